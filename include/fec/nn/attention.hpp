// fec/nn/attention.hpp: nn::MultiheadAttention, following torch.nn.MultiheadAttention
// (no dropout, no bias_k/bias_v, no add_zero_attn). With kdim = vdim = embed_dim (the
// default) the state is in_proj_weight [3E, E], in_proj_bias [3E], out_proj.weight,
// out_proj.bias; with a kdim or vdim of its own (cross-attention over keys/values of
// another width) torch's separate q_proj_weight [E, E], k_proj_weight [E, kdim] and
// v_proj_weight [E, vdim] replace in_proj_weight. Inputs: query (L, N, E), key (S, N, kdim),
// value (S, N, vdim); batch first with batch_first, or unbatched (L, E); attn_mask (L, S) or
// (N * num_heads, L, S), key_padding_mask (N, S); init as torch: xavier_uniform_ on the
// projection weights, zero biases, Linear init for out_proj.
//
// The attention itself is fec::scaled_dot_product_attention (ops/attention.hpp), row-blocked
// unless the weights are asked for (forward_with_weights materialises the probabilities).
#pragma once

#include <vector>

#include "fec/kernels/elementwise.hpp"
#include "fec/nn/init.hpp"
#include "fec/nn/linear.hpp"
#include "fec/nn/module.hpp"
#include "fec/ops/attention.hpp"
#include "fec/ops/shape.hpp"

namespace fec {

namespace nn {

struct MultiheadAttentionOptions {
  index_t embed_dim = 0;
  index_t num_heads = 1;
  bool bias = true;
  bool batch_first = false;
  index_t kdim = 0;  ///< key features; 0: embed_dim
  index_t vdim = 0;  ///< value features; 0: embed_dim
};

/// What MultiheadAttention::forward_with_weights() returns: the output and the attention
/// probabilities averaged over heads, (N, L, S) ((L, S) for unbatched input).
template <std::floating_point T>
struct AttentionResult {
  Var<T> output;
  Tensor<T> weights;
};

/// torch.nn.MultiheadAttention (see the file comment for the supported subset).
template <std::floating_point T = float>
class MultiheadAttention : public Module {
 public:
  using Options = MultiheadAttentionOptions;

  MultiheadAttention() = default;
  MultiheadAttention(const Options& opt, Generator& gen) : options_(opt) {
    FEC_CHECK(opt.embed_dim > 0 && opt.num_heads > 0 && opt.embed_dim % opt.num_heads == 0, ValueError,
              "MultiheadAttention: num_heads must be positive and divide embed_dim, got embed_dim=", opt.embed_dim,
              " num_heads=", opt.num_heads);
    FEC_CHECK(opt.kdim >= 0 && opt.vdim >= 0, ValueError,
              "MultiheadAttention: kdim and vdim must be >= 0 (0: embed_dim), got kdim=", opt.kdim, " vdim=", opt.vdim);
    const index_t e = opt.embed_dim;
    if (options_.kdim == 0) options_.kdim = e;
    if (options_.vdim == 0) options_.vdim = e;
    auto xavier = [&gen](index_t rows, index_t cols) {
      Tensor<T> w = Tensor<T>::empty({rows, cols});
      init::xavier_uniform_(w, gen);
      return Parameter<T>(std::move(w));
    };
    if (same_embed_dim()) {
      in_proj_weight_ = xavier(3 * e, e);
    } else {  // torch's order: q, k, v
      q_proj_weight_ = xavier(e, e);
      k_proj_weight_ = xavier(e, options_.kdim);
      v_proj_weight_ = xavier(e, options_.vdim);
    }
    out_proj_ = Linear<T>({.in = e, .out = e, .bias = opt.bias}, gen);
    if (opt.bias) {
      in_proj_bias_ = Parameter<T>(Tensor<T>::zeros({3 * e}));
      out_proj_.bias().mutable_value().zero_();
    }
  }

  /// kdim == vdim == embed_dim: one packed in_proj_weight (torch's _qkv_same_embed_dim).
  bool same_embed_dim() const { return options_.kdim == options_.embed_dim && options_.vdim == options_.embed_dim; }

  /// Attention of query (L, N, E) over key (S, N, kdim) and value (S, N, vdim) ((N, L, .)
  /// with batch_first, (L, .) unbatched). attn_mask: (L, S) or (N * num_heads, L, S);
  /// key_padding_mask (N, S).
  Var<T> forward(const Var<T>& query, const Var<T>& key, const Var<T>& value,
                 const AttentionMask<T>* attn_mask = nullptr, const AttentionMask<T>* key_padding_mask = nullptr,
                 bool is_causal = false) const {
    return run(query, key, value, attn_mask, key_padding_mask, is_causal, false).output;
  }
  /// Self-attention: forward(x, x, x).
  Var<T> forward(const Var<T>& x) const { return forward(x, x, x); }
  Var<T> operator()(const Var<T>& x) const { return forward(x); }
  /// Like forward(), also returning the head-averaged attention weights.
  AttentionResult<T> forward_with_weights(const Var<T>& query, const Var<T>& key, const Var<T>& value,
                                          const AttentionMask<T>* attn_mask = nullptr,
                                          const AttentionMask<T>* key_padding_mask = nullptr,
                                          bool is_causal = false) const {
    return run(query, key, value, attn_mask, key_padding_mask, is_causal, true);
  }

  void visit(Visitor<T>& v) {  // undefined parameters are skipped: torch's names and order either way
    v.parameter("in_proj_weight", in_proj_weight_);
    v.parameter("q_proj_weight", q_proj_weight_);
    v.parameter("k_proj_weight", k_proj_weight_);
    v.parameter("v_proj_weight", v_proj_weight_);
    v.parameter("in_proj_bias", in_proj_bias_);
    v.module("out_proj", out_proj_);
  }

  const Options& options() const { return options_; }
  /// Packed [3E, E] projection; undefined when kdim or vdim differs from embed_dim.
  Parameter<T>& in_proj_weight() { return in_proj_weight_; }
  /// Separate projections [E, E], [E, kdim], [E, vdim]; undefined when same_embed_dim().
  Parameter<T>& q_proj_weight() { return q_proj_weight_; }
  Parameter<T>& k_proj_weight() { return k_proj_weight_; }
  Parameter<T>& v_proj_weight() { return v_proj_weight_; }
  const Parameter<T>& q_proj_weight() const { return q_proj_weight_; }
  const Parameter<T>& k_proj_weight() const { return k_proj_weight_; }
  const Parameter<T>& v_proj_weight() const { return v_proj_weight_; }
  Parameter<T>& in_proj_bias() { return in_proj_bias_; }
  Linear<T>& out_proj() { return out_proj_; }
  const Parameter<T>& in_proj_weight() const { return in_proj_weight_; }
  const Parameter<T>& in_proj_bias() const { return in_proj_bias_; }
  const Linear<T>& out_proj() const { return out_proj_; }

 private:
  AttentionResult<T> run(const Var<T>& query, const Var<T>& key, const Var<T>& value,
                         const AttentionMask<T>* attn_mask, const AttentionMask<T>* key_padding_mask, bool is_causal,
                         bool want_weights) const {
    const index_t e = options_.embed_dim, h = options_.num_heads, dh = e / h;
    const bool batched = query.dim() == 3;
    FEC_CHECK((query.dim() == 2 || query.dim() == 3) && key.dim() == query.dim() && value.dim() == query.dim(),
              ShapeError, "MultiheadAttention::forward(): expected query, key, value of rank 3 (",
              options_.batch_first ? "N, L, E" : "L, N, E", ") or rank 2 (L, E), got ", to_string(query.shape()),
              ", ", to_string(key.shape()), ", ", to_string(value.shape()));
    // Everything below works on (N, L, E).
    auto to_nle = [&](const Var<T>& x) {
      if (!batched) return unsqueeze(x, 0);
      return options_.batch_first ? x : transpose(x, 0, 1);
    };
    const Var<T> q_in = to_nle(query), k_in = to_nle(key), v_in = to_nle(value);
    const index_t n = q_in.shape()[0], l = q_in.shape()[1], s = k_in.shape()[1];
    const index_t kd = options_.kdim, vd = options_.vdim;
    FEC_CHECK(q_in.shape()[2] == e && k_in.shape()[2] == kd && v_in.shape()[2] == vd && k_in.shape()[0] == n &&
                  v_in.shape()[0] == n && v_in.shape()[1] == s,
              ShapeError, "MultiheadAttention::forward(): expected embed dim ", e, ", key dim ", kd, ", value dim ",
              vd, " and matching batch and key/value lengths, got query ", to_string(query.shape()), ", key ",
              to_string(key.shape()), ", value ", to_string(value.shape()));
    const Var<T>* b_in = in_proj_bias_.defined() ? &in_proj_bias_.var() : nullptr;
    auto heads = [&](const Var<T>& x, index_t len) {  // (N, len, E) -> (N, H, len, dh)
      return permute(reshape(x, {n, len, h, dh}), {0, 2, 1, 3});
    };
    // Projection `part` (0 q, 1 k, 2 v) of x with weight w: x w^T + in_proj_bias[part].
    auto project = [&](const Var<T>& x, const Var<T>& w, index_t part, index_t len) {
      if (!b_in) return heads(linear(x, w), len);
      const Var<T> b = slice(*b_in, 0, part * e, (part + 1) * e);
      return heads(linear(x, w, &b), len);
    };
    Var<T> q, k, v;
    if (!same_embed_dim()) {
      q = project(q_in, q_proj_weight_.var(), 0, l);
      k = project(k_in, k_proj_weight_.var(), 1, s);
      v = project(v_in, v_proj_weight_.var(), 2, s);
    } else if (query.same_as(key) && key.same_as(value)) {  // self-attention: one GEMM
      const Var<T> qkv = linear(q_in, in_proj_weight_.var(), b_in);  // (N, L, 3E)
      const Var<T> split = permute(reshape(qkv, {n, l, 3, h, dh}), {2, 0, 3, 1, 4});  // (3, N, H, L, dh)
      q = select(split, 0, 0);
      k = select(split, 0, 1);
      v = select(split, 0, 2);
    } else {
      auto part_weight = [&](index_t part) { return slice(in_proj_weight_.var(), 0, part * e, (part + 1) * e); };
      q = project(q_in, part_weight(0), 0, l);
      k = project(k_in, part_weight(1), 1, s);
      v = project(v_in, part_weight(2), 2, s);
    }
    AttentionMask<T> mask = combined_mask(attn_mask, key_padding_mask, n, l, s, batched);
    auto [o, probs] = fec::detail::attention_with_probs(
        q, k, v, AttentionOptions<T>{.mask = mask.defined() ? &mask : nullptr, .is_causal = is_causal},
        "MultiheadAttention::forward()", want_weights);
    Var<T> y = out_proj_(reshape(permute(o, {0, 2, 1, 3}), {n, l, e}));  // (N, L, E)
    if (!batched) y = squeeze(y, 0);
    else if (!options_.batch_first) y = transpose(y, 0, 1);
    AttentionResult<T> result{std::move(y), Tensor<T>()};
    if (want_weights) {  // mean over heads: (N, H, L, S) -> (N, L, S)
      Tensor<T> w = Tensor<T>::zeros({n, l, s});
      for (index_t b = 0; b < n; ++b)
        for (index_t hh = 0; hh < h; ++hh) {
          const T* src = probs.data() + (b * h + hh) * l * s;
          T* dst = w.data() + b * l * s;
          for (index_t i = 0; i < l * s; ++i) dst[i] += src[i];
        }
      for (T& x : w.span()) x /= static_cast<T>(h);
      result.weights = batched ? w : w.reshape({l, s});
    }
    return result;
  }

  /// attn_mask and key_padding_mask as one additive mask broadcasting to (N, H, L, S).
  AttentionMask<T> combined_mask(const AttentionMask<T>* attn_mask, const AttentionMask<T>* kpm, index_t n,
                                 index_t l, index_t s, bool batched) const {
    const index_t h = options_.num_heads;
    Tensor<T> total;
    if (attn_mask && attn_mask->defined()) {
      const Shape& ms = attn_mask->shape();
      const bool two = ms == Shape{l, s}, three = ms == Shape{n * h, l, s};
      FEC_CHECK(two || three, ShapeError, "MultiheadAttention::forward(): attn_mask must be (", l, ", ", s, ") or (",
                n * h, ", ", l, ", ", s, "), got ", to_string(ms));
      total = attn_mask->bias().reshape(two ? Shape{1, 1, l, s} : Shape{n, h, l, s});
    }
    if (kpm && kpm->defined()) {
      const Shape want = batched ? Shape{n, s} : Shape{s};
      FEC_CHECK(kpm->shape() == want, ShapeError, "MultiheadAttention::forward(): key_padding_mask must be ",
                to_string(want), ", got ", to_string(kpm->shape()));
      const Tensor<T> pad = kpm->bias().reshape({n, 1, 1, s});
      total = total.defined() ? kernels::zip(total, pad, [](T a, T b) { return a + b; }, "MultiheadAttention::forward()")
                              : pad;
    }
    return total.defined() ? AttentionMask<T>::additive(std::move(total)) : AttentionMask<T>();
  }

  Options options_;
  Parameter<T> in_proj_weight_;
  Parameter<T> q_proj_weight_;
  Parameter<T> k_proj_weight_;
  Parameter<T> v_proj_weight_;
  Parameter<T> in_proj_bias_;
  Linear<T> out_proj_;
};

}  // namespace nn

}  // namespace fec

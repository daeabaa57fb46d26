// fec/nn/attention.hpp: scaled dot-product attention and nn::MultiheadAttention.
//
// scaled_dot_product_attention() is torch.nn.functional.scaled_dot_product_attention
// without dropout: softmax(q k^T * scale + mask) v with scale = 1/sqrt(E) by default, an
// optional additive or boolean mask broadcast to [..., L, S], and is_causal (query i sees
// keys j <= i). It is one fused op per (batch, head): two GEMMs and a row softmax forward,
// four GEMMs and the softmax backward in reverse; the attention probabilities are the only
// activation kept. A row whose keys are all masked gives zeros (torch gives NaN).
//
// nn::MultiheadAttention follows torch.nn.MultiheadAttention (kdim = vdim = embed_dim,
// no dropout, no bias_k/bias_v): state in_proj_weight [3E, E], in_proj_bias [3E],
// out_proj.weight, out_proj.bias; inputs (L, N, E), or (N, L, E) with batch_first, or
// unbatched (L, E); attn_mask (L, S) or (N * num_heads, L, S), key_padding_mask (N, S);
// init as torch: xavier_uniform_ in_proj_weight, zero biases, Linear init for out_proj.
#pragma once

#include <cmath>
#include <limits>
#include <optional>
#include <vector>

#include <Eigen/Core>

#include "fec/kernels/elementwise.hpp"
#include "fec/kernels/gemm.hpp"
#include "fec/nn/init.hpp"
#include "fec/nn/linear.hpp"
#include "fec/nn/module.hpp"
#include "fec/ops/detail.hpp"
#include "fec/ops/shape.hpp"

namespace fec {

/// An attention mask, held as the additive bias added to the scores (0 or -inf for
/// boolean masks). Its shape must broadcast to the scores' [..., L, S].
template <std::floating_point T>
class AttentionMask {
 public:
  AttentionMask() = default;
  /// Added to q k^T * scale (a float attn_mask in torch).
  static AttentionMask additive(Tensor<T> bias) {
    FEC_CHECK(bias.defined() && bias.dim() >= 1, ShapeError, "AttentionMask::additive(): needs a mask of rank >= 1");
    AttentionMask m;
    m.bias_ = std::move(bias);
    return m;
  }
  /// true: the query may attend to the key (F.scaled_dot_product_attention's bool mask).
  static AttentionMask allowed(const std::vector<bool>& allow, const Shape& shape) {
    return from_bool(allow, shape, true, "AttentionMask::allowed()");
  }
  /// true: the query may not attend to the key (nn.MultiheadAttention's bool masks).
  static AttentionMask blocked(const std::vector<bool>& block, const Shape& shape) {
    return from_bool(block, shape, false, "AttentionMask::blocked()");
  }

  bool defined() const { return bias_.defined(); }
  const Tensor<T>& bias() const { return bias_; }
  const Shape& shape() const { return bias_.shape(); }

 private:
  static AttentionMask from_bool(const std::vector<bool>& bits, const Shape& shape, bool true_allows,
                                 const char* call) {
    FEC_CHECK(!shape.empty() && fec::numel(shape) == static_cast<index_t>(bits.size()), ShapeError, call, ": ",
              bits.size(), " flags do not fill the shape ", to_string(shape));
    AttentionMask m;
    m.bias_ = Tensor<T>::empty(shape);
    for (std::size_t i = 0; i < bits.size(); ++i)
      m.bias_[static_cast<index_t>(i)] = bits[i] == true_allows ? T(0) : -std::numeric_limits<T>::infinity();
    return m;
  }
  Tensor<T> bias_;
};

template <std::floating_point T>
struct AttentionOptions {
  const AttentionMask<T>* mask = nullptr;
  bool is_causal = false;
  std::optional<double> scale = std::nullopt;  // default 1 / sqrt(E)
};

namespace detail {

/// Scores -> probabilities in place for one [L, S] block: mask, causal cut, row softmax.
template <class T>
void attention_softmax(T* p, index_t l, index_t s, const T* mask, index_t mask_rs, index_t mask_cs, bool causal) {
  constexpr T neg_inf = -std::numeric_limits<T>::infinity();
  for (index_t i = 0; i < l; ++i) {
    T* row = p + i * s;
    if (mask) {
      const T* mrow = mask + i * mask_rs;
      if (mask_cs == 1)
        Eigen::Map<Eigen::Array<T, Eigen::Dynamic, 1>>(row, s) += Eigen::Map<const Eigen::Array<T, Eigen::Dynamic, 1>>(mrow, s);
      else
        for (index_t j = 0; j < s; ++j) row[j] += mrow[j * mask_cs];
    }
    const index_t end = causal ? std::min(s, i + 1) : s;
    for (index_t j = end; j < s; ++j) row[j] = neg_inf;
    T m = neg_inf;
    for (index_t j = 0; j < end; ++j) m = std::max(m, row[j]);
    if (m == neg_inf) {  // every key masked: the row attends to nothing
      std::fill_n(row, s, T(0));
      continue;
    }
    auto live = Eigen::Map<Eigen::Array<T, Eigen::Dynamic, 1>>(row, end);
    live = (live - m).exp();  // Eigen's vectorised exp: the softmax's hot loop
    live *= T(1) / live.sum();
    for (index_t j = end; j < s; ++j) row[j] = T(0);
  }
}

/// The attention op; also returns the probabilities [..., L, S] (MultiheadAttention's weights).
template <std::floating_point T>
std::pair<Var<T>, Tensor<T>> attention_with_probs(const Var<T>& q, const Var<T>& k, const Var<T>& v,
                                                   const AttentionOptions<T>& opt, const char* call) {
  FEC_CHECK(q.dim() >= 2 && k.dim() == q.dim() && v.dim() == q.dim(), ShapeError, call,
            ": query, key and value need one rank >= 2, got ", to_string(q.shape()), ", ", to_string(k.shape()),
            ", ", to_string(v.shape()));
  const index_t r = q.dim();
  const Shape batch(q.shape().begin(), q.shape().end() - 2);
  FEC_CHECK(Shape(k.shape().begin(), k.shape().end() - 2) == batch &&
                Shape(v.shape().begin(), v.shape().end() - 2) == batch,
            ShapeError, call, ": query, key and value must share the batch dims, got ", to_string(q.shape()), ", ",
            to_string(k.shape()), ", ", to_string(v.shape()));
  const index_t l = q.shape()[r - 2], e = q.shape()[r - 1], s = k.shape()[r - 2], ev = v.shape()[r - 1];
  FEC_CHECK(k.shape()[r - 1] == e && v.shape()[r - 2] == s, ShapeError, call,
            ": expected key [..., S, E] and value [..., S, Ev] for query [..., L, E], got query ",
            to_string(q.shape()), ", key ", to_string(k.shape()), ", value ", to_string(v.shape()));
  const double scale_d = opt.scale.value_or(1.0 / std::sqrt(static_cast<double>(std::max<index_t>(e, 1))));
  const T scale = static_cast<T>(scale_d);
  Shape scores = batch;
  scores.push_back(l);
  scores.push_back(s);
  Shape mstrides;
  const T* mask = nullptr;
  if (opt.mask && opt.mask->defined()) {
    const Shape& ms = opt.mask->shape();
    bool fits = ms.size() <= scores.size();
    for (std::size_t i = 0; fits && i < ms.size(); ++i) {
      const index_t want = scores[scores.size() - ms.size() + i];
      fits = ms[i] == want || ms[i] == 1;
    }
    FEC_CHECK(fits, ShapeError, call, ": mask ", to_string(ms), " does not broadcast to the scores ",
              to_string(scores));
    mstrides = broadcast_strides(ms, scores);
    mask = opt.mask->bias().data();
  }
  const index_t nb = fec::numel(batch);
  Tensor<T> probs = Tensor<T>::empty(scores);
  Shape out_shape = batch;
  out_shape.push_back(l);
  out_shape.push_back(ev);
  Tensor<T> out = Tensor<T>::empty(out_shape);
  const T* pq = q.value().data();
  const T* pk = k.value().data();
  const T* pv = v.value().data();
  T* pp = probs.data();
  T* po = out.data();
  const bool causal = opt.is_causal;
  auto mask_offset = [&mstrides, &batch](index_t b) {
    index_t off = 0;
    for (index_t d = static_cast<index_t>(batch.size()) - 1; d >= 0; --d) {
      off += (b % batch[d]) * mstrides[d];
      b /= batch[d];
    }
    return off;
  };
  const index_t mrs = mask ? mstrides[scores.size() - 2] : 0, mcs = mask ? mstrides[scores.size() - 1] : 0;
  parallel_for(0, nb, 1, [&](index_t lo, index_t hi) {
    for (index_t b = lo; b < hi; ++b) {
      T* pb = pp + b * l * s;
      kernels::gemm(false, true, l, s, e, scale, pq + b * l * e, e, pk + b * s * e, e, T(0), pb, s);
      attention_softmax(pb, l, s, mask ? mask + mask_offset(b) : nullptr, mrs, mcs, causal);
      kernels::gemm(false, false, l, ev, s, T(1), pb, s, pv + b * s * ev, ev, T(0), po + b * l * ev, ev);
    }
  });
  Var<T> y = autograd::record(std::move(out), "scaled_dot_product_attention", {&q, &k, &v},
                              [probs, nb, l, s, e, ev, scale](autograd::Node<T>& n) {
    const T* g = n.grad.data();
    const T* pq = n.input_value(0).data();
    const T* pk = n.input_value(1).data();
    const T* pv = n.input_value(2).data();
    const T* pp = probs.data();
    const bool nq = n.input_needs_grad(0), nk = n.input_needs_grad(1), nv = n.input_needs_grad(2);
    Tensor<T> dq, dk, dv;
    if (nq) dq = Tensor<T>::empty(n.input_shape(0));
    if (nk) dk = Tensor<T>::empty(n.input_shape(1));
    if (nv) dv = Tensor<T>::empty(n.input_shape(2));
    parallel_for(0, nb, 1, [&](index_t lo, index_t hi) {
      std::vector<T> ds(static_cast<std::size_t>(l * s));
      for (index_t b = lo; b < hi; ++b) {
        const T* P = pp + b * l * s;
        const T* G = g + b * l * ev;
        if (nv) kernels::gemm(true, false, s, ev, l, T(1), P, s, G, ev, T(0), dv.data() + b * s * ev, ev);
        if (!nq && !nk) continue;
        // dP = G V^T, then dS = P * (dP - rowsum(dP * P)) (the softmax backward).
        kernels::gemm(false, true, l, s, ev, T(1), G, ev, pv + b * s * ev, ev, T(0), ds.data(), s);
        for (index_t i = 0; i < l; ++i) {
          auto row = Eigen::Map<Eigen::Array<T, Eigen::Dynamic, 1>>(ds.data() + i * s, s);
          const auto prow = Eigen::Map<const Eigen::Array<T, Eigen::Dynamic, 1>>(P + i * s, s);
          const T dot = (row * prow).sum();
          row = prow * (row - dot);
        }
        if (nq) kernels::gemm(false, false, l, e, s, scale, ds.data(), s, pk + b * s * e, e, T(0), dq.data() + b * l * e, e);
        if (nk) kernels::gemm(true, false, s, e, l, scale, ds.data(), s, pq + b * l * e, e, T(0), dk.data() + b * s * e, e);
      }
    });
    if (nq) ops::detail::send(n, 0, std::move(dq));
    if (nk) ops::detail::send(n, 1, std::move(dk));
    if (nv) ops::detail::send(n, 2, std::move(dv));
  });
  return {std::move(y), std::move(probs)};
}

}  // namespace detail

/// softmax(q k^T * scale + mask) v: q [..., L, E], k [..., S, E], v [..., S, Ev] -> [..., L, Ev].
template <std::floating_point T>
Var<T> scaled_dot_product_attention(const Var<T>& q, const Var<T>& k, const Var<T>& v,
                                    const AttentionOptions<T>& opt = {}) {
  return fec::detail::attention_with_probs(q, k, v, opt, "scaled_dot_product_attention()").first;
}

namespace nn {

struct MultiheadAttentionOptions {
  index_t embed_dim = 0;
  index_t num_heads = 1;
  bool bias = true;
  bool batch_first = false;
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
    const index_t e = opt.embed_dim;
    Tensor<T> w = Tensor<T>::empty({3 * e, e});
    init::xavier_uniform_(w, gen);
    in_proj_weight_ = Parameter<T>(std::move(w));
    out_proj_ = Linear<T>({.in = e, .out = e, .bias = opt.bias}, gen);
    if (opt.bias) {
      in_proj_bias_ = Parameter<T>(Tensor<T>::zeros({3 * e}));
      out_proj_.bias().mutable_value().zero_();
    }
  }

  /// Attention of query (L, N, E) over key/value (S, N, E) ((N, L, E) with batch_first,
  /// (L, E) unbatched). attn_mask: (L, S) or (N * num_heads, L, S); key_padding_mask (N, S).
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

  void visit(Visitor<T>& v) {
    v.parameter("in_proj_weight", in_proj_weight_);
    v.parameter("in_proj_bias", in_proj_bias_);
    v.module("out_proj", out_proj_);
  }

  const Options& options() const { return options_; }
  Parameter<T>& in_proj_weight() { return in_proj_weight_; }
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
    FEC_CHECK(q_in.shape()[2] == e && k_in.shape()[2] == e && v_in.shape()[2] == e && k_in.shape()[0] == n &&
                  v_in.shape()[0] == n && v_in.shape()[1] == s,
              ShapeError, "MultiheadAttention::forward(): expected embed dim ", e,
              " and matching batch and key/value lengths, got query ", to_string(query.shape()), ", key ",
              to_string(key.shape()), ", value ", to_string(value.shape()));
    const Var<T>* b_in = in_proj_bias_.defined() ? &in_proj_bias_.var() : nullptr;
    auto heads = [&](const Var<T>& x, index_t len) {  // (N, len, E) -> (N, H, len, dh)
      return permute(reshape(x, {n, len, h, dh}), {0, 2, 1, 3});
    };
    Var<T> q, k, v;
    if (query.same_as(key) && key.same_as(value)) {  // self-attention: one projection GEMM
      const Var<T> qkv = linear(q_in, in_proj_weight_.var(), b_in);  // (N, L, 3E)
      const Var<T> split = permute(reshape(qkv, {n, l, 3, h, dh}), {2, 0, 3, 1, 4});  // (3, N, H, L, dh)
      q = select(split, 0, 0);
      k = select(split, 0, 1);
      v = select(split, 0, 2);
    } else {
      auto project = [&](const Var<T>& x, index_t part, index_t len) {
        const Var<T> w = slice(in_proj_weight_.var(), 0, part * e, (part + 1) * e);
        if (!b_in) return heads(linear(x, w), len);
        const Var<T> b = slice(*b_in, 0, part * e, (part + 1) * e);
        return heads(linear(x, w, &b), len);
      };
      q = project(q_in, 0, l);
      k = project(k_in, 1, s);
      v = project(v_in, 2, s);
    }
    AttentionMask<T> mask = combined_mask(attn_mask, key_padding_mask, n, l, s, batched);
    auto [o, probs] = fec::detail::attention_with_probs(
        q, k, v, AttentionOptions<T>{.mask = mask.defined() ? &mask : nullptr, .is_causal = is_causal},
        "MultiheadAttention::forward()");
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
  Parameter<T> in_proj_bias_;
  Linear<T> out_proj_;
};

}  // namespace nn

}  // namespace fec

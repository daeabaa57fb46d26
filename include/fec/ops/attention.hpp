// fec/ops/attention.hpp: differentiable scaled dot-product attention,
// torch.nn.functional.scaled_dot_product_attention without dropout:
// softmax(q k^T * scale + mask) v with scale = 1/sqrt(E) by default, an optional additive
// or boolean mask broadcast to [..., L, S], and is_causal (query i sees keys j <= i). A row
// whose keys are all masked gives zeros (torch gives NaN).
//
// One fused op per call, computed by kernels/attention.hpp in one of two ways:
// AttentionPath::row_blocked never holds the [..., L, S] probabilities: the forward works in
// blocks of query rows and saves only the per-row log-sum-exp [..., L]; the backward
// recomputes each block's probabilities from it (one more GEMM). AttentionPath::materialized
// keeps the probabilities (L * S per slice); MultiheadAttention uses it when it returns the
// attention weights. The default, AttentionPath::automatic, materialises small problems (where
// that is faster: up to 4 MiB of probabilities per slice and 64 MiB per call) and
// row-blocks the rest.
#pragma once

#include <cmath>
#include <limits>
#include <optional>
#include <utility>
#include <vector>

#include "fec/kernels/attention.hpp"
#include "fec/ops/detail.hpp"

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

/// How scaled_dot_product_attention computes; both give the same results up to rounding
/// (tested: 1e-12 relative in double), and each is bitwise independent of the thread count.
enum class AttentionPath {
  automatic,     ///< materialized while a slice's probabilities take at most 4 MiB and the
                 ///< call's 64 MiB (kernels/attention.hpp says why), row_blocked beyond
  row_blocked,   ///< saves lse [..., L]; backward recomputes probabilities by row blocks
  materialized,  ///< saves the probabilities [..., L, S]
};

template <std::floating_point T>
struct AttentionOptions {
  const AttentionMask<T>* mask = nullptr;
  bool is_causal = false;
  std::optional<double> scale = std::nullopt;  // default 1 / sqrt(E)
  AttentionPath path = AttentionPath::automatic;
};

namespace detail {

/// Whether a call of `slices` problems of L queries and S keys keeps its probabilities.
template <std::floating_point T>
bool attention_materializes(AttentionPath path, index_t slices, index_t l, index_t s) {
  if (path != AttentionPath::automatic) return path == AttentionPath::materialized;
  const double slice = static_cast<double>(l) * static_cast<double>(s) * sizeof(T);
  return slice <= static_cast<double>(kernels::kAttentionMaterializeSliceBytes) &&
         slice * static_cast<double>(slices) <= static_cast<double>(kernels::kAttentionMaterializeBytes);
}

/// The attention op. With want_probs (or AttentionPath::materialized) it also returns the
/// probabilities [..., L, S] (MultiheadAttention's weights); otherwise an undefined tensor.
template <std::floating_point T>
std::pair<Var<T>, Tensor<T>> attention_with_probs(const Var<T>& q, const Var<T>& k, const Var<T>& v,
                                                   const AttentionOptions<T>& opt, const char* call,
                                                   bool want_probs = false) {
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
  kernels::AttentionGeometry g;
  g.slices = fec::numel(batch);
  g.l = l;
  g.s = s;
  g.e = e;
  g.ev = ev;
  g.scale = opt.scale.value_or(1.0 / std::sqrt(static_cast<double>(std::max<index_t>(e, 1))));
  g.causal = opt.is_causal;
  Shape scores = batch;
  scores.push_back(l);
  scores.push_back(s);
  kernels::AttentionMaskView<T> mask;
  const bool materialize = want_probs || attention_materializes<T>(opt.path, g.slices, l, s);
  const bool recording = autograd::is_grad_enabled() && (q.requires_grad() || k.requires_grad() || v.requires_grad());
  // The row-blocked backward re-reads the mask: it keeps its own copy (the caller's tensor
  // may change before backward runs), the mask's size; the materialised one needs none.
  Tensor<T> mask_bias;
  if (opt.mask && opt.mask->defined()) {
    const Shape& ms = opt.mask->shape();
    bool fits = ms.size() <= scores.size();
    for (std::size_t i = 0; fits && i < ms.size(); ++i) {
      const index_t want = scores[scores.size() - ms.size() + i];
      fits = ms[i] == want || ms[i] == 1;
    }
    FEC_CHECK(fits, ShapeError, call, ": mask ", to_string(ms), " does not broadcast to the scores ",
              to_string(scores));
    const Shape strides = broadcast_strides(ms, scores);
    mask_bias = recording && !materialize ? opt.mask->bias().clone() : opt.mask->bias();
    mask.data = mask_bias.data();
    mask.batch = batch;
    mask.batch_strides = Shape(strides.begin(), strides.end() - 2);
    mask.row_stride = strides[scores.size() - 2];
    mask.col_stride = strides[scores.size() - 1];
  }
  Shape out_shape = batch;
  out_shape.push_back(l);
  out_shape.push_back(ev);
  Tensor<T> out = Tensor<T>::empty(out_shape);
  Tensor<T> probs = materialize ? Tensor<T>::empty(scores) : Tensor<T>();
  Tensor<T> lse = materialize ? Tensor<T>() : Tensor<T>::empty({g.slices, l});
  kernels::attention_forward(g, q.value().data(), k.value().data(), v.value().data(), mask, out.data(),
                             materialize ? static_cast<T*>(nullptr) : lse.data(),
                             materialize ? probs.data() : static_cast<T*>(nullptr));
  if (materialize || !recording) {  // the backward will not read the mask: hold nothing of it
    mask = {};
    mask_bias = Tensor<T>();
  }
  Var<T> y = autograd::record(std::move(out), "scaled_dot_product_attention", {&q, &k, &v},
                              [g, mask, mask_bias, probs, lse](autograd::Node<T>& n) {
    const bool nq = n.input_needs_grad(0), nk = n.input_needs_grad(1), nv = n.input_needs_grad(2);
    Tensor<T> dq, dk, dv;
    if (nq) dq = Tensor<T>::empty(n.input_value(0).shape());
    if (nk) dk = Tensor<T>::empty(n.input_value(1).shape());
    if (nv) dv = Tensor<T>::empty(n.input_value(2).shape());
    kernels::attention_backward(g, n.input_value(0).data(), n.input_value(1).data(), n.input_value(2).data(), mask,
                                lse.defined() ? lse.data() : nullptr, probs.defined() ? probs.data() : nullptr,
                                n.grad.data(), nq ? dq.data() : nullptr, nk ? dk.data() : nullptr,
                                nv ? dv.data() : nullptr);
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

}  // namespace fec

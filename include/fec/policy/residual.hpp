// fec/policy/residual.hpp: the residual actor and twin critics of the paper's BC+RL controller
// (REFERENCES.md section 2, "BC+RL"): a frozen BC policy proposes a base action a_BC, a small
// residual delta is learnt with TD3 on top of it.
//
//   obs    = [features (feature_dim), g (cond_dim), base action (action_dim)]
//   actor  : obs -> (Linear -> LayerNorm -> ReLU) x {512, 512, 256} -> Linear(256 -> 7)
//            delta = tanh(.) * delta_scale,  delta_scale = [0.1 x 6 arm dims, 2.0 gripper]
//   critic : [obs, delta] -> (Linear -> LayerNorm -> ReLU) x {512, 512, 256} -> Linear(256 -> 1)
//   action : arm = clip(a_BC + delta, -1, 1); gripper = sign(base + delta_g)
//
// The actor's output Linear starts with weight and bias exactly zero, so delta = 0 and the
// composed action is the (clipped) BC action until TD3 moves it. sign() maps 0 to +1: the
// kitchen reads a gripper command >= 0 as open (examples/kitchen/kitchen/robot.hpp).
//
// ResidualActor satisfies rl::ActorModule (forward(obs) -> delta [N, action_dim]) and
// ResidualCritic rl::CriticModule (forward(obs, delta) -> Q [N, 1]); TD3<ResidualActor<>,
// ResidualCritic<>> trains them. For the control loop, ResidualActor::act_into() runs one step
// at batch 1 from spans into preallocated workspace: no graph, no heap allocation, forward()'s
// numbers to 1e-5 with float weights, or within binary16 rounding with act_precision f16
// (tests/policy/residual_test.cpp, tests/alloc/alloc_test.cpp).
#pragma once

#include <algorithm>
#include <bit>
#include <cmath>
#include <concepts>
#include <cstdint>
#include <limits>
#include <span>
#include <string>
#include <utility>
#include <vector>

#include "fec/autograd/var.hpp"
#include "fec/core/error.hpp"
#include "fec/core/random.hpp"
#include "fec/core/tensor.hpp"
#include "fec/io/dtype.hpp"
#include "fec/kernels/gemm.hpp"
#include "fec/nn/linear.hpp"
#include "fec/nn/module.hpp"
#include "fec/nn/norm.hpp"
#include "fec/ops/arithmetic.hpp"
#include "fec/ops/pointwise.hpp"
#include "fec/ops/shape.hpp"

#if defined(__AVX512F__) || (defined(__AVX2__) && defined(__FMA__) && defined(__F16C__))
#include <immintrin.h>
#endif

namespace fec::policy {

/// The paper's per-dimension residual limits: 0.1 for each of the 6 arm dims, 2.0 for the gripper.
inline std::vector<double> default_delta_scale() { return {0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 2.0}; }

/// The weights act_into() multiplies with. f32: the parameters themselves (the numbers of
/// forward()). f16: a binary16 copy (round to nearest even), half the bytes to stream per step;
/// the copy is remade whenever a weight tensor's version changes (optimizer steps, Polyak
/// updates, copy_() and load_state_dict() bump it), so it never acts with stale weights.
/// Activations, biases and LayerNorm stay float. float actors only.
enum class ActPrecision { f32, f16 };

struct ResidualActorOptions {
  index_t feature_dim = 256;               ///< BC features per step
  index_t cond_dim = 256;                  ///< d_g, the future condition g (0: a NoFuture base policy)
  index_t action_dim = 7;                  ///< arm dims then the gripper (last)
  std::vector<index_t> hidden = {512, 512, 256};
  std::vector<double> delta_scale = default_delta_scale();  ///< one limit per action dim
  double layer_norm_eps = 1e-5;
  ActPrecision act_precision = ActPrecision::f32;  ///< act_into()'s weights (forward() is always T)
};

struct ResidualCriticOptions {
  index_t feature_dim = 256;
  index_t cond_dim = 256;
  index_t action_dim = 7;  ///< size of the base action and of delta
  std::vector<index_t> hidden = {512, 512, 256};
  double layer_norm_eps = 1e-5;
};

namespace detail {

/// Options shared by actor and critic; `call` names the constructor in messages.
inline void check_residual_sizes(const char* call, index_t feature_dim, index_t cond_dim, index_t action_dim,
                                 const std::vector<index_t>& hidden, double eps) {
  FEC_CHECK(feature_dim >= 1, ValueError, call, ": feature_dim must be >= 1, got ", feature_dim);
  FEC_CHECK(cond_dim >= 0, ValueError, call, ": cond_dim must be >= 0 (0: a NoFuture base policy, no g), got ",
            cond_dim);
  FEC_CHECK(action_dim >= 2, ValueError, call, ": action_dim must be >= 2 (arm dims then the gripper), got ",
            action_dim);
  FEC_CHECK(!hidden.empty(), ValueError, call, ": hidden must list at least one layer width");
  for (std::size_t i = 0; i < hidden.size(); ++i)
    FEC_CHECK(hidden[i] >= 1, ValueError, call, ": hidden[", i, "] must be >= 1, got ", hidden[i]);
  FEC_CHECK(eps >= 0 && std::isfinite(eps), ValueError, call, ": layer_norm_eps must be finite and >= 0, got ", eps);
}

/// The trunk both networks share: (Linear -> LayerNorm -> ReLU) per hidden width.
template <std::floating_point T>
struct LayerNormTrunk : nn::Module {
  std::vector<nn::Linear<T>> fc;
  std::vector<nn::LayerNorm<T>> ln;

  LayerNormTrunk() = default;
  LayerNormTrunk(index_t in, const std::vector<index_t>& hidden, double eps, Generator& gen) {
    for (index_t width : hidden) {
      fc.emplace_back(nn::LinearOptions{.in = in, .out = width}, gen);
      ln.emplace_back(nn::LayerNormOptions{.normalized_shape = {width}, .eps = eps});
      in = width;
    }
  }
  Var<T> forward(Var<T> h) const {
    for (std::size_t i = 0; i < fc.size(); ++i) h = relu(ln[i](fc[i](h)));
    return h;
  }
  void visit(nn::Visitor<T>& v) {
    for (std::size_t i = 0; i < fc.size(); ++i) {
      v.module("fc" + std::to_string(i), fc[i]);
      v.module("ln" + std::to_string(i), ln[i]);
    }
  }
};

/// y = LayerNorm(y) then ReLU, in place, on one row of n values (two passes, float sums over
/// at most a few hundred values; double would not change a test's tolerance).
template <std::floating_point T>
void layer_norm_relu_row(T* y, index_t n, const T* w, const T* b, T eps) {
  T s = 0;
  for (index_t i = 0; i < n; ++i) s += y[i];
  const T m = s / static_cast<T>(n);
  T ss = 0;
  for (index_t i = 0; i < n; ++i) ss += (y[i] - m) * (y[i] - m);
  const T rstd = T(1) / std::sqrt(ss / static_cast<T>(n) + eps);
  for (index_t i = 0; i < n; ++i) y[i] = std::max(T(0), (y[i] - m) * rstd * w[i] + b[i]);
}

/// y[n] = b[n] + sum_k W[n, k] x[k]: one row through a Linear (weight [out, in] row-major).
template <std::floating_point T>
void linear_row(const nn::Linear<T>& fc, const T* x, T* y) {
  const index_t in = fc.options().in, out = fc.options().out;
  const T* b = fc.bias().value().data();
  std::copy(b, b + out, y);
  kernels::gemm<T>(false, true, 1, out, in, T(1), x, in, fc.weight().value().data(), in, T(1), y, out);
}

/// Rows of a binary16 weight copy are padded to a multiple of this many values (zeros).
inline constexpr index_t kF16RowPad = 16;
inline index_t f16_row_stride(index_t in) { return (in + kF16RowPad - 1) / kF16RowPad * kF16RowPad; }

/// dst[r * ld + k] = binary16(src[r * in + k]), padding k in [in, ld) with +0.
inline void encode_f16_rows(const float* src, index_t rows, index_t in, std::uint16_t* dst) {
  const index_t ld = f16_row_stride(in);
  for (index_t r = 0; r < rows; ++r) {
    const float* s = src + r * in;
    std::uint16_t* d = dst + r * ld;
    index_t k = 0;
#if defined(__F16C__)
    for (; k + 8 <= in; k += 8)
      _mm_storeu_si128(reinterpret_cast<__m128i*>(d + k),
                       _mm256_cvtps_ph(_mm256_loadu_ps(s + k), _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC));
#endif
    for (; k < in; ++k) d[k] = io::f16_from_float(s[k]);
    for (; k < ld; ++k) d[k] = 0;
  }
}

/// binary16 bits -> float, exactly (subnormals included), without branches on the common
/// path: shift the exponent and mantissa into place and rescale by 2^112 (float's exponent
/// bias minus binary16's, 127 - 15), which also normalises subnormals; inf and NaN set all
/// exponent bits. Written so that the scalar fallback vectorises.
inline float f16_to_float_fast(std::uint16_t h) {
  const std::uint32_t magnitude = static_cast<std::uint32_t>(h & 0x7fffu) << 13;
  float f = std::bit_cast<float>(magnitude) * 0x1.0p112f;
  std::uint32_t u = std::bit_cast<std::uint32_t>(f);
  if ((h & 0x7c00u) == 0x7c00u) u |= 0x7f800000u;  // inf / NaN
  return std::bit_cast<float>(u | (static_cast<std::uint32_t>(h & 0x8000u) << 16));
}

/// y[n] = b[n] + sum_k W16[n, k] x[k] with W16 [out, ld] binary16 (zero-padded rows) and x
/// holding ld floats (zeros past the layer's input width).
inline void linear_row_f16(const std::uint16_t* w, index_t ld, index_t out, const float* x, const float* b,
                           float* y) {
  index_t r = 0;
#if defined(__AVX512F__)
  // Four rows at a time share each load of x; ld is a multiple of 16.
  for (; r + 4 <= out; r += 4) {
    __m512 a0 = _mm512_setzero_ps(), a1 = a0, a2 = a0, a3 = a0;
    const std::uint16_t* p = w + r * ld;
    for (index_t k = 0; k < ld; k += 16) {
      const __m512 xv = _mm512_loadu_ps(x + k);
      auto row = [&](index_t i) {
        return _mm512_cvtph_ps(_mm256_loadu_si256(reinterpret_cast<const __m256i*>(p + i * ld + k)));
      };
      a0 = _mm512_fmadd_ps(row(0), xv, a0);
      a1 = _mm512_fmadd_ps(row(1), xv, a1);
      a2 = _mm512_fmadd_ps(row(2), xv, a2);
      a3 = _mm512_fmadd_ps(row(3), xv, a3);
    }
    y[r] = b[r] + _mm512_reduce_add_ps(a0);
    y[r + 1] = b[r + 1] + _mm512_reduce_add_ps(a1);
    y[r + 2] = b[r + 2] + _mm512_reduce_add_ps(a2);
    y[r + 3] = b[r + 3] + _mm512_reduce_add_ps(a3);
  }
#elif defined(__AVX2__) && defined(__FMA__) && defined(__F16C__)
  for (; r + 2 <= out; r += 2) {
    __m256 a0 = _mm256_setzero_ps(), a1 = a0;
    const std::uint16_t* p = w + r * ld;
    for (index_t k = 0; k < ld; k += 8) {
      const __m256 xv = _mm256_loadu_ps(x + k);
      a0 = _mm256_fmadd_ps(_mm256_cvtph_ps(_mm_loadu_si128(reinterpret_cast<const __m128i*>(p + k))), xv, a0);
      a1 = _mm256_fmadd_ps(_mm256_cvtph_ps(_mm_loadu_si128(reinterpret_cast<const __m128i*>(p + ld + k))), xv, a1);
    }
    alignas(32) float s0[8], s1[8];
    _mm256_store_ps(s0, a0);
    _mm256_store_ps(s1, a1);
    float t0 = 0, t1 = 0;
    for (int i = 0; i < 8; ++i) t0 += s0[i], t1 += s1[i];
    y[r] = b[r] + t0;
    y[r + 1] = b[r + 1] + t1;
  }
#endif
  for (; r < out; ++r) {  // the remaining rows, or all of them without the vector units
    // kF16RowPad partial sums (ld is a multiple of it): independent lanes the compiler
    // vectorises, where one running sum would serialise on the add latency.
    const std::uint16_t* p = w + r * ld;
    float acc[kF16RowPad] = {};
    for (index_t k = 0; k < ld; k += kF16RowPad)
      for (index_t j = 0; j < kF16RowPad; ++j) acc[j] += f16_to_float_fast(p[k + j]) * x[k + j];
    float total = 0;
    for (index_t j = 0; j < kF16RowPad; ++j) total += acc[j];
    y[r] = b[r] + total;
  }
}

}  // namespace detail

/// sign() of the composition: +1 for x >= 0 (the kitchen's "open"), -1 below.
template <std::floating_point T>
constexpr T gripper_sign(T x) {
  return x >= T(0) ? T(1) : T(-1);
}

/// action = [clip(base_arm + delta_arm, -1, 1), sign(base_g + delta_g)] for one step; the
/// gripper is the last entry. No allocation; out may alias neither input.
template <std::floating_point T>
void compose_action_into(std::span<const T> base, std::span<const T> delta, std::span<T> out) {
  FEC_CHECK(base.size() >= 2 && delta.size() == base.size() && out.size() == base.size(), ShapeError,
            "compose_action_into(): base, delta and out must have the same size >= 2, got ", base.size(), ", ",
            delta.size(), " and ", out.size());
  const std::size_t a = base.size();
  for (std::size_t i = 0; i < a; ++i)
    FEC_CHECK(std::isfinite(base[i]) && std::isfinite(delta[i]), ValueError, "compose_action_into(): entry ", i,
              " is not finite: base ", base[i], ", delta ", delta[i]);
  for (std::size_t i = 0; i + 1 < a; ++i) out[i] = std::clamp(base[i] + delta[i], T(-1), T(1));
  out[a - 1] = gripper_sign(base[a - 1] + delta[a - 1]);
}

/// The composition on tensors: base and delta [N, A] (or [A]) -> actions of the same shape.
template <std::floating_point T>
Tensor<T> compose_action(const Tensor<T>& base, const Tensor<T>& delta) {
  FEC_CHECK(base.defined() && delta.defined() && (base.dim() == 1 || base.dim() == 2) && base.shape() == delta.shape(),
            ShapeError, "compose_action(): expected base and delta of one shape [N, A] or [A], got ",
            base.defined() ? to_string(base.shape()) : std::string("undefined"), " and ",
            delta.defined() ? to_string(delta.shape()) : std::string("undefined"));
  const index_t a = base.shape().back(), rows = base.numel() / std::max<index_t>(a, 1);
  FEC_CHECK(a >= 2, ShapeError, "compose_action(): the action needs arm dims and a gripper (A >= 2), got shape ",
            to_string(base.shape()));
    Tensor<T> out = Tensor<T>::empty(base.shape());
  for (index_t r = 0; r < rows; ++r)
    compose_action_into<T>(std::span<const T>(base.data() + r * a, a), std::span<const T>(delta.data() + r * a, a),
                           std::span<T>(out.data() + r * a, a));
  return out;
}

/// obs = [features, g, base] along the last dim: [N, F], [N, G], [N, A] -> [N, F + G + A].
template <std::floating_point T>
Tensor<T> residual_obs(const Tensor<T>& features, const Tensor<T>& g, const Tensor<T>& base) {
  FEC_CHECK(features.defined() && g.defined() && base.defined() && features.dim() == 2 && g.dim() == 2 &&
                base.dim() == 2 && g.size(0) == features.size(0) && base.size(0) == features.size(0),
            ShapeError, "residual_obs(): expected features [N, F], g [N, G] and base [N, A] with one N, got ",
            features.defined() ? to_string(features.shape()) : std::string("undefined"), ", ",
            g.defined() ? to_string(g.shape()) : std::string("undefined"), " and ",
            base.defined() ? to_string(base.shape()) : std::string("undefined"));
  return concat<T>({Var<T>(features), Var<T>(g), Var<T>(base)}, 1).value();
}

/// The same for one step into a caller's buffer of F + G + A values (no allocation).
template <std::floating_point T>
void residual_obs_into(std::span<const T> features, std::span<const T> g, std::span<const T> base,
                       std::span<T> out) {
  FEC_CHECK(out.size() == features.size() + g.size() + base.size(), ShapeError,
            "residual_obs_into(): out must hold features + g + base = ", features.size(), " + ", g.size(), " + ",
            base.size(), " values, got ", out.size());
  auto it = std::copy(features.begin(), features.end(), out.begin());
  it = std::copy(g.begin(), g.end(), it);
  std::copy(base.begin(), base.end(), it);
}

/// The residual actor: forward(obs [N, F + G + A]) -> delta [N, A], |delta_i| <= delta_scale_i.
/// State names: trunk.fc{i}.weight/bias, trunk.ln{i}.weight/bias, out.weight/bias.
template <std::floating_point T = float>
class ResidualActor : public nn::Module {
 public:
  using Options = ResidualActorOptions;

  ResidualActor() = default;
  /// Trunk in PyTorch's default initialisation from `gen`; the output layer exactly zero.
  ResidualActor(const Options& opt, Generator& gen) : options_((check(opt), opt)) {
    trunk_ = detail::LayerNormTrunk<T>(obs_dim(), opt.hidden, opt.layer_norm_eps, gen);
    out_ = nn::Linear<T>({.in = opt.hidden.back(), .out = opt.action_dim}, gen);
    out_.weight().mutable_value().fill_(T(0));
    out_.bias().mutable_value().fill_(T(0));
    scale_ = Tensor<T>::empty({opt.action_dim});
    for (index_t i = 0; i < opt.action_dim; ++i) scale_[i] = static_cast<T>(opt.delta_scale[i]);
    // act_into's buffers, padded for the f16 kernel: obs, two hidden rows, delta, the action.
    index_t widest = 0;
    for (index_t w : opt.hidden) widest = std::max(widest, w);
    obs_stride_ = detail::f16_row_stride(obs_dim());
    hidden_stride_ = detail::f16_row_stride(widest);
    workspace_.assign(static_cast<std::size_t>(obs_stride_ + 2 * hidden_stride_ + 2 * opt.action_dim), T(0));
    if (opt.act_precision == ActPrecision::f16) {
      index_t total = 0;
      for (const nn::Linear<T>* fc : linears()) total += fc->options().out * detail::f16_row_stride(fc->options().in);
      f16_weights_.assign(static_cast<std::size_t>(total), 0);
      f16_versions_.assign(linears().size(), std::numeric_limits<std::uint64_t>::max());
    }
  }

  const Options& options() const { return options_; }
  /// feature_dim + cond_dim + action_dim.
  index_t obs_dim() const { return options_.feature_dim + options_.cond_dim + options_.action_dim; }

  Var<T> forward(const Var<T>& obs) const {
    FEC_CHECK(obs.dim() == 2 && obs.shape()[1] == obs_dim(), ShapeError, "ResidualActor::forward(): expected obs [N, ",
              obs_dim(), "] (features ", options_.feature_dim, " + g ", options_.cond_dim, " + base action ",
              options_.action_dim, "), got ", to_string(obs.shape()));
    return tanh(out_(trunk_.forward(obs))) * Var<T>(scale_);
  }
  Var<T> operator()(const Var<T>& obs) const { return forward(obs); }

  /// One control step at batch 1: obs = [features, g, base], delta = forward(obs), action =
  /// compose_action(base, delta). Runs on raw buffers in the actor's workspace (made by the
  /// constructor), so it records no graph and makes no heap allocation; `delta` may be empty.
  /// With act_precision f16 it multiplies by the binary16 copy of the weights (re-encoded
  /// first when a weight changed), so its delta differs from forward()'s by the rounding.
  /// One actor's workspace serves one caller at a time (copies have their own).
  void act_into(std::span<const T> features, std::span<const T> g, std::span<const T> base, std::span<T> action,
                std::span<T> delta = {}) {
    constexpr const char* call = "ResidualActor::act_into()";
    const std::size_t f = static_cast<std::size_t>(options_.feature_dim),
                      c = static_cast<std::size_t>(options_.cond_dim),
                      a = static_cast<std::size_t>(options_.action_dim);
    FEC_CHECK(features.size() == f && g.size() == c && base.size() == a && action.size() == a &&
                  (delta.empty() || delta.size() == a),
              ShapeError, call, ": expected features ", f, ", g ", c, ", base ", a, ", action ", a,
              " and delta 0 or ", a, " values, got ", features.size(), ", ", g.size(), ", ", base.size(), ", ",
              action.size(), " and ", delta.size());
    FEC_CHECK(!workspace_.empty(), ValueError, call, ": the actor was default-constructed (no layers)");
    T* x = workspace_.data();
    T* h0 = x + obs_stride_;
    T* h1 = h0 + hidden_stride_;
    T* d = h1 + hidden_stride_;
    residual_obs_into<T>(features, g, base, std::span<T>(x, static_cast<std::size_t>(obs_dim())));
    const T* in = x;
    T* bufs[2] = {h0, h1};
    const T eps = static_cast<T>(options_.layer_norm_eps);
    const bool f16 = options_.act_precision == ActPrecision::f16;
    if (f16) refresh_f16_weights();
    std::size_t f16_offset = 0;
    auto linear = [&](const nn::Linear<T>& fc, const T* src, T* dst) {
      if constexpr (std::same_as<T, float>) {
        if (f16) {
          const index_t ld = detail::f16_row_stride(fc.options().in);
          detail::linear_row_f16(f16_weights_.data() + f16_offset, ld, fc.options().out, src,
                                 fc.bias().value().data(), dst);
          f16_offset += static_cast<std::size_t>(fc.options().out * ld);
          return;
        }
      }
      detail::linear_row(fc, src, dst);
    };
    for (std::size_t i = 0; i < trunk_.fc.size(); ++i) {
      T* y = bufs[i % 2];
      const index_t width = trunk_.fc[i].options().out;
      linear(trunk_.fc[i], in, y);
      detail::layer_norm_relu_row(y, width, trunk_.ln[i].weight().value().data(), trunk_.ln[i].bias().value().data(),
                                  eps);
      // Zeros past the width: the f16 kernel reads the next layer's input up to its padded stride.
      std::fill(y + width, y + hidden_stride_, T(0));
      in = y;
    }
    linear(out_, in, d);
    for (std::size_t i = 0; i < a; ++i) d[i] = std::tanh(d[i]) * scale_[static_cast<index_t>(i)];
    // Checks (finite values) before anything reaches the caller's buffers.
    T* composed = d + a;
    compose_action_into<T>(base, std::span<const T>(d, a), std::span<T>(composed, a));
    std::copy(composed, composed + a, action.begin());
    if (!delta.empty()) std::copy(d, d + a, delta.begin());
  }

  void visit(nn::Visitor<T>& v) {
    v.module("trunk", trunk_);
    v.module("out", out_);
  }

  nn::Linear<T>& out() { return out_; }
  const nn::Linear<T>& out() const { return out_; }

 private:
  static void check(const Options& o) {
    constexpr const char* call = "ResidualActor()";
    constexpr bool is_float = std::same_as<T, float>;
    FEC_CHECK(o.act_precision == ActPrecision::f32 || is_float, ValueError, call,
              ": act_precision f16 needs a float actor");
    detail::check_residual_sizes(call, o.feature_dim, o.cond_dim, o.action_dim, o.hidden, o.layer_norm_eps);
    FEC_CHECK(static_cast<index_t>(o.delta_scale.size()) == o.action_dim, ValueError, call,
              ": delta_scale must have action_dim = ", o.action_dim, " entries, got ", o.delta_scale.size());
    for (std::size_t i = 0; i < o.delta_scale.size(); ++i)
      FEC_CHECK(o.delta_scale[i] > 0 && std::isfinite(o.delta_scale[i]), ValueError, call, ": delta_scale[", i,
                "] must be finite and > 0, got ", o.delta_scale[i]);
  }

  /// The Linear layers in act_into's order: the trunk's, then the output layer.
  std::vector<const nn::Linear<T>*> linears() const {
    std::vector<const nn::Linear<T>*> v;
    for (const auto& fc : trunk_.fc) v.push_back(&fc);
    v.push_back(&out_);
    return v;
  }
  /// Re-encodes each layer whose weight changed since it was last encoded (by its version).
  void refresh_f16_weights() {
    if constexpr (std::same_as<T, float>) {
      std::size_t offset = 0;
      auto layer = [&](std::size_t i, const nn::Linear<T>& fc) {
        const Tensor<T>& w = fc.weight().value();
        const index_t ld = detail::f16_row_stride(fc.options().in);
        if (f16_versions_[i] != w.version()) {
          detail::encode_f16_rows(w.data(), fc.options().out, fc.options().in, f16_weights_.data() + offset);
          f16_versions_[i] = w.version();
        }
        offset += static_cast<std::size_t>(fc.options().out * ld);
      };
      for (std::size_t i = 0; i < trunk_.fc.size(); ++i) layer(i, trunk_.fc[i]);
      layer(trunk_.fc.size(), out_);
    }
  }

  Options options_;
  detail::LayerNormTrunk<T> trunk_;
  nn::Linear<T> out_;
  index_t obs_stride_ = 0, hidden_stride_ = 0;
  std::vector<std::uint16_t> f16_weights_;    // act_precision f16: binary16 rows, padded to kF16RowPad
  std::vector<std::uint64_t> f16_versions_;   // the weight version each layer was encoded from
  Tensor<T> scale_;               // never written after construction, so copies may share it
  std::vector<T> workspace_;      // act_into's buffers; a vector, so a copied actor has its own
};

/// One critic of the twin pair: forward(obs [N, F + G + A], delta [N, A]) -> Q [N, 1]. TD3
/// takes two, constructed from different generator draws. State names: trunk.*, out.*.
template <std::floating_point T = float>
class ResidualCritic : public nn::Module {
 public:
  using Options = ResidualCriticOptions;

  ResidualCritic() = default;
  ResidualCritic(const Options& opt, Generator& gen) : options_((check(opt), opt)) {
    trunk_ = detail::LayerNormTrunk<T>(obs_dim() + opt.action_dim, opt.hidden, opt.layer_norm_eps, gen);
    out_ = nn::Linear<T>({.in = opt.hidden.back(), .out = 1}, gen);
  }

  const Options& options() const { return options_; }
  index_t obs_dim() const { return options_.feature_dim + options_.cond_dim + options_.action_dim; }

  Var<T> forward(const Var<T>& obs, const Var<T>& delta) const {
    FEC_CHECK(obs.dim() == 2 && obs.shape()[1] == obs_dim() && delta.dim() == 2 &&
                  delta.shape()[1] == options_.action_dim && delta.shape()[0] == obs.shape()[0],
              ShapeError, "ResidualCritic::forward(): expected obs [N, ", obs_dim(), "] and delta [N, ",
              options_.action_dim, "], got obs ", to_string(obs.shape()), " and delta ", to_string(delta.shape()));
    return out_(trunk_.forward(concat<T>({obs, delta}, 1)));
  }
  Var<T> operator()(const Var<T>& obs, const Var<T>& delta) const { return forward(obs, delta); }

  void visit(nn::Visitor<T>& v) {
    v.module("trunk", trunk_);
    v.module("out", out_);
  }

 private:
  static void check(const Options& o) {
    detail::check_residual_sizes("ResidualCritic()", o.feature_dim, o.cond_dim, o.action_dim, o.hidden,
                                 o.layer_norm_eps);
  }

  Options options_;
  detail::LayerNormTrunk<T> trunk_;
  nn::Linear<T> out_;
};

}  // namespace fec::policy

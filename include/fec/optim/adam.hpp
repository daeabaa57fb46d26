// fec/optim/adam.hpp: Adam (Kingma & Ba 2015) and AdamW (Loshchilov & Hutter 2019), exactly
// torch.optim.Adam / AdamW (torch 1.13 _single_tensor_adam / _single_tensor_adamw). Per
// parameter p with gradient g, its own step count t, and its group's lr and weight decay wd:
//
//   t = t + 1
//   g = maximize ? -g : g
//   Adam:  g = g + wd * p                        (L2 penalty added to the gradient)
//   AdamW: p = p * (1 - lr * wd)                 (decoupled decay, before the moment updates)
//   m = beta1 * m + (1 - beta1) * g
//   v = beta2 * v + (1 - beta2) * g * g
//   amsgrad: v_max = max(v_max, v), and v_max replaces v below
//   p = p - (lr / (1 - beta1^t)) * m / (sqrt(v) / sqrt(1 - beta2^t) + eps)
//
// m, v (and v_max) start at zero. The step count is per parameter, so a parameter that had
// no gradient on some steps has its own, smaller bias corrections (as in torch).
// State: state.<i>.step, state.<i>.exp_avg, state.<i>.exp_avg_sq and, with amsgrad,
// state.<i>.max_exp_avg_sq (torch's names).
// Defaults: lr 1e-3, betas (0.9, 0.999), eps 1e-8, weight decay 0 (Adam) / 1e-2 (AdamW).
// Checks: lr, weight_decay >= 0; 0 <= beta < 1; eps > 0 (torch also admits eps = 0).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <utility>

#if defined(__AVX2__) || defined(__AVX512F__)
#include <immintrin.h>
#endif

#include "fec/optim/optimizer.hpp"

namespace fec::optim {

struct AdamOptions {
  double lr = 1e-3;
  std::pair<double, double> betas = {0.9, 0.999};
  double eps = 1e-8;
  double weight_decay = 0;
  bool amsgrad = false;
  bool maximize = false;
};

/// AdamW's options: Adam's, with torch's AdamW default weight decay.
struct AdamWOptions {
  double lr = 1e-3;
  std::pair<double, double> betas = {0.9, 0.999};
  double eps = 1e-8;
  double weight_decay = 1e-2;
  bool amsgrad = false;
  bool maximize = false;
};

namespace detail {

/// The per-step constants of one Adam update (in T).
template <std::floating_point T>
struct AdamConstants {
  T b1, b2, one_minus_b1, one_minus_b2, eps, bias_correction2_sqrt, neg_step_size, wd, decay_factor;
};
struct AdamFlags {
  bool maximize, decoupled, l2, amsgrad;
};

/// a * b + c, fused (one rounding) where the target has FMA, so that the scalar loop and the
/// SIMD loop below give the same bits.
template <std::floating_point T>
inline T adam_madd(T a, T b, T c) {
#if defined(__FMA__)
  return std::fma(a, b, c);
#else
  return a * b + c;
#endif
}

/// One element of the update (the file's formula, in this order of operations).
template <std::floating_point T>
inline void adam_element(const AdamConstants<T>& c, const AdamFlags& f, index_t i, T* w, const T* gp, T* m, T* v,
                         T* vmax) {
  T g = f.maximize ? -gp[i] : gp[i];
  if (f.decoupled) w[i] = w[i] * c.decay_factor;
  if (f.l2) g = adam_madd(c.wd, w[i], g);
  m[i] = adam_madd(c.b1, m[i], c.one_minus_b1 * g);
  v[i] = adam_madd(c.b2, v[i], (c.one_minus_b2 * g) * g);
  T second = v[i];
  if (f.amsgrad) {
    vmax[i] = std::max(vmax[i], v[i]);
    second = vmax[i];
  }
  const T denom = std::sqrt(second) / c.bias_correction2_sqrt + c.eps;
  w[i] = w[i] + c.neg_step_size * m[i] / denom;
}

/// Elements [lo, hi). For float on AVX2+FMA / AVX-512 targets, whole vectors go through
/// intrinsics that do exactly adam_element's operations lane by lane (IEEE mul, add, fma, div
/// and sqrt are correctly rounded, max keeps std::max's operand on NaN), the rest through
/// adam_element: every element gets the same bits whichever path or chunking it falls in.
/// Scalar sqrt alone does not vectorise (errno), which made this loop a tenth of a TD3 update.
template <std::floating_point T>
inline void adam_kernel(const AdamConstants<T>& c, const AdamFlags& f, index_t lo, index_t hi, T* w, const T* gp,
                        T* m, T* v, T* vmax) {
  index_t i = lo;
#if defined(__AVX512F__) || (defined(__AVX2__) && defined(__FMA__))
  if constexpr (std::same_as<T, float>) {
#if defined(__AVX512F__)
    using V = __m512;
    constexpr index_t width = 16;
    const auto load = [](const float* p) { return _mm512_loadu_ps(p); };
    const auto store = [](float* p, V x) { _mm512_storeu_ps(p, x); };
    const auto set1 = [](float x) { return _mm512_set1_ps(x); };
    const auto mul = [](V a, V b) { return _mm512_mul_ps(a, b); };
    const auto add = [](V a, V b) { return _mm512_add_ps(a, b); };
    const auto neg = [](V a) {  // flips the sign bit, as the scalar -g (AVX-512F has no xor_ps)
      return _mm512_castsi512_ps(_mm512_xor_si512(_mm512_castps_si512(a), _mm512_set1_epi32(INT32_MIN)));
    };
    const auto div = [](V a, V b) { return _mm512_div_ps(a, b); };
    const auto fma = [](V a, V b, V x) { return _mm512_fmadd_ps(a, b, x); };
    const auto sqrt = [](V a) { return _mm512_sqrt_ps(a); };
    const auto vmaxf = [](V a, V b) { return _mm512_max_ps(a, b); };
#else
    using V = __m256;
    constexpr index_t width = 8;
    const auto load = [](const float* p) { return _mm256_loadu_ps(p); };
    const auto store = [](float* p, V x) { _mm256_storeu_ps(p, x); };
    const auto set1 = [](float x) { return _mm256_set1_ps(x); };
    const auto mul = [](V a, V b) { return _mm256_mul_ps(a, b); };
    const auto add = [](V a, V b) { return _mm256_add_ps(a, b); };
    const auto neg = [](V a) { return _mm256_xor_ps(a, _mm256_set1_ps(-0.0f)); };  // the scalar -g
    const auto div = [](V a, V b) { return _mm256_div_ps(a, b); };
    const auto fma = [](V a, V b, V x) { return _mm256_fmadd_ps(a, b, x); };
    const auto sqrt = [](V a) { return _mm256_sqrt_ps(a); };
    const auto vmaxf = [](V a, V b) { return _mm256_max_ps(a, b); };
#endif
    const V b1 = set1(c.b1), b2 = set1(c.b2), omb1 = set1(c.one_minus_b1), omb2 = set1(c.one_minus_b2);
    const V eps = set1(c.eps), bc2 = set1(c.bias_correction2_sqrt), nss = set1(c.neg_step_size);
    const V wd = set1(c.wd), decay = set1(c.decay_factor);
    for (; i + width <= hi; i += width) {
      V g = load(gp + i), wi = load(w + i);
      if (f.maximize) g = neg(g);
      if (f.decoupled) wi = mul(wi, decay);
      if (f.l2) g = fma(wd, wi, g);
      const V mi = fma(b1, load(m + i), mul(omb1, g));
      const V vi = fma(b2, load(v + i), mul(mul(omb2, g), g));
      store(m + i, mi);
      store(v + i, vi);
      V second = vi;
      if (f.amsgrad) {
        // std::max(vmax, v) returns vmax unless vmax < v; max_ps(v, vmax) returns its second
        // operand when either is NaN or they are equal: the same value.
        second = vmaxf(vi, load(vmax + i));
        store(vmax + i, second);
      }
      const V denom = add(div(sqrt(second), bc2), eps);
      store(w + i, add(wi, div(mul(nss, mi), denom)));
    }
  }
#endif
  for (; i < hi; ++i) adam_element(c, f, i, w, gp, m, v, vmax);
}

/// The update shared by Adam and AdamW; `decoupled` picks where weight decay goes.
template <std::floating_point T, bool decoupled>
class AdamBase : public Optimizer<T> {
 public:
  using typename Optimizer<T>::Group;
  using typename Optimizer<T>::ParamState;

  const AdamOptions& options() const { return options_; }

 protected:
  AdamBase(const char* name, std::vector<ParamGroup<T>> groups, const AdamOptions& options)
      : Optimizer<T>(name, std::move(groups), options.lr, options.weight_decay, slots(options.amsgrad),
                     /*counts_steps=*/true),
        options_(checked(name, options)) {}

  void update(const Group& group, Var<T>& p, ParamState& s) override {
    if (!s.initialized) {
      s.initialized = true;
      s.step = 0;
      for (std::size_t k = 0; k < (options_.amsgrad ? 3u : 2u); ++k) s.slots.push_back(Tensor<T>::zeros(p.value().shape()));
    }
    s.step = s.step + T(1);
    const double lr = group.lr, step = s.step;
    const auto [beta1, beta2] = options_.betas;
    const double bias_correction1 = 1 - std::pow(beta1, step);
    const double bias_correction2 = 1 - std::pow(beta2, step);
    const T neg_step_size = static_cast<T>(-(lr / bias_correction1));
    const T bias_correction2_sqrt = static_cast<T>(std::sqrt(bias_correction2));
    const T wd = group.weight_decay;
    const T decay_factor = static_cast<T>(1 - lr * static_cast<double>(group.weight_decay));
    const T b1 = static_cast<T>(beta1), b2 = static_cast<T>(beta2);
    const T one_minus_b1 = static_cast<T>(1 - beta1), one_minus_b2 = static_cast<T>(1 - beta2);
    const T eps = static_cast<T>(options_.eps);
    const bool maximize = options_.maximize;

    const AdamConstants<T> c{.b1 = b1, .b2 = b2, .one_minus_b1 = one_minus_b1, .one_minus_b2 = one_minus_b2,
                             .eps = eps, .bias_correction2_sqrt = bias_correction2_sqrt,
                             .neg_step_size = neg_step_size, .wd = wd, .decay_factor = decay_factor};
    const AdamFlags f{.maximize = maximize, .decoupled = decoupled, .l2 = !decoupled && wd != T(0),
                      .amsgrad = options_.amsgrad};
    T* w = p.mutable_value().data();
    const T* gp = p.grad().data();
    T* m = s.slots[0].data();
    T* v = s.slots[1].data();
    T* vmax = options_.amsgrad ? s.slots[2].data() : nullptr;
    detail::for_each_chunk(p.numel(), [=](index_t lo, index_t hi) { adam_kernel(c, f, lo, hi, w, gp, m, v, vmax); });
  }

 private:
  static std::vector<std::string> slots(bool amsgrad) {
    std::vector<std::string> s{"exp_avg", "exp_avg_sq"};
    if (amsgrad) s.emplace_back("max_exp_avg_sq");
    return s;
  }
  static const AdamOptions& checked(const char* name, const AdamOptions& o) {
    FEC_CHECK(o.betas.first >= 0 && o.betas.first < 1, ValueError, name, ": invalid beta1 ", o.betas.first,
              "; expected 0 <= beta1 < 1");
    FEC_CHECK(o.betas.second >= 0 && o.betas.second < 1, ValueError, name, ": invalid beta2 ", o.betas.second,
              "; expected 0 <= beta2 < 1");
    FEC_CHECK(std::isfinite(o.eps) && o.eps > 0, ValueError, name, ": invalid eps ", o.eps,
              "; expected a finite value > 0");
    return o;
  }

  AdamOptions options_;
};

}  // namespace detail

template <std::floating_point T = float>
class Adam : public detail::AdamBase<T, /*decoupled=*/false> {
 public:
  using Options = AdamOptions;

  Adam(std::vector<Var<T>> params, const Options& options = {})
      : Adam(std::vector<ParamGroup<T>>{{.params = std::move(params)}}, options) {}
  Adam(std::vector<ParamGroup<T>> groups, const Options& options = {})
      : detail::AdamBase<T, false>("Adam", std::move(groups), options) {}
};

template <std::floating_point T = float>
class AdamW : public detail::AdamBase<T, /*decoupled=*/true> {
 public:
  using Options = AdamWOptions;

  AdamW(std::vector<Var<T>> params, const Options& options = {})
      : AdamW(std::vector<ParamGroup<T>>{{.params = std::move(params)}}, options) {}
  AdamW(std::vector<ParamGroup<T>> groups, const Options& options = {})
      : detail::AdamBase<T, true>("AdamW", std::move(groups), as_adam(options)) {}

 private:
  static AdamOptions as_adam(const Options& o) {
    return {.lr = o.lr, .betas = o.betas, .eps = o.eps, .weight_decay = o.weight_decay, .amsgrad = o.amsgrad,
            .maximize = o.maximize};
  }
};

}  // namespace fec::optim

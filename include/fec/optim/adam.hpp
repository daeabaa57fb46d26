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
#include <utility>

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

    T* w = p.mutable_value().data();
    const T* gp = p.grad().data();
    T* m = s.slots[0].data();
    T* v = s.slots[1].data();
    T* vmax = options_.amsgrad ? s.slots[2].data() : nullptr;
    detail::for_each_chunk(p.numel(), [=](index_t lo, index_t hi) {
      for (index_t i = lo; i < hi; ++i) {
        T g = maximize ? -gp[i] : gp[i];
        if constexpr (decoupled) {
          w[i] = w[i] * decay_factor;
        } else {
          if (wd != 0) g = g + wd * w[i];
        }
        m[i] = m[i] * b1 + one_minus_b1 * g;
        v[i] = v[i] * b2 + one_minus_b2 * g * g;
        T second = v[i];
        if (vmax) {
          vmax[i] = std::max(vmax[i], v[i]);
          second = vmax[i];
        }
        const T denom = std::sqrt(second) / bias_correction2_sqrt + eps;
        w[i] = w[i] + neg_step_size * m[i] / denom;
      }
    });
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

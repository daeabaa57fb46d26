// fec/diffusion/schedule.hpp: the noise schedule of a discrete diffusion process: beta
// schedules, zero-terminal-SNR rescaling and SNR shift, inference timestep spacing, and the
// conversions between the noisy sample, the clean sample, the noise and the velocity.
//
// The formulas are diffusers' (DDIMScheduler, DDPMScheduler, CogVideoXDDIMScheduler); the
// table ᾱ_t is kept in double whatever the tensor type, as CogVideoX's scheduler does for
// scaled_linear. docs/diffusion.md lists the formulas and the values the tests pin.
#pragma once

#include <algorithm>
#include <cmath>
#include <concepts>
#include <numbers>
#include <span>
#include <string_view>
#include <utility>
#include <vector>

#include "fec/core/error.hpp"
#include "fec/core/tensor.hpp"

namespace fec::diffusion {

// ---------------------------------------------------------------------------------------------
// Names. Each enum reads and writes diffusers' configuration strings.

enum class BetaSchedule { linear, scaled_linear, squaredcos_cap_v2 };
enum class TimestepSpacing { leading, trailing, linspace };
enum class PredictionType { epsilon, v_prediction, sample };
/// DDPM's ancestral variance (diffusers' `variance_type`; the learned kinds need a model
/// that predicts its variance and are not offered).
enum class VarianceType { fixed_small, fixed_small_log, fixed_large };

inline std::string_view to_string(BetaSchedule s) {
  switch (s) {
    case BetaSchedule::linear: return "linear";
    case BetaSchedule::scaled_linear: return "scaled_linear";
    case BetaSchedule::squaredcos_cap_v2: return "squaredcos_cap_v2";
  }
  return "?";
}
inline std::string_view to_string(TimestepSpacing s) {
  switch (s) {
    case TimestepSpacing::leading: return "leading";
    case TimestepSpacing::trailing: return "trailing";
    case TimestepSpacing::linspace: return "linspace";
  }
  return "?";
}
inline std::string_view to_string(PredictionType p) {
  switch (p) {
    case PredictionType::epsilon: return "epsilon";
    case PredictionType::v_prediction: return "v_prediction";
    case PredictionType::sample: return "sample";
  }
  return "?";
}
inline std::string_view to_string(VarianceType v) {
  switch (v) {
    case VarianceType::fixed_small: return "fixed_small";
    case VarianceType::fixed_small_log: return "fixed_small_log";
    case VarianceType::fixed_large: return "fixed_large";
  }
  return "?";
}

namespace detail {
template <class E, std::size_t N>
E parse_name(std::string_view name, const E (&all)[N], const char* call, const char* what) {
  for (E e : all)
    if (to_string(e) == name) return e;
  std::string known;
  for (E e : all) {
    if (!known.empty()) known += ", ";
    known += to_string(e);
  }
  fail<ValueError>(call, ": unknown ", what, " '", name, "'; known: ", known);
}
}  // namespace detail

/// "linear" | "scaled_linear" | "squaredcos_cap_v2"; ValueError names the input and lists these.
inline BetaSchedule parse_beta_schedule(std::string_view name) {
  constexpr BetaSchedule all[] = {BetaSchedule::linear, BetaSchedule::scaled_linear,
                                  BetaSchedule::squaredcos_cap_v2};
  return detail::parse_name(name, all, "parse_beta_schedule()", "beta schedule");
}
inline TimestepSpacing parse_timestep_spacing(std::string_view name) {
  constexpr TimestepSpacing all[] = {TimestepSpacing::leading, TimestepSpacing::trailing,
                                     TimestepSpacing::linspace};
  return detail::parse_name(name, all, "parse_timestep_spacing()", "timestep spacing");
}
inline PredictionType parse_prediction_type(std::string_view name) {
  constexpr PredictionType all[] = {PredictionType::epsilon, PredictionType::v_prediction,
                                    PredictionType::sample};
  return detail::parse_name(name, all, "parse_prediction_type()", "prediction type");
}
inline VarianceType parse_variance_type(std::string_view name) {
  constexpr VarianceType all[] = {VarianceType::fixed_small, VarianceType::fixed_small_log,
                                  VarianceType::fixed_large};
  return detail::parse_name(name, all, "parse_variance_type()", "variance type");
}

// ---------------------------------------------------------------------------------------------
// Betas and ᾱ.

/// diffusers' DDIMScheduler defaults (linear 1e-4..0.02 over 1000 steps, no rescaling). The
/// paper's CogVideoX setting is {.beta_start = 0.00085, .beta_end = 0.012,
/// .beta_schedule = scaled_linear, .rescale_zero_terminal_snr = true}.
struct NoiseScheduleOptions {
  index_t num_train_timesteps = 1000;
  double beta_start = 1e-4;  ///< linear and scaled_linear only; 0 < beta_start <= beta_end < 1
  double beta_end = 0.02;
  BetaSchedule beta_schedule = BetaSchedule::linear;
  /// Lin et al. 2023, Algorithm 1: sqrt(ᾱ) shifted so ᾱ_{N-1} = 0 and rescaled so ᾱ_0 keeps
  /// its value (needs num_train_timesteps >= 2).
  bool rescale_zero_terminal_snr = false;
  /// CogVideoX's snr_shift_scale s: ᾱ' = ᾱ / (s + (1 - s) ᾱ), i.e. SNR' = SNR / s. 1 leaves ᾱ
  /// unchanged. Applied before the zero-SNR rescaling, in CogVideoXDDIMScheduler's order.
  double snr_shift_scale = 1.0;
};

/// The N betas of a schedule, before any rescaling (diffusers' formulas, in double):
/// linear = linspace(b0, b1, N); scaled_linear = linspace(sqrt b0, sqrt b1, N)^2;
/// squaredcos_cap_v2: beta_i = min(1 - f((i+1)/N) / f(i/N), 0.999),
/// f(t) = cos((t + 0.008) / 1.008 * pi/2)^2 (beta_start / beta_end unused).
inline std::vector<double> make_betas(const NoiseScheduleOptions& o) {
  constexpr const char* call = "make_betas()";
  const index_t n = o.num_train_timesteps;
  FEC_CHECK(n >= 1, ValueError, call, ": num_train_timesteps must be >= 1, got ", n);
  std::vector<double> betas(static_cast<std::size_t>(n));
  auto linspace = [&](double a, double b) {
    for (index_t i = 0; i < n; ++i)
      betas[i] = n == 1 ? a : a + (b - a) * static_cast<double>(i) / static_cast<double>(n - 1);
  };
  switch (o.beta_schedule) {
    case BetaSchedule::linear:
    case BetaSchedule::scaled_linear: {
      FEC_CHECK(std::isfinite(o.beta_start) && std::isfinite(o.beta_end) && o.beta_start > 0 &&
                    o.beta_start <= o.beta_end && o.beta_end < 1,
                ValueError, call, ": ", to_string(o.beta_schedule),
                " needs 0 < beta_start <= beta_end < 1, got beta_start ", o.beta_start, ", beta_end ",
                o.beta_end);
      if (o.beta_schedule == BetaSchedule::linear) {
        linspace(o.beta_start, o.beta_end);
      } else {
        linspace(std::sqrt(o.beta_start), std::sqrt(o.beta_end));
        for (double& b : betas) b *= b;
      }
      break;
    }
    case BetaSchedule::squaredcos_cap_v2: {
      auto f = [](double t) {
        const double c = std::cos((t + 0.008) / 1.008 * std::numbers::pi / 2);
        return c * c;
      };
      for (index_t i = 0; i < n; ++i) {
        const double t1 = static_cast<double>(i) / static_cast<double>(n);
        const double t2 = static_cast<double>(i + 1) / static_cast<double>(n);
        betas[i] = std::min(1.0 - f(t2) / f(t1), 0.999);
      }
      break;
    }
    default: fail<ValueError>(call, ": invalid beta schedule value ", static_cast<int>(o.beta_schedule));
  }
  return betas;
}

/// Inference timesteps, descending, for `steps` of `num_train` (diffusers' set_timesteps):
///   linspace: round(linspace(0, N-1, n)), reversed;
///   leading:  arange(n) * (N // n), reversed, + steps_offset;
///   trailing: round(arange(N, 0, -N/n)) - 1 (exactly n values).
/// Rounding is half to even, as numpy's. ValueError for steps < 1, steps > num_train, a
/// negative offset, or a leading offset that pushes a timestep past N-1.
inline std::vector<index_t> make_timesteps(index_t num_train, index_t steps, TimestepSpacing spacing,
                                           index_t steps_offset = 0) {
  constexpr const char* call = "make_timesteps()";
  FEC_CHECK(num_train >= 1, ValueError, call, ": num_train_timesteps must be >= 1, got ", num_train);
  FEC_CHECK(steps >= 1, ValueError, call, ": num_inference_steps must be >= 1, got ", steps);
  FEC_CHECK(steps <= num_train, ValueError, call, ": num_inference_steps ", steps,
            " cannot be larger than num_train_timesteps ", num_train);
  FEC_CHECK(steps_offset >= 0, ValueError, call, ": steps_offset must be >= 0, got ", steps_offset);
  auto round_even = [](double x) {
    const double r = std::round(x);  // halves away from zero
    if (std::abs(x - std::trunc(x)) == 0.5) return static_cast<index_t>(2.0 * std::round(x / 2.0));
    return static_cast<index_t>(r);
  };
  std::vector<index_t> ts(static_cast<std::size_t>(steps));
  switch (spacing) {
    case TimestepSpacing::linspace: {
      const double step = steps == 1 ? 0.0 : static_cast<double>(num_train - 1) / static_cast<double>(steps - 1);
      for (index_t i = 0; i < steps; ++i) {
        // numpy's linspace: start + i * step, the endpoint written exactly.
        const double v = i == steps - 1 && steps > 1 ? static_cast<double>(num_train - 1) : static_cast<double>(i) * step;
        ts[steps - 1 - i] = round_even(v);
      }
      break;
    }
    case TimestepSpacing::leading: {
      const index_t ratio = num_train / steps;
      FEC_CHECK((steps - 1) * ratio + steps_offset <= num_train - 1, ValueError, call, ": leading spacing with ",
                steps, " steps of ", num_train, " and steps_offset ", steps_offset, " reaches timestep ",
                (steps - 1) * ratio + steps_offset, " > ", num_train - 1);
      for (index_t i = 0; i < steps; ++i) ts[steps - 1 - i] = i * ratio + steps_offset;
      break;
    }
    case TimestepSpacing::trailing: {
      const double ratio = static_cast<double>(num_train) / static_cast<double>(steps);
      for (index_t i = 0; i < steps; ++i)
        ts[i] = round_even(static_cast<double>(num_train) - static_cast<double>(i) * ratio) - 1;
      break;
    }
    default: fail<ValueError>(call, ": invalid timestep spacing value ", static_cast<int>(spacing));
  }
  return ts;
}

/// ᾱ below which epsilon prediction's x0 = (x - sqrt(1-ᾱ) eps) / sqrt(ᾱ) divides by this floor
/// instead (2^-24, the value diffusers' Euler scheduler puts at ᾱ_T under zero SNR). Only the
/// epsilon-to-x0 conversion uses it; ᾱ itself stays exact (0 at the last training step).
inline constexpr double epsilon_alphabar_floor = 0x1p-24;

/// The ᾱ table and the conversions of the forward process.
class NoiseSchedule {
 public:
  using Options = NoiseScheduleOptions;

  explicit NoiseSchedule(const Options& o = {}) : o_(o) {
    constexpr const char* call = "NoiseSchedule()";
    FEC_CHECK(std::isfinite(o.snr_shift_scale) && o.snr_shift_scale > 0, ValueError, call,
              ": snr_shift_scale must be finite and > 0, got ", o.snr_shift_scale);
    FEC_CHECK(!o.rescale_zero_terminal_snr || o.num_train_timesteps >= 2, ValueError, call,
              ": rescale_zero_terminal_snr needs num_train_timesteps >= 2, got ", o.num_train_timesteps);
    const std::vector<double> betas = make_betas(o);
    alphabar_.resize(betas.size());
    double prod = 1.0;
    for (std::size_t i = 0; i < betas.size(); ++i) alphabar_[i] = prod *= 1.0 - betas[i];
    if (o.snr_shift_scale != 1.0) {
      const double s = o.snr_shift_scale;
      for (double& a : alphabar_) a = a / (s + (1.0 - s) * a);
    }
    if (o.rescale_zero_terminal_snr) {
      const double s0 = std::sqrt(alphabar_.front()), sT = std::sqrt(alphabar_.back());
      // s0 > sT: every beta is > 0, so ᾱ strictly decreases.
      for (double& a : alphabar_) {
        const double s = (std::sqrt(a) - sT) * s0 / (s0 - sT);
        a = s * s;
      }
      alphabar_.back() = 0.0;  // exactly, whatever the rounding of the line above
    }
  }

  const Options& options() const { return o_; }
  index_t num_train_timesteps() const { return static_cast<index_t>(alphabar_.size()); }
  /// ᾱ_t for t in [0, N); ValueError naming t otherwise.
  double alphabar(index_t t) const {
    check_timestep(t, "NoiseSchedule::alphabar()");
    return alphabar_[static_cast<std::size_t>(t)];
  }
  const std::vector<double>& alphas_cumprod() const { return alphabar_; }
  /// The betas that give this ᾱ (1 - ᾱ_t / ᾱ_{t-1}; after rescaling the last is 1).
  std::vector<double> betas() const {
    std::vector<double> b(alphabar_.size());
    for (std::size_t i = 0; i < b.size(); ++i) b[i] = 1.0 - alphabar_[i] / (i ? alphabar_[i - 1] : 1.0);
    return b;
  }
  /// ᾱ_t / (1 - ᾱ_t).
  double snr(index_t t) const {
    const double a = alphabar(t);
    return a / (1.0 - a);
  }

  void check_timestep(index_t t, const char* call) const {
    FEC_CHECK(t >= 0 && t < num_train_timesteps(), ValueError, call, ": timestep ", t, " is outside [0, ",
              num_train_timesteps() - 1, "]");
  }

  // --- Forward process; `t` is one timestep for the whole batch or one per item of dim 0. ---

  /// x_t = sqrt(ᾱ_t) x0 + sqrt(1 - ᾱ_t) noise.
  template <std::floating_point T>
  Tensor<T> add_noise(const Tensor<T>& x0, const Tensor<T>& noise, std::span<const index_t> t) const {
    return combine(x0, noise, t, "NoiseSchedule::add_noise()", [](double a) {
      return std::pair{std::sqrt(a), std::sqrt(1.0 - a)};
    });
  }
  template <std::floating_point T>
  Tensor<T> add_noise(const Tensor<T>& x0, const Tensor<T>& noise, index_t t) const {
    return add_noise(x0, noise, std::span<const index_t>(&t, 1));
  }

  /// The v target: v = sqrt(ᾱ_t) noise - sqrt(1 - ᾱ_t) x0.
  template <std::floating_point T>
  Tensor<T> velocity(const Tensor<T>& x0, const Tensor<T>& noise, std::span<const index_t> t) const {
    return combine(x0, noise, t, "NoiseSchedule::velocity()", [](double a) {
      return std::pair{-std::sqrt(1.0 - a), std::sqrt(a)};
    });
  }
  template <std::floating_point T>
  Tensor<T> velocity(const Tensor<T>& x0, const Tensor<T>& noise, index_t t) const {
    return velocity(x0, noise, std::span<const index_t>(&t, 1));
  }

  /// What a model of `type` learns to output: noise, velocity or x0.
  template <std::floating_point T>
  Tensor<T> target(PredictionType type, const Tensor<T>& x0, const Tensor<T>& noise,
                   std::span<const index_t> t) const {
    switch (type) {
      case PredictionType::epsilon: return combine(x0, noise, t, "NoiseSchedule::target()", [](double) {
          return std::pair{0.0, 1.0};
        });
      case PredictionType::v_prediction: return velocity(x0, noise, t);
      case PredictionType::sample: return combine(x0, noise, t, "NoiseSchedule::target()", [](double) {
          return std::pair{1.0, 0.0};
        });
    }
    fail<ValueError>("NoiseSchedule::target(): invalid prediction type ", static_cast<int>(type));
  }
  template <std::floating_point T>
  Tensor<T> target(PredictionType type, const Tensor<T>& x0, const Tensor<T>& noise, index_t t) const {
    return target(type, x0, noise, std::span<const index_t>(&t, 1));
  }

  /// x0 from a model output of `type` at x_t:
  ///   epsilon: (x - sqrt(1-ᾱ) eps) / sqrt(max(ᾱ, epsilon_alphabar_floor));
  ///   v_prediction: sqrt(ᾱ) x - sqrt(1-ᾱ) v;   sample: the output itself.
  template <std::floating_point T>
  Tensor<T> predict_x0(PredictionType type, const Tensor<T>& model_output, const Tensor<T>& x_t,
                       std::span<const index_t> t) const {
    constexpr const char* call = "NoiseSchedule::predict_x0()";
    switch (type) {
      case PredictionType::epsilon: return combine(x_t, model_output, t, call, [](double a) {
          const double r = 1.0 / std::sqrt(std::max(a, epsilon_alphabar_floor));
          return std::pair{r, -std::sqrt(1.0 - a) * r};
        });
      case PredictionType::v_prediction: return combine(x_t, model_output, t, call, [](double a) {
          return std::pair{std::sqrt(a), -std::sqrt(1.0 - a)};
        });
      case PredictionType::sample: return combine(x_t, model_output, t, call, [](double) {
          return std::pair{0.0, 1.0};
        });
    }
    fail<ValueError>(call, ": invalid prediction type ", static_cast<int>(type));
  }
  template <std::floating_point T>
  Tensor<T> predict_x0(PredictionType type, const Tensor<T>& model_output, const Tensor<T>& x_t, index_t t) const {
    return predict_x0(type, model_output, x_t, std::span<const index_t>(&t, 1));
  }

  /// The noise from a model output of `type` at x_t:
  ///   epsilon: the output;  v_prediction: sqrt(ᾱ) v + sqrt(1-ᾱ) x;
  ///   sample: (x - sqrt(ᾱ) x0) / sqrt(1-ᾱ) (1-ᾱ > 0 at every t: every beta is > 0).
  template <std::floating_point T>
  Tensor<T> predict_epsilon(PredictionType type, const Tensor<T>& model_output, const Tensor<T>& x_t,
                            std::span<const index_t> t) const {
    constexpr const char* call = "NoiseSchedule::predict_epsilon()";
    switch (type) {
      case PredictionType::epsilon: return combine(x_t, model_output, t, call, [](double) {
          return std::pair{0.0, 1.0};
        });
      case PredictionType::v_prediction: return combine(x_t, model_output, t, call, [](double a) {
          return std::pair{std::sqrt(1.0 - a), std::sqrt(a)};
        });
      case PredictionType::sample: return combine(x_t, model_output, t, call, [](double a) {
          const double r = 1.0 / std::sqrt(1.0 - a);
          return std::pair{r, -std::sqrt(a) * r};
        });
    }
    fail<ValueError>(call, ": invalid prediction type ", static_cast<int>(type));
  }
  template <std::floating_point T>
  Tensor<T> predict_epsilon(PredictionType type, const Tensor<T>& model_output, const Tensor<T>& x_t,
                            index_t t) const {
    return predict_epsilon(type, model_output, x_t, std::span<const index_t>(&t, 1));
  }

 private:
  /// out = a(ᾱ_t) x + b(ᾱ_t) y, with t per item of dim 0 (or one t for all); the coefficients
  /// are computed in double and rounded to T once.
  template <std::floating_point T, class Coef>
  Tensor<T> combine(const Tensor<T>& x, const Tensor<T>& y, std::span<const index_t> t, const char* call,
                    Coef coef) const {
    FEC_CHECK(x.defined() && y.defined(), ValueError, call, ": undefined tensor");
    FEC_CHECK(x.shape() == y.shape(), ShapeError, call, ": tensors must have the same shape, got ",
              to_string(x.shape()), " and ", to_string(y.shape()));
    FEC_CHECK(!t.empty(), ValueError, call, ": no timestep given");
    const index_t groups = static_cast<index_t>(t.size());
    if (groups > 1)
      FEC_CHECK(x.dim() >= 1 && x.size(0) == groups, ShapeError, call, ": ", groups,
                " timesteps need a batch of ", groups, " along dim 0, got shape ", to_string(x.shape()));
    for (index_t ti : t) check_timestep(ti, call);
    Tensor<T> out = Tensor<T>::empty(x.shape());
    const index_t inner = groups > 1 ? x.numel() / groups : x.numel();
    const T* xp = x.data();
    const T* yp = y.data();
    T* op = out.data();
    for (index_t g = 0; g < groups; ++g) {
      const auto [ca, cb] = coef(alphabar_[static_cast<std::size_t>(t[g])]);
      const T a = static_cast<T>(ca), b = static_cast<T>(cb);
      for (index_t i = g * inner, e = i + inner; i < e; ++i) op[i] = a * xp[i] + b * yp[i];
    }
    return out;
  }

  Options o_;
  std::vector<double> alphabar_;
};

}  // namespace fec::diffusion

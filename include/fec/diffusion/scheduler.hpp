// fec/diffusion/scheduler.hpp: the reverse process: DDIM (with eta) and DDPM ancestral steps
// over a NoiseSchedule, and classifier-free guidance. Generic over the tensor type; the
// coefficients are computed in double. Randomness comes only from the Generator passed to a
// step, so a seed reproduces a trajectory bitwise.
#pragma once

#include <algorithm>
#include <cmath>
#include <concepts>
#include <span>
#include <string>
#include <vector>

#include "fec/core/error.hpp"
#include "fec/core/random.hpp"
#include "fec/core/tensor.hpp"
#include "fec/diffusion/schedule.hpp"

namespace fec::diffusion {

template <std::floating_point T>
struct StepOutput {
  Tensor<T> prev_sample;           ///< x at the previous (less noisy) timestep
  Tensor<T> pred_original_sample;  ///< the x0 the step used (after clipping)
};

namespace detail {
inline void check_step_inputs(const char* call, const auto& model_output, const auto& sample) {
  FEC_CHECK(model_output.defined() && sample.defined(), ValueError, call, ": undefined tensor");
  FEC_CHECK(model_output.shape() == sample.shape(), ShapeError, call,
            ": model_output and sample must have the same shape, got ", to_string(model_output.shape()), " and ",
            to_string(sample.shape()));
}

template <std::floating_point T>
void clip_inplace(Tensor<T>& x, double range) {
  const T lo = static_cast<T>(-range), hi = static_cast<T>(range);
  for (T& v : x.span()) v = std::clamp(v, lo, hi);
}

/// out = a x + b y (+ c z when z is given).
template <std::floating_point T>
Tensor<T> axpby(double a, const Tensor<T>& x, double b, const Tensor<T>& y, double c = 0,
                const Tensor<T>* z = nullptr) {
  Tensor<T> out = Tensor<T>::empty(x.shape());
  const T ta = static_cast<T>(a), tb = static_cast<T>(b), tc = static_cast<T>(c);
  const T* xp = x.data();
  const T* yp = y.data();
  T* op = out.data();
  const index_t n = x.numel();
  if (z) {
    const T* zp = z->data();
    for (index_t i = 0; i < n; ++i) op[i] = ta * xp[i] + tb * yp[i] + tc * zp[i];
  } else {
    for (index_t i = 0; i < n; ++i) op[i] = ta * xp[i] + tb * yp[i];
  }
  return out;
}
}  // namespace detail

// ---------------------------------------------------------------------------------------------
// DDIM

/// diffusers' DDIMScheduler options. Deviation: clip_sample defaults to false here (diffusers
/// defaults to true, which is wrong for latents; every latent model's config turns it off).
struct DDIMSchedulerOptions {
  NoiseScheduleOptions schedule{};
  PredictionType prediction_type = PredictionType::epsilon;
  TimestepSpacing timestep_spacing = TimestepSpacing::leading;
  index_t steps_offset = 0;
  /// ᾱ "before" the last step: 1 (true) or ᾱ_0 (false).
  bool set_alpha_to_one = true;
  bool clip_sample = false;
  double clip_sample_range = 1.0;
};

class DDIMScheduler {
 public:
  using Options = DDIMSchedulerOptions;

  explicit DDIMScheduler(const Options& o = {}) : o_(o), schedule_(o.schedule) {
    FEC_CHECK(o.steps_offset >= 0, ValueError, "DDIMScheduler(): steps_offset must be >= 0, got ", o.steps_offset);
    FEC_CHECK(!o.clip_sample || o.clip_sample_range > 0, ValueError,
              "DDIMScheduler(): clip_sample_range must be > 0, got ", o.clip_sample_range);
    final_alphabar_ = o.set_alpha_to_one ? 1.0 : schedule_.alphas_cumprod().front();
  }

  const Options& options() const { return o_; }
  const NoiseSchedule& schedule() const { return schedule_; }
  index_t num_train_timesteps() const { return schedule_.num_train_timesteps(); }

  /// Chooses the inference timesteps (make_timesteps with this scheduler's spacing and offset).
  void set_timesteps(index_t num_inference_steps) {
    timesteps_ = make_timesteps(num_train_timesteps(), num_inference_steps, o_.timestep_spacing, o_.steps_offset);
    steps_ = num_inference_steps;
  }
  const std::vector<index_t>& timesteps() const { return timesteps_; }
  index_t num_inference_steps() const { return steps_; }

  /// t - N // n (DDIM's rule, whatever the spacing); negative means "past the end".
  index_t previous_timestep(index_t t) const {
    require_timesteps("DDIMScheduler::previous_timestep()");
    return t - num_train_timesteps() / steps_;
  }
  /// ᾱ at a previous timestep, or the final ᾱ (1 or ᾱ_0) when prev < 0.
  double alphabar_prev(index_t prev) const { return prev >= 0 ? schedule_.alphabar(prev) : final_alphabar_; }

  /// DDIM's sigma_t^2 / eta^2: (1 - ᾱ_prev) / (1 - ᾱ_t) * (1 - ᾱ_t / ᾱ_prev).
  double variance(index_t t, index_t prev) const {
    const double a = schedule_.alphabar(t), ap = alphabar_prev(prev);
    return (1.0 - ap) / (1.0 - a) * (1.0 - a / ap);
  }

  /// One deterministic step (eta = 0): x_prev = sqrt(ᾱ_prev) x0 + sqrt(1 - ᾱ_prev) eps.
  template <std::floating_point T>
  StepOutput<T> step(const Tensor<T>& model_output, index_t t, const Tensor<T>& sample) const {
    return step_impl<T>(model_output, t, sample, 0.0, nullptr);
  }
  /// One step with eta in [0, 1]: sigma = eta sqrt(variance), x_prev = sqrt(ᾱ_prev) x0 +
  /// sqrt(1 - ᾱ_prev - sigma^2) eps + sigma z, z ~ N(0, I) drawn from `gen` only when eta > 0.
  template <std::floating_point T>
  StepOutput<T> step(const Tensor<T>& model_output, index_t t, const Tensor<T>& sample, double eta,
                     Generator& gen) const {
    if (eta > 0) {
      validate(model_output, t, sample, eta);  // before drawing: a bad call leaves gen as it was
      const Tensor<T> z = randn<T>(sample.shape(), gen);
      return step_impl(model_output, t, sample, eta, &z);
    }
    return step_impl<T>(model_output, t, sample, eta, nullptr);
  }
  /// The same step with z given (diffusers' variance_noise; for parity checks and callers that
  /// draw their own noise). z must have the sample's shape; it is unused when eta = 0.
  template <std::floating_point T>
  StepOutput<T> step(const Tensor<T>& model_output, index_t t, const Tensor<T>& sample, double eta,
                     const Tensor<T>& variance_noise) const {
    FEC_CHECK(variance_noise.defined() && variance_noise.shape() == sample.shape(), ShapeError,
              "DDIMScheduler::step(): variance_noise must have the sample's shape ", to_string(sample.shape()),
              ", got ", variance_noise.defined() ? to_string(variance_noise.shape()) : std::string("undefined"));
    return step_impl(model_output, t, sample, eta, eta > 0 ? &variance_noise : nullptr);
  }

  template <std::floating_point T>
  Tensor<T> add_noise(const Tensor<T>& x0, const Tensor<T>& noise, std::span<const index_t> t) const {
    return schedule_.add_noise(x0, noise, t);
  }
  template <std::floating_point T>
  Tensor<T> velocity(const Tensor<T>& x0, const Tensor<T>& noise, std::span<const index_t> t) const {
    return schedule_.velocity(x0, noise, t);
  }

 private:
  static void check_eta(double eta) {
    FEC_CHECK(std::isfinite(eta) && eta >= 0 && eta <= 1, ValueError, "DDIMScheduler::step(): eta must be in [0, 1], got ",
              eta);
  }
  template <std::floating_point T>
  void validate(const Tensor<T>& model_output, index_t t, const Tensor<T>& sample, double eta) const {
    constexpr const char* call = "DDIMScheduler::step()";
    require_timesteps(call);
    detail::check_step_inputs(call, model_output, sample);
    schedule_.check_timestep(t, call);
    check_eta(eta);
  }
  void require_timesteps(const char* call) const {
    FEC_CHECK(steps_ > 0, ValueError, call, ": set_timesteps() has not been called");
  }

  template <std::floating_point T>
  StepOutput<T> step_impl(const Tensor<T>& model_output, index_t t, const Tensor<T>& sample, double eta,
                          const Tensor<T>* z) const {
    validate(model_output, t, sample, eta);
    const index_t prev = previous_timestep(t);
    const double ap = alphabar_prev(prev);
    const std::span<const index_t> ts(&t, 1);
    Tensor<T> x0 = schedule_.predict_x0(o_.prediction_type, model_output, sample, ts);
    // eps from the model output, not from the clipped x0 (diffusers' default,
    // use_clipped_model_output = false).
    const Tensor<T> eps = schedule_.predict_epsilon(o_.prediction_type, model_output, sample, ts);
    if (o_.clip_sample) detail::clip_inplace(x0, o_.clip_sample_range);
    const double sigma = eta * std::sqrt(variance(t, prev));
    // sigma^2 <= 1 - ᾱ_prev for eta <= 1; the max() only absorbs rounding at eta = 1.
    const double dir = std::sqrt(std::max(0.0, 1.0 - ap - sigma * sigma));
    if (z) return {detail::axpby(std::sqrt(ap), x0, dir, eps, sigma, z), x0};
    return {detail::axpby(std::sqrt(ap), x0, dir, eps), x0};
  }

  Options o_;
  NoiseSchedule schedule_;
  double final_alphabar_ = 1.0;
  std::vector<index_t> timesteps_;
  index_t steps_ = 0;
};

// ---------------------------------------------------------------------------------------------
// DDPM

struct DDPMSchedulerOptions {
  NoiseScheduleOptions schedule{};
  PredictionType prediction_type = PredictionType::epsilon;
  VarianceType variance_type = VarianceType::fixed_small;
  TimestepSpacing timestep_spacing = TimestepSpacing::leading;
  index_t steps_offset = 0;
  bool clip_sample = false;  ///< diffusers defaults to true; see DDIMSchedulerOptions
  double clip_sample_range = 1.0;
};

class DDPMScheduler {
 public:
  using Options = DDPMSchedulerOptions;

  explicit DDPMScheduler(const Options& o = {}) : o_(o), schedule_(o.schedule) {
    FEC_CHECK(o.steps_offset >= 0, ValueError, "DDPMScheduler(): steps_offset must be >= 0, got ", o.steps_offset);
    FEC_CHECK(!o.clip_sample || o.clip_sample_range > 0, ValueError,
              "DDPMScheduler(): clip_sample_range must be > 0, got ", o.clip_sample_range);
    timesteps_.resize(static_cast<std::size_t>(num_train_timesteps()));
    for (index_t i = 0; i < num_train_timesteps(); ++i) timesteps_[i] = num_train_timesteps() - 1 - i;
  }

  const Options& options() const { return o_; }
  const NoiseSchedule& schedule() const { return schedule_; }
  index_t num_train_timesteps() const { return schedule_.num_train_timesteps(); }

  /// Chooses the inference timesteps; until called, every training timestep N-1..0 is used.
  void set_timesteps(index_t num_inference_steps) {
    timesteps_ = make_timesteps(num_train_timesteps(), num_inference_steps, o_.timestep_spacing, o_.steps_offset);
    steps_ = num_inference_steps;
  }
  const std::vector<index_t>& timesteps() const { return timesteps_; }
  /// 0 until set_timesteps() is called.
  index_t num_inference_steps() const { return steps_; }

  /// The next timestep of the list (DDPM's rule), -1 after the last; t - 1 before
  /// set_timesteps(). ValueError when t is not among the timesteps.
  index_t previous_timestep(index_t t) const { return previous_timestep(t, "DDPMScheduler::previous_timestep()"); }
  /// The same, with errors naming `call`.
  index_t previous_timestep(index_t t, const char* call) const {
    schedule_.check_timestep(t, call);
    if (steps_ == 0) return t - 1;
    const auto it = std::find(timesteps_.begin(), timesteps_.end(), t);
    FEC_CHECK(it != timesteps_.end(), ValueError, call, ": timestep ", t, " is not one of the ", steps_,
              " inference timesteps (first ", timesteps_.front(), ", last ", timesteps_.back(), ")");
    return it + 1 == timesteps_.end() ? -1 : *(it + 1);
  }

  /// The variance of the noise a step from t adds: fixed_small and fixed_small_log give the
  /// posterior variance (1 - ᾱ_prev) / (1 - ᾱ_t) * beta_t, clamped at 1e-20; fixed_large
  /// gives beta_t = 1 - ᾱ_t / ᾱ_prev.
  double variance(index_t t) const {
    const index_t prev = previous_timestep(t);
    const double a = schedule_.alphabar(t), ap = prev >= 0 ? schedule_.alphabar(prev) : 1.0;
    const double beta = 1.0 - a / ap;
    if (o_.variance_type == VarianceType::fixed_large) return beta;
    return std::max((1.0 - ap) / (1.0 - a) * beta, 1e-20);
  }

  /// One ancestral step: x_prev = sqrt(ᾱ_prev) beta_t / (1 - ᾱ_t) x0
  ///   + sqrt(alpha_t) (1 - ᾱ_prev) / (1 - ᾱ_t) x + std z, with alpha_t = ᾱ_t / ᾱ_prev and
  /// z ~ N(0, I) from `gen`, drawn only when t > 0 (as diffusers; the last step t = 0 is the mean).
  template <std::floating_point T>
  StepOutput<T> step(const Tensor<T>& model_output, index_t t, const Tensor<T>& sample, Generator& gen) const {
    // Checked before drawing, so a bad call leaves gen as it was.
    detail::check_step_inputs("DDPMScheduler::step()", model_output, sample);
    previous_timestep(t, "DDPMScheduler::step()");
    if (t > 0) {
      const Tensor<T> z = randn<T>(sample.shape(), gen);
      return step_impl(model_output, t, sample, &z);
    }
    return step_impl<T>(model_output, t, sample, nullptr);
  }
  /// The same step with z given (must have the sample's shape; unused at t = 0).
  template <std::floating_point T>
  StepOutput<T> step(const Tensor<T>& model_output, index_t t, const Tensor<T>& sample,
                     const Tensor<T>& variance_noise) const {
    FEC_CHECK(variance_noise.defined() && variance_noise.shape() == sample.shape(), ShapeError,
              "DDPMScheduler::step(): variance_noise must have the sample's shape ", to_string(sample.shape()),
              ", got ", variance_noise.defined() ? to_string(variance_noise.shape()) : std::string("undefined"));
    return step_impl(model_output, t, sample, t > 0 ? &variance_noise : nullptr);
  }

  template <std::floating_point T>
  Tensor<T> add_noise(const Tensor<T>& x0, const Tensor<T>& noise, std::span<const index_t> t) const {
    return schedule_.add_noise(x0, noise, t);
  }
  template <std::floating_point T>
  Tensor<T> velocity(const Tensor<T>& x0, const Tensor<T>& noise, std::span<const index_t> t) const {
    return schedule_.velocity(x0, noise, t);
  }

 private:
  template <std::floating_point T>
  StepOutput<T> step_impl(const Tensor<T>& model_output, index_t t, const Tensor<T>& sample,
                          const Tensor<T>* z) const {
    constexpr const char* call = "DDPMScheduler::step()";
    detail::check_step_inputs(call, model_output, sample);
    const index_t prev = previous_timestep(t, call);  // checks t
    const double a = schedule_.alphabar(t), ap = prev >= 0 ? schedule_.alphabar(prev) : 1.0;
    const double alpha = a / ap, beta = 1.0 - alpha;
    const std::span<const index_t> ts(&t, 1);
    Tensor<T> x0 = schedule_.predict_x0(o_.prediction_type, model_output, sample, ts);
    if (o_.clip_sample) detail::clip_inplace(x0, o_.clip_sample_range);
    const double cx0 = std::sqrt(ap) * beta / (1.0 - a);
    const double cx = std::sqrt(alpha) * (1.0 - ap) / (1.0 - a);
    if (z) {
      const double var = variance(t);
      // fixed_small_log: exp(0.5 log var), diffusers' form of the same standard deviation.
      const double sd = o_.variance_type == VarianceType::fixed_small_log ? std::exp(0.5 * std::log(var))
                                                                          : std::sqrt(var);
      return {detail::axpby(cx0, x0, cx, sample, sd, z), x0};
    }
    return {detail::axpby(cx0, x0, cx, sample), x0};
  }

  Options o_;
  NoiseSchedule schedule_;
  std::vector<index_t> timesteps_;
  index_t steps_ = 0;
};

// ---------------------------------------------------------------------------------------------
// Classifier-free guidance

/// uncond + scale (cond - uncond) (Ho & Salimans; diffusers' pipelines). scale = 1 returns the
/// conditional output; scale < 1 is a ValueError naming it.
template <std::floating_point T>
Tensor<T> classifier_free_guidance(const Tensor<T>& uncond, const Tensor<T>& cond, double scale) {
  constexpr const char* call = "classifier_free_guidance()";
  FEC_CHECK(std::isfinite(scale) && scale >= 1, ValueError, call, ": guidance scale must be finite and >= 1, got ",
            scale);
  FEC_CHECK(uncond.defined() && cond.defined(), ValueError, call, ": undefined tensor");
  FEC_CHECK(uncond.shape() == cond.shape(), ShapeError, call,
            ": unconditional and conditional outputs must have the same shape, got ", to_string(uncond.shape()),
            " and ", to_string(cond.shape()));
  // u + 1 (c - u) need not round back to c (u = 1e8, c = 1 in float gives 0), so scale 1 copies.
  if (scale == 1) return cond.clone();
  Tensor<T> out = Tensor<T>::empty(cond.shape());
  const T s = static_cast<T>(scale);
  const T* u = uncond.data();
  const T* c = cond.data();
  T* o = out.data();
  for (index_t i = 0, n = out.numel(); i < n; ++i) o[i] = u[i] + s * (c[i] - u[i]);
  return out;
}

}  // namespace fec::diffusion

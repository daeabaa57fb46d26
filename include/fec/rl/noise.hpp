// fec/rl/noise.hpp: exploration noise added to a deterministic policy's actions.
//
// GaussianNoise: n_i = clip(N(0, sigma^2), -clip, clip) per dimension, independent per step
// (TD3's behaviour noise, sfujim/TD3 main.py, unclipped there: clip = infinity; the paper's
// fine-tuning uses sigma 0.04 clipped at 0.08, REFERENCES.md section 2).
// OrnsteinUhlenbeckNoise: DDPG's temporally correlated noise, the Euler-Maruyama step of
//   x <- x + theta (mu - x) dt + sigma sqrt(dt) N(0, 1)      (x starts at x0, default mu)
// as in OpenAI Baselines' / Stable-Baselines3's OrnsteinUhlenbeckActionNoise, then clipped to
// [-clip, clip] on output (the state itself is not clipped).
// Both draw from a Generator passed to each call, one normal per dimension in order, and
// write into a caller-owned span (no allocation). apply() adds the noise to an action and
// clips the sum to the action bounds.
#pragma once

#include <algorithm>
#include <cmath>
#include <limits>
#include <span>
#include <vector>

#include "fec/core/error.hpp"
#include "fec/core/random.hpp"

namespace fec::rl {

struct GaussianNoiseOptions {
  double sigma = 0.1;
  double clip = std::numeric_limits<double>::infinity();  ///< |n_i| <= clip
};

class GaussianNoise {
 public:
  using Options = GaussianNoiseOptions;
  explicit GaussianNoise(const Options& o = {}) : o_(o) {
    FEC_CHECK(o.sigma >= 0 && std::isfinite(o.sigma), ValueError, "GaussianNoise::GaussianNoise(): sigma must be >= 0, got ",
              o.sigma);
    FEC_CHECK(o.clip > 0, ValueError, "GaussianNoise::GaussianNoise(): clip must be > 0, got ", o.clip);
  }
  const Options& options() const { return o_; }
  /// Writes one noise vector into `out`.
  void sample(Generator& gen, std::span<double> out) {
    for (double& v : out) v = std::clamp(gen.normal() * o_.sigma, -o_.clip, o_.clip);
  }
  /// Nothing to reset (independent draws); here so both noises read alike.
  void reset() {}

 private:
  Options o_;
};

struct OrnsteinUhlenbeckNoiseOptions {
  double theta = 0.15;
  double sigma = 0.2;
  double dt = 1e-2;
  double mu = 0.0;
  double clip = std::numeric_limits<double>::infinity();
};

class OrnsteinUhlenbeckNoise {
 public:
  using Options = OrnsteinUhlenbeckNoiseOptions;
  OrnsteinUhlenbeckNoise(std::size_t dim, const Options& o = {}) : o_(o), x_(dim, o.mu) {
    constexpr const char* call = "OrnsteinUhlenbeckNoise::OrnsteinUhlenbeckNoise()";
    FEC_CHECK(dim >= 1, ValueError, call, ": dim must be >= 1, got ", dim);
    FEC_CHECK(o.theta >= 0 && o.sigma >= 0 && o.dt > 0, ValueError, call,
              ": needs theta >= 0, sigma >= 0, dt > 0, got theta ", o.theta, ", sigma ", o.sigma, ", dt ", o.dt);
    FEC_CHECK(o.clip > 0, ValueError, call, ": clip must be > 0, got ", o.clip);
  }
  const Options& options() const { return o_; }
  std::size_t dim() const { return x_.size(); }
  /// The current state x (before clipping).
  std::span<const double> state() const { return x_; }
  /// Advances the process one step and writes the clipped state into `out`.
  void sample(Generator& gen, std::span<double> out) {
    FEC_CHECK(out.size() == x_.size(), ShapeError, "OrnsteinUhlenbeckNoise::sample(): expected ", x_.size(),
              " values, got ", out.size());
    const double s = o_.sigma * std::sqrt(o_.dt);
    for (std::size_t i = 0; i < x_.size(); ++i) {
      x_[i] += o_.theta * (o_.mu - x_[i]) * o_.dt + s * gen.normal();
      out[i] = std::clamp(x_[i], -o_.clip, o_.clip);
    }
  }
  /// Back to mu (call at each episode start).
  void reset() { std::fill(x_.begin(), x_.end(), o_.mu); }

 private:
  Options o_;
  std::vector<double> x_;
};

/// action_i <- clip(action_i + noise_i, low_i, high_i).
inline void add_clipped(std::span<double> action, std::span<const double> noise, std::span<const double> low,
                        std::span<const double> high) {
  FEC_CHECK(noise.size() == action.size() && low.size() == action.size() && high.size() == action.size(),
            ShapeError, "rl::add_clipped(): action, noise, low and high need one size, got ", action.size(), ", ",
            noise.size(), ", ", low.size(), ", ", high.size());
  for (std::size_t i = 0; i < action.size(); ++i) action[i] = std::clamp(action[i] + noise[i], low[i], high[i]);
}

}  // namespace fec::rl

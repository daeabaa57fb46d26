// pendulum.hpp: Pendulum-v1 with gymnasium's dynamics, reward and reset
// (gymnasium/envs/classic_control/pendulum.py; REFERENCES.md section 2), as an
// fec::rl::Environment.
//
//   u = clip(u, -2, 2)
//   cost = normalize(th)^2 + 0.1 thdot^2 + 0.001 u^2,  normalize(x) = ((x + pi) mod 2pi) - pi
//   thdot' = clip(thdot + (3 g / (2 l) sin th + 3 / (m l^2) u) dt, -8, 8);  th' = th + thdot' dt
//   reward = -cost (of the state before the step); obs = (cos th, sin th, thdot)
//   reset: th ~ U(-pi, pi), thdot ~ U(-1, 1); g = 10, m = l = 1, dt = 0.05
// Episodes are cut after 200 steps (gymnasium's TimeLimit): truncated, never terminated.
// Differences from gymnasium: the reset draws come from fec::Generator(seed), not numpy's
// PCG64, so a seed gives other start states than gymnasium's; the state stays double and the
// observation is double (gymnasium rounds the observation to float32).
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <numbers>
#include <span>

#include "fec/core/error.hpp"
#include "fec/core/random.hpp"
#include "fec/rl/env.hpp"

namespace fec::examples {

class Pendulum {
 public:
  using Observation = std::array<double, 3>;
  static constexpr double max_speed = 8.0, max_torque = 2.0, dt = 0.05, g = 10.0, m = 1.0, l = 1.0;
  static constexpr int max_episode_steps = 200;

  /// ((x + pi) mod 2pi) - pi, with numpy's floor-mod (result in [-pi, pi)).
  static double angle_normalize(double x) {
    constexpr double pi = std::numbers::pi, two_pi = 2 * std::numbers::pi;
    const double y = x + pi;
    return y - two_pi * std::floor(y / two_pi) - pi;
  }

  const Observation& reset(std::uint64_t seed) {
    Generator gen(seed);
    th_ = gen.uniform(-std::numbers::pi, std::numbers::pi);
    thdot_ = gen.uniform(-1.0, 1.0);
    steps_ = 0;
    obs_ = observe();
    return obs_;
  }
  /// Sets the state directly (tests, evaluation from chosen states).
  void set_state(double th, double thdot) {
    th_ = th;
    thdot_ = thdot;
    steps_ = 0;
  }

  const rl::StepResult<Observation>& step(std::span<const double> action) {
    FEC_CHECK(action.size() == 1, ShapeError, "Pendulum::step(): expected 1 action value (torque), got ",
              action.size());
    FEC_CHECK(!std::isnan(action[0]), ValueError, "Pendulum::step(): the torque is NaN");
    FEC_CHECK(steps_ < max_episode_steps, ValueError, "Pendulum::step(): the episode ended after ", steps_,
              " steps; call reset()");
    const double u = std::clamp(action[0], -max_torque, max_torque);
    const double cost = angle_normalize(th_) * angle_normalize(th_) + 0.1 * thdot_ * thdot_ + 0.001 * u * u;
    double newthdot = thdot_ + (3 * g / (2 * l) * std::sin(th_) + 3.0 / (m * l * l) * u) * dt;
    newthdot = std::clamp(newthdot, -max_speed, max_speed);
    th_ = th_ + newthdot * dt;
    thdot_ = newthdot;
    ++steps_;
    result_.observation = observe();
    result_.reward = -cost;
    result_.terminated = false;
    result_.truncated = steps_ >= max_episode_steps;
    result_.timeout = result_.truncated;
    return result_;
  }

  std::size_t action_dim() const { return 1; }
  std::span<const double> action_low() const { return low_; }
  std::span<const double> action_high() const { return high_; }
  double theta() const { return th_; }
  double theta_dot() const { return thdot_; }
  /// Steps taken in the current episode.
  int episode_steps() const { return steps_; }
  /// Restores a state saved mid-episode (theta(), theta_dot(), episode_steps()): what a
  /// resumed training run needs to continue the episode it was in. Returns the observation
  /// of that state (the one step() or reset() returned there).
  const Observation& restore(double th, double thdot, int episode_steps) {
    FEC_CHECK(std::isfinite(th) && std::isfinite(thdot) && episode_steps >= 0 && episode_steps < max_episode_steps,
              ValueError, "Pendulum::restore(): expected a finite state and 0 <= episode_steps < ",
              max_episode_steps, ", got theta ", th, ", theta_dot ", thdot, ", episode_steps ", episode_steps);
    th_ = th;
    thdot_ = thdot;
    steps_ = episode_steps;
    obs_ = observe();
    return obs_;
  }

 private:
  Observation observe() const { return {std::cos(th_), std::sin(th_), thdot_}; }

  static constexpr std::array<double, 1> low_{-max_torque}, high_{max_torque};
  double th_ = 0, thdot_ = 0;
  int steps_ = 0;
  Observation obs_{};
  rl::StepResult<Observation> result_{};
};

static_assert(rl::Environment<Pendulum>);

}  // namespace fec::examples

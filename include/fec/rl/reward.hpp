// fec/rl/reward.hpp: the paper's fine-tuning reward (Eqs. 14-15; REFERENCES.md section 2,
// "BC+RL"):
//
//   r = -0.005 - 0.02 * sum(delta_arm^2) + 120 [success] - 25 [timeout and not success],
//   clipped to [-50, 150]; a broken (invalid) step gives -20 and ends the episode.
//
// Episode ends: success terminates (the episode stops at the first success, no bootstrap); a
// broken step terminates; a timeout without success truncates (terminated = false, so TD3
// bootstraps it, as gymnasium's split of `done` intends). truncated is set only when the step
// does not terminate.
#pragma once

#include <algorithm>
#include <cmath>
#include <concepts>
#include <cstddef>
#include <span>

#include "fec/core/error.hpp"
#include "fec/core/tensor.hpp"

namespace fec::rl {

/// The constants of Eqs. 14-15 (the paper's values by default).
struct FecRewardOptions {
  index_t action_dim = 7;         ///< delta's size: arm dims then the gripper (last, not penalised)
  double step_penalty = 0.005;    ///< subtracted every step
  double delta_penalty = 0.02;    ///< times sum(delta_arm^2)
  double success_bonus = 120.0;
  double timeout_penalty = 25.0;  ///< subtracted on a timeout without success
  double broken_reward = -20.0;   ///< the whole reward of a broken step
  double min_reward = -50.0;      ///< clip range
  double max_reward = 150.0;
};

/// What happened at this step.
struct FecRewardEvents {
  bool success = false;  ///< the task's success check passed
  bool timeout = false;  ///< the step limit was reached at this step
  bool broken = false;   ///< an invalid step (the simulation refused it)
};

/// One step's reward and episode end.
struct FecStepReward {
  double reward = 0;
  bool terminated = false;  ///< do not bootstrap (success or broken)
  bool truncated = false;   ///< time limit without success: bootstrap
};

namespace detail {
inline void check_fec_reward_options(const FecRewardOptions& o) {
  constexpr const char* call = "fec_reward()";
  FEC_CHECK(o.action_dim >= 2, ValueError, call, ": action_dim must be >= 2 (arm dims then the gripper), got ",
            o.action_dim);
  FEC_CHECK(std::isfinite(o.step_penalty) && std::isfinite(o.delta_penalty) && std::isfinite(o.success_bonus) &&
                std::isfinite(o.timeout_penalty) && std::isfinite(o.broken_reward),
            ValueError, call, ": reward constants must be finite, got step_penalty ", o.step_penalty,
            ", delta_penalty ", o.delta_penalty, ", success_bonus ", o.success_bonus, ", timeout_penalty ",
            o.timeout_penalty, ", broken_reward ", o.broken_reward);
  FEC_CHECK(std::isfinite(o.min_reward) && std::isfinite(o.max_reward) && o.min_reward <= o.max_reward, ValueError,
            call, ": the clip range must be finite with min_reward <= max_reward, got [", o.min_reward, ", ",
            o.max_reward, "]");
}
}  // namespace detail

/// Eqs. 14-15 for one step; `delta` is the residual the actor applied (action_dim values).
template <std::floating_point T>
FecStepReward fec_reward(std::span<const T> delta, const FecRewardEvents& events,
                         const FecRewardOptions& options = {}) {
  detail::check_fec_reward_options(options);
  FEC_CHECK(static_cast<index_t>(delta.size()) == options.action_dim, ShapeError, "fec_reward(): delta must have ",
            options.action_dim, " values (action_dim), got ", delta.size());
  double sq = 0;
  for (std::size_t i = 0; i < delta.size(); ++i) {
    FEC_CHECK(std::isfinite(delta[i]), ValueError, "fec_reward(): delta[", i, "] is not finite: ", delta[i]);
    if (i + 1 < delta.size()) sq += static_cast<double>(delta[i]) * static_cast<double>(delta[i]);
  }
  if (events.broken) return {.reward = options.broken_reward, .terminated = true, .truncated = false};
  double r = -options.step_penalty - options.delta_penalty * sq;
  if (events.success) r += options.success_bonus;
  else if (events.timeout) r -= options.timeout_penalty;
  r = std::min(std::max(r, options.min_reward), options.max_reward);
  const bool terminated = events.success;
  return {.reward = r, .terminated = terminated, .truncated = events.timeout && !terminated};
}

/// The same for a delta tensor of action_dim values ([A] or [1, A]).
template <std::floating_point T>
FecStepReward fec_reward(const Tensor<T>& delta, const FecRewardEvents& events, const FecRewardOptions& options = {}) {
  FEC_CHECK(delta.defined(), ValueError, "fec_reward(): delta is undefined");
  return fec_reward<T>(std::span<const T>(delta.data(), static_cast<std::size_t>(delta.numel())), events, options);
}

}  // namespace fec::rl

// fec/rl/env.hpp: the environment concept the RL code (TD3, evaluation loops) drives.
//
// An environment is reset by a seed and stepped by an action; it reports what happened in a
// StepResult. It does NOT have to compute the paper's reward: for the kitchen tasks the
// library's RL code computes Eqs. 14-15 of the paper (REFERENCES.md section 2:
// r = -0.005 - 0.02 |delta_arm|^2 + 120 [success] - 25 [timeout and not success], clipped to
// [-50, 150]; a broken step gives -20 and ends the episode) from the success, timeout and
// invalid flags, so such environments leave `reward` at 0. Environments with a reward of their
// own (Pendulum-v1: reward = -cost) fill it in.
#pragma once

#include <concepts>
#include <cstddef>
#include <cstdint>
#include <span>

namespace fec::rl {

/// What one step() reports.
template <class Observation>
struct StepResult {
  Observation observation{};  ///< the observation after the step
  double reward = 0.0;        ///< the environment's own reward; 0 where the RL code computes it
  bool success = false;       ///< the task's success rule holds after this step
  bool timeout = false;       ///< the step limit was reached without success
  bool invalid = false;       ///< a broken step (e.g. the arm driven into a solid); ends the episode
  bool done = false;          ///< the episode is over (success, timeout or invalid); reset() next
};

/// An environment: `E::Observation`, `reset(seed) -> Observation`,
/// `step(std::span<const double> action) -> StepResult<Observation>`, `action_dim()`.
/// The same seed and the same actions must give the same observations.
template <class E>
concept Environment = requires(E& e, const E& ce, std::uint64_t seed, std::span<const double> action) {
  typename E::Observation;
  { e.reset(seed) } -> std::same_as<typename E::Observation>;
  { e.step(action) } -> std::same_as<StepResult<typename E::Observation>>;
  { ce.action_dim() } -> std::convertible_to<std::size_t>;
};

}  // namespace fec::rl

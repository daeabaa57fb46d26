// fec/rl/env.hpp: the environment concept the RL code (TD3, evaluation loops) drives.
//
// An environment is reset by a seed and stepped by an action; it reports what happened in a
// StepResult with gymnasium's two end flags (gymnasium.Env.step): `terminated` means the MDP
// reached a terminal state, so the value of the next state is 0 and TD targets do not
// bootstrap; `truncated` means the episode was cut from outside (a time limit), so the next
// state still has a value and targets do bootstrap. Either ends the episode. This is the
// paper's "timeouts are not bootstrapped" (REFERENCES.md section 2) made explicit.
//
// An environment does NOT have to compute the paper's reward: for the kitchen tasks the
// library's RL code computes Eqs. 14-15 (r = -0.005 - 0.02 |delta_arm|^2 + 120 [success]
// - 25 [timeout and not success], clipped to [-50, 150]; a broken step gives -20 and ends the
// episode) from the info flags success, timeout and invalid, so such environments leave
// `reward` at 0. Environments with a reward of their own (Pendulum-v1: reward = -cost) fill it
// in and may leave the info flags false.
#pragma once

#include <concepts>
#include <cstddef>
#include <cstdint>
#include <ranges>
#include <span>

namespace fec::rl {

/// What one step() reports.
template <class Observation>
struct StepResult {
  Observation observation{};  ///< the observation after the step
  double reward = 0.0;        ///< the environment's own reward; 0 where the RL code computes it
  bool terminated = false;    ///< a terminal state of the MDP was reached: do not bootstrap
  bool truncated = false;     ///< cut from outside (time limit) in a non-terminal state: bootstrap
  // Info: why the episode ended, for rewards and statistics (not for bootstrapping).
  bool success = false;  ///< the task's success rule holds after this step
  bool timeout = false;  ///< the step limit was reached without success
  bool invalid = false;  ///< a broken step (e.g. the arm driven into a solid)

  /// The episode is over (terminated or truncated); call reset() next.
  bool done() const { return terminated || truncated; }
};

namespace detail {
/// `T` is `U` returned by value or by const reference (an environment may hand out a view of
/// an observation it owns and reuses, so that a step does not allocate).
template <class T, class U>
concept value_or_const_ref = std::same_as<T, U> || std::same_as<T, const U&>;

/// Action bounds: a view of doubles that outlives the call (a span, or a reference to a
/// container the environment keeps). A container returned by value is refused, because the
/// span made from it would dangle.
template <class T>
concept bounds_view = std::convertible_to<T, std::span<const double>> && std::ranges::borrowed_range<T>;
}  // namespace detail

/// An environment:
/// - `E::Observation`;
/// - `reset(seed)` -> `Observation` (by value or `const Observation&`);
/// - `step(std::span<const double> action)` -> `StepResult<Observation>` (by value or const
///   reference). What a const reference refers to is owned by the environment and stays valid
///   until its next step() or reset(), which overwrite it in place: copy what you keep
///   (copy-assigning into an observation of the same size reuses its buffers);
/// - `action_dim()`, and `action_low()` / `action_high()`: the per-dimension bounds of
///   meaningful actions, `action_dim()` values each, as something that converts to
///   `std::span<const double>` and lives as long as the environment (a span of, or a const
///   reference to, a member or static std::array; a container returned by value is refused).
///   Entries outside the bounds are clipped or refused by the environment, which says which.
/// The same seed and the same actions must give the same observations.
template <class E>
concept Environment = requires(E& e, const E& ce, std::uint64_t seed, std::span<const double> action) {
  typename E::Observation;
  { e.reset(seed) } -> detail::value_or_const_ref<typename E::Observation>;
  { e.step(action) } -> detail::value_or_const_ref<StepResult<typename E::Observation>>;
  { ce.action_dim() } -> std::convertible_to<std::size_t>;
  { ce.action_low() } -> detail::bounds_view;
  { ce.action_high() } -> detail::bounds_view;
};

}  // namespace fec::rl

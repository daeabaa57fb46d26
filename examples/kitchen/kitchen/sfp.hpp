// kitchen/sfp.hpp: the kitchen's side of the streaming flow policy baseline (fec/policy/sfp.hpp):
// the policy kitchen_sfp trains, and closed-loop evaluation under the paper's future conditions.
//
// An episode (run_sfp_episode) is run_bc_episode's with SfpPolicy::next_action() in place of
// the chunk's first action: the policy sees the same observations (KitchenObserver), streams
// one action per control step and re-plans from the newest observation after `execute`
// actions, each chunk starting from the last executed action plus N(0, sigma0^2). The start
// noise is drawn from a Generator seeded by the episode's seed, so an episode replays exactly.
// A flow that diverges (a non-finite streamed point) ends its episode as a failure, flagged
// `diverged`, instead of stopping the evaluation.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "fec/policy/sfp_trainer.hpp"
#include "kitchen/bc.hpp"

namespace fec::kitchen {

/// The SFP policy kitchen_sfp trains: the observation side of make_kitchen_bc_policy (the same
/// frozen ConvEncoder, K = 4 steps of the static camera and proprioception, T = 16, B = 4,
/// d_g = 256 with LayerNorm) and the flow of `flow` (sfp_fec_options() unless given).
using KitchenSfpPolicy = policy::SfpPolicy<encoders::ConvEncoder<float>>;

inline KitchenSfpPolicy make_kitchen_sfp_policy(index_t num_tasks, bool use_future, std::uint64_t seed,
                                                policy::SfpPolicyOptions po = policy::sfp_fec_options()) {
  Generator gen(seed);
  encoders::ConvEncoder<float> encoder(
      {.in_channels = 3, .width = 16, .depth = 4, .max_width = 64, .embedding_dim = 128, .groups = 4, .pool_size = 4},
      gen);
  po.history = 4;
  po.cameras = 1;
  po.proprio_dim = kProprioDim;
  po.use_future = use_future;
  po.future = {.frames = 16, .bins = 4, .cond_dim = 256, .layer_norm = true};
  po.num_tasks = num_tasks;
  po.arm_dim = kActionDim - 1;
  KitchenSfpPolicy policy(std::move(encoder), po, gen);
  nn::set_requires_grad<float>(policy.encoder(), false);
  return policy;
}

/// Runs the SFP `policy` for one episode of `task` from `seed` under `condition` (see the file
/// comment) and reports how it ended.
template <class Policy>
BCEpisodeResult run_sfp_episode(Policy& policy, TaskId task, index_t task_id, std::uint64_t seed,
                                conditioning::FutureCondition condition, const Episode* future_source,
                                const BCEvalOptions& opt = {}) {
  KitchenObserver<Policy> observer(policy, task_id, "run_sfp_episode");
  KitchenEnv env = detail::evaluation_env(task, opt);
  observer.begin(env.reset(seed), condition, future_source, opt.transform);
  policy.reset_stream();
  Generator gen(seed);
  return detail::play_episode(
      env,
      [&](int step) -> const float* {
        try {
          return policy.next_action(observer.input(step), gen).data();
        } catch (const ValueError&) {  // a diverging flow (FlowStream refuses a non-finite point)
          return nullptr;
        }
      },
      [&](const KitchenObservation& o) { observer.observe(o); });
}

/// Successes of the SFP `policy` (run_sfp_episode) as evaluate_episodes() counts them.
template <class Policy>
std::vector<std::vector<int>> evaluate_sfp(Policy& policy, const std::vector<TaskId>& tasks, int episodes,
                                          const std::vector<conditioning::FutureCondition>& conditions,
                                          bool progress = true, const BCEvalOptions& opt = {}) {
  return evaluate_episodes(tasks, episodes, conditions, progress, opt.record,
                           [&](TaskId task, index_t id, std::uint64_t seed, conditioning::FutureCondition c,
                               const Episode* src) { return run_sfp_episode(policy, task, id, seed, c, src, opt); });
}

}  // namespace fec::kitchen

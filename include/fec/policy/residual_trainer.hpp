// fec/policy/residual_trainer.hpp: BC+RL, TD3 fine-tuning of a residual on a frozen BC policy
// (paper Sec. III-E; REFERENCES.md section 2, "BC+RL"): a = compose(a_BC, delta).
//
// The loop drives a ResidualTask: an environment with the frozen BC policy inside it. After
// reset() and after each step() the task has run the BC forward once (no gradients) on the
// current observation and exposes its decision: BC features, g and the base action. Per
// environment step:
//   obs    = [features, g, base]
//   delta  = uniform in [-delta_scale, +delta_scale] during the first td3.start_steps steps
//            (warm-up), else actor(obs) + N(0, exploration_noise) clipped to
//            +-exploration_clip, then to +-delta_scale
//   action = arm clip(base + delta, -1, 1), gripper sign(base + delta_g)
//   r      = rl::fec_reward(delta, events) (Eqs. 14-15); terminated on success or a broken
//            step, a timeout truncates (stored with terminated = 0: bootstrapped)
//   the transition (obs, delta, r, next obs, terminated) goes into the replay buffer; once it
//   holds update_after transitions, updates_per_step TD3 updates follow each step.
// The TD3 agent's options should bound target actions by the actor's limits
// (residual_td3_options()); train_residual() refuses other per-dimension bounds.
// Every eval_every steps (and before the first), eval_episodes episodes on their own seeds run
// with the deterministic delta; the success rate goes to the CSV and JSON-lines logs.
#pragma once

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <span>
#include <string>
#include <vector>

#include "fec/core/progress.hpp"
#include "fec/policy/residual.hpp"
#include "fec/rl/noise.hpp"
#include "fec/rl/replay_buffer.hpp"
#include "fec/rl/reward.hpp"
#include "fec/rl/td3.hpp"

namespace fec::policy {

/// The BC policy's decision on the current observation (row vectors).
template <std::floating_point T = float>
struct ResidualObservation {
  std::span<const T> features;
  std::span<const T> g;     ///< empty when the BC policy has no future input
  std::span<const T> base;  ///< the BC action: arm values then the gripper
};

/// An environment episode with the frozen BC policy inside it (see the file comment).
template <class E, class T>
concept ResidualTask = requires(E& e, std::uint64_t seed, std::span<const T> action) {
  { e.reset(seed) };
  { e.observation() } -> std::convertible_to<ResidualObservation<T>>;
  { e.step(action) } -> std::convertible_to<rl::FecRewardEvents>;
  { e.done() } -> std::convertible_to<bool>;
};

struct ResidualTrainOptions {
  /// For building the agent (residual_td3_options()); the loop reads the agent's own options
  /// (batch, exploration noise, warm-up start_steps).
  rl::TD3Options td3 = rl::fec_finetune();
  index_t total_steps = 140000;    ///< environment steps
  index_t update_after = 2000;     ///< transitions in the buffer before the first update
  int updates_per_step = 1;
  index_t buffer_capacity = 150000;
  double exploration_clip = 0.08;  ///< |exploration noise| <= this (the noise's std is td3.exploration_noise)
  index_t eval_every = 5000;       ///< environment steps between evaluations
  int eval_episodes = 20;
  std::uint64_t train_seed = 0;    ///< first training episode's seed (then +1 per episode)
  std::uint64_t eval_seed = 1000000;  ///< evaluation episodes use eval_seed + i, the same at every evaluation
  std::uint64_t seed = 0;          ///< the loop's generator: warm-up deltas, exploration, TD3's noise, sampling
  rl::FecRewardOptions reward{};  ///< its action_dim is taken from the actor
  std::filesystem::path csv{};     ///< evaluation log (step, success_rate, ...) when set
  std::filesystem::path jsonl{};   ///< the same as JSON lines when set
  bool progress = true;
};

/// One evaluation.
struct ResidualEvalLog {
  index_t step = 0;       ///< environment steps done when it ran
  double success_rate = 0;
  double mean_return = 0;
  double mean_length = 0;
  std::int64_t updates = 0;
  double critic_loss = 0, actor_loss = 0, q_mean = 0;  ///< means over the updates since the last evaluation
  double seconds = 0;     ///< since the start of training
};

struct ResidualTrainResult {
  std::vector<ResidualEvalLog> evaluations;
  index_t episodes = 0;
  double seconds = 0;
};

namespace detail {
inline void check_residual_train_options(const ResidualTrainOptions& o, index_t batch_size) {
  constexpr const char* call = "train_residual()";
  FEC_CHECK(o.total_steps >= 1, ValueError, call, ": total_steps must be >= 1, got ", o.total_steps);
  FEC_CHECK(o.update_after >= 1, ValueError, call, ": update_after must be >= 1, got ", o.update_after);
  FEC_CHECK(o.updates_per_step >= 0, ValueError, call, ": updates_per_step must be >= 0, got ", o.updates_per_step);
  FEC_CHECK(o.buffer_capacity >= batch_size, ValueError, call, ": buffer_capacity ", o.buffer_capacity,
            " is smaller than the batch ", batch_size);
  FEC_CHECK(o.update_after >= batch_size, ValueError, call, ": update_after ", o.update_after,
            " must be at least the batch size ", batch_size);
  FEC_CHECK(o.exploration_clip > 0, ValueError, call, ": exploration_clip must be > 0, got ", o.exploration_clip);
  FEC_CHECK(o.eval_every >= 1 && o.eval_episodes >= 1, ValueError, call,
            ": eval_every and eval_episodes must be >= 1, got ", o.eval_every, " and ", o.eval_episodes);
}
}  // namespace detail

template <std::floating_point T = float>
using ResidualTD3 = rl::TD3<ResidualActor<T>, ResidualCritic<T>, T>;

/// TD3 options for a residual actor: `base` (the paper's fec_finetune() by default) with the
/// target actions bounded per dimension by the actor's delta limits, so the target policy
/// smoothing clips the 0.1 arm and 2.0 gripper limits rather than a single max_action.
inline rl::TD3Options residual_td3_options(const ResidualActorOptions& actor, rl::TD3Options base = rl::fec_finetune()) {
  base.action_bounds = actor.delta_scale;
  return base;
}

/// Success rate, mean return and mean length of `episodes` episodes with the deterministic
/// residual (delta = actor(obs)); seeds first_seed + i. The reward's action_dim is the actor's.
template <std::floating_point T, class Task>
  requires ResidualTask<Task, T>
ResidualEvalLog evaluate_residual(ResidualActor<T>& actor, Task& task, int episodes, std::uint64_t first_seed,
                                  rl::FecRewardOptions reward = {}) {
  const std::size_t a = static_cast<std::size_t>(actor.options().action_dim);
  reward.action_dim = actor.options().action_dim;
  std::vector<T> action(a), delta(a);
  ResidualEvalLog log;
  for (int e = 0; e < episodes; ++e) {
    task.reset(first_seed + static_cast<std::uint64_t>(e));
    double ret = 0;
    int len = 0;
    bool success = false;
    while (!task.done()) {
      const ResidualObservation<T> o = task.observation();
      actor.act_into(o.features, o.g, o.base, action, delta);
      const rl::FecRewardEvents ev = task.step(std::span<const T>(action));
      ret += rl::fec_reward<T>(std::span<const T>(delta), ev, reward).reward;
      ++len;
      success = success || ev.success;
    }
    log.success_rate += success ? 1.0 : 0.0;
    log.mean_return += ret;
    log.mean_length += len;
  }
  log.success_rate /= episodes;
  log.mean_return /= episodes;
  log.mean_length /= episodes;
  return log;
}

/// Runs the BC+RL loop (see the file comment) on `task`, evaluating on `eval_task`.
template <std::floating_point T, class Task>
  requires ResidualTask<Task, T>
ResidualTrainResult train_residual(ResidualTD3<T>& agent, Task& task, Task& eval_task, const ResidualTrainOptions& opt) {
  detail::check_residual_train_options(opt, agent.options().batch_size);
  ResidualActor<T>& actor = agent.actor();
  const index_t f = actor.options().feature_dim, c = actor.options().cond_dim, a = actor.options().action_dim;
  const index_t d = actor.obs_dim();
  const std::vector<double>& scale = actor.options().delta_scale;
  rl::FecRewardOptions reward_opt = opt.reward;
  reward_opt.action_dim = a;
  FEC_CHECK(agent.options().action_bounds.empty() || agent.options().action_bounds == scale, ValueError,
            "train_residual(): the TD3 agent's action_bounds must be the actor's delta_scale (residual_td3_options())");
  rl::ReplayBuffer<T> buffer(opt.buffer_capacity, {{"obs", {d}}, {"delta", {a}}, {"reward", {1}}, {"next_obs", {d}},
                                                   {"terminated", {1}}});
  std::vector<Tensor<T>> sampled = buffer.make_batch(agent.options().batch_size);
  rl::GaussianNoise noise({.sigma = agent.options().exploration_noise, .clip = opt.exploration_clip});
  Generator gen(opt.seed);
  std::vector<T> obs(static_cast<std::size_t>(d)), next_obs(static_cast<std::size_t>(d));
  std::vector<T> delta(static_cast<std::size_t>(a)), action(static_cast<std::size_t>(a));
  std::vector<double> eps(static_cast<std::size_t>(a));
  auto read_obs = [&](std::vector<T>& out) {
    const ResidualObservation<T> o = task.observation();
    FEC_CHECK(static_cast<index_t>(o.features.size()) == f && static_cast<index_t>(o.g.size()) == c &&
                  static_cast<index_t>(o.base.size()) == a,
              ShapeError, "train_residual(): the actor takes features ", f, ", g ", c, " and a base action of ", a,
              " values; the task gives ", o.features.size(), ", ", o.g.size(), " and ", o.base.size());
    residual_obs_into<T>(o.features, o.g, o.base, std::span<T>(out));
  };

  std::ofstream csv, jsonl;
  if (!opt.csv.empty()) {
    csv.open(opt.csv);
    FEC_CHECK(csv.good(), IoError, "train_residual(): cannot write '", opt.csv.string(), "'");
    csv << "step,success_rate,mean_return,mean_length,updates,critic_loss,actor_loss,q_mean,seconds\n";
  }
  if (!opt.jsonl.empty()) {
    jsonl.open(opt.jsonl);
    FEC_CHECK(jsonl.good(), IoError, "train_residual(): cannot write '", opt.jsonl.string(), "'");
  }
  ResidualTrainResult result;
  ProgressBar bar("BC+RL", static_cast<long>(opt.total_steps), stderr, opt.progress);
  double critic_sum = 0, actor_sum = 0, q_sum = 0;
  std::int64_t n_updates = 0, n_actor = 0;
  auto evaluate = [&](index_t step) {
    ResidualEvalLog log = evaluate_residual<T>(actor, eval_task, opt.eval_episodes, opt.eval_seed, reward_opt);
    log.step = step;
    log.updates = agent.step();
    log.critic_loss = n_updates ? critic_sum / double(n_updates) : 0.0;
    log.q_mean = n_updates ? q_sum / double(n_updates) : 0.0;
    log.actor_loss = n_actor ? actor_sum / double(n_actor) : 0.0;
    log.seconds = bar.seconds();
    critic_sum = actor_sum = q_sum = 0;
    n_updates = n_actor = 0;
    if (csv.is_open())
      csv << log.step << ',' << log.success_rate << ',' << log.mean_return << ',' << log.mean_length << ','
          << log.updates << ',' << log.critic_loss << ',' << log.actor_loss << ',' << log.q_mean << ',' << log.seconds
          << '\n'
          << std::flush;
    if (jsonl.is_open())
      jsonl << nlohmann::json{{"step", log.step},           {"success_rate", log.success_rate},
                              {"mean_return", log.mean_return}, {"mean_length", log.mean_length},
                              {"updates", log.updates},     {"critic_loss", log.critic_loss},
                              {"actor_loss", log.actor_loss}, {"q_mean", log.q_mean},
                              {"seconds", log.seconds}}
                   .dump()
            << '\n'
            << std::flush;
    result.evaluations.push_back(log);
  };

  std::uint64_t episode_seed = opt.train_seed;
  task.reset(episode_seed++);
  read_obs(obs);  // checks the task's sizes against the actor's
  evaluate(0);
  for (index_t step = 1; step <= opt.total_steps; ++step) {
    const std::span<const T> features(obs.data(), static_cast<std::size_t>(f)), g(obs.data() + f, static_cast<std::size_t>(c)),
        base(obs.data() + f + c, static_cast<std::size_t>(a));
    if (step <= agent.options().start_steps) {
      for (index_t i = 0; i < a; ++i) delta[i] = static_cast<T>(gen.uniform(-scale[i], scale[i]));
    } else {
      actor.act_into(features, g, base, action, delta);
      noise.sample(gen, eps);
      for (index_t i = 0; i < a; ++i)
        delta[i] = static_cast<T>(std::clamp(double(delta[i]) + eps[i], -scale[i], scale[i]));
    }
    compose_action_into<T>(base, delta, action);
    const rl::FecRewardEvents ev = task.step(std::span<const T>(action));
    const rl::FecStepReward r = rl::fec_reward<T>(std::span<const T>(delta), ev, reward_opt);
    read_obs(next_obs);
    const T reward = static_cast<T>(r.reward), terminated = r.terminated ? T(1) : T(0);
    buffer.add({std::span<const T>(obs), std::span<const T>(delta), std::span<const T>(&reward, 1),
                std::span<const T>(next_obs), std::span<const T>(&terminated, 1)});
    if (task.done()) {
      ++result.episodes;
      task.reset(episode_seed++);
      read_obs(obs);
    } else {
      std::swap(obs, next_obs);
    }
    if (buffer.size() >= opt.update_after) {
      for (int u = 0; u < opt.updates_per_step; ++u) {
        buffer.sample(gen, sampled);
        const rl::TD3Stats s = agent.update({sampled[0], sampled[1], sampled[2], sampled[3], sampled[4]}, gen);
        critic_sum += s.critic_loss;
        q_sum += s.q1_mean;
        ++n_updates;
        if (s.actor_updated) {
          actor_sum += s.actor_loss;
          ++n_actor;
        }
      }
    }
    if (step % opt.eval_every == 0 || step == opt.total_steps) {
      evaluate(step);
      char status[64];
      std::snprintf(status, sizeof status, "success %.2f", result.evaluations.back().success_rate);
      bar.update(static_cast<long>(step), status);
    } else {
      bar.update(static_cast<long>(step));
    }
  }
  char status[64];
  std::snprintf(status, sizeof status, "success %.2f", result.evaluations.back().success_rate);
  bar.finish(status);
  result.seconds = bar.seconds();
  return result;
}

}  // namespace fec::policy

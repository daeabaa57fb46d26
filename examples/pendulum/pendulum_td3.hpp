// pendulum_td3.hpp: TD3 from scratch on Pendulum-v1 (the issue-10 external check), as a
// function the program (fec_pendulum_td3) and the tests share.
//
// The loop is sfujim/TD3's main.py: uniform random actions for start_steps, then
// clip(actor(s) + N(0, (exploration_noise * max_action)^2), -max, max); one TD3 update per
// environment step from start_steps on; the 200-step time limit is a truncation (stored with
// terminated = 0, so it bootstraps). Every eval_every steps the deterministic policy runs
// eval_episodes episodes (reset seeds 1'000'000 + 1000 * seed + episode, never used in
// training) and the mean return is one point of the curve.
// Hyperparameters (defaults of PendulumTd3Config): TD3's (td3_defaults()) with
// rl-baselines3-zoo's Pendulum-v1 changes (REFERENCES.md): gamma 0.98, lr 1e-3; smaller nets
// (128-128 instead of 400-300) and 1,000 random start steps so that 20k steps run in minutes
// on two cores.
//
// Checkpoints (PendulumTd3Config::checkpoint): every checkpoint_every steps and at the end,
// one file (io::save_checkpoint, written atomically) holds the agent (networks, targets, both
// AdamW states, update count), the replay buffer, the exploration, sampling and update
// generators, the environment mid-episode, the episode counter and the curve so far. A run
// whose checkpoint file exists resumes from it, and continuing reproduces the uninterrupted run
// bitwise (tests/crash: killed with SIGKILL at random moments, mid-write included). Only the
// curve's wall_s, a measurement of the process, starts again from 0 in a resumed process.
#pragma once

#include <chrono>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <vector>

#include <nlohmann/json.hpp>

#include "fec/nn/linear.hpp"
#include "fec/ops/pointwise.hpp"
#include "fec/ops/shape.hpp"
#include "fec/rl/noise.hpp"
#include "fec/rl/replay_buffer.hpp"
#include "fec/rl/td3.hpp"
#include "pendulum.hpp"

namespace fec::examples {

/// a = max_action * tanh(MLP(s)).
class PendulumActor : public nn::Module {
 public:
  PendulumActor(index_t obs_dim, index_t action_dim, index_t hidden, double max_action, Generator& gen)
      : fc1_({.in = obs_dim, .out = hidden}, gen),
        fc2_({.in = hidden, .out = hidden}, gen),
        fc3_({.in = hidden, .out = action_dim}, gen),
        max_action_(static_cast<float>(max_action)) {}
  Var<float> forward(const Var<float>& s) const {
    return tanh(fc3_(relu(fc2_(relu(fc1_(s)))))) * max_action_;
  }
  void visit(nn::Visitor<float>& v) {
    v.module("l1", fc1_);
    v.module("l2", fc2_);
    v.module("l3", fc3_);
  }

 private:
  nn::Linear<float> fc1_, fc2_, fc3_;
  float max_action_;
};

/// Q(s, a) = MLP([s, a]).
class PendulumCritic : public nn::Module {
 public:
  PendulumCritic(index_t obs_dim, index_t action_dim, index_t hidden, Generator& gen)
      : fc1_({.in = obs_dim + action_dim, .out = hidden}, gen),
        fc2_({.in = hidden, .out = hidden}, gen),
        fc3_({.in = hidden, .out = 1}, gen) {}
  Var<float> forward(const Var<float>& s, const Var<float>& a) const {
    return fc3_(relu(fc2_(relu(fc1_(concat<float>({s, a}, 1))))));
  }
  void visit(nn::Visitor<float>& v) {
    v.module("l1", fc1_);
    v.module("l2", fc2_);
    v.module("l3", fc3_);
  }

 private:
  nn::Linear<float> fc1_, fc2_, fc3_;
};

using PendulumTD3 = rl::TD3<PendulumActor, PendulumCritic, float>;

struct PendulumTd3Config {
  std::uint64_t seed = 0;
  index_t steps = 20000;
  index_t eval_every = 1000;
  int eval_episodes = 10;
  index_t hidden = 128;
  index_t replay_capacity = 100000;
  std::filesystem::path checkpoint{};  ///< when set: resume from it if it exists, write it as below
  index_t checkpoint_every = 0;        ///< steps between checkpoints (0: only at the end)
  rl::TD3Options td3 = [] {
    rl::TD3Options o = rl::td3_defaults();
    o.gamma = 0.98;
    o.actor_lr = o.critic_lr = 1e-3;
    o.max_action = Pendulum::max_torque;
    o.start_steps = 1000;
    return o;
  }();
};

struct PendulumEvalPoint {
  index_t step = 0;
  double mean_return = 0, min_return = 0, max_return = 0;
  double wall_s = 0;  ///< since the start of training (not part of the deterministic curve)
};

/// Mean return of the deterministic policy over `episodes` episodes from the given seeds.
inline std::vector<double> evaluate_pendulum(PendulumTD3& agent, std::uint64_t first_seed, int episodes) {
  std::vector<double> returns;
  Pendulum env;
  Tensor<float> obs = Tensor<float>::empty({1, 3});
  for (int e = 0; e < episodes; ++e) {
    Pendulum::Observation o = env.reset(first_seed + static_cast<std::uint64_t>(e));
    double ret = 0;
    for (;;) {
      for (int i = 0; i < 3; ++i) obs[i] = static_cast<float>(o[i]);
      obs.mark_modified();
      const double a = agent.act(obs)[0];
      const auto& r = env.step(std::span<const double>(&a, 1));
      ret += r.reward;
      o = r.observation;
      if (r.done()) break;
    }
    returns.push_back(ret);
  }
  return returns;
}

/// Trains TD3 from scratch (or resumes from cfg.checkpoint); `on_eval` (if set) sees each new
/// curve point as it is made (a resumed run does not repeat the points it loaded).
template <class OnEval = std::nullptr_t>
std::vector<PendulumEvalPoint> train_pendulum_td3(const PendulumTd3Config& cfg, OnEval on_eval = nullptr) {
  constexpr const char* call = "train_pendulum_td3()";
  FEC_CHECK(cfg.steps >= 1 && cfg.eval_every >= 1 && cfg.eval_episodes >= 1 && cfg.checkpoint_every >= 0,
            ValueError, call, ": expected steps >= 1, eval_every >= 1, eval_episodes >= 1, checkpoint_every >= 0, got ",
            cfg.steps, ", ", cfg.eval_every, ", ", cfg.eval_episodes, ", ", cfg.checkpoint_every);
  const auto t0 = std::chrono::steady_clock::now();
  Generator init_gen(cfg.seed), noise_gen(cfg.seed + 1), sample_gen(cfg.seed + 2), td3_gen(cfg.seed + 3);
  const double max_a = cfg.td3.max_action;
  PendulumActor actor(3, 1, cfg.hidden, max_a, init_gen);
  PendulumCritic c1(3, 1, cfg.hidden, init_gen), c2(3, 1, cfg.hidden, init_gen);
  PendulumTD3 agent(std::move(actor), std::move(c1), std::move(c2), cfg.td3);
  rl::ReplayBuffer<float> replay(cfg.replay_capacity, {{"obs", {3}}, {"action", {1}}, {"reward", {1}},
                                                       {"next_obs", {3}}, {"terminated", {1}}});
  std::vector<Tensor<float>> batch = replay.make_batch(cfg.td3.batch_size);
  rl::GaussianNoise noise({.sigma = cfg.td3.exploration_noise * max_a});

  Pendulum env;
  std::uint64_t episode = 0;
  Pendulum::Observation o = env.reset(cfg.seed * 1000003ULL + episode);
  Tensor<float> obs_t = Tensor<float>::empty({1, 3});
  std::vector<PendulumEvalPoint> curve;
  index_t t = 0;  // environment steps done

  const std::vector<std::pair<std::string, const Generator*>> gens{
      {"noise", &noise_gen}, {"sample", &sample_gen}, {"td3", &td3_gen}};
  auto save = [&](index_t steps_done) {
    io::Checkpoint<float> c = agent.checkpoint();
    c.generators = gens;
    replay.add_to(c);
    nlohmann::json points = nlohmann::json::array();
    for (const PendulumEvalPoint& p : curve)
      points.push_back({{"step", p.step}, {"mean", p.mean_return}, {"min", p.min_return}, {"max", p.max_return}});
    c.metadata["pendulum_td3"] = {{"seed", cfg.seed},
                                  {"env_steps", steps_done},
                                  {"episode", episode},
                                  {"env", {env.theta(), env.theta_dot(), env.episode_steps()}},
                                  {"curve", points}};
    io::save_checkpoint<float>(cfg.checkpoint, c);
  };
  if (!cfg.checkpoint.empty() && std::filesystem::exists(cfg.checkpoint)) {
    io::CheckpointTargets<float> targets = agent.checkpoint_targets();
    targets.generators = {{"noise", &noise_gen}, {"sample", &sample_gen}, {"td3", &td3_gen}};
    replay.add_targets(targets);
    const io::CheckpointInfo info = io::load_checkpoint<float>(cfg.checkpoint, targets);
    try {
      const nlohmann::json& m = info.metadata.at("pendulum_td3");
      FEC_CHECK(m.at("seed").get<std::uint64_t>() == cfg.seed, ValueError, call, ": ", cfg.checkpoint.string(),
                " was written by a run of seed ", m.at("seed").dump(), ", this run has seed ", cfg.seed);
      t = m.at("env_steps").get<index_t>();
      FEC_CHECK(t >= 1 && t <= cfg.steps, ValueError, call, ": ", cfg.checkpoint.string(), " holds ", t,
                " steps, this run has ", cfg.steps);
      episode = m.at("episode").get<std::uint64_t>();
      const nlohmann::json& e = m.at("env");
      o = env.restore(e.at(0).get<double>(), e.at(1).get<double>(), e.at(2).get<int>());
      for (const nlohmann::json& p : m.at("curve"))
        curve.push_back({.step = p.at("step").get<index_t>(), .mean_return = p.at("mean").get<double>(),
                         .min_return = p.at("min").get<double>(), .max_return = p.at("max").get<double>()});
    } catch (const nlohmann::json::exception& ex) {
      throw ValueError(std::string(call) + ": " + cfg.checkpoint.string() +
                       " has no valid 'pendulum_td3' metadata: " + ex.what());
    }
    agent.restored(info);
    replay.restore(info);
  }
  for (; t < cfg.steps; ++t) {
    double a;
    if (t < cfg.td3.start_steps) {
      a = noise_gen.uniform(-max_a, max_a);
    } else {
      for (int i = 0; i < 3; ++i) obs_t[i] = static_cast<float>(o[i]);
      obs_t.mark_modified();
      double n;
      noise.sample(noise_gen, std::span<double>(&n, 1));
      a = std::clamp(static_cast<double>(agent.act(obs_t)[0]) + n, -max_a, max_a);
    }
    const auto& r = env.step(std::span<const double>(&a, 1));
    const float s[3] = {float(o[0]), float(o[1]), float(o[2])};
    const float s2[3] = {float(r.observation[0]), float(r.observation[1]), float(r.observation[2])};
    const float af = static_cast<float>(a), rf = static_cast<float>(r.reward), term = r.terminated ? 1.f : 0.f;
    replay.add({std::span<const float>(s, 3), std::span<const float>(&af, 1), std::span<const float>(&rf, 1),
                std::span<const float>(s2, 3), std::span<const float>(&term, 1)});
    o = r.observation;
    if (r.done()) o = env.reset(cfg.seed * 1000003ULL + (++episode));
    if (t >= cfg.td3.start_steps) {
      replay.sample(sample_gen, batch);
      agent.update({batch[0], batch[1], batch[2], batch[3], batch[4]}, td3_gen);
    }
    if ((t + 1) % cfg.eval_every == 0) {
      const std::vector<double> rets = evaluate_pendulum(agent, 1000000 + 1000 * cfg.seed, cfg.eval_episodes);
      PendulumEvalPoint p{.step = t + 1};
      double sum = 0;
      p.min_return = p.max_return = rets[0];
      for (double v : rets) {
        sum += v;
        p.min_return = std::min(p.min_return, v);
        p.max_return = std::max(p.max_return, v);
      }
      p.mean_return = sum / static_cast<double>(rets.size());
      p.wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      curve.push_back(p);
      if constexpr (!std::is_same_v<OnEval, std::nullptr_t>) on_eval(p);
    }
    if (!cfg.checkpoint.empty() && ((cfg.checkpoint_every > 0 && (t + 1) % cfg.checkpoint_every == 0) ||
                                    t + 1 == cfg.steps)) {
      save(t + 1);
    }
  }
  return curve;
}

}  // namespace fec::examples

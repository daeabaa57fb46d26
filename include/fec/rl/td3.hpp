// fec/rl/td3.hpp: TD3, Twin Delayed Deep Deterministic policy gradient (Fujimoto et al. 2018),
// generic over the actor and critic modules, with TD3+BC (Fujimoto & Gu 2021) as an option.
//
// One update(batch), in the order of sfujim/TD3 (TD3.py, train()):
//   1. it += 1 (once the forwards of step 3 accepted the batch)
//   2. under NoGradGuard: noise = clip(N(0, policy_noise * max_action), -noise_clip * max_action,
//      +noise_clip * max_action); a' = clip(actor_target(s') + noise, -max_action, max_action)
//      (per dimension with action_bounds: -action_bounds[i] .. action_bounds[i]);
//      y = r + (1 - terminated) * gamma * min(Q1'(s', a'), Q2'(s', a'))
//   3. critic loss = MSE(Q1(s, a), y) + MSE(Q2(s, a), y); one step of the critic optimizer
//      (both critics' parameters), gradients clipped to grad_clip_norm when > 0
//   4. if it % policy_delay == 0 (and it > critic_warmup, 0 by default; before that only the
//      critics' soft updates run): actor loss = -mean Q1(s, actor(s)) (TD3+BC:
//      -lambda mean Q1 + MSE(actor(s), a), lambda = bc_alpha / mean|Q1| detached); one actor
//      step; then the soft updates theta' <- tau theta + (1 - tau) theta' of both critics,
//      then the actor (optim::polyak_update).
// A non-finite loss or gradient throws naming the update and the parameter, or with
// skip_non_finite skips that network's step and counts it.
// Only `terminated` stops bootstrapping: a truncated transition (time limit) is stored with
// terminated = 0 and bootstraps, as gymnasium's split of `done` intends.
// The actor loss is built after the critic step, so it runs through the updated critic (the
// graph of step 3 is released by its backward; reusing it would throw, docs/autograd.md).
// Q1's parameters stop requiring gradients while the actor loss is differentiated, so the
// actor step computes no critic gradients (sfujim computes and then discards them).
//
// Modules: an Actor has `Var<T> forward(const Var<T>& obs)` -> [N, action_dim] (bounded to
// [-max_action, max_action] by its own output layer, e.g. max_action * tanh); a Critic has
// `Var<T> forward(const Var<T>& obs, const Var<T>& action)` -> [N, 1]. Targets are
// nn::frozen_copy()s. The two critics are passed in separately initialised.
#pragma once

#include <cmath>
#include <concepts>
#include <cstdint>
#include <filesystem>
#include <limits>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "fec/autograd/var.hpp"
#include "fec/core/error.hpp"
#include "fec/core/random.hpp"
#include "fec/core/tensor.hpp"
#include "fec/core/tensor_math.hpp"
#include "fec/io/checkpoint.hpp"
#include "fec/nn/module.hpp"
#include "fec/ops/arithmetic.hpp"
#include "fec/ops/loss.hpp"
#include "fec/ops/pointwise.hpp"
#include "fec/ops/reduce.hpp"
#include "fec/ops/select.hpp"
#include "fec/optim/adam.hpp"
#include "fec/optim/clip_grad.hpp"
#include "fec/optim/ema.hpp"

namespace fec::rl {

/// An actor module: forward(obs [N, obs_dim]) -> actions [N, action_dim].
template <class A, class T>
concept ActorModule = nn::ModuleOf<A, T> && std::copy_constructible<A> && requires(A& a, const Var<T>& s) {
  { a.forward(s) } -> std::convertible_to<Var<T>>;
};

/// A critic module: forward(obs [N, obs_dim], action [N, action_dim]) -> Q [N, 1].
template <class C, class T>
concept CriticModule = nn::ModuleOf<C, T> && std::copy_constructible<C> && requires(C& c, const Var<T>& s) {
  { c.forward(s, s) } -> std::convertible_to<Var<T>>;
};

enum class TD3Optimizer { adam, adamw };

/// Every TD3 hyperparameter. Noise scales are fractions of max_action (sfujim's main.py
/// passes policy_noise * max_action and noise_clip * max_action).
struct TD3Options {
  index_t batch_size = 256;
  double gamma = 0.99;           ///< discount
  double tau = 0.005;            ///< soft target update rate, in (0, 1]
  int policy_delay = 2;          ///< actor and target updates every policy_delay critic updates
  double actor_lr = 3e-4;
  double critic_lr = 3e-4;
  TD3Optimizer optimizer = TD3Optimizer::adam;
  double weight_decay = 0.0;     ///< Adam's L2 / AdamW's decoupled decay
  double grad_clip_norm = 0.0;   ///< clip_grad_norm_ of each network's gradients; 0 = off
  double policy_noise = 0.2;     ///< target policy smoothing std (x max_action)
  double noise_clip = 0.5;       ///< its clip (x max_action)
  double max_action = 1.0;       ///< actions live in [-max_action, max_action]
  /// Per-dimension bounds of the target actions, |a'_i| <= action_bounds[i], for actors whose
  /// dimensions have different ranges (the residual's 0.1 arm and 2.0 gripper limits); empty:
  /// max_action for every dimension. The noises stay scaled by max_action.
  std::vector<double> action_bounds{};
  double exploration_noise = 0.1;  ///< std of the behaviour noise (x max_action), for the training loop
  index_t start_steps = 25000;     ///< uniform random actions before the policy acts, for the training loop
  /// Updates at the start that train the critics only (their targets still follow every
  /// policy_delay updates); the actor steps from update critic_warmup + 1 on. 0: sfujim's
  /// schedule. For fine-tuning, where an actor that follows an untrained critic walks away
  /// from a good starting policy.
  std::int64_t critic_warmup = 0;
  /// A non-finite critic or actor loss or gradient: false (default) throws a ValueError naming
  /// the update and the parameter; true skips that network's step (and the soft updates after
  /// an actor's) and counts it (skipped_updates()).
  bool skip_non_finite = false;
  bool td3_bc = false;           ///< TD3+BC actor loss
  double bc_alpha = 2.5;         ///< TD3+BC's alpha
};

/// The TD3 paper's values (sfujim/TD3 main.py and TD3.py; REFERENCES.md section 2).
inline TD3Options td3_defaults() { return {}; }

/// The paper's TD3 fine-tuning (REFERENCES.md section 2, with the authors' AdamW, weight
/// decay, gradient clipping and exploration noise N(0, 0.04) clipped +-0.08).
inline TD3Options fec_finetune() {
  return {.batch_size = 256, .gamma = 0.99, .tau = 0.005, .policy_delay = 2, .actor_lr = 5e-5, .critic_lr = 5e-5,
          .optimizer = TD3Optimizer::adamw, .weight_decay = 1e-5, .grad_clip_norm = 5.0, .policy_noise = 0.05,
          .noise_clip = 0.08, .max_action = 1.0, .exploration_noise = 0.04, .start_steps = 4000};
}

/// A sampled batch: obs [N, ...], action [N, A], reward [N, 1], next_obs [N, ...],
/// terminated [N, 1] (1 = terminal, do not bootstrap).
template <std::floating_point T = float>
struct TD3Batch {
  Tensor<T> obs, action, reward, next_obs, terminated;
};

/// What one update measured (numbers, no graphs).
struct TD3Stats {
  double critic_loss = 0;    ///< MSE(Q1, y) + MSE(Q2, y)
  double q1_mean = 0;        ///< mean Q1(s, a) over the batch
  double q2_mean = 0;
  double target_mean = 0;    ///< mean y
  bool actor_updated = false;
  bool skipped = false;      ///< a network's step was skipped for a non-finite loss or gradient (skip_non_finite)
  double actor_loss = std::numeric_limits<double>::quiet_NaN();  ///< NaN when the actor did not update
  double critic_grad_norm = 0, actor_grad_norm = 0;              ///< before clipping (0 when not measured)
};

namespace detail {
inline void check_td3_options(const TD3Options& o) {
  constexpr const char* call = "TD3::TD3()";
  FEC_CHECK(o.batch_size >= 1, ValueError, call, ": batch_size must be >= 1, got ", o.batch_size);
  FEC_CHECK(o.gamma >= 0 && o.gamma <= 1, ValueError, call, ": gamma must be in [0, 1], got ", o.gamma);
  FEC_CHECK(o.tau > 0 && o.tau <= 1, ValueError, call, ": tau must be in (0, 1], got ", o.tau);
  FEC_CHECK(o.policy_delay >= 1, ValueError, call, ": policy_delay must be >= 1, got ", o.policy_delay);
  FEC_CHECK(o.actor_lr > 0 && o.critic_lr > 0, ValueError, call, ": learning rates must be > 0, got actor_lr ",
            o.actor_lr, " and critic_lr ", o.critic_lr);
  FEC_CHECK(o.weight_decay >= 0, ValueError, call, ": weight_decay must be >= 0, got ", o.weight_decay);
  FEC_CHECK(o.grad_clip_norm >= 0, ValueError, call, ": grad_clip_norm must be >= 0 (0 = off), got ",
            o.grad_clip_norm);
  FEC_CHECK(o.policy_noise >= 0 && o.noise_clip >= 0, ValueError, call,
            ": policy_noise and noise_clip must be >= 0, got ", o.policy_noise, " and ", o.noise_clip);
  FEC_CHECK(o.max_action > 0 && std::isfinite(o.max_action), ValueError, call, ": max_action must be > 0, got ",
            o.max_action);
  for (std::size_t i = 0; i < o.action_bounds.size(); ++i)
    FEC_CHECK(o.action_bounds[i] > 0 && std::isfinite(o.action_bounds[i]), ValueError, call, ": action_bounds[", i,
              "] must be finite and > 0, got ", o.action_bounds[i]);
  FEC_CHECK(o.exploration_noise >= 0, ValueError, call, ": exploration_noise must be >= 0, got ",
            o.exploration_noise);
  FEC_CHECK(o.start_steps >= 0, ValueError, call, ": start_steps must be >= 0, got ", o.start_steps);
  FEC_CHECK(o.critic_warmup >= 0, ValueError, call, ": critic_warmup must be >= 0, got ", o.critic_warmup);
  FEC_CHECK(o.bc_alpha > 0, ValueError, call, ": bc_alpha must be > 0, got ", o.bc_alpha);
}

template <std::floating_point T>
std::unique_ptr<optim::Optimizer<T>> make_optimizer(std::vector<Var<T>> params, const TD3Options& o, double lr) {
  if (o.optimizer == TD3Optimizer::adamw)
    return std::make_unique<optim::AdamW<T>>(std::move(params), optim::AdamWOptions{.lr = lr, .weight_decay = o.weight_decay});
  return std::make_unique<optim::Adam<T>>(std::move(params), optim::AdamOptions{.lr = lr, .weight_decay = o.weight_decay});
}

template <std::floating_point T>
std::vector<Var<T>> joined(std::vector<Var<T>> a, const std::vector<Var<T>>& b) {
  a.insert(a.end(), b.begin(), b.end());
  return a;
}
}  // namespace detail

template <class Actor, class Critic, std::floating_point T = float>
  requires ActorModule<Actor, T> && CriticModule<Critic, T>
class TD3 {
 public:
  using Options = TD3Options;

  TD3(Actor actor, Critic critic1, Critic critic2, const Options& options = td3_defaults())
      : options_((detail::check_td3_options(options), options)),
        actor_(std::move(actor)),
        critic1_(std::move(critic1)),
        critic2_(std::move(critic2)),
        actor_target_(nn::frozen_copy<T>(actor_)),
        critic1_target_(nn::frozen_copy<T>(critic1_)),
        critic2_target_(nn::frozen_copy<T>(critic2_)),
        actor_opt_(detail::make_optimizer<T>(nn::parameters<T>(actor_), options_, options_.actor_lr)),
        critic_opt_(detail::make_optimizer<T>(
            detail::joined(nn::parameters<T>(critic1_), nn::parameters<T>(critic2_)), options_, options_.critic_lr)) {}

  // The optimizers hold the modules' leaves, which moves keep; copies would not.
  TD3(const TD3&) = delete;
  TD3& operator=(const TD3&) = delete;
  TD3(TD3&&) noexcept = default;
  TD3& operator=(TD3&&) noexcept = default;

  const Options& options() const { return options_; }
  Actor& actor() { return actor_; }
  const Actor& actor() const { return actor_; }
  Critic& critic1() { return critic1_; }
  Critic& critic2() { return critic2_; }
  const Actor& actor_target() const { return actor_target_; }
  const Critic& critic1_target() const { return critic1_target_; }
  const Critic& critic2_target() const { return critic2_target_; }
  optim::Optimizer<T>& actor_optimizer() { return *actor_opt_; }
  optim::Optimizer<T>& critic_optimizer() { return *critic_opt_; }
  /// Updates done so far (sfujim's total_it).
  std::int64_t step() const { return step_; }

  /// The deterministic action for one batch of observations, without gradients.
  Tensor<T> act(const Tensor<T>& obs) {
    NoGradGuard no_grad;
    return actor_.forward(Var<T>(obs)).value();
  }

  /// One TD3 update on `batch`; `gen` draws the target policy smoothing noise.
  TD3Stats update(const TD3Batch<T>& batch, Generator& gen) {
    check_batch(batch);
    TD3Stats stats;
    const T max_a = static_cast<T>(options_.max_action);
    Var<T> y;
    {
      NoGradGuard no_grad;
      Var<T> next_action = actor_target_.forward(Var<T>(batch.next_obs));
      Tensor<T> noise = Tensor<T>::empty(next_action.shape());
      const double sigma = options_.policy_noise * options_.max_action, c = options_.noise_clip * options_.max_action;
      for (index_t i = 0; i < noise.numel(); ++i)
        noise[i] = static_cast<T>(std::clamp(gen.normal() * sigma, -c, c));
      if (options_.action_bounds.empty()) {
        next_action = clamp(next_action + Var<T>(noise), -max_a, max_a);
      } else {
        Tensor<T> hi = Tensor<T>::empty({next_action.size(-1)});
        for (index_t i = 0; i < hi.numel(); ++i) hi[i] = static_cast<T>(options_.action_bounds[i]);
        const Var<T> bound(hi);
        next_action = minimum(maximum(next_action + Var<T>(noise), -bound), bound);
      }
      const Var<T> next_obs(batch.next_obs);
      const Var<T> q_next = minimum(critic1_target_.forward(next_obs, next_action),
                                    critic2_target_.forward(next_obs, next_action));
      const Var<T> not_done = rsub(T(1), Var<T>(batch.terminated));
      y = Var<T>(batch.reward) + not_done * q_next * static_cast<T>(options_.gamma);
      stats.target_mean = mean(y.value());
    }
    const Var<T> obs(batch.obs), action(batch.action);
    const Var<T> q1 = critic1_.forward(obs, action), q2 = critic2_.forward(obs, action);
    check_q(q1, batch, "critic1");
    check_q(q2, batch, "critic2");
    ++step_;  // after the forwards that can refuse the batch, before anything changes
    const Var<T> critic_loss = mse_loss(q1, y) + mse_loss(q2, y);
    critic_opt_->zero_grad();
    critic_loss.backward();
    stats.critic_loss = critic_loss.item();
    if (const std::string bad = non_finite(stats.critic_loss, "critic", *critic_opt_, stats.critic_grad_norm,
                                           std::pair{&critic1_, "critic1"}, std::pair{&critic2_, "critic2"});
        !bad.empty()) {
      critic_opt_->zero_grad();
      --step_;  // the update did not happen
      refuse(bad, step_ + 1, stats);
      return stats;
    }
    critic_opt_->step();
    stats.q1_mean = mean(q1.value());
    stats.q2_mean = mean(q2.value());

    if (step_ % options_.policy_delay == 0 && step_ <= options_.critic_warmup) {
      // Critic warm-up: the targets follow, the actor waits.
      optim::polyak_update<T>(critic1_target_, critic1_, options_.tau);
      optim::polyak_update<T>(critic2_target_, critic2_, options_.tau);
    } else if (step_ % options_.policy_delay == 0) {
      // Built after the critic step: it differentiates through the critic as it is now.
      const std::vector<Var<T>> critic1_params = nn::parameters<T>(critic1_);
      for (Var<T> p : critic1_params) p.set_requires_grad(false);
      Var<T> actor_loss;
      try {
        const Var<T> pi = actor_.forward(obs);
        const Var<T> q = critic1_.forward(obs, pi);
        if (options_.td3_bc) {
          const double lambda = options_.bc_alpha / std::max(mean(abs(q.value())), T(1e-12));
          actor_loss = mse_loss(pi, action) - mean(q) * static_cast<T>(lambda);
        } else {
          actor_loss = -mean(q);
        }
        actor_opt_->zero_grad();
        actor_loss.backward();
      } catch (...) {
        for (Var<T> p : critic1_params) p.set_requires_grad(true);
        throw;
      }
      for (Var<T> p : critic1_params) p.set_requires_grad(true);
      const double actor_loss_value = actor_loss.item();
      if (const std::string bad =
              non_finite(actor_loss_value, "actor", *actor_opt_, stats.actor_grad_norm, std::pair{&actor_, "actor"});
          !bad.empty()) {
        actor_opt_->zero_grad();
        refuse(bad + " (the critic step of this update stands)", step_, stats);
        return stats;
      }
      actor_opt_->step();
      stats.actor_updated = true;
      stats.actor_loss = actor_loss_value;
      optim::polyak_update<T>(critic1_target_, critic1_, options_.tau);
      optim::polyak_update<T>(critic2_target_, critic2_, options_.tau);
      optim::polyak_update<T>(actor_target_, actor_, options_.tau);
    }
    return stats;
  }

  /// Updates whose critic or actor step was skipped for a non-finite loss or gradient.
  std::int64_t skipped_updates() const { return skipped_; }

  /// The agent's parts for io::save_checkpoint: modules actor, critic1, critic2, actor_target,
  /// critic1_target, critic2_target; optimizers actor and critic; step = updates done. Add
  /// generators, a replay buffer's tensors or metadata before saving.
  io::Checkpoint<T> checkpoint() const {
    io::Checkpoint<T> c;
    c.modules = {{"actor", actor_}, {"critic1", critic1_}, {"critic2", critic2_},
                 {"actor_target", actor_target_}, {"critic1_target", critic1_target_},
                 {"critic2_target", critic2_target_}};
    c.optimizers = {{"actor", actor_opt_.get()}, {"critic", critic_opt_.get()}};
    c.step = step_;
    c.metadata = {{"td3", {{"policy_delay", options_.policy_delay}, {"td3_bc", options_.td3_bc}}}};
    return c;
  }
  /// The matching targets for io::load_checkpoint; call restored(info) with what it returns.
  io::CheckpointTargets<T> checkpoint_targets() {
    io::CheckpointTargets<T> t;
    t.modules = {{"actor", actor_}, {"critic1", critic1_}, {"critic2", critic2_},
                 {"actor_target", actor_target_}, {"critic1_target", critic1_target_},
                 {"critic2_target", critic2_target_}};
    t.optimizers = {{"actor", actor_opt_.get()}, {"critic", critic_opt_.get()}};
    return t;
  }
  /// Takes the step back from a loaded checkpoint.
  void restored(const io::CheckpointInfo& info) { step_ = info.step; }

  /// Saves the whole agent (and the given generators) to one checkpoint file.
  void save(const std::filesystem::path& path,
            const std::vector<std::pair<std::string, const Generator*>>& generators = {}) const {
    io::Checkpoint<T> c = checkpoint();
    c.generators = generators;
    io::save_checkpoint<T>(path, c);
  }
  /// Loads what save() wrote (all or nothing).
  void load(const std::filesystem::path& path, const std::vector<std::pair<std::string, Generator*>>& generators = {}) {
    io::CheckpointTargets<T> t = checkpoint_targets();
    t.generators = generators;
    restored(io::load_checkpoint<T>(path, t));
  }

 private:
  void check_batch(const TD3Batch<T>& b) const {
    constexpr const char* call = "TD3::update()";
    FEC_CHECK(b.obs.defined() && b.action.defined() && b.reward.defined() && b.next_obs.defined() &&
                  b.terminated.defined(),
              ValueError, call, ": every batch field (obs, action, reward, next_obs, terminated) must be defined");
    FEC_CHECK(b.obs.dim() >= 2 && b.action.dim() == 2, ShapeError, call,
              ": expected obs [N, ...] and action [N, A], got obs ", to_string(b.obs.shape()), " and action ",
              to_string(b.action.shape()));
    const index_t n = b.obs.size(0);
    FEC_CHECK(options_.action_bounds.empty() || static_cast<index_t>(options_.action_bounds.size()) == b.action.size(1),
              ShapeError, call, ": ", options_.action_bounds.size(), " action_bounds for actions of ", b.action.size(1),
              " dimensions");
    FEC_CHECK(b.action.size(0) == n && b.next_obs.shape() == b.obs.shape(), ShapeError, call,
              ": obs ", to_string(b.obs.shape()), ", action ", to_string(b.action.shape()), " and next_obs ",
              to_string(b.next_obs.shape()), " disagree");
    FEC_CHECK(b.reward.shape() == Shape({n, 1}) && b.terminated.shape() == Shape({n, 1}), ShapeError, call,
              ": expected reward and terminated of shape [", n, ", 1], got ", to_string(b.reward.shape()), " and ",
              to_string(b.terminated.shape()));
    for (index_t i = 0; i < n; ++i) {
      FEC_CHECK(std::isfinite(b.reward[i]), ValueError, call, ": reward ", i, " is ", b.reward[i]);
      FEC_CHECK(b.terminated[i] == T(0) || b.terminated[i] == T(1), ValueError, call, ": terminated ", i,
                " must be 0 or 1, got ", b.terminated[i]);
    }
  }
  void check_q(const Var<T>& q, const TD3Batch<T>& b, const char* which) const {
    FEC_CHECK(q.shape() == b.reward.shape(), ShapeError, "TD3::update(): ", which, " returned Q of shape ",
              to_string(q.shape()), ", expected [", b.reward.size(0), ", 1]");
  }

  Options options_;
  Actor actor_;
  Critic critic1_, critic2_;
  Actor actor_target_;
  Critic critic1_target_, critic2_target_;
  std::unique_ptr<optim::Optimizer<T>> actor_opt_, critic_opt_;
  std::int64_t step_ = 0;
  std::int64_t skipped_ = 0;

  // The first parameter of `m` whose gradient holds a NaN or an infinity, as "label 'name'".
  template <class M>
  static std::string non_finite_grad(const M& m, const char* label) {
    const auto named = nn::named_parameters<T>(m);
    std::vector<Var<T>> params;
    for (const auto& np : named) params.push_back(np.second);
    const index_t i = optim::first_non_finite_grad(params);
    return i < 0 ? std::string() : std::string(label) + " '" + named[static_cast<std::size_t>(i)].first + "'";
  }

  // After a backward: "" when the loss and the gradients are finite (clipping them when
  // grad_clip_norm > 0, whose norm check is then the gradient check), else what is not.
  template <class... M>
  std::string non_finite(double loss, const char* net, optim::Optimizer<T>& opt, double& grad_norm,
                         std::pair<M*, const char*>... modules) const {
    if (!std::isfinite(loss)) return std::string("the ") + net + " loss is " + std::to_string(loss);
    if (options_.grad_clip_norm > 0) {
      try {
        grad_norm = optim::clip_grad_norm_(opt.parameters(), options_.grad_clip_norm, 2.0, true);
        return {};
      } catch (const ValueError&) {
        // the gradients are unchanged: find the parameter below
      }
    }
    std::string which;
    ((which = which.empty() ? non_finite_grad(*modules.first, modules.second) : which), ...);
    return which.empty() ? std::string() : "the gradient of " + which + " is not finite";
  }

  void refuse(const std::string& what, std::int64_t update, TD3Stats& stats) {
    FEC_CHECK(options_.skip_non_finite, ValueError, "TD3::update(): update ", update, ": ", what,
              " (set skip_non_finite to skip such updates)");
    ++skipped_;
    stats.skipped = true;
  }
};

}  // namespace fec::rl

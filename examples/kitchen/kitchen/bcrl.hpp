// kitchen/bcrl.hpp: one kitchen task with a frozen BC policy inside, as the BC+RL loop's
// policy::ResidualTask (fec/policy/residual_trainer.hpp).
//
// reset(seed) starts an episode from the task's seeded initial state and reads the future from
// the FutureProvider given for the condition: by default, for GTFuture, the expert's
// demonstration from the same seed (the oracle future of the paper's GTFuture); GenFuture and
// WrongFuture need a provider (a generated clip, another task's demonstration), so that BC+RL
// can be fine-tuned under each of the four conditions; every reset() and step() ends with one BC forward on the
// new observation (BCController::decide), whose features, g and action are observation().
// step() reports success, timeout and a broken (invalid) step for rl::fec_reward.
#pragma once

#include <array>
#include <functional>
#include <span>

#include "fec/policy/residual_trainer.hpp"
#include "kitchen/bc.hpp"

namespace fec::kitchen {

/// The future an episode from `seed` reads (KitchenObserver::begin): a demonstration or a
/// future_episode() of a generated clip.
using FutureProvider = std::function<Episode(std::uint64_t seed)>;

template <class Policy>
class ResidualKitchenTask {
 public:
  ResidualKitchenTask(Policy& policy, TaskId task, index_t task_id,
                      conditioning::FutureCondition condition = conditioning::FutureCondition::gt_future,
                      const BCEvalOptions& opt = {}, FutureProvider future = {})
      : task_(task),
        condition_(condition),
        opt_(opt),
        future_(std::move(future)),
        env_({.task = std::string(task_name(task)), .max_steps = opt.max_steps, .render = true, .width = opt.record.width,
              .height = opt.record.height}),
        controller_(policy, task_id) {
    using conditioning::FutureCondition;
    FEC_CHECK(future_ || condition == FutureCondition::gt_future || condition == FutureCondition::no_future, ValueError,
              "ResidualKitchenTask(): ", conditioning::to_string(condition),
              " needs a FutureProvider (the generated clip or the other task's demonstration of each seed)");
  }

  void reset(std::uint64_t seed) {
    const Episode* source = nullptr;
    if (condition_ != conditioning::FutureCondition::no_future) {
      demo_ = future_ ? future_(seed) : record_episode(task_, seed, opt_.record);
      source = &demo_;
    }
    controller_.begin(env_.reset(seed), condition_, source, opt_.transform);
    controller_.decide(0);
    done_ = false;
  }

  policy::ResidualObservation<float> observation() const {
    const BCDecision& d = controller_.last_decision();
    return {std::span<const float>(d.features.data(), static_cast<std::size_t>(d.features.numel())),
            d.g.defined() ? std::span<const float>(d.g.data(), static_cast<std::size_t>(d.g.numel()))
                          : std::span<const float>(),
            std::span<const float>(d.action.data(), static_cast<std::size_t>(d.action.numel()))};
  }

  rl::FecRewardEvents step(std::span<const float> action) {
    FEC_CHECK(action.size() == kActionDim, ShapeError, "ResidualKitchenTask::step(): expected ", kActionDim,
              " action values, got ", action.size());
    std::array<double, kActionDim> a;
    for (std::size_t i = 0; i < a.size(); ++i) a[i] = action[i];
    const auto& r = env_.step(a);
    done_ = r.done();
    const rl::FecRewardEvents events{.success = r.success, .timeout = r.timeout, .broken = r.invalid};
    controller_.observe(r.observation);
    controller_.decide(env_.steps());
    return events;
  }

  bool done() const { return done_; }
  const KitchenEnv& env() const { return env_; }

 private:
  TaskId task_;
  conditioning::FutureCondition condition_;
  BCEvalOptions opt_;
  FutureProvider future_;
  KitchenEnv env_;
  BCController<Policy> controller_;
  Episode demo_;
  bool done_ = true;
};

static_assert(policy::ResidualTask<ResidualKitchenTask<KitchenBCPolicy>, float>);

}  // namespace fec::kitchen

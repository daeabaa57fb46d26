// fec/optim/lr_scheduler.hpp: learning-rate schedules driving an optimizer's group lrs, in
// the manner of torch.optim.lr_scheduler: constructing a scheduler records each group's
// current lr as its base lr and sets the lr for step 0; each step(opt) — one call per
// epoch or per optimizer step, after opt.step() — advances t by one and sets lr(t).
//
// Every schedule here is a closed form of (base_lr, t), per group:
//   StepLR:          lr = base * gamma^floor(t / step_size)
//   LambdaLR:        lr = base * fn(t)
//   WarmupCosineLR:  lr = base * t / W                                      t < W
//                    lr = min_lr + (base - min_lr) * (1 + cos(pi (t - W) / (T - W))) / 2
//                                                                           W <= t < T
//                    lr = min_lr                                            t >= T
//                    (W = warmup_steps, T = total_steps). With W = 0 it is torch's
//                    CosineAnnealingLR(T_max = T, eta_min = min_lr) up to T; with
//                    min_lr = 0 it is transformers' get_cosine_schedule_with_warmup.
// StepLR agrees with torch's recursive StepLR and CosineAnnealingLR with its recursive
// form to rounding. Being closed forms, they overwrite any lr set by hand at the next
// step, and a restored scheduler (last_step, base lrs) needs nothing else to resume.
//
// The scheduler does not keep the optimizer: step(opt) takes it each time (it must have
// as many groups as at construction).
#pragma once

#include <cmath>
#include <functional>
#include <numbers>
#include <string>
#include <utility>
#include <vector>

#include "fec/optim/optimizer.hpp"

namespace fec::optim {

class LrScheduler {
 public:
  virtual ~LrScheduler() = default;

  /// The schedule: the lr of a group with base lr `base_lr` at step t >= 0.
  virtual double lr_at(double base_lr, index_t t) const = 0;
  virtual const char* name() const = 0;

  /// Advances one step and sets every group's lr of `opt`.
  template <std::floating_point T>
  void step(Optimizer<T>& opt) {
    apply(opt, t_ + 1);
  }

  /// Steps taken since construction (torch's last_epoch).
  index_t last_step() const { return t_; }
  const std::vector<double>& base_lrs() const { return base_lrs_; }
  /// The lrs of step last_step(), per group, as computed (the optimizer holds them at its
  /// precision T).
  std::vector<double> last_lr() const {
    std::vector<double> out;
    for (double b : base_lrs_) out.push_back(lr_at(b, t_));
    return out;
  }

  /// "last_step" and "base_lr.<g>", 0-dim tensors. The base lrs came from the optimizer,
  /// so they are exact in T.
  template <std::floating_point T>
  OptimizerState<T> state_dict() const {
    OptimizerState<T> out;
    out.emplace("last_step", Tensor<T>::scalar(static_cast<T>(t_)));
    for (std::size_t g = 0; g < base_lrs_.size(); ++g)
      out.emplace("base_lr." + std::to_string(g), Tensor<T>::scalar(static_cast<T>(base_lrs_[g])));
    return out;
  }
  /// Restores last_step and the base lrs (as many groups as now); the optimizer's lrs are
  /// the optimizer state's business. Problems are listed in one ValueError; nothing changes.
  template <std::floating_point T>
  void load_state_dict(const OptimizerState<T>& dict) {
    std::string problems;
    std::vector<double> base(base_lrs_.size());
    auto it = dict.find("last_step");
    if (it == dict.end())
      problems += "\n  last_step: missing";
    else if (!detail::holds_count(it->second))
      problems += "\n  last_step: expected one non-negative integer";
    for (std::size_t g = 0; g < base.size(); ++g) {
      const std::string key = "base_lr." + std::to_string(g);
      auto b = dict.find(key);
      if (b == dict.end()) {
        problems += "\n  " + key + ": missing";
      } else if (b->second.numel() != 1 || !(std::isfinite(b->second.data()[0]) && b->second.data()[0] >= 0)) {
        problems += "\n  " + key + ": expected one finite value >= 0";
      } else {
        base[g] = b->second.data()[0];
      }
    }
    for (const auto& [key, value] : dict) {
      bool known = key == "last_step";
      for (std::size_t g = 0; g < base.size() && !known; ++g) known = key == "base_lr." + std::to_string(g);
      if (!known)
        problems += "\n  " + key + ": unexpected entry (the scheduler has " + std::to_string(base.size()) + " group(s))";
    }
    FEC_CHECK(problems.empty(), ValueError, name(), "::load_state_dict(): the state does not fit this scheduler:",
              problems);
    t_ = static_cast<index_t>(it->second.data()[0]);
    base_lrs_ = std::move(base);
  }

 protected:
  LrScheduler() = default;

  /// Records opt's lrs as the base lrs and sets step 0 (derived constructors call it last).
  template <std::floating_point T>
  void attach(Optimizer<T>& opt) {
    base_lrs_.clear();
    for (std::size_t g = 0; g < opt.num_groups(); ++g) base_lrs_.push_back(opt.lr(g));
    apply(opt, 0);
  }

 private:
  template <std::floating_point T>
  void apply(Optimizer<T>& opt, index_t t) {
    FEC_CHECK(opt.num_groups() == base_lrs_.size(), ValueError, name(), "::step(): the optimizer has ",
              opt.num_groups(), " group(s), the scheduler was made for ", base_lrs_.size());
    std::vector<double> lrs;
    for (std::size_t g = 0; g < base_lrs_.size(); ++g) {
      lrs.push_back(lr_at(base_lrs_[g], t));
      FEC_CHECK(std::isfinite(lrs.back()) && lrs.back() >= 0, ValueError, name(), ": the schedule gives lr ",
                lrs.back(), " at step ", t, " for group ", g, " (base lr ", base_lrs_[g], ")");
    }
    for (std::size_t g = 0; g < lrs.size(); ++g) opt.set_lr(g, lrs[g]);
    t_ = t;
  }

  std::vector<double> base_lrs_;
  index_t t_ = 0;
};

struct StepLROptions {
  index_t step_size = 1;
  double gamma = 0.1;
};

/// lr = base * gamma^floor(t / step_size) (torch.optim.lr_scheduler.StepLR).
class StepLR : public LrScheduler {
 public:
  using Options = StepLROptions;

  template <std::floating_point T>
  StepLR(Optimizer<T>& opt, const Options& options) : options_(options) {
    FEC_CHECK(options.step_size >= 1, ValueError, "StepLR: step_size must be >= 1, got ", options.step_size);
    FEC_CHECK(std::isfinite(options.gamma) && options.gamma >= 0, ValueError, "StepLR: gamma must be >= 0, got ",
              options.gamma);
    attach(opt);
  }
  double lr_at(double base_lr, index_t t) const override {
    // NOLINTNEXTLINE(bugprone-integer-division): floor(t / step_size) is the schedule (torch StepLR)
    return base_lr * std::pow(options_.gamma, static_cast<double>(t / options_.step_size));
  }
  const char* name() const override { return "StepLR"; }
  const Options& options() const { return options_; }

 private:
  Options options_;
};

/// lr = base * fn(t) (torch.optim.lr_scheduler.LambdaLR). fn must give a finite value
/// >= 0; step() throws otherwise (and leaves the lrs as they were).
class LambdaLR : public LrScheduler {
 public:
  using Function = std::function<double(index_t)>;

  template <std::floating_point T>
  LambdaLR(Optimizer<T>& opt, Function fn) : fn_(std::move(fn)) {
    FEC_CHECK(static_cast<bool>(fn_), ValueError, "LambdaLR: the function is empty");
    attach(opt);
  }
  double lr_at(double base_lr, index_t t) const override { return base_lr * fn_(t); }
  const char* name() const override { return "LambdaLR"; }

 private:
  Function fn_;
};

struct WarmupCosineLROptions {
  index_t warmup_steps = 0;
  index_t total_steps = 0;
  double min_lr = 0;
};

/// Linear warm-up from 0 over warmup_steps, then cosine annealing to min_lr at total_steps
/// (the formula at the top of this file).
class WarmupCosineLR : public LrScheduler {
 public:
  using Options = WarmupCosineLROptions;

  template <std::floating_point T>
  WarmupCosineLR(Optimizer<T>& opt, const Options& options) : options_(options) {
    FEC_CHECK(options.total_steps >= 1, ValueError, "WarmupCosineLR: total_steps must be >= 1, got ",
              options.total_steps);
    FEC_CHECK(options.warmup_steps >= 0 && options.warmup_steps <= options.total_steps, ValueError,
              "WarmupCosineLR: warmup_steps must be in [0, total_steps = ", options.total_steps, "], got ",
              options.warmup_steps);
    FEC_CHECK(std::isfinite(options.min_lr) && options.min_lr >= 0, ValueError,
              "WarmupCosineLR: min_lr must be >= 0, got ", options.min_lr);
    attach(opt);
  }
  double lr_at(double base_lr, index_t t) const override {
    const index_t w = options_.warmup_steps, total = options_.total_steps;
    if (t < w) return base_lr * static_cast<double>(t) / static_cast<double>(w);
    if (t >= total) return options_.min_lr;
    const double progress = static_cast<double>(t - w) / static_cast<double>(total - w);
    return options_.min_lr + (base_lr - options_.min_lr) * (1 + std::cos(std::numbers::pi * progress)) / 2;
  }
  const char* name() const override { return "WarmupCosineLR"; }
  const Options& options() const { return options_; }

 private:
  Options options_;
};

}  // namespace fec::optim

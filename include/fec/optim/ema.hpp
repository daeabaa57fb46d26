// fec/optim/ema.hpp: averages of parameters: polyak_update(), the soft update of target
// networks, and ExponentialMovingAverage, a shadow copy of parameters for evaluation.
//
// Both use one rule, written once (detail::lerp_into), in T:
//   target = target * (1 - w) + w * source
// polyak_update: w = tau, target network theta' <- tau theta + (1 - tau) theta' (TD3,
// Fujimoto et al. 2018; tau = 0.005 in the paper's TD3 fine-tuning; the operation order is
// Stable-Baselines3's polyak_update). The module overload averages parameters and copies
// buffers (running statistics), as Stable-Baselines3 does for batch-norm statistics.
//
// ExponentialMovingAverage: w = 1 - decay_n at the n-th update (n = 1, 2, ...), with
//   decay_n = decay                                  (warmup = false)
//   decay_n = min(decay, (1 + n) / (10 + n))         (warmup = true; the rule of the
//                                                     pytorch_ema / TensorFlow
//                                                     ExponentialMovingAverage num_updates)
// The shadow starts as a copy of the parameters. apply_to() puts the shadow into the
// parameters (keeping their values), restore() puts them back: evaluate in between.
#pragma once

#include <cmath>
#include <string>
#include <utility>
#include <vector>

#include "fec/nn/module.hpp"
#include "fec/optim/optimizer.hpp"

namespace fec::optim {

namespace detail {

/// target = target * (1 - w) + w * source, element-wise.
template <std::floating_point T>
void lerp_into(Tensor<T>& target, const Tensor<T>& source, double w) {
  const T keep = static_cast<T>(1 - w), take = static_cast<T>(w);
  T* t = target.data();
  const T* s = source.data();
  for_each_chunk(target.numel(), [=](index_t lo, index_t hi) {
    for (index_t i = lo; i < hi; ++i) t[i] = t[i] * keep + take * s[i];
  });
}

inline void check_tau(double tau, const char* call) {
  FEC_CHECK(tau >= 0 && tau <= 1, ValueError, call, ": tau must be in [0, 1], got ", tau);
}

}  // namespace detail

/// Soft update target[i] <- tau * source[i] + (1 - tau) * target[i] for every pair.
/// Lists must have equal lengths and shapes (checked before anything changes).
template <std::floating_point T>
void polyak_update(const std::vector<Var<T>>& target, const std::vector<Var<T>>& source, double tau) {
  detail::check_tau(tau, "polyak_update()");
  FEC_CHECK(target.size() == source.size(), ValueError, "polyak_update(): ", target.size(), " target and ",
            source.size(), " source parameters");
  for (std::size_t i = 0; i < target.size(); ++i) {
    FEC_CHECK(target[i].defined() && source[i].defined(), ValueError, "polyak_update(): parameter ", i,
              " is an undefined Var");
    FEC_CHECK(target[i].shape() == source[i].shape(), ShapeError, "polyak_update(): parameter ", i, " has shape ",
              to_string(target[i].shape()), " in the target and ", to_string(source[i].shape()), " in the source");
  }
  for (std::size_t i = 0; i < target.size(); ++i) {
    Var<T> t = target[i];  // a handle to the same leaf
    detail::lerp_into(t.mutable_value(), source[i].value(), tau);
  }
}

/// Soft update of a target module from a source module of the same structure: parameters
/// averaged with tau, buffers copied. Names and shapes must match (checked first).
template <std::floating_point T, class M>
  requires nn::ModuleOf<M, T>
void polyak_update(M& target, const M& source, double tau) {
  detail::check_tau(tau, "polyak_update()");
  const auto tp = nn::named_parameters<T>(target), sp = nn::named_parameters<T>(source);
  const auto tb = nn::named_buffers<T>(target), sb = nn::named_buffers<T>(source);
  auto same = [](const auto& a, const auto& b, const char* what) {
    FEC_CHECK(a.size() == b.size(), ValueError, "polyak_update(): the target has ", a.size(), " ", what,
              ", the source ", b.size());
    for (std::size_t i = 0; i < a.size(); ++i) {
      FEC_CHECK(a[i].first == b[i].first, ValueError, "polyak_update(): ", what, " ", i, " is '", a[i].first,
                "' in the target and '", b[i].first, "' in the source");
      FEC_CHECK(a[i].second.shape() == b[i].second.shape(), ShapeError, "polyak_update(): '", a[i].first,
                "' has shape ", to_string(a[i].second.shape()), " in the target and ",
                to_string(b[i].second.shape()), " in the source");
    }
  };
  same(tp, sp, "parameters");
  same(tb, sb, "buffers");
  for (std::size_t i = 0; i < tp.size(); ++i) {
    Var<T> t = tp[i].second;
    detail::lerp_into(t.mutable_value(), sp[i].second.value(), tau);
  }
  for (std::size_t i = 0; i < tb.size(); ++i) {
    Tensor<T> t = tb[i].second;  // shares the buffer's storage
    t.copy_(sb[i].second);
  }
}

struct EmaOptions {
  double decay = 0.999;
  bool warmup = false;  // decay_n = min(decay, (1 + n) / (10 + n))
};

template <std::floating_point T = float>
class ExponentialMovingAverage {
 public:
  using Options = EmaOptions;

  /// Tracks `params` (Var handles sharing the module's leaves); the shadow starts as a copy.
  explicit ExponentialMovingAverage(std::vector<Var<T>> params, const Options& options = {})
      : options_(options), params_(std::move(params)) {
    FEC_CHECK(options.decay >= 0 && options.decay <= 1, ValueError,
              "ExponentialMovingAverage: decay must be in [0, 1], got ", options.decay);
    FEC_CHECK(!params_.empty(), ValueError, "ExponentialMovingAverage: got an empty parameter list");
    for (std::size_t i = 0; i < params_.size(); ++i) {
      FEC_CHECK(params_[i].defined(), ValueError, "ExponentialMovingAverage: parameter ", i, " is an undefined Var");
      shadow_.push_back(params_[i].value().clone());
    }
  }

  ExponentialMovingAverage(const ExponentialMovingAverage&) = delete;  // the shadow would be shared
  ExponentialMovingAverage& operator=(const ExponentialMovingAverage&) = delete;
  ExponentialMovingAverage(ExponentialMovingAverage&&) noexcept = default;
  ExponentialMovingAverage& operator=(ExponentialMovingAverage&&) noexcept = default;

  /// The decay the next update() uses.
  double next_decay() const {
    const double n = static_cast<double>(num_updates_ + 1);
    return options_.warmup ? std::min(options_.decay, (1 + n) / (10 + n)) : options_.decay;
  }

  /// shadow <- decay_n * shadow + (1 - decay_n) * param.
  void update() {
    FEC_CHECK(!applied(), ValueError,
              "ExponentialMovingAverage::update(): the shadow is applied to the parameters; call restore() first");
    check_shapes("update");
    const double w = 1 - next_decay();
    for (std::size_t i = 0; i < params_.size(); ++i) detail::lerp_into(shadow_[i], params_[i].value(), w);
    ++num_updates_;
  }

  /// Copies the shadow into the parameters, keeping their current values for restore().
  void apply_to() {
    FEC_CHECK(!applied(), ValueError, "ExponentialMovingAverage::apply_to(): already applied; call restore() first");
    check_shapes("apply_to");
    for (std::size_t i = 0; i < params_.size(); ++i) {
      backup_.push_back(params_[i].value().clone());
      params_[i].mutable_value().copy_(shadow_[i]);
    }
  }
  /// Puts back the values apply_to() replaced.
  void restore() {
    FEC_CHECK(applied(), ValueError, "ExponentialMovingAverage::restore(): apply_to() was not called");
    for (std::size_t i = 0; i < params_.size(); ++i) params_[i].mutable_value().copy_(backup_[i]);
    backup_.clear();
  }
  bool applied() const { return !backup_.empty(); }

  const std::vector<Tensor<T>>& shadow() const { return shadow_; }
  index_t num_updates() const { return num_updates_; }
  const Options& options() const { return options_; }

  /// "shadow.<i>" for each parameter and "num_updates" (a 0-dim tensor), copied.
  OptimizerState<T> state_dict() const {
    OptimizerState<T> out;
    for (std::size_t i = 0; i < shadow_.size(); ++i) out.emplace("shadow." + std::to_string(i), shadow_[i].clone());
    out.emplace("num_updates", Tensor<T>::scalar(static_cast<T>(num_updates_)));
    return out;
  }
  /// Replaces shadow and counter; any missing, unexpected or mis-shaped entry throws a
  /// ValueError listing all of them, and nothing changes.
  void load_state_dict(const OptimizerState<T>& dict) {
    std::string problems;
    std::size_t known = 0;
    for (std::size_t i = 0; i < shadow_.size(); ++i) {
      const std::string key = "shadow." + std::to_string(i);
      auto it = dict.find(key);
      if (it == dict.end()) {
        problems += "\n  " + key + ": missing";
        continue;
      }
      ++known;
      if (it->second.shape() != shadow_[i].shape())
        problems += "\n  " + key + ": shape " + to_string(it->second.shape()) + ", the parameter has shape " +
                    to_string(shadow_[i].shape());
    }
    auto n = dict.find("num_updates");
    if (n == dict.end()) {
      problems += "\n  num_updates: missing";
    } else {
      ++known;
      if (!detail::holds_count(n->second)) problems += "\n  num_updates: expected one non-negative integer";
    }
    if (known != dict.size())
      for (const auto& [key, value] : dict)
        if (key != "num_updates" && !is_shadow_key(key)) problems += "\n  " + key + ": unexpected entry";
    FEC_CHECK(problems.empty(), ValueError,
              "ExponentialMovingAverage::load_state_dict(): the state does not fit these parameters:", problems);
    for (std::size_t i = 0; i < shadow_.size(); ++i) shadow_[i].copy_(dict.at("shadow." + std::to_string(i)));
    num_updates_ = static_cast<index_t>(n->second.data()[0]);
  }

 private:
  bool is_shadow_key(const std::string& key) const {
    for (std::size_t i = 0; i < shadow_.size(); ++i)
      if (key == "shadow." + std::to_string(i)) return true;
    return false;
  }
  void check_shapes(const char* call) const {
    for (std::size_t i = 0; i < params_.size(); ++i)
      FEC_CHECK(params_[i].shape() == shadow_[i].shape(), ShapeError, "ExponentialMovingAverage::", call,
                "(): parameter ", i, " now has shape ", to_string(params_[i].shape()), ", the shadow ",
                to_string(shadow_[i].shape()));
  }

  Options options_;
  std::vector<Var<T>> params_;
  std::vector<Tensor<T>> shadow_;
  std::vector<Tensor<T>> backup_;
  index_t num_updates_ = 0;
};

}  // namespace fec::optim

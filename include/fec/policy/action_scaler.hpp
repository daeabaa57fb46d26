// fec/policy/action_scaler.hpp: the z-scoring of a controller's arm actions and the reading of
// its gripper, written once for BC (policy/bc.hpp) and the streaming flow policy (policy/sfp.hpp).
//
// An action is arm_dim arm values then one gripper command (>= 0: open, as the kitchen's and
// CALVIN's +1). The arm's statistics are buffers of the owning model ("action_mean",
// "action_std"), so they travel with its state dict; the gripper is a logit, read as +1 (open)
// where it is >= 0, else -1.
#pragma once

#include <algorithm>
#include <cmath>
#include <span>
#include <string>
#include <utility>

#include "fec/nn/module.hpp"

namespace fec::policy {

template <std::floating_point T = float>
class ActionScaler {
 public:
  ActionScaler() = default;
  /// Identity statistics (mean 0, std 1) for `arm_dim` values; `owner` names the policy in messages.
  ActionScaler(index_t arm_dim, const char* owner)
      : arm_dim_(arm_dim),
        owner_(owner),
        mean_(Tensor<T>::zeros({arm_dim})),
        std_(Tensor<T>::ones({arm_dim})) {}

  index_t arm_dim() const { return arm_dim_; }
  const Tensor<T>& mean() const { return mean_.value(); }
  const Tensor<T>& std() const { return std_.value(); }

  /// Sets the statistics (std values below 1e-6 become 1e-6).
  void set(std::span<const T> mean, std::span<const T> std) {
    FEC_CHECK(static_cast<index_t>(mean.size()) == arm_dim_ && static_cast<index_t>(std.size()) == arm_dim_, ShapeError,
              owner_, "::set_action_statistics(): expected ", arm_dim_, " means and stds, got ", mean.size(), " and ",
              std.size());
    for (std::size_t i = 0; i < mean.size(); ++i)
      FEC_CHECK(std::isfinite(mean[i]) && std::isfinite(std[i]) && std[i] >= 0, ValueError, owner_,
                "::set_action_statistics(): value ", i, " has mean ", mean[i], " and std ", std[i]);
    T* m = mean_.mutable_value().data();
    T* s = std_.mutable_value().data();
    for (std::size_t i = 0; i < mean.size(); ++i) {
      m[i] = mean[i];
      s[i] = std::max(std[i], T(1e-6));
    }
  }

  /// `rows` raw actions [rows, arm_dim + 1] -> z-scored arm values [rows, arm_dim] and, when
  /// `grip` is given, gripper targets [rows] in {0, 1} (1: open).
  void normalize_into(const T* actions, index_t rows, T* arm, T* grip) const {
    const index_t a = arm_dim_;
    const T* m = mean_.value().data();
    const T* s = std_.value().data();
    for (index_t r = 0; r < rows; ++r) {
      for (index_t j = 0; j < a; ++j) arm[r * a + j] = (actions[r * (a + 1) + j] - m[j]) / s[j];
      if (grip != nullptr) grip[r] = actions[r * (a + 1) + a] >= 0 ? T(1) : T(0);
    }
  }

  /// `rows` of (z-scored arm [arm_dim], gripper logit) -> raw actions [rows, arm_dim + 1].
  void raw_into(const T* arm, const T* grip_logits, index_t rows, T* out) const {
    const index_t a = arm_dim_;
    const T* m = mean_.value().data();
    const T* s = std_.value().data();
    for (index_t r = 0; r < rows; ++r) {
      for (index_t j = 0; j < a; ++j) out[r * (a + 1) + j] = arm[r * a + j] * s[j] + m[j];
      out[r * (a + 1) + a] = grip_logits[r] >= 0 ? T(1) : T(-1);
    }
  }

  void visit(nn::Visitor<T>& v) {
    v.buffer("action_mean", mean_);
    v.buffer("action_std", std_);
  }

 private:
  index_t arm_dim_ = 0;
  const char* owner_ = "policy";
  nn::Buffer<T> mean_, std_;
};

}  // namespace fec::policy

// fec/optim/optimizer.hpp: the base every optimizer derives from (torch.optim.Optimizer):
// parameter groups, per-parameter state, zero_grad(), step(), and the state dict that
// checkpoints save so that resumed training is bitwise identical.
//
// Parameter groups. An optimizer takes one list of parameters or several groups, each
// with its own learning rate and weight decay; a group that leaves one unset takes the
// optimizer's option (as torch fills a param_group dict from the defaults):
//
//   optim::AdamW<float> opt({{.params = encoder_params, .lr = 2e-5},
//                            {.params = head_params}},
//                           {.lr = 1e-4, .weight_decay = 1e-4});
//
// The other hyperparameters (momentum, betas, eps, ...) are the optimizer's, shared by
// all groups. Parameters are Var handles sharing the module's leaves; a parameter whose
// gradient is undefined is skipped by step() (torch skips grad None), and its state —
// including Adam's step count, kept per parameter — does not advance.
//
// Precision. Group hyperparameters (lr, weight decay) are held at the optimizer's
// precision T: set_lr(5e-5) on a float optimizer stores float(5e-5). That makes a
// state_dict() round trip exact, so a resumed run repeats the uninterrupted one bit for
// bit. Scalars derived per step (bias corrections, step sizes) are computed in double and
// rounded to T where they meet the tensors, as torch does with Python floats.
//
// State dict naming (a flat map of tensors; every scalar is a 0-dim tensor):
//   group.<g>.lr, group.<g>.weight_decay   the group's hyperparameters
//   group.<g>.num_params                   how many parameters group g holds
//   state.<i>.step                         steps taken by parameter i (optimizers that count)
//   state.<i>.<slot>                       per-parameter buffers, e.g. state.3.exp_avg
// Parameters are numbered 0, 1, ... through the groups in order (torch's numbering).
// Only parameters that have state (stepped at least once) appear under state.<i>.
// Counters are stored in T, exact up to 2^24 for float (torch stores step in float32).
#pragma once

#include <charconv>
#include <cmath>
#include <concepts>
#include <map>
#include <optional>
#include <set>
#include <string>
#include <string_view>
#include <unordered_set>
#include <utility>
#include <vector>

#include "fec/autograd/var.hpp"
#include "fec/core/error.hpp"
#include "fec/core/parallel.hpp"
#include "fec/core/tensor.hpp"

namespace fec::optim {

/// Parameters with optional per-group hyperparameters (unset: the optimizer's option).
template <std::floating_point T>
struct ParamGroup {
  std::vector<Var<T>> params = {};
  std::optional<double> lr = std::nullopt;
  std::optional<double> weight_decay = std::nullopt;
};

/// What state_dict() returns and load_state_dict() takes (see the naming above).
template <std::floating_point T>
using OptimizerState = std::map<std::string, Tensor<T>>;

namespace detail {

/// Calls body(lo, hi) over [0, n) in parallel chunks; for element-wise updates, whose
/// results do not depend on how the range is split.
template <class Body>
void for_each_chunk(index_t n, Body&& body) {
  parallel_for(0, n, index_t{1} << 14, std::forward<Body>(body));
}

/// Parses "<index>.<rest>" (the part after "state." or "group."); false when malformed.
inline bool split_index(std::string_view s, std::size_t& index, std::string_view& rest) {
  const auto dot = s.find('.');
  if (dot == std::string_view::npos || dot == 0) return false;
  const auto [ptr, ec] = std::from_chars(s.data(), s.data() + dot, index);
  if (ec != std::errc() || ptr != s.data() + dot) return false;
  rest = s.substr(dot + 1);
  return !rest.empty();
}

/// Whether a one-element tensor holds a non-negative integer (step counts, sizes).
template <std::floating_point T>
bool holds_count(const Tensor<T>& t) {
  if (t.numel() != 1) return false;
  const T v = t.data()[0];
  return std::isfinite(v) && v >= 0 && v == std::floor(v);
}

}  // namespace detail

template <std::floating_point T>
class Optimizer {
 public:
  using value_type = T;

  virtual ~Optimizer() = default;
  Optimizer(const Optimizer&) = delete;  // the state would be shared; build a new one and load_state_dict()
  Optimizer& operator=(const Optimizer&) = delete;
  Optimizer(Optimizer&&) noexcept = default;
  Optimizer& operator=(Optimizer&&) noexcept = default;

  /// "SGD", "Adam", "AdamW": the prefix of this optimizer's error messages.
  const std::string& name() const { return name_; }

  /// One update of every parameter that has a gradient. Gradients are checked first, so a
  /// bad one throws before any parameter or state changes.
  void step() {
    for (const Group& g : groups_)
      for (const Var<T>& p : g.params)
        if (p.grad().defined())
          FEC_CHECK(p.grad().shape() == p.value().shape(), ShapeError, name_, "::step(): a parameter of shape ",
                    to_string(p.value().shape()), " has a gradient of shape ", to_string(p.grad().shape()));
    std::size_t i = 0;
    for (Group& g : groups_)
      for (Var<T>& p : g.params) {
        ParamState& s = state_[i++];
        if (p.grad().defined()) update(g, p, s);
      }
  }

  /// Drops every parameter's gradient (torch's zero_grad(set_to_none=True)).
  void zero_grad() {
    for (Group& g : groups_)
      for (Var<T>& p : g.params) p.zero_grad();
  }

  std::size_t num_groups() const { return groups_.size(); }
  /// Parameters of group `group`, in order.
  const std::vector<Var<T>>& params(std::size_t group) const { return groups_.at(check_group(group, "params")).params; }
  /// Every parameter, numbered as in the state dict.
  std::vector<Var<T>> parameters() const {
    std::vector<Var<T>> out;
    for (const Group& g : groups_) out.insert(out.end(), g.params.begin(), g.params.end());
    return out;
  }
  std::size_t num_params() const { return state_.size(); }

  double lr(std::size_t group = 0) const { return groups_[check_group(group, "lr")].lr; }
  /// Sets one group's learning rate (what schedulers drive); stored at precision T.
  void set_lr(std::size_t group, double lr) {
    check_group(group, "set_lr");
    check_lr(lr, group);
    groups_[group].lr = static_cast<T>(lr);
  }
  /// Sets every group's learning rate.
  void set_lr(double lr) {
    for (std::size_t g = 0; g < groups_.size(); ++g) check_lr(lr, g);
    for (Group& g : groups_) g.lr = static_cast<T>(lr);
  }
  double weight_decay(std::size_t group = 0) const { return groups_[check_group(group, "weight_decay")].weight_decay; }
  void set_weight_decay(std::size_t group, double wd) {
    check_group(group, "set_weight_decay");
    check_weight_decay(wd, group);
    groups_[group].weight_decay = static_cast<T>(wd);
  }

  /// Steps taken by parameter i (0 before its first update, and for optimizers that do
  /// not count steps).
  double param_step(std::size_t i) const {
    FEC_CHECK(i < state_.size(), ValueError, name_, "::param_step(): parameter ", i, " of ", state_.size());
    return state_[i].step;
  }

  /// The state (hyperparameters of each group, buffers of each stepped parameter), copied.
  OptimizerState<T> state_dict() const {
    OptimizerState<T> out;
    for (std::size_t g = 0; g < groups_.size(); ++g) {
      const std::string prefix = "group." + std::to_string(g) + ".";
      out.emplace(prefix + "lr", Tensor<T>::scalar(groups_[g].lr));
      out.emplace(prefix + "weight_decay", Tensor<T>::scalar(groups_[g].weight_decay));
      out.emplace(prefix + "num_params", Tensor<T>::scalar(static_cast<T>(groups_[g].params.size())));
    }
    for (std::size_t i = 0; i < state_.size(); ++i) {
      const ParamState& s = state_[i];
      if (!s.initialized) continue;
      const std::string prefix = "state." + std::to_string(i) + ".";
      if (counts_steps_) out.emplace(prefix + "step", Tensor<T>::scalar(s.step));
      for (std::size_t k = 0; k < slot_names_.size(); ++k) out.emplace(prefix + slot_names_[k], s.slots[k].clone());
    }
    return out;
  }

  /// Replaces the state with `dict` (from state_dict() of an optimizer of the same kind and
  /// options over parameters of the same shapes). Every problem — missing or unexpected
  /// entries, a different number of groups or parameters, wrong shapes, bad values — is
  /// listed in one ValueError, and then nothing changes.
  void load_state_dict(const OptimizerState<T>& dict) {
    std::vector<std::string> problems;
    const std::vector<const Var<T>*> flat = flat_params();
    // entries[i][k]: the tensor for slot k of parameter i (k == slots: the step count)
    const std::size_t step_slot = slot_names_.size();
    std::vector<std::vector<const Tensor<T>*>> entries(flat.size());
    std::vector<std::vector<const Tensor<T>*>> group_entries(groups_.size(), std::vector<const Tensor<T>*>(3));
    static constexpr std::string_view group_fields[3] = {"lr", "weight_decay", "num_params"};

    for (const auto& [key, value] : dict) {
      std::string_view k = key, rest;
      std::size_t index = 0;
      if (k.starts_with("group.") && detail::split_index(k.substr(6), index, rest)) {
        if (index >= groups_.size()) {
          problems.push_back(key + ": the optimizer has " + std::to_string(groups_.size()) + " group(s)");
          continue;
        }
        std::size_t f = 0;
        while (f < 3 && group_fields[f] != rest) ++f;
        if (f == 3) {
          problems.push_back(key + ": unexpected entry");
          continue;
        }
        group_entries[index][f] = &value;
      } else if (k.starts_with("state.") && detail::split_index(k.substr(6), index, rest)) {
        if (index >= flat.size()) {
          problems.push_back(key + ": the optimizer has " + std::to_string(flat.size()) + " parameter(s)");
          continue;
        }
        if (entries[index].empty()) entries[index].resize(step_slot + 1, nullptr);  // parameter i has state
        std::size_t slot = 0;
        while (slot < slot_names_.size() && slot_names_[slot] != rest) ++slot;
        if (slot == step_slot && !(counts_steps_ && rest == "step")) {
          problems.push_back(key + ": unexpected entry (" + name_ + " keeps " + describe_slots() + ")");
          continue;
        }
        entries[index][slot] = &value;
        const Shape& want = flat[index]->value().shape();
        if (slot == step_slot) {
          if (!detail::holds_count(value)) problems.push_back(key + ": expected one non-negative integer");
        } else if (value.shape() != want) {
          problems.push_back(key + ": shape " + to_string(value.shape()) + ", the parameter has shape " +
                             to_string(want));
        }
      } else {
        problems.push_back(key + ": unexpected entry");
      }
    }
    for (std::size_t g = 0; g < groups_.size(); ++g) {
      const std::string prefix = "group." + std::to_string(g) + ".";
      for (std::size_t f = 0; f < 3; ++f) {
        const Tensor<T>* t = group_entries[g][f];
        const std::string key = prefix + std::string(group_fields[f]);
        if (!t) {
          problems.push_back(key + ": missing");
        } else if (t->numel() != 1) {
          problems.push_back(key + ": expected one value, got shape " + to_string(t->shape()));
        } else if (f == 2 && t->data()[0] != static_cast<T>(groups_[g].params.size())) {
          problems.push_back(fec::detail::concat_message(key, ": the state's group has ", t->data()[0],
                                                         " parameter(s), this optimizer's has ", groups_[g].params.size()));
        } else if (f < 2 && !(std::isfinite(t->data()[0]) && t->data()[0] >= 0)) {
          problems.push_back(key + ": expected a finite value >= 0");
        }
      }
    }
    for (std::size_t i = 0; i < entries.size(); ++i) {
      if (entries[i].empty()) continue;
      for (std::size_t slot = 0; slot <= step_slot; ++slot)
        if (!entries[i][slot] && (slot < step_slot || counts_steps_))
          problems.push_back("state." + std::to_string(i) + "." +
                             (slot < step_slot ? slot_names_[slot] : std::string("step")) + ": missing");
    }
    if (!problems.empty()) {
      std::string msg;
      for (const auto& p : problems) msg += "\n  " + p;
      fail<ValueError>(name_, "::load_state_dict(): the state does not fit this optimizer:", msg);
    }

    for (std::size_t g = 0; g < groups_.size(); ++g) {
      groups_[g].lr = group_entries[g][0]->data()[0];
      groups_[g].weight_decay = group_entries[g][1]->data()[0];
    }
    for (std::size_t i = 0; i < state_.size(); ++i) {
      ParamState& s = state_[i];
      s = ParamState{};
      if (entries[i].empty()) continue;
      s.initialized = true;
      if (counts_steps_) s.step = entries[i][step_slot]->data()[0];
      for (std::size_t k = 0; k < step_slot; ++k) s.slots.push_back(entries[i][k]->clone());
    }
  }

 protected:
  struct Group {
    std::vector<Var<T>> params;
    T lr;
    T weight_decay;
  };
  /// Per-parameter state: whether it exists yet, the step count, and one buffer per slot name.
  struct ParamState {
    bool initialized = false;
    T step = 0;
    std::vector<Tensor<T>> slots;
  };

  /// `slot_names`: the per-parameter buffers the optimizer keeps (state.<i>.<slot>);
  /// `counts_steps`: whether it keeps state.<i>.step.
  Optimizer(std::string name, std::vector<ParamGroup<T>> groups, double default_lr, double default_weight_decay,
            std::vector<std::string> slot_names, bool counts_steps)
      : name_(std::move(name)), slot_names_(std::move(slot_names)), counts_steps_(counts_steps) {
    FEC_CHECK(!groups.empty(), ValueError, name_, ": got an empty parameter list");
    std::unordered_set<const void*> seen;
    for (std::size_t g = 0; g < groups.size(); ++g) {
      ParamGroup<T>& pg = groups[g];
      const double lr = pg.lr.value_or(default_lr);
      const double wd = pg.weight_decay.value_or(default_weight_decay);
      check_lr(lr, g);
      check_weight_decay(wd, g);
      for (std::size_t j = 0; j < pg.params.size(); ++j) {
        const Var<T>& p = pg.params[j];
        FEC_CHECK(p.defined(), ValueError, name_, ": parameter ", j, " of group ", g, " is an undefined Var");
        FEC_CHECK(p.is_leaf(), ValueError, name_, ": parameter ", j, " of group ", g, " is the result of ",
                  p.op_name(), "; an optimizer updates leaves (parameters) only");
        FEC_CHECK(seen.insert(p.node()).second, ValueError, name_, ": parameter ", j, " of group ", g,
                  " appears more than once in the parameter groups");
      }
      groups_.push_back(Group{std::move(pg.params), static_cast<T>(lr), static_cast<T>(wd)});
    }
    FEC_CHECK(!seen.empty(), ValueError, name_, ": got an empty parameter list");
    state_.resize(seen.size());
  }

  /// Updates parameter `p` (its gradient is defined and has p's shape) with state `s`.
  virtual void update(const Group& group, Var<T>& p, ParamState& s) = 0;

  const std::vector<std::string>& slot_names() const { return slot_names_; }

 private:
  std::size_t check_group(std::size_t group, const char* call) const {
    FEC_CHECK(group < groups_.size(), ValueError, name_, "::", call, "(): group ", group, " out of range; the optimizer has ",
              groups_.size(), " group(s)");
    return group;
  }
  void check_lr(double lr, std::size_t group) const {
    FEC_CHECK(std::isfinite(lr) && lr >= 0, ValueError, name_, ": invalid learning rate ", lr, " (group ", group,
              "); expected a finite value >= 0");
  }
  void check_weight_decay(double wd, std::size_t group) const {
    FEC_CHECK(std::isfinite(wd) && wd >= 0, ValueError, name_, ": invalid weight_decay ", wd, " (group ", group,
              "); expected a finite value >= 0");
  }
  std::vector<const Var<T>*> flat_params() const {
    std::vector<const Var<T>*> out;
    for (const Group& g : groups_)
      for (const Var<T>& p : g.params) out.push_back(&p);
    return out;
  }
  std::string describe_slots() const {
    std::string s;
    for (const auto& n : slot_names_) s += (s.empty() ? "" : ", ") + n;
    if (counts_steps_) s += (s.empty() ? "" : ", ") + std::string("step");
    return s.empty() ? std::string("no per-parameter state") : s;
  }

  std::string name_;
  std::vector<std::string> slot_names_;
  bool counts_steps_;
  std::vector<Group> groups_;
  std::vector<ParamState> state_;
};

}  // namespace fec::optim

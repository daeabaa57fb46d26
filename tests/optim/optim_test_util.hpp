// tests/optim/optim_test_util.hpp: the PyTorch-parity problem of make_fixtures.py on the C++
// side: two parameters in two groups, deterministic gradients, and the table of optimizer
// configurations (mirrors CONFIGS there), shared by sgd_test.cpp and adam_test.cpp.
#pragma once

#include <gtest/gtest.h>

#include <memory>
#include <set>
#include <string>
#include <vector>

#include "fec/optim.hpp"
#include "support/fixtures.hpp"

namespace fec::testing {

inline const std::map<std::string, Tensor<double>>& optimizer_fixture() {
  static const auto f = load_fixture<double>("optim/optimizers.safetensors");
  return f;
}

/// The problem: p0 [3, 2], p1 [4]; g = scale * (p - target) + 0.1 * p * p * p; p1 has no
/// gradient on steps 3 and 7 (1-based).
template <std::floating_point T>
struct ParityProblem {
  std::vector<Var<T>> params;
  std::vector<Tensor<T>> target, scale;

  ParityProblem() {
    const auto& f = optimizer_fixture();
    for (const char* n : {"p0", "p1"}) {
      params.push_back(param(fixture_entry(f, std::string("init.") + n).to<T>()));
      target.push_back(fixture_entry(f, std::string("target.") + n).to<T>());
      scale.push_back(fixture_entry(f, std::string("scale.") + n).to<T>());
    }
  }

  static bool p1_skipped(int step) { return step == 3 || step == 7; }

  void set_grads(int step) {
    for (std::size_t k = 0; k < params.size(); ++k) {
      Var<T>& p = params[k];
      if (k == 1 && p1_skipped(step)) {
        p.zero_grad();
        continue;
      }
      const Tensor<T>& w = p.value();
      Tensor<T> g = Tensor<T>::empty(w.shape());
      for (index_t i = 0; i < w.numel(); ++i)
        g[i] = scale[k][i] * (w[i] - target[k][i]) + T(0.1) * w[i] * w[i] * w[i];
      p.mutable_grad() = g;
    }
  }
};

/// The configurations of make_fixtures.py's CONFIGS: group 0 = {p0} with the optimizer's
/// options, group 1 = {p1} with its overrides.
template <std::floating_point T>
std::unique_ptr<optim::Optimizer<T>> make_parity_optimizer(const std::string& name, const std::vector<Var<T>>& p) {
  using namespace optim;
  auto groups = [&](double lr1, std::optional<double> wd1 = std::nullopt) {
    return std::vector<ParamGroup<T>>{{.params = {p[0]}}, {.params = {p[1]}, .lr = lr1, .weight_decay = wd1}};
  };
  if (name == "sgd_plain") return std::make_unique<SGD<T>>(groups(0.05), SGDOptions{.lr = 0.1});
  if (name == "sgd_momentum") return std::make_unique<SGD<T>>(groups(0.05), SGDOptions{.lr = 0.1, .momentum = 0.9});
  if (name == "sgd_dampening")
    return std::make_unique<SGD<T>>(groups(0.05), SGDOptions{.lr = 0.1, .momentum = 0.9, .dampening = 0.3});
  if (name == "sgd_nesterov")
    return std::make_unique<SGD<T>>(groups(0.05), SGDOptions{.lr = 0.1, .momentum = 0.9, .nesterov = true});
  if (name == "sgd_weight_decay")
    return std::make_unique<SGD<T>>(groups(0.05, 0.2), SGDOptions{.lr = 0.1, .momentum = 0.5, .weight_decay = 0.05});
  if (name == "sgd_maximize")
    return std::make_unique<SGD<T>>(groups(0.02), SGDOptions{.lr = 0.05, .momentum = 0.9, .maximize = true});
  if (name == "adam") return std::make_unique<Adam<T>>(groups(0.02), AdamOptions{.lr = 0.05});
  if (name == "adam_amsgrad")
    return std::make_unique<Adam<T>>(groups(0.02), AdamOptions{.lr = 0.05, .betas = {0.8, 0.99}, .amsgrad = true});
  if (name == "adam_l2")
    return std::make_unique<Adam<T>>(groups(0.02, 0.3), AdamOptions{.lr = 0.05, .weight_decay = 0.1});
  if (name == "adamw")
    return std::make_unique<AdamW<T>>(groups(0.02, 0.3), AdamWOptions{.lr = 0.05, .weight_decay = 0.1});
  if (name == "adamw_amsgrad")
    return std::make_unique<AdamW<T>>(
        groups(0.02), AdamWOptions{.lr = 0.05, .betas = {0.85, 0.95}, .eps = 1e-6, .weight_decay = 0.1,
                                   .amsgrad = true, .maximize = true});
  throw std::runtime_error("no parity configuration " + name);
}

constexpr int kParitySteps = 10;

/// Runs configuration `name` for kParitySteps steps in T and compares every step's
/// parameters and the final state_dict() with torch's (dtype tag "f64" / "f32").
template <std::floating_point T>
void check_parity(const std::string& name, double rtol) {
  SCOPED_TRACE(name);
  const auto& f = optimizer_fixture();
  const std::string tag = std::is_same_v<T, double> ? "f64." : "f32.";
  ParityProblem<T> prob;
  auto opt = make_parity_optimizer<T>(name, prob.params);
  for (int step = 1; step <= kParitySteps; ++step) {
    SCOPED_TRACE("step " + std::to_string(step));
    prob.set_grads(step);
    opt->step();
    for (std::size_t k = 0; k < 2; ++k) {
      const Tensor<double> want = fixture_entry(f, tag + name + ".p" + std::to_string(k)).select0(step - 1);
      EXPECT_TRUE(allclose(prob.params[k].value().template to<double>(), want, rtol)) << "p" << k;
    }
  }
  // The final state: same entries as torch's (under fec's names) and the same values.
  std::set<std::string> theirs;
  const std::string prefix = tag + name + ".state.";
  for (const auto& [key, value] : f)
    if (key.starts_with(prefix)) theirs.insert(key.substr(tag.size() + name.size() + 1));
  const optim::OptimizerState<T> ours = opt->state_dict();
  std::set<std::string> mine;
  for (const auto& [key, value] : ours)
    if (key.starts_with("state.")) mine.insert(key);
  EXPECT_EQ(mine, theirs);
  for (const auto& key : theirs) {
    if (ours.count(key)) {
      EXPECT_TRUE(allclose(ours.at(key).template to<double>(), fixture_entry(f, tag + name + "." + key), rtol)) << key;
    }
  }
}

}  // namespace fec::testing

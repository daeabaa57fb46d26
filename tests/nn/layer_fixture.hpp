// tests/nn/layer_fixture.hpp: running a module against a case of the PyTorch fixtures
// written by tests/fixtures/gen_nn_layers.py (entries "C/input", "C/output",
// "C/grad_output", "C/grad_input", "C/state/<name>", "C/state_after/<name>", "C/grad/<name>").
#pragma once

#include <gtest/gtest.h>

#include <map>
#include <string>
#include <vector>

#include "fec/nn/module.hpp"
#include "support/expect_error.hpp"
#include "support/fixtures.hpp"

namespace fec::testing::layers {

using Fixture = std::map<std::string, Tensor<float>>;

/// The entries under `prefix` with the prefix removed (a state dict from "C/state/").
inline nn::StateDict<float> with_prefix(const Fixture& f, const std::string& prefix) {
  nn::StateDict<float> out;
  for (const auto& [name, t] : f)
    if (name.rfind(prefix, 0) == 0) out.emplace(name.substr(prefix.size()), t);
  return out;
}

/// Every parameter gradient of `m` against "C/grad/<name>" (each must be present).
template <class M>
::testing::AssertionResult parameter_grads_match(const M& m, const Fixture& f, const std::string& c, double rtol) {
  for (const auto& [name, p] : nn::named_parameters<float>(m)) {
    if (!p.grad().defined()) return ::testing::AssertionFailure() << name << ": no gradient";
    auto r = allclose(p.grad(), fixture_entry(f, c + "/grad/" + name), rtol);
    if (!r) return r << " (parameter " << name << ")";
  }
  return ::testing::AssertionSuccess();
}

/// Every buffer of `m` against "C/state_after/<name>".
template <class M>
::testing::AssertionResult buffers_match(const M& m, const Fixture& f, const std::string& c, double rtol) {
  for (const auto& [name, b] : nn::named_buffers<float>(m)) {
    auto r = allclose(b, fixture_entry(f, c + "/state_after/" + name), rtol);
    if (!r) return r << " (buffer " << name << ")";
  }
  return ::testing::AssertionSuccess();
}

/// Loads "C/state/" strictly, runs y = forward(x) on "C/input", checks the output, then
/// backward with "C/grad_output" and checks the input and parameter gradients.
template <class M, class Forward>
void check_case(M& m, const Fixture& f, const std::string& c, double rtol, Forward forward) {
  SCOPED_TRACE("case " + c);
  nn::load_state_dict(m, with_prefix(f, c + "/state/"), /*strict=*/true);
  nn::zero_grad<float>(m);
  Var<float> x = param(fixture_entry(f, c + "/input").clone());
  Var<float> y = forward(m, x);
  EXPECT_TRUE(allclose(y.value(), fixture_entry(f, c + "/output"), rtol));
  y.backward(fixture_entry(f, c + "/grad_output"));
  EXPECT_TRUE(allclose(x.grad(), fixture_entry(f, c + "/grad_input"), rtol));
  EXPECT_TRUE(parameter_grads_match(m, f, c, rtol));
}

template <class M>
void check_case(M& m, const Fixture& f, const std::string& c, double rtol) {
  check_case(m, f, c, rtol, [](M& mod, const Var<float>& x) { return mod.forward(x); });
}

/// The shared error assertion (tests/support/expect_error.hpp), under the name the layer tests use.
using fec::testing::throws_with;

}  // namespace fec::testing::layers

// tests/nn/conv_fixture_case.hpp: one case of the PyTorch fixtures written by
// tests/fixtures/gen_nn_conv.py (entries "<case>/input", "<case>/state/<name>", ...), and the
// parity check shared by conv_test, pool_test and upsample_test: load the state dict
// strictly (names must be PyTorch's), run forward and backward with the recorded upstream
// gradient, compare output, input gradient and every parameter gradient.
#pragma once

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <functional>
#include <map>
#include <string>

#include "fec/nn/module.hpp"
#include "support/fixtures.hpp"

namespace fec::testing {

class FixtureCase {
 public:
  FixtureCase(const std::string& file, std::string name)
      : all_(load_fixture<float>(file)), name_(std::move(name)) {}

  const Tensor<float>& operator[](const std::string& key) const { return fixture_entry(all_, name_ + "/" + key); }
  /// The module's state_dict as PyTorch wrote it.
  nn::StateDict<float> state() const { return with_prefix(name_ + "/state/"); }
  /// Gradient of every parameter, by PyTorch name.
  std::map<std::string, Tensor<float>> param_grads() const { return with_prefix(name_ + "/grad/"); }
  const std::string& name() const { return name_; }

 private:
  std::map<std::string, Tensor<float>> with_prefix(const std::string& prefix) const {
    std::map<std::string, Tensor<float>> out;
    for (const auto& [k, v] : all_)
      if (k.rfind(prefix, 0) == 0) out.emplace(k.substr(prefix.size()), v);
    return out;
  }
  std::map<std::string, Tensor<float>> all_;
  std::string name_;
};

/// allclose with the absolute floor at rtol * RMS(expected): |a - e| <= rtol * (|e| + RMS(e))
/// per element. Float sums of many O(1) products that cancel to near zero (weight
/// gradients, reductions over N * positions) carry rounding errors of the summands' scale,
/// not of the small result; the RMS term measures them on the tensor's own scale.
inline ::testing::AssertionResult close_to_reference(const Tensor<float>& actual, const Tensor<float>& expected,
                                                     double rtol) {
  double sq = 0;
  for (index_t i = 0; i < expected.numel(); ++i) sq += double(expected[i]) * expected[i];
  const double rms = expected.numel() ? std::sqrt(sq / static_cast<double>(expected.numel())) : 0.0;
  return allclose(actual, expected, rtol, std::max(rtol * rms, 1e-12));
}

/// Loads c's state into m (strict), runs forward(c.input) and backward(c.grad_output), and
/// compares output, input gradient and parameter gradients with close_to_reference(rtol).
template <class M>
void expect_matches_torch(M& m, const FixtureCase& c, double rtol,
                          const std::function<Var<float>(M&, const Var<float>&)>& forward = {}) {
  SCOPED_TRACE("fixture case " + c.name());
  nn::load_state_dict(m, c.state(), /*strict=*/true);
  nn::zero_grad<float>(m);
  Var<float> x = param(c["input"].clone());
  Var<float> y = forward ? forward(m, x) : m.forward(x);
  EXPECT_TRUE(close_to_reference(y.value(), c["output"], rtol)) << "output";
  y.backward(c["grad_output"]);
  EXPECT_TRUE(close_to_reference(x.grad(), c["grad_input"], rtol)) << "grad_input";
  const auto grads = c.param_grads();
  const auto params = nn::named_parameters<float>(m);
  EXPECT_EQ(params.size(), grads.size());
  for (const auto& [name, p] : params) {
    auto it = grads.find(name);
    ASSERT_NE(it, grads.end()) << "no torch gradient for parameter " << name;
    EXPECT_TRUE(close_to_reference(p.grad(), it->second, rtol)) << "grad of " << name;
  }
}

/// A module with no state whose forward is a functional op: lets expect_matches_torch check
/// the op (the fixture case then has no state and no parameter gradients).
struct Stateless : nn::Module {
  std::function<Var<float>(const Var<float>&)> f;
  Var<float> forward(const Var<float>& x) const { return f(x); }
  void visit(nn::Visitor<float>&) {}
};

/// expect_matches_torch for a functional op f(x) (fixtures written through gen_nn_resample.py's Fn).
inline void expect_op_matches_torch(const FixtureCase& c, const std::function<Var<float>(const Var<float>&)>& f,
                                    double rtol) {
  Stateless m;
  m.f = f;
  expect_matches_torch(m, c, rtol);
}

}  // namespace fec::testing

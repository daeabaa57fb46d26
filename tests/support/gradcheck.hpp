// tests/support/gradcheck.hpp: the one finite-difference gradient checker every op and
// module test uses. In double: the output is contracted with fixed random weights w,
// L = sum(w * f(x)), and dL/dx from backward() is compared with central differences
// (L(x + eps) - L(x - eps)) / (2 eps) at every element, or at a seeded random subset of
// `max_checks_per_input` elements for big tensors.
#pragma once

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <functional>
#include <sstream>
#include <string>
#include <vector>

#include "fec/core.hpp"

namespace fec::testing {

struct GradCheckOptions {
  double eps = 1e-6;
  double atol = 1e-6;
  double rtol = 1e-4;
  index_t max_checks_per_input = 48;
  std::uint64_t seed = 1234;
};

using GradFn = std::function<Var<double>(const std::vector<Var<double>>&)>;

/// Checks d sum(w * f(inputs)) / d inputs[i] for every input against central differences.
inline ::testing::AssertionResult gradcheck(const GradFn& f, const std::vector<Tensor<double>>& inputs,
                                            const GradCheckOptions& opt = {}) {
  Generator gen(opt.seed);
  std::vector<Var<double>> vars;
  for (const auto& x : inputs) vars.push_back(param(x.clone()));
  const Var<double> out = f(vars);
  const Tensor<double> w = randn<double>(out.shape(), gen);
  auto loss_at = [&](const std::vector<Var<double>>& xs) {
    NoGradGuard ng;
    const Tensor<double> y = f(xs).value();
    double s = 0;
    for (index_t k = 0; k < y.numel(); ++k) s += w[k] * y[k];
    return s;
  };
  out.backward(w);
  for (std::size_t i = 0; i < vars.size(); ++i) {
    const Tensor<double>& g = vars[i].grad();
    const index_t n = inputs[i].numel();
    std::vector<index_t> idx(static_cast<std::size_t>(n));
    for (index_t k = 0; k < n; ++k) idx[k] = k;
    if (n > opt.max_checks_per_input) {
      idx = gen.permutation(n);
      idx.resize(static_cast<std::size_t>(opt.max_checks_per_input));
    }
    for (index_t k : idx) {
      std::vector<Var<double>> plus, minus;
      for (std::size_t j = 0; j < vars.size(); ++j) {
        plus.emplace_back(inputs[j].clone());
        minus.emplace_back(inputs[j].clone());
      }
      plus[i].mutable_value()[k] += opt.eps;
      minus[i].mutable_value()[k] -= opt.eps;
      const double numeric = (loss_at(plus) - loss_at(minus)) / (2 * opt.eps);
      const double analytic = g.defined() ? g[k] : 0.0;
      if (!(std::abs(numeric - analytic) <= opt.atol + opt.rtol * std::abs(numeric))) {
        return ::testing::AssertionFailure()
               << "input " << i << " (shape " << to_string(inputs[i].shape()) << ") element " << k
               << ": analytic " << analytic << " vs numeric " << numeric;
      }
    }
  }
  return ::testing::AssertionSuccess();
}

}  // namespace fec::testing

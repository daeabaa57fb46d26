#include <gtest/gtest.h>

#include "support/gradcheck.hpp"

namespace {
using fec::Tensor;
using fec::Var;

TEST(OpsSmoke, MatmulTanhGradient) {
  fec::Generator g(3);
  EXPECT_TRUE(fec::testing::gradcheck(
      [](const std::vector<Var<double>>& x) { return fec::tanh(fec::matmul(x[0], x[1])); },
      {fec::randn<double>({3, 4}, g), fec::randn<double>({2, 4, 5}, g)}));
}
}  // namespace

// Tests for fec/nn/activation.hpp: each activation module against torch.nn's, and a
// gradient check of each in double.
#include <gtest/gtest.h>

#include "fec/core.hpp"
#include "fec/nn/activation.hpp"
#include "layer_fixture.hpp"
#include "support/gradcheck.hpp"

namespace fec {
namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

using testing::layers::Fixture;

template <class M>
void check(const Fixture& f, const std::string& c, M m) {
  // Parity tolerance 1e-5 relative (+1e-6 absolute), float32 (the ops' own formulas).
  testing::layers::check_case(m, f, c, 1e-5);
}

TEST(Activations, MatchTorch) {
  const Fixture f = testing::load_fixture<float>("nn/activation_layers.safetensors");
  check(f, "relu", nn::ReLU<float>());
  check(f, "silu", nn::SiLU<float>());
  check(f, "gelu", nn::GELU<float>());
  check(f, "gelu_tanh", nn::GELU<float>({.approximate = GeluApproximation::tanh}));
  check(f, "tanh", nn::Tanh<float>());
  check(f, "mish", nn::Mish<float>());
  check(f, "leaky_relu", nn::LeakyReLU<float>({.negative_slope = 0.2}));
  check(f, "sigmoid", nn::Sigmoid<float>());
  check(f, "identity", nn::Identity<float>());
  check(f, "flatten", nn::Flatten<float>());
  check(f, "flatten_0_1", nn::Flatten<float>({.start_dim = 0, .end_dim = 1}));
}

template <class M>
void gradcheck_module(M m) {
  Generator gen(1);
  Tensor<double> x = randn<double>({3, 4, 2}, gen);
  for (double& v : x.span())
    if (std::abs(v) < 1e-3) v = 0.5;  // keep away from the kink of relu / leaky_relu
  EXPECT_TRUE(testing::gradcheck([&m](const std::vector<Var<double>>& v) { return m(v[0]); }, {x}));
}

TEST(Activations, Gradcheck) {
  gradcheck_module(nn::ReLU<double>());
  gradcheck_module(nn::SiLU<double>());
  gradcheck_module(nn::GELU<double>());
  gradcheck_module(nn::GELU<double>({.approximate = GeluApproximation::tanh}));
  gradcheck_module(nn::Tanh<double>());
  gradcheck_module(nn::Mish<double>());
  gradcheck_module(nn::LeakyReLU<double>({.negative_slope = 0.1}));
  gradcheck_module(nn::Sigmoid<double>());
  gradcheck_module(nn::Identity<double>());
  gradcheck_module(nn::Flatten<double>());
}

TEST(Activations, HaveNoState) {
  nn::Mish<float> m;
  EXPECT_TRUE(nn::state_dict<float>(m).empty());
  nn::Flatten<float> fl({.start_dim = 1});
  EXPECT_EQ(fl(Var<float>(Tensor<float>::zeros({2, 3, 4}))).shape(), (Shape{2, 12}));
}

}  // namespace FEC_TEST_UNIT
}  // namespace fec

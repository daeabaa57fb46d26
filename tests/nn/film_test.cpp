// Tests for fec/nn/film.hpp: film() and nn::FiLM against a PyTorch reference of the same
// definition, gradient checks, broadcasting over spatial dims, errors.
#include <gtest/gtest.h>

#include "fec/core.hpp"
#include "fec/nn/film.hpp"
#include "layer_fixture.hpp"
#include "support/gradcheck.hpp"

namespace fec {
namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

using testing::allclose;
using testing::fixture_entry;
using testing::layers::Fixture;
using testing::layers::throws_with;

TEST(FiLM, MatchesTorch) {
  const Fixture f = testing::load_fixture<float>("nn/film_layers.safetensors");
  Generator gen(1);
  const std::vector<std::tuple<std::string, index_t, index_t>> cases = {{"film2d", 5, 3}, {"film_flat", 4, 6}};
  for (const auto& [c, cond_dim, channels] : cases) {
    SCOPED_TRACE(c);
    nn::FiLM<float> film({.cond_dim = cond_dim, .channels = channels}, gen);
    const Var<float> cond = param(fixture_entry(f, c + "/cond").clone());
    // Parity tolerance 1e-5 relative (+1e-6 absolute), float32.
    testing::layers::check_case(film, f, c, 1e-5, [&cond](auto& m, const Var<float>& x) { return m(x, cond); });
    EXPECT_TRUE(allclose(cond.grad(), fixture_entry(f, c + "/grad_cond"), 1e-5));
  }
}

TEST(FiLM, IsGammaTimesXPlusBeta) {
  const Var<double> x(Tensor<double>::from({1, 2, 2}, {1, 2, 3, 4}));
  const Var<double> g(Tensor<double>::from({1, 2}, {2, -1})), b(Tensor<double>::from({1, 2}, {0.5, 10}));
  EXPECT_TRUE(bitwise_equal(film(x, g, b).value(), Tensor<double>::from({1, 2, 2}, {2.5, 4.5, 7, 6})));
}

TEST(FiLM, Gradcheck) {
  Generator gen(2);
  EXPECT_TRUE(testing::gradcheck([](const std::vector<Var<double>>& v) { return film(v[0], v[1], v[2]); },
                                 {randn<double>({2, 3, 2, 2}, gen), randn<double>({2, 3}, gen), randn<double>({2, 3}, gen)}));
  nn::FiLM<double> m({.cond_dim = 4, .channels = 3}, gen);
  EXPECT_TRUE(testing::gradcheck(
      [&m](const std::vector<Var<double>>& v) {
        m.proj().weight().var() = v[2];
        m.proj().bias().var() = v[3];
        return m(v[0], v[1]);
      },
      {randn<double>({2, 3, 5}, gen), randn<double>({2, 4}, gen), randn<double>({6, 4}, gen), randn<double>({6}, gen)}));
  std::vector<std::string> names;
  for (const auto& [n, p] : nn::named_parameters<double>(m)) names.push_back(n);
  EXPECT_EQ(names, (std::vector<std::string>{"proj.weight", "proj.bias"}));
}

TEST(FiLM, BadInputThrows) {
  Generator gen(3);
  nn::FiLM<float> m({.cond_dim = 4, .channels = 3}, gen);
  EXPECT_TRUE(throws_with<ShapeError>(
      [&] { m(Var<float>(randn<float>({2, 5, 4}, gen)), Var<float>(randn<float>({2, 4}, gen))); },
      {"FiLM::forward()", "(N, 3, *)", "[2, 5, 4]"}));
  EXPECT_TRUE(throws_with<ShapeError>(
      [&] { m(Var<float>(randn<float>({2, 3, 4}, gen)), Var<float>(randn<float>({3, 4}, gen))); },
      {"FiLM::forward()", "[2, 4]", "[3, 4]"}));
  EXPECT_TRUE(throws_with<ShapeError>(
      [&] {
        film(Var<float>(randn<float>({2, 3}, gen)), Var<float>(randn<float>({2, 2}, gen)),
             Var<float>(randn<float>({2, 3}, gen)));
      },
      {"film()", "[2, 3]", "gamma [2, 2]"}));
}

}  // namespace FEC_TEST_UNIT
}  // namespace fec

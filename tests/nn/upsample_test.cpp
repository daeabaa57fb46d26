// Tests of fec/nn/upsample.hpp and fec/ops/upsample.hpp: nearest upsampling of (N,C,L),
// (N,C,H,W) and (N,C,T,H,W) against PyTorch (tests/data/nn/upsample_nearest.safetensors,
// from tests/fixtures/gen_nn_conv.py), gradient checks in double, errors.
#include <gtest/gtest.h>

#include "conv_fixture_case.hpp"
#include "fec/nn/upsample.hpp"
#include "support/gradcheck.hpp"
#include "support/expect_error.hpp"

namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

using fec::Generator;
using fec::index_t;
using fec::Shape;
using fec::Tensor;
using fec::Var;
namespace nn = fec::nn;
using fec::testing::expect_matches_torch;
using fec::testing::FixtureCase;
using fec::testing::gradcheck;

// Nearest upsampling copies values and sums gradients of at most a few outputs: exact up to
// the sums' rounding; 1e-6 relative to |reference| + RMS(reference).
constexpr double kRtol = 1e-6;

TEST(UpsampleParity, MatchesTorch) {
  const std::vector<std::pair<const char*, fec::UpsampleFuncOptions>> cases = {
      {"4d_x2", {.scale_factor = {2}}},
      {"5d_hw", {.scale_factor = {1, 2, 2}}},
      {"5d_thw", {.scale_factor = {2}}},
      {"4d_x3_x1p5", {.scale_factor = {3, 1.5}}},
      {"4d_size5x7", {.size = {5, 7}}},
      {"3d_x2p5", {.scale_factor = {2.5}}}};
  for (const auto& [name, opt] : cases) {
    nn::Upsample<float> m(opt);
    expect_matches_torch(m, FixtureCase("nn/upsample_nearest.safetensors", name), kRtol);
  }
  const FixtureCase c("nn/upsample_nearest.safetensors", "5d_hw");
  EXPECT_TRUE(fec::testing::close_to_reference(
      fec::upsample_nearest(Var<float>(c["input"]), {.scale_factor = {1, 2, 2}}).value(), c["output"], kRtol));
}

// The video U-Net's upsampling: NCTHW over H and W keeps T and repeats each pixel 2x2.
TEST(Upsample, VideoOverHeightAndWidth) {
  Generator g(1);
  const Tensor<float> x = fec::randn<float>({2, 3, 4, 5, 6}, g);
  const Tensor<float> y = fec::upsample_nearest(Var<float>(x), {.scale_factor = {1, 2, 2}}).value();
  ASSERT_EQ(y.shape(), (Shape{2, 3, 4, 10, 12}));
  for (index_t n = 0; n < 2; ++n)
    for (index_t c = 0; c < 3; ++c)
      for (index_t t = 0; t < 4; ++t)
        for (index_t h = 0; h < 10; ++h)
          for (index_t w = 0; w < 12; ++w) ASSERT_EQ(y.at({n, c, t, h, w}), x.at({n, c, t, h / 2, w / 2}));
  EXPECT_EQ(fec::upsample_nearest(Var<float>(x), {.scale_factor = {2}}).shape(), (Shape{2, 3, 8, 10, 12}));
}

TEST(UpsampleGradcheck, FunctionalAndModule) {
  Generator g(2);
  EXPECT_TRUE(gradcheck([](const std::vector<Var<double>>& v) {
    return fec::upsample_nearest(v[0], {.scale_factor = {3, 1.5}});
  }, {fec::randn<double>({1, 2, 3, 4}, g)}));
  EXPECT_TRUE(gradcheck([](const std::vector<Var<double>>& v) {
    return fec::upsample_nearest(v[0], {.size = {3, 2, 5}});
  }, {fec::randn<double>({1, 2, 2, 3, 4}, g)}));
  nn::Upsample<double> up({.scale_factor = {1, 2, 2}});
  EXPECT_TRUE(gradcheck([&](const std::vector<Var<double>>& v) { return up(v[0]); },
                        {fec::randn<double>({1, 2, 2, 2, 3}, g)}));
}

using fec::testing::expect_error;

TEST(UpsampleErrors, NameTheCallAndShapes) {
  nn::Upsample<float> up({.scale_factor = {1, 2, 2}});
  expect_error<fec::ShapeError>([&] { up(Var<float>(Tensor<float>::zeros({2, 3}))); },
                                "Upsample::forward(): expected rank-3, rank-4 or rank-5 input");
  expect_error<fec::ValueError>([&] { up(Var<float>(Tensor<float>::zeros({1, 1, 2, 2}))); },
                                "Upsample::forward(): expected 1 or 2 scale factors for input [1, 1, 2, 2], got 3");
  expect_error<fec::ValueError>([] { nn::Upsample<float>(fec::UpsampleFuncOptions{}); }, "Upsample: give exactly one of size and scale_factor");
  expect_error<fec::ValueError>([] { nn::Upsample<float>({.size = {2}, .scale_factor = {2}}); },
                                "Upsample: give exactly one of size and scale_factor");
  expect_error<fec::ValueError>([] { nn::Upsample<float>({.scale_factor = {-1}}); },
                                "Upsample: scale factors must be > 0, got -1");
  expect_error<fec::ShapeError>(
      [] { fec::upsample_nearest(Var<float>(Tensor<float>::zeros({1, 1, 3})), {.scale_factor = {0.2}}); },
      "upsample_nearest(): input [1, 1, 3] gives an empty output");
}

}  // namespace FEC_TEST_UNIT

// Tests of fec/nn/pooling.hpp and fec/ops/pooling.hpp (kernels/pool.hpp): PyTorch parity
// from tests/data/nn/pool_*.safetensors (tests/fixtures/gen_nn_conv.py), the adaptive
// uneven-bin rule used by FEC's temporal binning, gradient checks in double, errors.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "conv_fixture_case.hpp"
#include "fec/nn/pooling.hpp"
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

// 1e-5 relative to |reference| + RMS(reference) (conv_fixture_case.hpp); references exact.
constexpr double kRtol = 1e-5;

TEST(MaxPool2dParity, MatchesTorch) {
  const std::vector<std::pair<const char*, fec::MaxPool2dFuncOptions>> cases = {
      {"k2", {.kernel = 2}},
      {"k3s2p1", {.kernel = 3, .stride = 2, .padding = 1}},
      {"ceil_dil", {.kernel = {3, 2}, .stride = {2, 1}, .padding = {1, 1}, .dilation = {1, 2}, .ceil_mode = true}}};
  for (const auto& [name, opt] : cases) {
    nn::MaxPool2d<float> m(opt);
    expect_matches_torch(m, FixtureCase("nn/pool_max2d.safetensors", name), kRtol);
  }
}

TEST(AvgPool2dParity, MatchesTorch) {
  const std::vector<std::pair<const char*, fec::AvgPool2dFuncOptions>> cases = {
      {"k2", {.kernel = 2}},
      {"k3s2p1", {.kernel = 3, .stride = 2, .padding = 1}},
      {"k3s2p1_exclude_pad", {.kernel = 3, .stride = 2, .padding = 1, .count_include_pad = false}},
      {"ceil", {.kernel = {3, 2}, .stride = {2, 2}, .padding = {1, 1}, .ceil_mode = true}},
      {"divisor3", {.kernel = 2, .divisor_override = 3}}};
  for (const auto& [name, opt] : cases) {
    nn::AvgPool2d<float> m(opt);
    expect_matches_torch(m, FixtureCase("nn/pool_avg2d.safetensors", name), kRtol);
  }
}

TEST(AdaptiveAvgPoolParity, MatchesTorch) {
  const std::string file = "nn/pool_adaptive.safetensors";
  for (const auto& [name, bins] : std::vector<std::pair<const char*, index_t>>{{"1d_16to4", 4}, {"1d_7to3", 3}, {"1d_3to5", 5}}) {
    nn::AdaptiveAvgPool1d<float> m({.output_size = bins});
    expect_matches_torch(m, FixtureCase(file, name), kRtol);
  }
  nn::AdaptiveAvgPool2d<float> global({.output_size = 1});
  expect_matches_torch(global, FixtureCase(file, "2d_1x1"), kRtol);
  nn::AdaptiveAvgPool2d<float> a2({.output_size = {3, 2}});
  expect_matches_torch(a2, FixtureCase(file, "2d_3x2"), kRtol);
  nn::AdaptiveAvgPool3d<float> a3({.output_size = {2, 3, 1}});
  expect_matches_torch(a3, FixtureCase(file, "3d_2x3x1"), kRtol);
}

// The functional forms are what the modules call; check one of each against torch too.
TEST(PoolParity, FunctionalFormsMatchTorch) {
  const FixtureCase mx("nn/pool_max2d.safetensors", "k3s2p1");
  EXPECT_TRUE(fec::testing::close_to_reference(
      fec::max_pool2d(Var<float>(mx["input"]), {.kernel = 3, .stride = 2, .padding = 1}).value(), mx["output"], kRtol));
  const FixtureCase av("nn/pool_avg2d.safetensors", "k3s2p1_exclude_pad");
  EXPECT_TRUE(fec::testing::close_to_reference(
      fec::avg_pool2d(Var<float>(av["input"]), {.kernel = 3, .stride = 2, .padding = 1, .count_include_pad = false})
          .value(),
      av["output"], kRtol));
  const FixtureCase ad("nn/pool_adaptive.safetensors", "1d_16to4");
  EXPECT_TRUE(fec::testing::close_to_reference(fec::adaptive_avg_pool1d(Var<float>(ad["input"]), 4).value(),
                                               ad["output"], kRtol));
}

// Bin b of B over L covers [floor(b L / B), ceil((b+1) L / B)): probe each frame with a
// one-hot channel and read which bins average it.
TEST(AdaptiveAvgPool1d, UnevenBinsFollowPyTorchRule) {
  const index_t L = 7, B = 3;
  Tensor<double> x = Tensor<double>::zeros({1, L, L});
  for (index_t c = 0; c < L; ++c) x.at({0, c, c}) = 1.0;
  const Tensor<double> y = fec::adaptive_avg_pool1d(Var<double>(x), B).value();
  const std::vector<std::vector<index_t>> bins = {{0, 1, 2}, {2, 3, 4}, {4, 5, 6}};
  for (index_t b = 0; b < B; ++b)
    for (index_t c = 0; c < L; ++c) {
      const bool in_bin = std::find(bins[b].begin(), bins[b].end(), c) != bins[b].end();
      EXPECT_DOUBLE_EQ(y.at({0, c, b}), in_bin ? 1.0 / 3.0 : 0.0) << "frame " << c << " bin " << b;
    }
  // More bins than frames: each bin still covers at least one frame.
  const Tensor<double> up = fec::adaptive_avg_pool1d(Var<double>(Tensor<double>::from({1, 1, 3}, {1.0, 2.0, 4.0})), 5).value();
  EXPECT_EQ(up.to_vector(), (std::vector<double>{1.0, 1.5, 2.0, 3.0, 4.0}));
}

// FEC temporal binning (paper Sec. III-B): T = 16 frame embeddings into B = 4 bins is the
// mean of frames 4b..4b+3, exactly (integer-valued inputs make every sum exact).
TEST(AdaptiveAvgPool1d, TemporalBinningSixteenFramesIntoFour) {
  const index_t N = 3, C = 8, T = 16;
  Tensor<float> e = Tensor<float>::empty({N, C, T});
  for (index_t i = 0; i < e.numel(); ++i) e[i] = static_cast<float>((i * 7) % 23) - 11.0f;
  const Tensor<float> y = fec::adaptive_avg_pool1d(Var<float>(e), 4).value();
  ASSERT_EQ(y.shape(), (Shape{N, C, 4}));
  for (index_t n = 0; n < N; ++n)
    for (index_t c = 0; c < C; ++c)
      for (index_t b = 0; b < 4; ++b) {
        float s = 0;
        for (index_t t = 4 * b; t < 4 * b + 4; ++t) s += e.at({n, c, t});
        EXPECT_EQ(y.at({n, c, b}), s / 4.0f);
      }
}

TEST(MaxPool2d, ResNetStemShapeAndRouting) {
  nn::MaxPool2d<float> pool({.kernel = 3, .stride = 2, .padding = 1});
  Generator g(1);
  EXPECT_EQ(pool(Var<float>(fec::randn<float>({1, 2, 112, 112}, g))).shape(), (Shape{1, 2, 56, 56}));
  // The gradient goes to the first maximum of each window only.
  Var<float> x = fec::param(Tensor<float>::from({1, 1, 2, 2}, {1.0f, 3.0f, 3.0f, 0.0f}));
  Var<float> y = fec::max_pool2d(x, {.kernel = 2});
  EXPECT_EQ(y.item(), 3.0f);
  y.backward();
  EXPECT_EQ(x.grad().to_vector(), (std::vector<float>{0, 1, 0, 0}));
}

// Without a graph (no-grad, or an input that needs no gradient) max pooling skips the argmax
// and runs max_pool_values; its outputs must be the recording path's bits, NaN included, for
// strides, padding, dilation and ceil_mode in 1-3 D.
TEST(MaxPool, ValuesWithoutAGraphEqualTheRecordingPath) {
  Generator gen(12);
  Tensor<float> x2 = fec::randn<float>({2, 3, 11, 9}, gen);
  x2.at({1, 2, 4, 5}) = std::numeric_limits<float>::quiet_NaN();
  const Tensor<float> x1 = fec::randn<float>({2, 3, 17}, gen), x3 = fec::randn<float>({1, 2, 5, 7, 6}, gen);
  const auto both = [](const Tensor<float>& x, auto pool) {
    const Var<float> leaf(x.clone(), true);
    const Tensor<float> recorded = pool(leaf).value();
    fec::NoGradGuard ng;
    const Tensor<float> plain = pool(Var<float>(x)).value();
    EXPECT_TRUE(fec::bitwise_equal(recorded, plain));
    return recorded;
  };
  const Tensor<float> y = both(x2, [](const Var<float>& v) { return fec::max_pool2d(v, {.kernel = 3, .stride = 2, .padding = 1}); });
  EXPECT_TRUE(std::isnan(y.at({1, 2, 2, 2})));  // the window around the NaN
  both(x2, [](const Var<float>& v) {
    return fec::max_pool2d(v, {.kernel = {2, 3}, .stride = {1, 2}, .padding = {1, 1}, .dilation = {2, 1}, .ceil_mode = true});
  });
  both(x1, [](const Var<float>& v) { return fec::max_pool1d(v, {.kernel = 4, .stride = 3, .padding = 2}); });
  both(x3, [](const Var<float>& v) { return fec::max_pool3d(v, {.kernel = {1, 3, 3}, .stride = {1, 2, 2}, .padding = {0, 1, 1}}); });
}

TEST(PoolGradcheck, Functional) {
  Generator g(2);
  EXPECT_TRUE(gradcheck([](const std::vector<Var<double>>& v) {
    return fec::max_pool2d(v[0], {.kernel = 3, .stride = 2, .padding = 1});
  }, {fec::randn<double>({2, 2, 7, 6}, g)}));
  EXPECT_TRUE(gradcheck([](const std::vector<Var<double>>& v) {
    return fec::max_pool2d(v[0], {.kernel = {2, 3}, .stride = {1, 2}, .padding = {1, 1}, .dilation = {2, 1},
                                  .ceil_mode = true});
  }, {fec::randn<double>({1, 2, 6, 7}, g)}));
  for (bool include : {true, false})
    EXPECT_TRUE(gradcheck([include](const std::vector<Var<double>>& v) {
      return fec::avg_pool2d(v[0], {.kernel = 3, .stride = 2, .padding = 1, .ceil_mode = true,
                                    .count_include_pad = include});
    }, {fec::randn<double>({2, 2, 6, 5}, g)}));
  EXPECT_TRUE(gradcheck([](const std::vector<Var<double>>& v) {
    return fec::avg_pool2d(v[0], {.kernel = 2, .stride = 1, .divisor_override = 3});
  }, {fec::randn<double>({1, 2, 4, 3}, g)}));
  EXPECT_TRUE(gradcheck([](const std::vector<Var<double>>& v) { return fec::adaptive_avg_pool1d(v[0], 3); },
                        {fec::randn<double>({2, 3, 7}, g)}));
  EXPECT_TRUE(gradcheck([](const std::vector<Var<double>>& v) { return fec::adaptive_avg_pool2d(v[0], {3, 2}); },
                        {fec::randn<double>({1, 2, 7, 5}, g)}));
  EXPECT_TRUE(gradcheck([](const std::vector<Var<double>>& v) { return fec::adaptive_avg_pool3d(v[0], {2, 3, 4}); },
                        {fec::randn<double>({1, 2, 3, 5, 3}, g)}));
}

TEST(PoolGradcheck, Modules) {
  Generator g(3);
  nn::MaxPool2d<double> mp({.kernel = 2});
  nn::AvgPool2d<double> ap({.kernel = 3, .stride = 1, .padding = 1, .count_include_pad = false});
  nn::AdaptiveAvgPool1d<double> a1({.output_size = 4});
  nn::AdaptiveAvgPool2d<double> a2({.output_size = 1});
  nn::AdaptiveAvgPool3d<double> a3({.output_size = {2, 1, 2}});
  EXPECT_TRUE(gradcheck([&](const std::vector<Var<double>>& v) { return mp(v[0]); }, {fec::randn<double>({1, 2, 4, 6}, g)}));
  EXPECT_TRUE(gradcheck([&](const std::vector<Var<double>>& v) { return ap(v[0]); }, {fec::randn<double>({1, 2, 4, 4}, g)}));
  EXPECT_TRUE(gradcheck([&](const std::vector<Var<double>>& v) { return a1(v[0]); }, {fec::randn<double>({2, 3, 16}, g)}));
  EXPECT_TRUE(gradcheck([&](const std::vector<Var<double>>& v) { return a2(v[0]); }, {fec::randn<double>({2, 3, 5, 4}, g)}));
  EXPECT_TRUE(gradcheck([&](const std::vector<Var<double>>& v) { return a3(v[0]); }, {fec::randn<double>({1, 2, 3, 2, 5}, g)}));
}

using fec::testing::expect_error;

TEST(PoolErrors, NameTheCallAndShapes) {
  nn::MaxPool2d<float> mp({.kernel = 3, .stride = 2, .padding = 1});
  expect_error<fec::ShapeError>([&] { mp(Var<float>(Tensor<float>::zeros({2, 3}))); },
                                "MaxPool2d::forward(): expected rank-4 input (N,C,H,W), got [2, 3]");
  expect_error<fec::ShapeError>([&] { fec::max_pool2d(Var<float>(Tensor<float>::zeros({1, 1, 1, 1})), {.kernel = 3}); },
                                "max_pool2d(): kernel (3, 3) with dilation (1, 1) is larger than the padded input (1, 1)");
  expect_error<fec::ValueError>([] { nn::MaxPool2d<float>({.kernel = 3, .padding = 2}); },
                                "MaxPool2d: padding (2, 2) must be at most half the kernel size (3, 3)");
  expect_error<fec::ValueError>([] { nn::AvgPool2d<float>(fec::AvgPool2dFuncOptions{}); }, "AvgPool2d: kernel size must be given");
  expect_error<fec::ValueError>([] { nn::AvgPool2d<float>({.kernel = 2, .divisor_override = 0}); },
                                "AvgPool2d: divisor_override must be non-zero");
  nn::AvgPool2d<float> ap({.kernel = 2});
  expect_error<fec::ShapeError>([&] { ap(Var<float>(Tensor<float>::zeros({1, 2, 3, 4, 5}))); },
                                "AvgPool2d::forward(): expected rank-4 input (N,C,H,W), got [1, 2, 3, 4, 5]");
  expect_error<fec::ValueError>([] { nn::AdaptiveAvgPool1d<float>({.output_size = 0}); },
                                "AdaptiveAvgPool1d: output size must be >= 1, got (0)");
  nn::AdaptiveAvgPool1d<float> a1({.output_size = 4});
  expect_error<fec::ShapeError>([&] { a1(Var<float>(Tensor<float>::zeros({16, 512}))); },
                                "AdaptiveAvgPool1d::forward(): expected rank-3 input (N,C,L), got [16, 512]");
  expect_error<fec::ShapeError>([&] { fec::adaptive_avg_pool2d(Var<float>(Tensor<float>::zeros({1, 2, 0, 3})), 1); },
                                "adaptive_avg_pool2d(): input [1, 2, 0, 3] has an empty spatial dimension");
}

}  // namespace FEC_TEST_UNIT

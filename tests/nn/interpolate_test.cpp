// Tests of fec/ops/interpolate.hpp (kernels/interpolate.hpp) and nn::Upsample's modes:
// the source index / coordinate of every output for many sizes and scale factors against
// torch (tests/data/nn/interpolate_maps.safetensors), PyTorch parity of values and
// gradients for nearest_exact, linear, bilinear and trilinear with align_corners, sizes,
// scale factors and recompute_scale_factor (tests/data/nn/interpolate.safetensors; both
// from tests/fixtures/gen_nn_resample.py), gradient checks in double, errors.
#include <gtest/gtest.h>

#include "conv_fixture_case.hpp"
#include "fec/nn/upsample.hpp"
#include "fec/ops/interpolate.hpp"
#include "support/expect_error.hpp"
#include "support/gradcheck.hpp"

namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

using fec::Generator;
using fec::index_t;
using fec::InterpolateMode;
using fec::InterpolateFuncOptions;
using fec::Shape;
using fec::Tensor;
using fec::Var;
namespace nn = fec::nn;
using fec::testing::expect_matches_torch;
using fec::testing::FixtureCase;
using fec::testing::gradcheck;
using fec::testing::throws_with;

// Interpolation sums at most 8 weighted values per output (and per input gradient a few
// dozen): 1e-5 relative to |reference| + RMS(reference), references exact.
constexpr double kRtol = 1e-5;

// interpolate(arange(in)) gives, per output, the source index (nearest modes) or the
// clamped source coordinate (linear): every rule of the index computation, for 1..7 inputs,
// 1..13 outputs by size and 11 scale factors with and without recompute_scale_factor.
TEST(InterpolateMaps, MatchTorchForManySizesAndScales) {
  const auto all = fec::testing::load_fixture<double>("nn/interpolate_maps.safetensors");
  const std::vector<std::pair<std::string, InterpolateFuncOptions>> groups = {
      {"nearest", {.mode = InterpolateMode::nearest}},
      {"nearest_exact", {.mode = InterpolateMode::nearest_exact}},
      {"linear", {.mode = InterpolateMode::linear, .align_corners = false}},
      {"linear_align", {.mode = InterpolateMode::linear, .align_corners = true}}};
  for (const auto& [name, base] : groups) {
    const Tensor<double>& spec = fec::testing::fixture_entry(all, name + "/spec");
    const Tensor<double>& values = fec::testing::fixture_entry(all, name + "/values");
    index_t at = 0;
    ASSERT_GT(spec.shape()[0], 200);
    for (index_t c = 0; c < spec.shape()[0]; ++c) {
      const index_t in = static_cast<index_t>(spec.at({c, 0})), out = static_cast<index_t>(spec.at({c, 1}));
      const double scale = spec.at({c, 2});
      InterpolateFuncOptions p = base;
      if (scale > 0) {
        p.scale_factor = {scale};
        p.recompute_scale_factor = spec.at({c, 3}) != 0;
      } else {
        p.size = {out};
      }
      Tensor<double> x = Tensor<double>::arange(in).reshape({1, 1, in});
      const Tensor<double> y = fec::interpolate(Var<double>(x), p).value();
      ASSERT_EQ(y.shape(), (Shape{1, 1, out})) << name << " in=" << in << " scale=" << scale;
      for (index_t o = 0; o < out; ++o, ++at)
        EXPECT_NEAR(y[o], values[at], 1e-6 * (1 + std::abs(values[at])))
            << name << ": in=" << in << " out=" << out << " scale=" << scale << " recompute=" << spec.at({c, 3})
            << " o=" << o;
    }
    EXPECT_EQ(at, values.numel()) << name;
  }
}

struct InterpolateCase {
  const char* name;
  InterpolateFuncOptions p;
};

TEST(InterpolateParity, MatchesTorch) {
  using M = InterpolateMode;
  const std::vector<InterpolateCase> cases = {
      {"nearest_exact_4d_x1p5", {.scale_factor = {1.5}, .mode = M::nearest_exact}},
      {"nearest_exact_4d_size", {.size = {5, 7}, .mode = M::nearest_exact}},
      {"nearest_exact_3d_down", {.size = {3}, .mode = M::nearest_exact}},
      {"nearest_exact_5d_size", {.size = {3, 5, 2}, .mode = M::nearest_exact}},
      {"nearest_4d_x1p7_recompute", {.scale_factor = {1.7}, .mode = M::nearest, .recompute_scale_factor = true}},
      {"linear_x2", {.scale_factor = {2}, .mode = M::linear, .align_corners = false}},
      {"linear_x2_align", {.scale_factor = {2}, .mode = M::linear, .align_corners = true}},
      {"linear_size7", {.size = {7}, .mode = M::linear}},
      {"linear_size7_align", {.size = {7}, .mode = M::linear, .align_corners = true}},
      {"linear_down_0p6", {.scale_factor = {0.6}, .mode = M::linear}},
      {"linear_x1p7", {.scale_factor = {1.7}, .mode = M::linear}},
      {"linear_x1p7_recompute", {.scale_factor = {1.7}, .mode = M::linear, .recompute_scale_factor = true}},
      {"bilinear_x2_x1p5", {.scale_factor = {2, 1.5}, .mode = M::bilinear, .align_corners = false}},
      {"bilinear_size_align", {.size = {5, 3}, .mode = M::bilinear, .align_corners = true}},
      {"bilinear_half", {.scale_factor = {0.5}, .mode = M::bilinear}},
      {"bilinear_recompute", {.scale_factor = {1.3, 2.1}, .mode = M::bilinear, .recompute_scale_factor = true}},
      {"bilinear_one_row_align", {.size = {1, 4}, .mode = M::bilinear, .align_corners = true}},
      {"trilinear_hw", {.scale_factor = {1, 2, 2}, .mode = M::trilinear}},
      {"trilinear_size_align", {.size = {3, 5, 4}, .mode = M::trilinear, .align_corners = true}},
      {"trilinear_0p7", {.scale_factor = {0.7}, .mode = M::trilinear}}};
  for (const auto& c : cases) {
    nn::Upsample<float> m(c.p);  // torch.nn.Upsample made them
    expect_matches_torch(m, FixtureCase("nn/interpolate.safetensors", c.name), kRtol);
  }
  // C > 1, scale factors 2.1 (3 -> 6) and 1.01 (2 -> 2): torch's forward reads
  // floor(o / s), no special case. Its backward does special-case out == 2 in and out == in,
  // so torch 1.13's gradient there is not the adjoint of its forward (torch.autograd.gradcheck
  // fails on it); fec's is (gradchecked below), so only the output is compared.
  const FixtureCase nc("nn/interpolate.safetensors", "nearest_4d_x2p1_x1p01");
  EXPECT_TRUE(fec::testing::close_to_reference(fec::interpolate(Var<float>(nc["input"]), {.scale_factor = {2.1, 1.01}}).value(),
                                               nc["output"], kRtol));
  const FixtureCase f("nn/interpolate.safetensors", "trilinear_size_align");
  EXPECT_TRUE(fec::testing::close_to_reference(
      fec::interpolate(Var<float>(f["input"]), {.size = {3, 5, 4}, .mode = InterpolateMode::trilinear, .align_corners = true})
          .value(),
      f["output"], kRtol));
}

// Separability and exactness: bilinear of a tensor that varies along W only equals linear
// along W; align_corners keeps the corner values exactly; an identity size copies.
TEST(Interpolate, BilinearIsSeparableAndCornersAreKept) {
  Generator g(1);
  const Tensor<double> row = fec::randn<double>({2, 3, 5}, g);
  Tensor<double> img = Tensor<double>::empty({2, 3, 4, 5});
  for (index_t p = 0; p < 6; ++p)
    for (index_t h = 0; h < 4; ++h)
      for (index_t w = 0; w < 5; ++w) img[(p * 4 + h) * 5 + w] = row[p * 5 + w];
  const Tensor<double> up2 =
      fec::interpolate(Var<double>(img), {.size = {7, 9}, .mode = InterpolateMode::bilinear, .align_corners = true}).value();
  const Tensor<double> up1 =
      fec::interpolate(Var<double>(row), {.size = {9}, .mode = InterpolateMode::linear, .align_corners = true}).value();
  for (index_t p = 0; p < 6; ++p)
    for (index_t h = 0; h < 7; ++h)
      for (index_t w = 0; w < 9; ++w) EXPECT_NEAR(up2[(p * 7 + h) * 9 + w], up1[p * 9 + w], 1e-14);
  for (index_t p = 0; p < 6; ++p) {
    EXPECT_EQ(up1[p * 9], row[p * 5]);
    EXPECT_EQ(up1[p * 9 + 8], row[p * 5 + 4]);
  }
  EXPECT_TRUE(fec::bitwise_equal(
      fec::interpolate(Var<double>(img), {.size = {4, 5}, .mode = InterpolateMode::bilinear}).value(), img));
}

// nn::Upsample keeps its nearest default and upsample_nearest is interpolate's nearest.
TEST(Interpolate, NearestUpsampleIsInterpolateNearest) {
  Generator g(2);
  const Var<float> x(fec::randn<float>({1, 2, 3, 5, 4}, g));
  const Tensor<float> a = fec::upsample_nearest(x, {.scale_factor = {1, 2, 1.5}}).value();
  const Tensor<float> b = fec::interpolate(x, {.scale_factor = {1, 2, 1.5}}).value();
  const Tensor<float> c = nn::Upsample<float>({.scale_factor = {1, 2, 1.5}})(x).value();
  EXPECT_TRUE(fec::bitwise_equal(a, b));
  EXPECT_TRUE(fec::bitwise_equal(a, c));
  EXPECT_EQ(a.shape(), (Shape{1, 2, 3, 10, 6}));
}

TEST(InterpolateGradcheck, EveryMode) {
  Generator g(3);
  using M = InterpolateMode;
  const std::vector<std::pair<InterpolateFuncOptions, Shape>> cases = {
      {{.scale_factor = {1.5, 2.5}, .mode = M::nearest_exact}, {1, 2, 3, 2}},
      {{.size = {5}, .mode = M::nearest, .recompute_scale_factor = {}}, {2, 2, 3}},
      {{.scale_factor = {2.1, 1.01}, .mode = M::nearest}, {2, 3, 3, 2}},
      {{.scale_factor = {2.5}, .mode = M::linear}, {2, 2, 4}},
      {{.size = {6}, .mode = M::linear, .align_corners = true}, {2, 2, 4}},
      {{.scale_factor = {0.6}, .mode = M::linear}, {1, 2, 7}},
      {{.size = {5, 3}, .mode = M::bilinear}, {1, 2, 3, 4}},
      {{.scale_factor = {1.7, 0.8}, .mode = M::bilinear, .align_corners = true}, {1, 2, 3, 5}},
      {{.scale_factor = {1.3}, .mode = M::bilinear, .recompute_scale_factor = true}, {1, 1, 4, 3}},
      {{.scale_factor = {1, 2, 2}, .mode = M::trilinear}, {1, 2, 2, 2, 3}},
      {{.size = {3, 2, 4}, .mode = M::trilinear, .align_corners = true}, {1, 1, 2, 3, 3}}};
  for (const auto& [p, shape] : cases) {
    SCOPED_TRACE(std::string(to_string(p.mode)) + " on " + fec::to_string(shape));
    EXPECT_TRUE(gradcheck([p = p](const std::vector<Var<double>>& v) { return fec::interpolate(v[0], p); },
                          {fec::randn<double>(shape, g)}));
  }
  nn::Upsample<double> up({.scale_factor = {2}, .mode = InterpolateMode::bilinear, .align_corners = false});
  EXPECT_TRUE(gradcheck([&](const std::vector<Var<double>>& v) { return up(v[0]); }, {fec::randn<double>({1, 2, 3, 3}, g)}));
}

TEST(InterpolateErrors, NameTheCallAndValues) {
  const Var<float> x4(Tensor<float>::zeros({1, 2, 3, 4}));
  EXPECT_TRUE(throws_with<fec::ShapeError>(
      [&] { fec::interpolate(x4, {.scale_factor = {2}, .mode = InterpolateMode::linear}); },
      {"interpolate(): mode linear needs a rank-3 input (N,C,L), got [1, 2, 3, 4]"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>(
      [&] { fec::interpolate(x4, {.scale_factor = {2}, .mode = InterpolateMode::trilinear}); },
      {"interpolate(): mode trilinear needs a rank-5 input (N,C,D,H,W), got [1, 2, 3, 4]"}));
  EXPECT_TRUE(throws_with<fec::ValueError>(
      [&] { fec::interpolate(x4, {.scale_factor = {2}, .align_corners = true}); },
      {"interpolate(): align_corners is only for the linear modes", "got mode nearest"}));
  EXPECT_TRUE(throws_with<fec::ValueError>(
      [&] { fec::interpolate(x4, {.size = {2, 2}, .mode = InterpolateMode::bilinear, .recompute_scale_factor = true}); },
      {"interpolate(): recompute_scale_factor is only meaningful with scale_factor"}));
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { fec::interpolate(x4, {}); },
                                           {"interpolate(): give exactly one of size and scale_factor"}));
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { fec::interpolate(x4, {.size = {2, 3, 4}}); },
                                           {"interpolate(): expected 1 or 2 sizes for input [1, 2, 3, 4], got 3"}));
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { fec::interpolate(x4, {.scale_factor = {2, -1}}); },
                                           {"interpolate(): scale factors must be > 0, got -1"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>(
      [&] { fec::interpolate(x4, {.scale_factor = {0.3}, .mode = InterpolateMode::bilinear}); },
      {"interpolate(): input [1, 2, 3, 4] gives an empty output"}));
  EXPECT_TRUE(throws_with<fec::ValueError>(
      [&] { fec::upsample_nearest(x4, {.scale_factor = {2}, .mode = InterpolateMode::bilinear}); },
      {"upsample_nearest(): mode must be nearest, got bilinear"}));
  EXPECT_TRUE(throws_with<fec::ValueError>(
      [] { nn::Upsample<float>({.scale_factor = {2}, .mode = InterpolateMode::nearest_exact, .align_corners = false}); },
      {"Upsample: align_corners is only for the linear modes"}));
}

}  // namespace FEC_TEST_UNIT

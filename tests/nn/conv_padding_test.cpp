// Tests of the convolution front-ends added to fec/ops/conv.hpp and fec/nn/conv.hpp:
// padding = Padding::same / Padding::valid (torch's strings, with the odd total padded at
// the end), causal temporal padding (TemporalPadding::causal), conv_transpose1d / 3d and
// ConvTranspose1d / 3d. PyTorch parity from tests/data/nn/{conv_padding,
// conv_transpose_nd}.safetensors (tests/fixtures/gen_nn_resample.py), causality and shape
// properties, gradient checks in double, errors.
#include <gtest/gtest.h>

#include "conv_fixture_case.hpp"
#include "fec/nn/conv.hpp"
#include "support/expect_error.hpp"
#include "support/gradcheck.hpp"

namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

using fec::Generator;
using fec::index_t;
using fec::Padding;
using fec::Shape;
using fec::TemporalPadding;
using fec::Tensor;
using fec::Var;
namespace nn = fec::nn;
using fec::testing::expect_matches_torch;
using fec::testing::FixtureCase;
using fec::testing::gradcheck;
using fec::testing::throws_with;

// As conv_test.cpp: 1e-5 relative to |reference| + RMS(reference); references exact.
constexpr double kRtol = 1e-5;
const std::string kPadFile = "nn/conv_padding.safetensors";

template <std::size_t D>
void expect_conv_case(const char* name, const nn::ConvOptions<D>& opt) {
  Generator gen(7);
  nn::ConvNd<D, float> m(opt, gen);
  expect_matches_torch(m, FixtureCase(kPadFile, name), kRtol);
}

TEST(ConvSamePaddingParity, MatchesTorch) {
  expect_conv_case<1>("same_1d_k3", {.in = 3, .out = 4, .kernel = 3, .padding = Padding::same});
  expect_conv_case<1>("same_1d_k4_odd", {.in = 2, .out = 3, .kernel = 4, .padding = Padding::same});
  expect_conv_case<2>("same_2d_dil",
                      {.in = 3, .out = 4, .kernel = {3, 4}, .padding = Padding::same, .dilation = {2, 1}});
  expect_conv_case<2>("same_2d_k2_groups", {.in = 4, .out = 6, .kernel = 2, .padding = Padding::same, .groups = 2});
  expect_conv_case<3>("same_3d", {.in = 2, .out = 3, .kernel = {2, 3, 3}, .padding = Padding::same});
  expect_conv_case<2>("valid_2d", {.in = 3, .out = 2, .kernel = 3, .padding = Padding::valid});
}

TEST(ConvCausalPaddingParity, MatchesTorch) {
  // torch reference: F.pad(x, (0, 0, 0, 0, d*(k-1), 0)) then the convolution.
  expect_conv_case<3>("causal_3d", {.in = 2, .out = 3, .kernel = 3, .padding = {0, 1, 1},
                                    .temporal_padding = TemporalPadding::causal});
  expect_conv_case<3>("causal_3d_dil_stride",
                      {.in = 2, .out = 2, .kernel = {3, 1, 1}, .stride = {2, 1, 1}, .dilation = {2, 1, 1},
                       .temporal_padding = TemporalPadding::causal});
  // causal in T, 'same' in H and W (kernel 4: one more at the end), as CogVideoX's causal conv
  expect_conv_case<3>("causal_3d_same", {.in = 2, .out = 3, .kernel = {3, 4, 4}, .padding = Padding::same,
                                         .temporal_padding = TemporalPadding::causal});
  expect_conv_case<1>("causal_1d",
                      {.in = 3, .out = 2, .kernel = 3, .dilation = 2, .temporal_padding = TemporalPadding::causal});
}

TEST(ConvSamePaddingParity, FunctionalMatchesTorch) {
  const FixtureCase c(kPadFile, "same_2d_dil");
  Var<float> x = fec::param(c["input"].clone());
  Var<float> w = fec::param(c.state().at("weight").clone()), b = fec::param(c.state().at("bias").clone());
  Var<float> y = fec::conv2d(x, w, b, {.padding = Padding::same, .dilation = {2, 1}});
  EXPECT_TRUE(fec::testing::close_to_reference(y.value(), c["output"], kRtol));
  y.backward(c["grad_output"]);
  EXPECT_TRUE(fec::testing::close_to_reference(x.grad(), c["grad_input"], kRtol));
  EXPECT_TRUE(fec::testing::close_to_reference(w.grad(), c.param_grads().at("weight"), kRtol));
  const FixtureCase cc(kPadFile, "causal_3d");
  const Var<float> y3 = fec::conv3d(Var<float>(cc["input"]), Var<float>(cc.state().at("weight")),
                                    Var<float>(cc.state().at("bias")),
                                    {.padding = {0, 1, 1}, .temporal_padding = TemporalPadding::causal});
  EXPECT_TRUE(fec::testing::close_to_reference(y3.value(), cc["output"], kRtol));
}

// 'same' keeps every spatial size for any kernel and dilation (stride 1).
TEST(ConvSamePadding, KeepsTheInputSize) {
  Generator g(1);
  const Var<float> x(fec::randn<float>({1, 2, 5, 6, 7}, g));
  for (index_t k : {1, 2, 3, 4, 5})
    for (index_t d : {1, 2}) {
      const Var<float> w(fec::randn<float>({3, 2, k, k, k}, g));
      EXPECT_EQ(fec::conv3d(x, w, nullptr, {.padding = Padding::same, .dilation = d}).shape(), (Shape{1, 3, 5, 6, 7}))
          << "k=" << k << " d=" << d;
    }
}

// Causal: output frame t depends on input frames <= t only, and T is kept (stride 1).
TEST(ConvCausalPadding, OutputsDoNotSeeTheFuture) {
  Generator g(2);
  nn::Conv3d<double> c({.in = 2, .out = 3, .kernel = 3, .padding = {0, 1, 1}, .dilation = {2, 1, 1},
                        .temporal_padding = TemporalPadding::causal},
                       g);
  const Tensor<double> x = fec::randn<double>({1, 2, 8, 4, 4}, g);
  const Tensor<double> y = c(Var<double>(x)).value();
  ASSERT_EQ(y.shape(), (Shape{1, 3, 8, 4, 4}));
  for (index_t t = 0; t < 8; ++t) {
    Tensor<double> xf = x.clone();
    for (index_t ch = 0; ch < 2; ++ch)
      for (index_t h = 0; h < 4; ++h)
        for (index_t w = 0; w < 4; ++w) xf.at({0, ch, t, h, w}) += 1.0;
    const Tensor<double> yf = c(Var<double>(xf)).value();
    for (index_t u = 0; u < 8; ++u) {
      bool same = true;
      for (index_t co = 0; co < 3; ++co)
        for (index_t h = 0; h < 4; ++h)
          for (index_t w = 0; w < 4; ++w) same = same && yf.at({0, co, u, h, w}) == y.at({0, co, u, h, w});
      // frames u < t cannot see frame t; frames t, t+2, t+4 (dilation 2) do
      if (u < t) {
        EXPECT_TRUE(same) << "output frame " << u << " changed when input frame " << t << " did";
      } else if ((u - t) % 2 == 0 && u - t <= 4) {
        EXPECT_FALSE(same) << "frame " << u << " ignores frame " << t;
      }
    }
  }
}

TEST(ConvTransposeNdParity, MatchesTorch) {
  const std::string file = "nn/conv_transpose_nd.safetensors";
  const std::vector<std::pair<const char*, nn::ConvTransposeOptions<1>>> c1 = {
      {"1d_basic", {.in = 3, .out = 4, .kernel = 3}},
      {"1d_s2_groups", {.in = 4, .out = 6, .kernel = 3, .stride = 2, .padding = 1, .output_padding = 1, .groups = 2}},
      {"1d_dil_nobias", {.in = 2, .out = 3, .kernel = 2, .stride = 3, .bias = false, .dilation = 2}}};
  for (const auto& [name, opt] : c1) {
    Generator gen(7);
    nn::ConvTranspose1d<float> m(opt, gen);
    expect_matches_torch(m, FixtureCase(file, name), kRtol);
  }
  const std::vector<std::pair<const char*, nn::ConvTransposeOptions<3>>> c3 = {
      {"3d_basic", {.in = 2, .out = 3, .kernel = 3}},
      {"3d_grouped",
       {.in = 4, .out = 2, .kernel = {2, 3, 3}, .stride = {1, 2, 2}, .padding = {0, 1, 1}, .output_padding = {0, 1, 0},
        .groups = 2, .dilation = {2, 1, 1}}},
      {"3d_k144_nobias", {.in = 2, .out = 2, .kernel = {1, 4, 4}, .stride = {1, 2, 2}, .padding = {0, 1, 1}, .bias = false}}};
  for (const auto& [name, opt] : c3) {
    Generator gen(7);
    nn::ConvTranspose3d<float> m(opt, gen);
    expect_matches_torch(m, FixtureCase(file, name), kRtol);
  }
  // The functional forms with the fixture's tensors.
  const FixtureCase f1(file, "1d_s2_groups");
  EXPECT_TRUE(fec::testing::close_to_reference(
      fec::conv_transpose1d(Var<float>(f1["input"]), Var<float>(f1.state().at("weight")), Var<float>(f1.state().at("bias")),
                            {.stride = 2, .padding = 1, .output_padding = 1, .groups = 2})
          .value(),
      f1["output"], kRtol));
  const FixtureCase f3(file, "3d_k144_nobias");
  EXPECT_TRUE(fec::testing::close_to_reference(
      fec::conv_transpose3d(Var<float>(f3["input"]), Var<float>(f3.state().at("weight")), nullptr,
                            {.stride = {1, 2, 2}, .padding = {0, 1, 1}})
          .value(),
      f3["output"], kRtol));
}

TEST(ConvPaddingGradcheck, SameCausalAndTransposed) {
  Generator g(3);
  EXPECT_TRUE(gradcheck(  // odd total along W: the explicit pad path
      [](const std::vector<Var<double>>& v) {
        return fec::conv2d(v[0], v[1], v[2], {.padding = Padding::same, .dilation = {2, 1}});
      },
      {fec::randn<double>({2, 2, 5, 4}, g), fec::randn<double>({3, 2, 3, 2}, g), fec::randn<double>({3}, g)}));
  EXPECT_TRUE(gradcheck(
      [](const std::vector<Var<double>>& v) { return fec::conv1d(v[0], v[1], nullptr, {.padding = Padding::same}); },
      {fec::randn<double>({2, 2, 6}, g), fec::randn<double>({2, 2, 3}, g)}));
  EXPECT_TRUE(gradcheck(
      [](const std::vector<Var<double>>& v) {
        return fec::conv3d(v[0], v[1], v[2],
                           {.stride = {2, 1, 1}, .padding = {0, 1, 0}, .temporal_padding = TemporalPadding::causal});
      },
      {fec::randn<double>({1, 2, 5, 3, 3}, g), fec::randn<double>({2, 2, 3, 3, 1}, g), fec::randn<double>({2}, g)}));
  EXPECT_TRUE(gradcheck(
      [](const std::vector<Var<double>>& v) {
        return fec::conv_transpose1d(v[0], v[1], v[2], {.stride = 2, .padding = 1, .output_padding = 1, .groups = 2});
      },
      {fec::randn<double>({2, 4, 4}, g), fec::randn<double>({4, 3, 3}, g), fec::randn<double>({6}, g)}));
  EXPECT_TRUE(gradcheck(
      [](const std::vector<Var<double>>& v) {
        return fec::conv_transpose3d(v[0], v[1], v[2], {.stride = {1, 2, 2}, .padding = {0, 1, 0}, .dilation = {2, 1, 1}});
      },
      {fec::randn<double>({1, 2, 2, 3, 2}, g), fec::randn<double>({2, 3, 2, 3, 2}, g), fec::randn<double>({3}, g)}));
}

/// Gradient check of a conv module w.r.t. its input and parameters (as conv_test.cpp).
template <class M>
void expect_module_gradcheck(M& m, const Tensor<double>& x) {
  std::vector<Tensor<double>> inputs{x};
  for (const auto& [name, p] : nn::named_parameters<double>(m)) inputs.push_back(p.value().clone());
  EXPECT_TRUE(gradcheck(
      [&m](const std::vector<Var<double>>& v) {
        m.weight().var() = v[1];
        if (v.size() > 2) m.bias().var() = v[2];
        return m.forward(v[0]);
      },
      inputs));
}

TEST(ConvPaddingGradcheck, Modules) {
  Generator g(4);
  nn::Conv3d<double> causal({.in = 2, .out = 2, .kernel = {2, 2, 3}, .padding = Padding::same,
                             .temporal_padding = TemporalPadding::causal},
                            g);
  expect_module_gradcheck(causal, fec::randn<double>({1, 2, 3, 3, 4}, g));
  nn::Conv1d<double> same({.in = 2, .out = 3, .kernel = 4, .padding = Padding::same}, g);
  expect_module_gradcheck(same, fec::randn<double>({2, 2, 5}, g));
  nn::ConvTranspose1d<double> t1({.in = 2, .out = 2, .kernel = 3, .stride = 2}, g);
  expect_module_gradcheck(t1, fec::randn<double>({2, 2, 4}, g));
  nn::ConvTranspose3d<double> t3({.in = 2, .out = 2, .kernel = {1, 2, 2}, .stride = {1, 2, 2}, .bias = false}, g);
  expect_module_gradcheck(t3, fec::randn<double>({1, 2, 2, 2, 3}, g));
}

TEST(ConvTransposeNd, DefaultInitAndNames) {
  Generator g(5);
  nn::ConvTranspose3d<float> t({.in = 8, .out = 6, .kernel = {1, 3, 3}, .groups = 2}, g);
  EXPECT_EQ(t.weight().shape(), (Shape{8, 3, 1, 3, 3}));
  EXPECT_EQ(t.bias().shape(), (Shape{6}));
  const double bound = 1.0 / std::sqrt(3.0 * 9.0);  // fan_in = weight.size(1) * prod(kernel)
  for (index_t i = 0; i < t.weight().value().numel(); ++i) EXPECT_LE(std::abs(t.weight().value()[i]), bound);
  const auto sd = nn::state_dict<float>(t);
  EXPECT_TRUE(sd.count("weight") && sd.count("bias"));
  nn::ConvTranspose1d<float> t1({.in = 3, .out = 4, .kernel = 5}, g);
  EXPECT_EQ(t1(Var<float>(Tensor<float>::zeros({2, 3, 6}))).shape(), (Shape{2, 4, 10}));
}

TEST(ConvPaddingErrors, NameTheCallAndValues) {
  Generator g(6);
  EXPECT_TRUE(throws_with<fec::ValueError>(
      [&] { nn::Conv2d<float>({.in = 2, .out = 2, .kernel = 3, .stride = 2, .padding = Padding::same}, g); },
      {"Conv2d: padding='same' needs stride 1 (as torch), got stride (2, 2)"}));
  const Var<float> x(Tensor<float>::zeros({1, 2, 5})), w(Tensor<float>::zeros({2, 2, 3}));
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { fec::conv1d(x, w, nullptr, {.stride = 3, .padding = Padding::same}); },
                                           {"conv1d(): padding='same' needs stride 1", "got stride (3)"}));
  EXPECT_TRUE(throws_with<fec::ValueError>(
      [&] { nn::Conv2d<float>({.in = 2, .out = 2, .kernel = 3, .temporal_padding = TemporalPadding::causal}, g); },
      {"Conv2d: causal temporal padding pads the time dimension", "a 2-D convolution has none"}));
  EXPECT_TRUE(throws_with<fec::ValueError>(
      [&] {
        nn::Conv3d<float>({.in = 2, .out = 2, .kernel = 3, .padding = 1, .temporal_padding = TemporalPadding::causal}, g);
      },
      {"Conv3d: causal temporal padding replaces the temporal padding, so padding[0] must be 0, got padding (1, 1, 1)"}));
  nn::Conv3d<float> c({.in = 2, .out = 2, .kernel = 3, .padding = Padding::same}, g);
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { c(Var<float>(Tensor<float>::zeros({1, 2, 3, 3}))); },
                                           {"Conv3d::forward(): expected rank-5 input (N,C,D,H,W), got [1, 2, 3, 3]"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { c(Var<float>(Tensor<float>::zeros({1, 3, 3, 3, 3}))); },
                                           {"Conv3d::forward(): input [1, 3, 3, 3, 3] has 3 channels"}));
  nn::Conv3d<float> causal({.in = 2, .out = 2, .kernel = {2, 2, 2}, .padding = Padding::same,
                            .temporal_padding = TemporalPadding::causal},
                           g);  // asymmetric: the input is padded first, the error names it unpadded
  EXPECT_TRUE(throws_with<fec::ShapeError>(
      [&] { causal(Var<float>(Tensor<float>::zeros({1, 3, 3, 3, 3}))); },
      {"Conv3d::forward(): input [1, 3, 3, 3, 3] has 3 channels, weight [2, 2, 2, 2, 2] with groups=1 expects 2"}));
  nn::ConvTranspose3d<float> t({.in = 2, .out = 3, .kernel = 3}, g);
  EXPECT_TRUE(throws_with<fec::ShapeError>(
      [&] { t(Var<float>(Tensor<float>::zeros({1, 2, 4, 4}))); },
      {"ConvTranspose3d::forward(): expected rank-5 input (N,C,D,H,W), got [1, 2, 4, 4]"}));
  EXPECT_TRUE(throws_with<fec::ValueError>(
      [&] { nn::ConvTranspose1d<float>({.in = 2, .out = 2, .kernel = 3, .stride = 2, .output_padding = 2}, g); },
      {"ConvTranspose1d: output_padding must be >= 0 and smaller than stride or dilation"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>(
      [&] { fec::conv_transpose1d(Var<float>(Tensor<float>::zeros({1, 3, 4})), Var<float>(Tensor<float>::zeros({2, 2, 3}))); },
      {"conv_transpose1d(): input [1, 3, 4] has 3 channels, weight [2, 2, 3] expects 2"}));
}

}  // namespace FEC_TEST_UNIT

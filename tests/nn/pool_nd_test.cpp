// Tests of the 1-D and 3-D pooling front-ends (fec/ops/pooling.hpp, fec/nn/pooling.hpp)
// and of max pooling's indices (torch's return_indices=True): PyTorch parity from
// tests/data/nn/{pool_nd,pool_indices}.safetensors (tests/fixtures/gen_nn_resample.py),
// gradient checks in double, errors.
#include <gtest/gtest.h>

#include "conv_fixture_case.hpp"
#include "fec/nn/pooling.hpp"
#include "support/expect_error.hpp"
#include "support/gradcheck.hpp"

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
using fec::testing::throws_with;

constexpr double kRtol = 1e-5;  // as pool_test.cpp
const std::string kFile = "nn/pool_nd.safetensors";

TEST(PoolNdParity, MaxPool1dAnd3dMatchTorch) {
  nn::MaxPool1d<float> m1({.kernel = 2});
  expect_matches_torch(m1, FixtureCase(kFile, "max1d_k2"), kRtol);
  nn::MaxPool1d<float> m1b({.kernel = 3, .stride = 2, .padding = 1, .dilation = 2, .ceil_mode = true});
  expect_matches_torch(m1b, FixtureCase(kFile, "max1d_dil_ceil"), kRtol);
  nn::MaxPool3d<float> m3({.kernel = 2});
  expect_matches_torch(m3, FixtureCase(kFile, "max3d_k2"), kRtol);
  nn::MaxPool3d<float> m3b({.kernel = {1, 3, 3}, .stride = {1, 2, 2}, .padding = {0, 1, 1}});
  expect_matches_torch(m3b, FixtureCase(kFile, "max3d_133"), kRtol);
  nn::MaxPool3d<float> m3c({.kernel = 3, .stride = 2, .padding = 1, .dilation = {1, 2, 1}, .ceil_mode = true});
  expect_matches_torch(m3c, FixtureCase(kFile, "max3d_dil_ceil"), kRtol);
}

TEST(PoolNdParity, AvgPool1dAnd3dMatchTorch) {
  nn::AvgPool1d<float> a1({.kernel = 3, .stride = 2, .padding = 1});
  expect_matches_torch(a1, FixtureCase(kFile, "avg1d_k3s2p1"), kRtol);
  nn::AvgPool1d<float> a1b({.kernel = 2, .ceil_mode = true, .count_include_pad = false});
  expect_matches_torch(a1b, FixtureCase(kFile, "avg1d_ceil_exclude"), kRtol);
  nn::AvgPool3d<float> a3({.kernel = 2});
  expect_matches_torch(a3, FixtureCase(kFile, "avg3d_k2"), kRtol);
  nn::AvgPool3d<float> a3b({.kernel = {1, 3, 3}, .stride = {1, 2, 2}, .padding = {0, 1, 1}, .count_include_pad = false});
  expect_matches_torch(a3b, FixtureCase(kFile, "avg3d_133_exclude"), kRtol);
  nn::AvgPool3d<float> a3c({.kernel = 3, .stride = 2, .padding = 1, .ceil_mode = true, .divisor_override = 5});
  expect_matches_torch(a3c, FixtureCase(kFile, "avg3d_ceil_divisor"), kRtol);
}

TEST(PoolNdParity, FunctionalFormsMatchTorch) {
  const FixtureCase m(kFile, "max3d_133");
  EXPECT_TRUE(fec::testing::close_to_reference(
      fec::max_pool3d(Var<float>(m["input"]), {.kernel = {1, 3, 3}, .stride = {1, 2, 2}, .padding = {0, 1, 1}}).value(),
      m["output"], kRtol));
  const FixtureCase a(kFile, "avg1d_k3s2p1");
  EXPECT_TRUE(fec::testing::close_to_reference(
      fec::avg_pool1d(Var<float>(a["input"]), {.kernel = 3, .stride = 2, .padding = 1}).value(), a["output"], kRtol));
  const FixtureCase m1(kFile, "max1d_k2");
  EXPECT_TRUE(fec::testing::close_to_reference(fec::max_pool1d(Var<float>(m1["input"]), {.kernel = 2}).value(),
                                               m1["output"], kRtol));
  const FixtureCase a3(kFile, "avg3d_k2");
  EXPECT_TRUE(fec::testing::close_to_reference(fec::avg_pool3d(Var<float>(a3["input"]), {.kernel = 2}).value(),
                                               a3["output"], kRtol));
}

/// Indices as torch returns them (stored as exact floats) equal fec's, element by element.
void expect_indices(const std::vector<index_t>& actual, const Tensor<float>& expected) {
  ASSERT_EQ(static_cast<index_t>(actual.size()), expected.numel());
  for (index_t i = 0; i < expected.numel(); ++i)
    ASSERT_EQ(actual[i], static_cast<index_t>(expected[i])) << "index " << i;
}

TEST(MaxPoolIndices, MatchTorchReturnIndices) {
  const std::string file = "nn/pool_indices.safetensors";
  const FixtureCase c2(file, "2d_k3s2p1");
  const auto r2 = fec::max_pool2d_with_indices(Var<float>(c2["input"]), {.kernel = 3, .stride = 2, .padding = 1});
  EXPECT_TRUE(fec::testing::close_to_reference(r2.output.value(), c2["output"], kRtol));
  expect_indices(r2.indices, c2["indices"]);
  const FixtureCase c2b(file, "2d_ceil_dil");
  nn::MaxPool2d<float> pool({.kernel = {3, 2}, .stride = {2, 1}, .padding = {1, 1}, .dilation = {1, 2}, .ceil_mode = true});
  const auto r2b = pool.forward_with_indices(Var<float>(c2b["input"]));
  EXPECT_TRUE(fec::testing::close_to_reference(r2b.output.value(), c2b["output"], kRtol));
  expect_indices(r2b.indices, c2b["indices"]);
  const FixtureCase c1(file, "1d_k3s2p1");
  expect_indices(fec::max_pool1d_with_indices(Var<float>(c1["input"]), {.kernel = 3, .stride = 2, .padding = 1}).indices,
                 c1["indices"]);
  const FixtureCase c3(file, "3d_k2");
  expect_indices(fec::max_pool3d_with_indices(Var<float>(c3["input"]), {.kernel = 2}).indices, c3["indices"]);
}

// The indices address the input plane: reading the input there gives the output, and the
// output of the indexed call still differentiates like max_pool2d's.
TEST(MaxPoolIndices, AddressTheInputPlaneAndKeepTheGradient) {
  Generator g(1);
  const Tensor<double> x = fec::randn<double>({2, 3, 7, 6}, g);
  Var<double> xv = fec::param(x.clone());
  const auto r = fec::max_pool2d_with_indices(xv, {.kernel = 2, .stride = 2, .padding = 1});
  const Shape& ys = r.output.shape();
  ASSERT_EQ(ys, (Shape{2, 3, 4, 4}));
  for (index_t p = 0; p < 6; ++p)
    for (index_t o = 0; o < 16; ++o) {
      const index_t idx = r.indices[p * 16 + o];
      ASSERT_GE(idx, 0);
      ASSERT_LT(idx, 42);
      EXPECT_EQ(r.output.value()[p * 16 + o], x[p * 42 + idx]);
    }
  r.output.backward(Tensor<double>::ones(ys));
  const Var<double> plain = fec::max_pool2d(fec::param(x.clone()), {.kernel = 2, .stride = 2, .padding = 1});
  Var<double> xp = fec::param(x.clone());
  fec::max_pool2d(xp, {.kernel = 2, .stride = 2, .padding = 1}).backward(Tensor<double>::ones(ys));
  EXPECT_TRUE(fec::bitwise_equal(xv.grad(), xp.grad()));
  EXPECT_TRUE(fec::bitwise_equal(plain.value(), r.output.value()));
}

TEST(PoolNdGradcheck, FunctionalAndModules) {
  Generator g(2);
  EXPECT_TRUE(gradcheck([](const std::vector<Var<double>>& v) {
    return fec::max_pool1d(v[0], {.kernel = 3, .stride = 2, .padding = 1, .dilation = 2, .ceil_mode = true});
  }, {fec::randn<double>({2, 2, 9}, g)}));
  EXPECT_TRUE(gradcheck([](const std::vector<Var<double>>& v) {
    return fec::max_pool3d(v[0], {.kernel = {2, 3, 3}, .stride = {1, 2, 2}, .padding = {1, 1, 0}});
  }, {fec::randn<double>({1, 2, 3, 5, 4}, g)}));
  EXPECT_TRUE(gradcheck([](const std::vector<Var<double>>& v) {
    return fec::avg_pool1d(v[0], {.kernel = 3, .stride = 2, .padding = 1, .ceil_mode = true, .count_include_pad = false});
  }, {fec::randn<double>({2, 2, 8}, g)}));
  EXPECT_TRUE(gradcheck([](const std::vector<Var<double>>& v) {
    return fec::avg_pool3d(v[0], {.kernel = 3, .stride = 2, .padding = 1, .divisor_override = 7});
  }, {fec::randn<double>({1, 2, 4, 5, 3}, g)}));
  EXPECT_TRUE(gradcheck([](const std::vector<Var<double>>& v) {
    return fec::max_pool2d_with_indices(v[0], {.kernel = 3, .stride = 2, .padding = 1}).output;
  }, {fec::randn<double>({1, 2, 6, 5}, g)}));
  nn::MaxPool3d<double> mp({.kernel = {1, 2, 2}});
  nn::AvgPool1d<double> ap({.kernel = 2, .stride = 1});
  EXPECT_TRUE(gradcheck([&](const std::vector<Var<double>>& v) { return mp(v[0]); }, {fec::randn<double>({1, 2, 2, 4, 4}, g)}));
  EXPECT_TRUE(gradcheck([&](const std::vector<Var<double>>& v) { return ap(v[0]); }, {fec::randn<double>({2, 3, 5}, g)}));
}

TEST(PoolNdErrors, NameTheCallAndShapes) {
  nn::MaxPool3d<float> m3({.kernel = 2});
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { m3(Var<float>(Tensor<float>::zeros({1, 2, 4, 4}))); },
                                           {"MaxPool3d::forward(): expected rank-5 input (N,C,D,H,W), got [1, 2, 4, 4]"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>(
      [] { fec::max_pool1d(Var<float>(Tensor<float>::zeros({1, 1, 2})), {.kernel = 3}); },
      {"max_pool1d(): kernel (3) with dilation (1) is larger than the padded input (2)"}));
  EXPECT_TRUE(throws_with<fec::ValueError>([] { nn::MaxPool1d<float>({.kernel = 2, .padding = 2}); },
                                           {"MaxPool1d: padding (2) must be at most half the kernel size (2)"}));
  EXPECT_TRUE(throws_with<fec::ValueError>([] { nn::AvgPool3d<float>(fec::AvgPool3dFuncOptions{}); },
                                           {"AvgPool3d: kernel size must be given"}));
  EXPECT_TRUE(throws_with<fec::ValueError>([] { nn::AvgPool3d<float>({.kernel = 2, .divisor_override = 0}); },
                                           {"AvgPool3d: divisor_override must be non-zero"}));
  nn::AvgPool1d<float> a1({.kernel = 2});
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { a1(Var<float>(Tensor<float>::zeros({4, 8}))); },
                                           {"AvgPool1d::forward(): expected rank-3 input (N,C,L), got [4, 8]"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>(
      [] { fec::max_pool2d_with_indices(Var<float>(Tensor<float>::zeros({2, 2, 2})), {.kernel = 2}); },
      {"max_pool2d_with_indices(): expected rank-4 input (N,C,H,W), got [2, 2, 2]"}));
  EXPECT_TRUE(throws_with<fec::ValueError>([] { nn::MaxPool3d<float>({.kernel = {2, 2, 0}}); },
                                           {"MaxPool3d: kernel size must be >= 1, got (2, 2, 0)"}));
}

}  // namespace FEC_TEST_UNIT

// Tests of fec/nn/conv.hpp and fec/ops/conv.hpp (kernels/conv.hpp, kernels/im2col.hpp):
// PyTorch parity from tests/data/nn/conv_*.safetensors (tests/fixtures/gen_nn_conv.py),
// a direct-loop reference over random geometries, finite-difference gradient checks in
// double for the functional and module forms, default initialisation statistics, thread
// independence and error messages.
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "conv_fixture_case.hpp"
#include "fec/nn/conv.hpp"
#include "fec/nn/pooling.hpp"
#include "fec/nn/upsample.hpp"
#include "support/expect_error.hpp"
#include "support/gradcheck.hpp"
#include "support/threads.hpp"

namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

using fec::ExpandingArray;
using fec::Generator;
using fec::index_t;
using fec::Shape;
using fec::Tensor;
using fec::Var;
namespace nn = fec::nn;
using fec::testing::FixtureCase;
using fec::testing::expect_matches_torch;
using fec::testing::gradcheck;

// Float parity tolerance: 1e-5 relative to |reference| + RMS(reference) per element
// (close_to_reference in conv_fixture_case.hpp says why); references are exact (float64).
constexpr double kRtol = 1e-5;

template <std::size_t D>
struct ConvCase {
  const char* name;
  nn::ConvOptions<D> opt;
};

template <std::size_t D>
void check_conv_cases(const std::string& file, const std::vector<ConvCase<D>>& cases) {
  for (const auto& c : cases) {
    Generator gen(7);
    nn::ConvNd<D, float> m(c.opt, gen);
    expect_matches_torch(m, FixtureCase(file, c.name), kRtol);
  }
}

TEST(Conv1dParity, MatchesTorch) {
  check_conv_cases<1>("nn/conv_1d.safetensors",
                      {{"basic", {.in = 3, .out = 4, .kernel = 3}},
                       {"s2_p2_d2_g2", {.in = 4, .out = 6, .kernel = 3, .stride = 2, .padding = 2, .dilation = 2, .groups = 2}},
                       {"k1_nobias", {.in = 3, .out = 5, .kernel = 1, .bias = false}}});
}

TEST(Conv2dParity, MatchesTorch) {
  check_conv_cases<2>(
      "nn/conv_2d.safetensors",
      {{"basic3x3", {.in = 3, .out = 4, .kernel = 3, .padding = 1}},
       {"stem7x7s2", {.in = 3, .out = 8, .kernel = 7, .stride = 2, .padding = 3, .bias = false}},
       {"down1x1s2", {.in = 8, .out = 16, .kernel = 1, .stride = 2, .bias = false}},
       {"pointwise", {.in = 6, .out = 5, .kernel = 1}},
       {"grouped",
        {.in = 6, .out = 9, .kernel = {3, 2}, .stride = {2, 1}, .padding = {1, 0}, .dilation = {1, 2}, .groups = 3}},
       {"depthwise", {.in = 4, .out = 4, .kernel = 3, .padding = 1, .groups = 4}}});
}

TEST(Conv3dParity, MatchesTorch) {
  check_conv_cases<3>("nn/conv_3d.safetensors",
                      {{"spatial133", {.in = 3, .out = 4, .kernel = {1, 3, 3}, .padding = {0, 1, 1}}},
                       {"temporal311", {.in = 4, .out = 4, .kernel = {3, 1, 1}, .padding = {1, 0, 0}}},
                       {"down_s2", {.in = 3, .out = 6, .kernel = 3, .stride = 2, .padding = 1}},
                       {"grouped_dil",
                        {.in = 4,
                         .out = 6,
                         .kernel = {2, 3, 3},
                         .stride = {1, 2, 1},
                         .padding = {1, 0, 2},
                         .dilation = {2, 1, 2},
                         .groups = 2}}});
}

TEST(ConvTranspose2dParity, MatchesTorch) {
  const std::vector<std::pair<const char*, nn::ConvTransposeOptions<2>>> cases = {
      {"basic", {.in = 3, .out = 4, .kernel = 3}},
      {"s2_p1_op1", {.in = 4, .out = 3, .kernel = 3, .stride = 2, .padding = 1, .output_padding = 1}},
      {"grouped_dil",
       {.in = 4,
        .out = 6,
        .kernel = {3, 2},
        .stride = {2, 3},
        .padding = {1, 0},
        .output_padding = {1, 2},
        .groups = 2,
        .dilation = {2, 1}}},
      {"k4s2_nobias", {.in = 2, .out = 2, .kernel = 4, .stride = 2, .padding = 1, .bias = false}}};
  for (const auto& [name, opt] : cases) {
    Generator gen(7);
    nn::ConvTranspose2d<float> m(opt, gen);
    expect_matches_torch(m, FixtureCase("nn/conv_transpose2d.safetensors", name), kRtol);
  }
}

// The functional form with the fixture's tensors gives the module's result.
TEST(Conv2dParity, FunctionalMatchesTorch) {
  const FixtureCase c("nn/conv_2d.safetensors", "grouped");
  Var<float> x = fec::param(c["input"].clone());
  Var<float> w = fec::param(c.state().at("weight").clone()), b = fec::param(c.state().at("bias").clone());
  Var<float> y = fec::conv2d(x, w, b, {.stride = {2, 1}, .padding = {1, 0}, .dilation = {1, 2}, .groups = 3});
  EXPECT_TRUE(fec::testing::close_to_reference(y.value(), c["output"], kRtol));
  y.backward(c["grad_output"]);
  EXPECT_TRUE(fec::testing::close_to_reference(x.grad(), c["grad_input"], kRtol));
  EXPECT_TRUE(fec::testing::close_to_reference(w.grad(), c.param_grads().at("weight"), kRtol));
  EXPECT_TRUE(fec::testing::close_to_reference(b.grad(), c.param_grads().at("bias"), kRtol));
}

// ResNet-18 stem and a video U-Net block, as in gen_nn_conv.py (names are PyTorch's).
template <class T>
struct ResNetStem : nn::Module {
  nn::Conv2d<T> conv1, conv2, down;
  explicit ResNetStem(Generator& g)
      : conv1({.in = 3, .out = 8, .kernel = 7, .stride = 2, .padding = 3, .bias = false}, g),
        conv2({.in = 8, .out = 8, .kernel = 3, .padding = 1}, g),
        down({.in = 8, .out = 16, .kernel = 1, .stride = 2, .bias = false}, g) {}
  Var<T> forward(const Var<T>& x) const {
    Var<T> h = fec::max_pool2d(fec::relu(conv1(x)), {.kernel = 3, .stride = 2, .padding = 1});
    return fec::adaptive_avg_pool2d(down(fec::relu(conv2(h))), 1);
  }
  void visit(nn::Visitor<T>& v) {
    v.module("conv1", conv1);
    v.module("conv2", conv2);
    v.module("down", down);
  }
};

template <class T>
struct VideoBlock : nn::Module {
  nn::Conv3d<T> spatial, temporal, down;
  nn::Upsample<T> up{{.scale_factor = {1, 2, 2}}};
  explicit VideoBlock(Generator& g)
      : spatial({.in = 3, .out = 4, .kernel = {1, 3, 3}, .padding = {0, 1, 1}}, g),
        temporal({.in = 4, .out = 4, .kernel = {3, 1, 1}, .padding = {1, 0, 0}}, g),
        down({.in = 4, .out = 5, .kernel = 3, .stride = 2, .padding = 1}, g) {}
  Var<T> forward(const Var<T>& x) const {
    return fec::adaptive_avg_pool3d(down(up(temporal(fec::silu(spatial(x))))), {2, 1, 1});
  }
  void visit(nn::Visitor<T>& v) {
    v.module("spatial", spatial);
    v.module("temporal", temporal);
    v.module("down", down);
  }
};

TEST(ConvComposition, ResNetStemMatchesTorch) {
  Generator gen(3);
  ResNetStem<float> m(gen);
  expect_matches_torch(m, FixtureCase("nn/conv_composition.safetensors", "resnet_stem"), kRtol);
}

TEST(ConvComposition, VideoBlockMatchesTorch) {
  Generator gen(3);
  VideoBlock<float> m(gen);
  expect_matches_torch(m, FixtureCase("nn/conv_composition.safetensors", "video_block"), kRtol);
}

// ---- direct-loop reference over random geometries -------------------------------------

/// y[n, co, o...] = b[co] + sum over (ci in group, taps) w * x, by definition; x and w are
/// (N, C, D, H, W) and (C_out, C_in/g, kd, kh, kw).
Tensor<double> reference_conv3d(const Tensor<double>& x, const Tensor<double>& w, const Tensor<double>* b,
                                std::array<index_t, 3> s, std::array<index_t, 3> p, std::array<index_t, 3> d,
                                index_t groups) {
  const Shape& xs = x.shape();
  const Shape& ws = w.shape();
  const index_t cig = ws[1], cog = ws[0] / groups;
  std::array<index_t, 3> o{};
  for (int i = 0; i < 3; ++i) o[i] = (xs[2 + i] + 2 * p[i] - d[i] * (ws[2 + i] - 1) - 1) / s[i] + 1;
  Tensor<double> y = Tensor<double>::zeros({xs[0], ws[0], o[0], o[1], o[2]});
  for (index_t n = 0; n < xs[0]; ++n)
    for (index_t co = 0; co < ws[0]; ++co)
      for (index_t a = 0; a < o[0]; ++a)
        for (index_t bb = 0; bb < o[1]; ++bb)
          for (index_t c = 0; c < o[2]; ++c) {
            double acc = b ? (*b)[co] : 0.0;
            for (index_t ci = 0; ci < cig; ++ci)
              for (index_t ka = 0; ka < ws[2]; ++ka)
                for (index_t kb = 0; kb < ws[3]; ++kb)
                  for (index_t kc = 0; kc < ws[4]; ++kc) {
                    const index_t i0 = a * s[0] - p[0] + ka * d[0], i1 = bb * s[1] - p[1] + kb * d[1],
                                  i2 = c * s[2] - p[2] + kc * d[2];
                    if (i0 < 0 || i0 >= xs[2] || i1 < 0 || i1 >= xs[3] || i2 < 0 || i2 >= xs[4]) continue;
                    acc += w.at({co, ci, ka, kb, kc}) * x.at({n, (co / cog) * cig + ci, i0, i1, i2});
                  }
            y.at({n, co, a, bb, c}) = acc;
          }
  return y;
}

TEST(Conv3d, MatchesDirectLoopsOnRandomGeometries) {
  std::mt19937_64 rng(11);
  auto pick = [&](index_t lo, index_t hi) { return std::uniform_int_distribution<index_t>(lo, hi)(rng); };
  Generator gen(5);
  int tested = 0;
  for (int trial = 0; trial < 60; ++trial) {
    const index_t groups = pick(1, 3), cig = pick(1, 3), cog = pick(1, 3);
    std::array<index_t, 3> in{}, k{}, s{}, p{}, d{};
    for (int i = 0; i < 3; ++i) {
      in[i] = pick(1, 7);
      k[i] = pick(1, 3);
      s[i] = pick(1, 3);
      p[i] = pick(0, 2);
      d[i] = pick(1, 2);
    }
    bool fits = true;
    for (int i = 0; i < 3; ++i) fits = fits && in[i] + 2 * p[i] >= d[i] * (k[i] - 1) + 1;
    if (!fits) continue;
    const index_t batch = pick(1, 3);
    const Tensor<double> x = fec::randn<double>({batch, groups * cig, in[0], in[1], in[2]}, gen);
    const Tensor<double> w = fec::randn<double>({groups * cog, cig, k[0], k[1], k[2]}, gen);
    const Tensor<double> b = fec::randn<double>({groups * cog}, gen);
    const bool with_bias = trial % 2 == 0;
    const Var<double> bv(b);
    const Var<double> y = fec::conv3d(Var<double>(x), Var<double>(w), with_bias ? &bv : nullptr,
                                      {.stride = s, .padding = p, .dilation = d, .groups = groups});
    const Tensor<double> ref = reference_conv3d(x, w, with_bias ? &b : nullptr, s, p, d, groups);
    ASSERT_TRUE(fec::testing::allclose(y.value(), ref, 1e-12)) << "trial " << trial;
    ++tested;
  }
  EXPECT_GT(tested, 30);
}

// A plane whose column buffer exceeds the forward's cache block is lowered in several
// blocks of output rows; the result must not depend on that.
TEST(Conv2d, LargePlaneLoweredInBlocksMatchesDirectLoops) {
  Generator gen(6);
  const Tensor<double> x = fec::randn<double>({2, 16, 61, 64}, gen);
  const Tensor<double> w = fec::randn<double>({3, 16, 3, 3}, gen), b = fec::randn<double>({3}, gen);
  const Var<double> wv(w), bv(b);
  for (index_t stride : {1, 2}) {
    const auto g = fec::ops::detail::conv_geometry<2>(x.shape(), w.shape(), {.stride = stride, .padding = 1}, "test");
    ASSERT_LT(fec::kernels::rows_per_block<double>(g), fec::kernels::output_rows(g)) << "not blocked";
    const Var<double> y = fec::conv2d(Var<double>(x), wv, bv, {.stride = stride, .padding = 1});
    const Tensor<double> ref = reference_conv3d(x.reshape({2, 16, 1, 61, 64}), w.reshape({3, 16, 1, 3, 3}), &b,
                                                {1, stride, stride}, {0, 1, 1}, {1, 1, 1}, 1);
    EXPECT_TRUE(fec::testing::allclose(y.value(), ref.reshape(y.shape()), 1e-12)) << "stride " << stride;
  }
}

// ---- backward workspace: blocks of output positions under conv_workspace_limit() -----

/// Restores the workspace limit when a test ends, however it ends.
struct WorkspaceLimit {
  std::size_t before = fec::conv_workspace_limit();
  explicit WorkspaceLimit(std::size_t bytes) { fec::set_conv_workspace_limit(bytes); }
  ~WorkspaceLimit() { fec::set_conv_workspace_limit(before); }
};

template <class T, class Op>
std::vector<Tensor<T>> conv_grads(const Tensor<T>& x, const Tensor<T>& w, const Tensor<T>& b, const Tensor<T>& gy,
                                  Op op) {
  const Var<T> xv = fec::param(x.clone()), wv = fec::param(w.clone()), bv = fec::param(b.clone());
  const Var<T> y = op(xv, wv, bv);
  y.backward(gy);
  return {y.value(), xv.grad(), wv.grad(), bv.grad()};
}

// A conv3d plane whose column buffer is 16.6 MiB per sample (double): under a 1 MiB limit
// the backward lowers it in blocks of output positions (rows cut mid-way), each worker's
// workspace stays under the limit, and the gradients equal the one-block ones up to the
// order of their sums (1e-12 relative in double). conv_transpose2d's forward (this
// backward-data) and its own gradients too.
// The bound is asserted on conv_backward_plan(), which sizes every buffer conv_backward
// allocates, and on the allocator's peak counter around the two runs.
TEST(ConvBackward, LargePlaneWorkspaceStaysUnderTheLimitAndGradientsMatch) {
  Generator gen(21);
  const Tensor<double> x = fec::randn<double>({2, 8, 6, 40, 40}, gen), w = fec::randn<double>({4, 8, 3, 3, 3}, gen);
  const Tensor<double> b = fec::randn<double>({4}, gen), gy = fec::randn<double>({2, 4, 6, 40, 40}, gen);
  auto conv = [](const Var<double>& xv, const Var<double>& wv, const Var<double>& bv) {
    return fec::conv3d(xv, wv, bv, {.padding = 1});
  };
  const auto g = fec::ops::detail::conv_geometry<3>(x.shape(), w.shape(), {.padding = 1}, "test");
  const std::size_t limit = std::size_t{1} << 20;
  const auto whole = fec::kernels::conv_backward_plan<double>(g, true, std::size_t{1} << 40);
  ASSERT_EQ(whole.block, g.out_plane());
  ASSERT_GT(whole.column_bytes, 15 * limit);  // the unbounded buffer: the whole plane, 15.8 MiB
  const auto plan = fec::kernels::conv_backward_plan<double>(g, true, limit);
  EXPECT_LT(plan.block, g.out_plane());
  EXPECT_NE(plan.block % g.out[2], 0) << "blocks should also cut rows";
  EXPECT_LE(plan.column_bytes + plan.partial_bytes, limit);
  EXPECT_LE(plan.workspace_bytes(), static_cast<std::size_t>(fec::num_threads()) * limit);
  EXPECT_EQ(plan.partial_bytes, std::size_t{4 * 8 * 27} * sizeof(double));

  std::vector<Tensor<double>> one, blocked;
  std::size_t peak_one = 0, peak_blocked = 0;  // peak live bytes above what lived before
  {
    const WorkspaceLimit big(whole.column_bytes + whole.partial_bytes);
    fec::reset_peak_memory();
    const std::size_t before = fec::memory_stats().live_bytes;
    one = conv_grads(x, w, b, gy, conv);
    peak_one = fec::memory_stats().peak_bytes - before;
  }
  {
    const WorkspaceLimit small(limit);
    fec::reset_peak_memory();
    const std::size_t before = fec::memory_stats().live_bytes;
    blocked = conv_grads(x, w, b, gy, conv);
    peak_blocked = fec::memory_stats().peak_bytes - before;
  }
  for (std::size_t i = 0; i < one.size(); ++i)
    EXPECT_TRUE(fec::testing::allclose(blocked[i], one[i], 1e-12, 1e-12)) << "tensor " << i;
  // The whole-plane column buffer (a 16 MiB bucket) is gone; what is left is each worker's
  // block under the 1 MiB limit.
  std::printf("conv3d backward peak live bytes above the inputs: one block %zu, under a 1 MiB limit %zu\n",
              peak_one, peak_blocked);
  EXPECT_GE(peak_one, peak_blocked + 12 * limit);

  // conv_transpose2d: its forward is the backward-data pass, its weight gradient the
  // backward-weight pass (input and output gradient swapped).
  const Tensor<double> xt = fec::randn<double>({3, 6, 45, 47}, gen), wt = fec::randn<double>({6, 5, 4, 4}, gen);
  const Tensor<double> bt = fec::randn<double>({5}, gen), gyt = fec::randn<double>({3, 5, 90, 94}, gen);
  auto tconv = [](const Var<double>& xv, const Var<double>& wv, const Var<double>& bv) {
    return fec::conv_transpose2d(xv, wv, bv, {.stride = 2, .padding = 1});
  };
  const auto gt = fec::ops::detail::conv_transpose_geometry<2>(xt.shape(), wt.shape(), {.stride = 2, .padding = 1}, "test");
  const std::size_t tlimit = 64 << 10;
  EXPECT_LT(fec::kernels::conv_backward_plan<double>(gt, false, tlimit).block, gt.out_plane());
  std::vector<Tensor<double>> tone, tblocked;
  {
    const WorkspaceLimit big(std::size_t{1} << 30);
    tone = conv_grads(xt, wt, bt, gyt, tconv);
  }
  {
    const WorkspaceLimit small(tlimit);
    tblocked = conv_grads(xt, wt, bt, gyt, tconv);
  }
  for (std::size_t i = 0; i < tone.size(); ++i)
    EXPECT_TRUE(fec::testing::allclose(tblocked[i], tone[i], 1e-12, 1e-12)) << "transposed, tensor " << i;
}

// Float: the blocked sums stay within 1e-5 of |reference| + RMS(reference) (a different
// summation order, not different arithmetic; measured 1.6e-6 on the weight gradient).
TEST(ConvBackward, BlockedFloatGradientsMatchOneBlock) {
  Generator gen(22);
  const Tensor<float> x = fec::randn<float>({3, 16, 50, 61}, gen), w = fec::randn<float>({8, 16, 3, 3}, gen);
  const Tensor<float> b = fec::randn<float>({8}, gen), gy = fec::randn<float>({3, 8, 25, 31}, gen);
  auto conv = [](const Var<float>& xv, const Var<float>& wv, const Var<float>& bv) {
    return fec::conv2d(xv, wv, bv, {.stride = 2, .padding = 1});
  };
  std::vector<Tensor<float>> one, blocked;
  {
    const WorkspaceLimit big(std::size_t{1} << 30);
    one = conv_grads(x, w, b, gy, conv);
  }
  {
    const WorkspaceLimit small(48 << 10);  // 144 positions' columns: the 256-position floor
    blocked = conv_grads(x, w, b, gy, conv);
  }
  for (std::size_t i = 0; i < one.size(); ++i)
    EXPECT_TRUE(fec::testing::close_to_reference(blocked[i], one[i], 1e-5)) << "tensor " << i;
}

TEST(ConvBackward, WorkspaceLimitMustBePositive) {
  EXPECT_TRUE(fec::testing::throws_with<fec::ValueError>([] { fec::set_conv_workspace_limit(0); },
                                                         {"set_conv_workspace_limit()", "bytes must be >= 1", "0"}));
  EXPECT_EQ(fec::conv_workspace_limit(), fec::kDefaultConvWorkspaceBytes);
}

// ---- gradient checks in double -------------------------------------------------------

TEST(ConvGradcheck, Conv1dFunctional) {
  Generator g(1);
  EXPECT_TRUE(gradcheck(
      [](const std::vector<Var<double>>& v) {
        return fec::conv1d(v[0], v[1], v[2], {.stride = 2, .padding = 2, .dilation = 2, .groups = 2});
      },
      {fec::randn<double>({2, 4, 9}, g), fec::randn<double>({6, 2, 3}, g), fec::randn<double>({6}, g)}));
}

TEST(ConvGradcheck, Conv2dFunctionalGeometries) {
  Generator g(2);
  EXPECT_TRUE(gradcheck(
      [](const std::vector<Var<double>>& v) { return fec::conv2d(v[0], v[1], v[2], {.padding = 1}); },
      {fec::randn<double>({2, 3, 5, 4}, g), fec::randn<double>({4, 3, 3, 3}, g), fec::randn<double>({4}, g)}));
  EXPECT_TRUE(gradcheck(  // strided 1x1 (ResNet downsample), no bias
      [](const std::vector<Var<double>>& v) { return fec::conv2d(v[0], v[1], nullptr, {.stride = 2}); },
      {fec::randn<double>({2, 4, 5, 5}, g), fec::randn<double>({3, 4, 1, 1}, g)}));
  EXPECT_TRUE(gradcheck(  // pointwise: the direct GEMM path
      [](const std::vector<Var<double>>& v) { return fec::conv2d(v[0], v[1], v[2], {.groups = 2}); },
      {fec::randn<double>({3, 4, 3, 2}, g), fec::randn<double>({6, 2, 1, 1}, g), fec::randn<double>({6}, g)}));
  EXPECT_TRUE(gradcheck(
      [](const std::vector<Var<double>>& v) {
        return fec::conv2d(v[0], v[1], v[2], {.stride = {2, 1}, .padding = {1, 2}, .dilation = {1, 2}, .groups = 3});
      },
      {fec::randn<double>({2, 6, 7, 5}, g), fec::randn<double>({3, 2, 3, 2}, g), fec::randn<double>({3}, g)}));
}

TEST(ConvGradcheck, Conv3dFunctional) {
  Generator g(3);
  EXPECT_TRUE(gradcheck(
      [](const std::vector<Var<double>>& v) {
        return fec::conv3d(v[0], v[1], v[2], {.stride = {1, 2, 2}, .padding = {1, 0, 1}, .dilation = {2, 1, 1}});
      },
      {fec::randn<double>({2, 2, 4, 5, 4}, g), fec::randn<double>({3, 2, 2, 3, 3}, g), fec::randn<double>({3}, g)}));
}

TEST(ConvGradcheck, ConvTranspose2dFunctional) {
  Generator g(4);
  EXPECT_TRUE(gradcheck(
      [](const std::vector<Var<double>>& v) {
        return fec::conv_transpose2d(v[0], v[1], v[2],
                                     {.stride = {2, 3}, .padding = {1, 0}, .output_padding = {1, 2}, .groups = 2});
      },
      {fec::randn<double>({2, 4, 3, 3}, g), fec::randn<double>({4, 3, 3, 2}, g), fec::randn<double>({6}, g)}));
}

/// Gradient check of a module in double with respect to its input and every parameter:
/// the parameters' leaves are swapped for the checker's Vars.
template <class M>
void expect_module_gradcheck(M& m, const Tensor<double>& x) {
  std::vector<Tensor<double>> inputs{x};
  auto params = nn::named_parameters<double>(m);
  for (const auto& [name, p] : params) inputs.push_back(p.value().clone());
  EXPECT_TRUE(gradcheck(
      [&m](const std::vector<Var<double>>& v) {
        m.weight().var() = v[1];
        if (v.size() > 2) m.bias().var() = v[2];
        return m.forward(v[0]);
      },
      inputs));
}

TEST(ConvGradcheck, Modules) {
  Generator g(5);
  nn::Conv1d<double> c1({.in = 2, .out = 3, .kernel = 3, .padding = 1}, g);
  expect_module_gradcheck(c1, fec::randn<double>({2, 2, 6}, g));
  nn::Conv2d<double> c2({.in = 4, .out = 2, .kernel = 3, .stride = 2, .groups = 2}, g);
  expect_module_gradcheck(c2, fec::randn<double>({2, 4, 6, 5}, g));
  nn::Conv3d<double> c3({.in = 2, .out = 2, .kernel = {3, 1, 1}, .padding = {1, 0, 0}, .bias = false}, g);
  expect_module_gradcheck(c3, fec::randn<double>({1, 2, 4, 3, 3}, g));
  nn::ConvTranspose2d<double> ct({.in = 3, .out = 2, .kernel = 3, .stride = 2, .padding = 1, .output_padding = 1}, g);
  expect_module_gradcheck(ct, fec::randn<double>({2, 3, 3, 2}, g));
}

// ---- initialisation -----------------------------------------------------------------

template <class T>
void expect_uniform_within(const Tensor<T>& t, double bound) {
  double sum = 0, sq = 0, worst = 0;
  for (index_t i = 0; i < t.numel(); ++i) {
    sum += t[i];
    sq += double(t[i]) * t[i];
    worst = std::max(worst, std::abs(double(t[i])));
  }
  const double n = static_cast<double>(t.numel()), mean = sum / n, var = sq / n - mean * mean;
  EXPECT_LE(worst, bound);
  EXPECT_GT(worst, 0.9 * bound);  // the draws fill the interval
  EXPECT_NEAR(mean, 0.0, 4 * bound / std::sqrt(3 * n));
  EXPECT_NEAR(var, bound * bound / 3, 0.1 * bound * bound / 3);  // U(-b, b) has variance b^2/3
}

TEST(ConvInit, PyTorchDefaultBounds) {
  Generator g(42);
  nn::Conv2d<float> c2({.in = 16, .out = 32, .kernel = 3}, g);  // fan_in 16*9
  EXPECT_EQ(c2.weight().shape(), (Shape{32, 16, 3, 3}));
  expect_uniform_within(c2.weight().value(), 1.0 / 12.0);
  nn::Conv2d<float> big_bias({.in = 4, .out = 2000, .kernel = 1}, g);  // enough bias draws for statistics
  expect_uniform_within(big_bias.bias().value(), 0.5);
  nn::Conv3d<float> c3({.in = 8, .out = 16, .kernel = {1, 3, 3}, .groups = 2}, g);  // fan_in 4*9
  EXPECT_EQ(c3.weight().shape(), (Shape{16, 4, 1, 3, 3}));
  expect_uniform_within(c3.weight().value(), 1.0 / 6.0);
  nn::Conv1d<float> c1({.in = 10, .out = 64, .kernel = 5, .bias = false}, g);  // fan_in 50
  expect_uniform_within(c1.weight().value(), 1.0 / std::sqrt(50.0));
  EXPECT_FALSE(c1.bias().defined());
  nn::ConvTranspose2d<float> ct({.in = 64, .out = 8, .kernel = 3, .groups = 2}, g);  // weight [64, 4, 3, 3], fan_in 36
  EXPECT_EQ(ct.weight().shape(), (Shape{64, 4, 3, 3}));
  expect_uniform_within(ct.weight().value(), 1.0 / 6.0);
  EXPECT_EQ(ct.bias().shape(), (Shape{8}));
  // Same seed, same weights.
  Generator a(9), b(9);
  EXPECT_TRUE(fec::bitwise_equal(nn::Conv2d<float>({.in = 3, .out = 4, .kernel = 3}, a).weight().value(),
                                 nn::Conv2d<float>({.in = 3, .out = 4, .kernel = 3}, b).weight().value()));
}

TEST(ConvModule, StateNamesAndCopies) {
  Generator g(1);
  nn::Conv2d<float> c({.in = 3, .out = 4, .kernel = 3}, g);
  const auto sd = nn::state_dict<float>(c);
  ASSERT_EQ(sd.size(), 2u);
  EXPECT_TRUE(sd.count("weight") && sd.count("bias"));
  nn::Conv2d<float> copy = c;  // deep copy
  copy.weight().mutable_value()[0] += 1.0f;
  EXPECT_NE(copy.weight().value()[0], c.weight().value()[0]);
}

// ---- threads and determinism --------------------------------------------------------

TEST(ConvThreads, SameResultWithOneOrMoreThreads) {
  FEC_SKIP_WITHOUT_TWO_THREADS();
  Generator g(8);
  const Tensor<float> x = fec::randn<float>({4, 3, 9, 8}, g), gy = fec::randn<float>({4, 5, 5, 4}, g);
  nn::Conv2d<float> c({.in = 3, .out = 5, .kernel = 3, .stride = 2, .padding = 1}, g);
  const int before = fec::num_threads();
  auto run = [&](int threads) {
    fec::set_num_threads(threads);
    nn::zero_grad<float>(c);
    Var<float> xv = fec::param(x.clone());
    Var<float> y = c(xv);
    y.backward(gy);
    return std::vector<Tensor<float>>{y.value(), xv.grad(), c.weight().grad(), c.bias().grad()};
  };
  const auto one = run(1), two = run(2), two_again = run(2);
  fec::set_num_threads(before);
  for (std::size_t i = 0; i < one.size(); ++i) {  // weight and bias gradients included
    EXPECT_TRUE(fec::bitwise_equal(two[i], one[i])) << "tensor " << i;
    EXPECT_TRUE(fec::bitwise_equal(two[i], two_again[i])) << "tensor " << i;
  }
}

TEST(ConvNoGrad, RecordsNothing) {
  Generator g(8);
  nn::Conv2d<float> c({.in = 2, .out = 2, .kernel = 3}, g);
  fec::NoGradGuard ng;
  const Var<float> y = c(Var<float>(fec::randn<float>({1, 2, 4, 4}, g)));
  EXPECT_FALSE(y.requires_grad());
  EXPECT_TRUE(y.is_leaf());
}

// Inference keeps the module's packed weights (kernels::PackedLhsCache): the same bits as a
// call that packs them itself, one packed copy across calls, and a weight change (an optimizer
// step, load_state_dict, any write bumps the storage version) is followed, never a stale copy.
TEST(ConvNoGrad, KeepsThePackedWeightsAndFollowsTheirChanges) {
  Generator g(12);
  nn::Conv2d<float> c({.in = 8, .out = 16, .kernel = 3, .padding = 1}, g);
  const Var<float> x(fec::randn<float>({2, 8, 12, 12}, g));
  const auto packs = [] { return fec::kernels::gemm_isa() != fec::kernels::GemmIsa::portable; };
  const Tensor<float> trained = c(x).value();  // the weight needs a gradient: packed per call, not kept
  EXPECT_EQ(c.packed_weight_bytes(), 0u);
  Tensor<float> first, again;
  {
    fec::NoGradGuard ng;
    first = c(x).value();
    const std::size_t kept = c.packed_weight_bytes();
    EXPECT_EQ(kept > 0, packs());
    again = c(x).value();
    EXPECT_EQ(c.packed_weight_bytes(), kept);
  }
  EXPECT_TRUE(fec::bitwise_equal(first, trained));
  EXPECT_TRUE(fec::bitwise_equal(again, trained));
  // Change the weights in place: the next inference call must use the new ones.
  c.weight().mutable_value()[5] += 0.5f;
  const Tensor<float> changed_trained = c(x).value();
  EXPECT_FALSE(fec::bitwise_equal(changed_trained, trained));
  {
    fec::NoGradGuard ng;
    EXPECT_TRUE(fec::bitwise_equal(c(x).value(), changed_trained));
  }
  // A frozen module (no gradient for its weight) keeps them with grad mode on too.
  nn::Conv2d<float> frozen = c;
  for (auto& p : nn::parameters<float>(frozen)) p.set_requires_grad(false);
  EXPECT_TRUE(fec::bitwise_equal(frozen(x).value(), changed_trained));
  EXPECT_EQ(frozen.packed_weight_bytes() > 0, packs());
}

// ---- errors ---------------------------------------------------------------------------

using fec::testing::expect_error;

TEST(ConvErrors, NameTheCallAndShapes) {
  Generator g(1);
  nn::Conv2d<float> c({.in = 3, .out = 4, .kernel = 3}, g);
  expect_error<fec::ShapeError>([&] { c(Var<float>(Tensor<float>::zeros({2, 3}))); },
                                "Conv2d::forward(): expected rank-4 input (N,C,H,W), got [2, 3]");
  expect_error<fec::ShapeError>([&] { c(Var<float>(Tensor<float>::zeros({1, 5, 8, 8}))); },
                                "Conv2d::forward(): input [1, 5, 8, 8] has 5 channels, weight [4, 3, 3, 3] with groups=1 expects 3");
  expect_error<fec::ShapeError>([&] { c(Var<float>(Tensor<float>::zeros({1, 3, 2, 8}))); },
                                "Conv2d::forward(): kernel (3, 3) with dilation (1, 1) is larger than the padded input (2, 8)");
  expect_error<fec::ValueError>([&] { nn::Conv2d<float>({.in = 6, .out = 4, .kernel = 3, .groups = 4}, g); },
                                "Conv2d: groups=4 must be >= 1 and divide in=6 and out=4");
  expect_error<fec::ValueError>([&] { nn::Conv3d<float>({.in = 2, .out = 2}, g); }, "Conv3d: kernel size must be given");
  expect_error<fec::ValueError>([&] { nn::Conv1d<float>({.in = 2, .out = 2, .kernel = 3, .stride = 0}, g); },
                                "Conv1d: stride must be >= 1, got (0)");
  nn::Conv3d<float> c3({.in = 2, .out = 2, .kernel = 1}, g);
  expect_error<fec::ShapeError>([&] { c3(Var<float>(Tensor<float>::zeros({1, 2, 3, 3}))); },
                                "Conv3d::forward(): expected rank-5 input (N,C,D,H,W), got [1, 2, 3, 3]");
  const Var<float> x(Tensor<float>::zeros({1, 4, 5, 5})), w(Tensor<float>::zeros({6, 2, 3, 3}));
  expect_error<fec::ValueError>([&] { fec::conv2d(x, w, nullptr, {.groups = 4}); },
                                "conv2d(): groups=4 does not divide the weight's 6 output channels");
  expect_error<fec::ShapeError>([&] { fec::conv2d(x, w, Var<float>(Tensor<float>::zeros({5})), {.groups = 2}); },
                                "conv2d(): bias must be [6], got [5]");
  expect_error<fec::ShapeError>([&] { fec::conv1d(x, w); }, "conv1d(): expected rank-3 input (N,C,L), got [1, 4, 5, 5]");
  expect_error<fec::ValueError>(
      [&] { nn::ConvTranspose2d<float>({.in = 2, .out = 2, .kernel = 3, .stride = 2, .output_padding = 2}, g); },
      "ConvTranspose2d: output_padding must be >= 0 and smaller than stride or dilation");
  nn::ConvTranspose2d<float> ct({.in = 2, .out = 3, .kernel = 3}, g);
  expect_error<fec::ShapeError>([&] { ct(Var<float>(Tensor<float>::zeros({1, 3, 4, 4}))); },
                                "ConvTranspose2d::forward(): input [1, 3, 4, 4] has 3 channels, weight [2, 3, 3, 3] expects 2");
  expect_error<fec::ValueError>([] { (void)ExpandingArray<2>{1, 2, 3}; }, "ExpandingArray: expected 1 or 2 sizes, got 3");
}

}  // namespace FEC_TEST_UNIT

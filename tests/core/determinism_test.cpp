// tests/core/determinism_test.cpp: the reproducibility promises of DESIGN.md: the same
// seeded computation gives bitwise-equal values and gradients, and (with OpenMP) results
// do not depend on the thread count, because every output element is computed by one
// thread in a fixed order (and reductions such as conv weight gradients sum in an order
// fixed by the shapes). parallel_for's partition itself is checked here too. Thread-count
// comparisons skip without a second thread (support/threads.hpp) instead of comparing a
// run with itself.
#include <gtest/gtest.h>

#include <algorithm>
#include <iostream>
#include <mutex>
#include <utility>

#include "fec/core.hpp"
#include "fec/ops/conv.hpp"
#include "support/threads.hpp"

namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

using fec::Tensor;
using fec::Var;

struct MlpResult {
  std::vector<Tensor<float>> values;  // loss, logits
  std::vector<Tensor<float>> grads;   // every parameter
};

/// A seeded two-layer MLP classifier: forward (linear, relu, matmul, softmax, reductions)
/// and backward. Sizes chosen so the kernels split across threads when there are several.
MlpResult run_mlp(std::uint64_t seed, fec::index_t batch, fec::index_t in, fec::index_t hidden) {
  fec::Generator g(seed);
  const fec::index_t classes = 10;
  Var<float> w1 = fec::param(fec::randn<float>({hidden, in}, g, 0, 0.1));
  Var<float> b1 = fec::param(fec::randn<float>({hidden}, g, 0, 0.1));
  Var<float> w2 = fec::param(fec::randn<float>({hidden, classes}, g, 0, 0.1));
  const Var<float> x(fec::randn<float>({batch, in}, g));
  Tensor<float> onehot = Tensor<float>::zeros({batch, classes});
  for (fec::index_t i = 0; i < batch; ++i) onehot.at({i, g.integer(0, classes - 1)}) = 1;
  const Var<float> h = fec::relu(fec::linear(x, w1, b1));
  const Var<float> logits = fec::matmul(h, w2);
  const Var<float> p = fec::softmax(logits, -1);
  const Var<float> nll = -fec::mean(fec::sum(fec::log_softmax(logits, 1) * Var<float>(onehot), {1}));
  const Var<float> loss = nll + fec::var(h) * 0.1f + fec::mean(fec::max(p, 1)) +
                          fec::sum(fec::tanh(h) * fec::exp(-h)) / float(batch * hidden);
  loss.backward();
  return {{loss.value(), logits.value()}, {w1.grad(), b1.grad(), w2.grad()}};
}

::testing::AssertionResult all_bitwise_equal(const std::vector<Tensor<float>>& a, const std::vector<Tensor<float>>& b) {
  if (a.size() != b.size()) return ::testing::AssertionFailure() << "different counts";
  for (std::size_t i = 0; i < a.size(); ++i)
    if (!fec::bitwise_equal(a[i], b[i])) {
      double worst = 0;
      for (fec::index_t k = 0; k < std::min(a[i].numel(), b[i].numel()); ++k)
        worst = std::max(worst, std::abs(double(a[i][k]) - double(b[i][k])));
      return ::testing::AssertionFailure() << "tensor " << i << " differs (max |diff| " << worst << ")";
    }
  return ::testing::AssertionSuccess();
}

TEST(Determinism, SameSeedGivesBitwiseEqualValuesAndGradients) {
  const MlpResult a = run_mlp(7, 64, 32, 48), b = run_mlp(7, 64, 32, 48);
  EXPECT_TRUE(all_bitwise_equal(a.values, b.values));
  EXPECT_TRUE(all_bitwise_equal(a.grads, b.grads));
  const MlpResult c = run_mlp(8, 64, 32, 48);
  EXPECT_FALSE(fec::bitwise_equal(a.values[0], c.values[0]));  // the seed matters
}

using fec::testing::with_threads;

TEST(Determinism, ParallelForPartitionIsFixedAndContiguous) {
  FEC_SKIP_WITHOUT_TWO_THREADS();
  std::vector<std::pair<fec::index_t, fec::index_t>> ranges;
  std::mutex mu;
  auto record = [&](fec::index_t lo, fec::index_t hi) {
    std::lock_guard<std::mutex> lock(mu);
    ranges.emplace_back(lo, hi);
  };
  with_threads(2, [&] {
    fec::parallel_for(0, 1000, 10, record);
    return 0;
  });
  std::sort(ranges.begin(), ranges.end());
  EXPECT_EQ(ranges, (std::vector<std::pair<fec::index_t, fec::index_t>>{{0, 500}, {500, 1000}}));
  ranges.clear();
  with_threads(2, [&] {
    fec::parallel_for(0, 15, 10, record);  // fewer than grain items per thread: serial
    fec::parallel_for(5, 5, 1, record);    // empty: no call
    return 0;
  });
  EXPECT_EQ(ranges, (std::vector<std::pair<fec::index_t, fec::index_t>>{{0, 15}}));
  // Nested calls stay serial (one level of parallelism).
  std::vector<int> inner_calls(2, 0);
  with_threads(2, [&] {
    fec::parallel_for(0, 2, 1, [&](fec::index_t lo, fec::index_t hi) {
      for (fec::index_t i = lo; i < hi; ++i) {
        EXPECT_TRUE(fec::in_parallel_region());
        fec::parallel_for(0, 100, 1, [&](fec::index_t, fec::index_t) { ++inner_calls[i]; });
      }
    });
    return 0;
  });
  EXPECT_EQ(inner_calls, (std::vector<int>{1, 1}));
  EXPECT_EQ(with_threads(3, [] { return fec::num_threads(); }), 3);
  EXPECT_THROW(fec::set_num_threads(0), fec::ValueError);
}

// Element-wise ops and reductions: one thread vs two, on tensors large enough to split.
TEST(Determinism, ElementwiseAndReductionsIndependentOfThreadCount) {
  FEC_SKIP_WITHOUT_TWO_THREADS();
  auto compute = [] {
    fec::Generator g(3);
    const Var<float> a(fec::randn<float>({300, 700}, g)), b(fec::randn<float>({700}, g));
    const Var<float> c(fec::randn<float>({300, 1}, g));
    std::vector<Tensor<float>> out;
    out.push_back(fec::exp(a).value());
    out.push_back(fec::gelu(a).value());
    out.push_back((a + b).value());
    out.push_back((a * c).value());                         // broadcast walk over rows
    out.push_back(fec::sum(a, {1}).value());
    out.push_back(fec::sum(a, {0}).value());                // reduction with inner > 1
    out.push_back(fec::mean(fec::reshape(a, {30, 10, 700}), {1}).value());
    out.push_back(fec::var(a, {0, 1}).value());
    out.push_back(fec::softmax(a, 1).value());
    out.push_back(fec::log_softmax(fec::reshape(a, {300, 7, 100}), 1).value());
    out.push_back(fec::max(a, 0).value());
    out.push_back(fec::sum(a).value());
    out.push_back(fec::permute(fec::reshape(a, {300, 7, 100}), {2, 0, 1}).value());
    // Gradients through the same ops (broadcast sums, in-place accumulation).
    Var<float> pa = fec::param(a.value().clone()), pb = fec::param(b.value().clone());
    fec::sum(fec::softmax(pa + pb, 1) * fec::tanh(pa)).backward();
    out.push_back(pa.grad());
    out.push_back(pb.grad());
    return out;
  };
  const auto one = with_threads(1, compute), two = with_threads(2, compute);
  EXPECT_TRUE(all_bitwise_equal(one, two));
}

// A whole MLP step (linear, matmul, softmax, reductions and their gradients) and a plain
// product large enough that kernels::gemm splits C across threads.
TEST(Determinism, MatmulAndMlpWithShallowDepthIndependentOfThreadCount) {
  FEC_SKIP_WITHOUT_TWO_THREADS();
  auto gemm_only = [] {
    fec::Generator g(4);
    const Var<float> a(fec::randn<float>({512, 64}, g)), b(fec::randn<float>({64, 384}, g));
    return std::vector<Tensor<float>>{fec::matmul(a, b).value()};
  };
  EXPECT_TRUE(all_bitwise_equal(with_threads(1, gemm_only), with_threads(2, gemm_only)));
  const MlpResult one = with_threads(1, [] { return run_mlp(9, 64, 64, 64); });
  const MlpResult two = with_threads(2, [] { return run_mlp(9, 64, 64, 64); });
  EXPECT_TRUE(all_bitwise_equal(one.values, two.values));
  EXPECT_TRUE(all_bitwise_equal(one.grads, two.grads));
}

// Deep K: Eigen's own threaded GEMM picks its depth block from the thread count (kc capped
// at 320 when threaded, ~800 single-threaded), so its last bits changed between 1 and 2
// threads for K = 384, 512, 1024. kernels::gemm now keeps Eigen single-threaded and splits C
// into fixed 64-row blocks, so the products, their gradients and a deep linear layer are
// bitwise equal across thread counts.
TEST(Determinism, DeepKMatmulAndItsGradientsAreBitwiseEqualAcrossThreadCounts) {
  FEC_SKIP_WITHOUT_TWO_THREADS();
  for (fec::index_t k : {384, 512, 1024}) {
    auto deep = [k] {
      fec::Generator g(5);
      const Var<float> a = fec::param(fec::randn<float>({256, k}, g)), b = fec::param(fec::randn<float>({k, 200}, g));
      const Var<float> c = fec::matmul(a, b);
      fec::sum(fec::tanh(c)).backward();
      return std::vector<Tensor<float>>{c.value(), a.grad(), b.grad()};
    };
    const auto one = with_threads(1, deep), two = with_threads(2, deep);
    for (std::size_t i = 0; i < one.size(); ++i) EXPECT_TRUE(fec::bitwise_equal(one[i], two[i])) << "K = " << k << ", tensor " << i;
  }
}

// Convolution gradients: the weight (and bias) gradient sums over samples and positions.
// Per-sample partials are added in sample order and each sample's column blocks in block
// order, both fixed by the shapes and the workspace limit, so 1 and 2 threads agree
// bitwise; batches 2 and 3 (a wave of two samples and a remainder) and 1 (GEMMs threaded
// inside one sample), with one column block and with several.
struct ConvGrads {
  std::vector<Tensor<float>> t;  // output, input grad, weight grad, bias grad
};

template <class Op>
ConvGrads run_conv(std::uint64_t seed, const fec::Shape& xs, const fec::Shape& ws, fec::index_t bias, Op op) {
  fec::Generator g(seed);
  const Var<float> x = fec::param(fec::randn<float>(xs, g)), w = fec::param(fec::randn<float>(ws, g, 0, 0.2));
  const Var<float> b = fec::param(fec::randn<float>({bias}, g));
  const Var<float> y = op(x, w, b);
  y.backward(fec::randn<float>(y.shape(), g));
  return {{y.value(), x.grad(), w.grad(), b.grad()}};
}

TEST(Determinism, ConvGradientsAreBitwiseEqualAcrossThreadCounts) {
  FEC_SKIP_WITHOUT_TWO_THREADS();
  const std::size_t before = fec::conv_workspace_limit();
  for (std::size_t limit : {fec::kDefaultConvWorkspaceBytes, std::size_t{16} << 10}) {  // one block; several
    fec::set_conv_workspace_limit(limit);
    for (fec::index_t batch : {1, 2, 3}) {
      SCOPED_TRACE("batch " + std::to_string(batch) + ", workspace limit " + std::to_string(limit));
      auto c1 = [&] {
        return run_conv(11, {batch, 6, 1201}, {8, 3, 5}, 8, [](const Var<float>& x, const Var<float>& w,
                                                                 const Var<float>& b) {
          return fec::conv1d(x, w, b, {.stride = 2, .padding = 2, .groups = 2});
        });
      };
      auto c2 = [&] {
        return run_conv(12, {batch, 5, 40, 37}, {16, 5, 3, 3}, 16, [](const Var<float>& x, const Var<float>& w,
                                                                        const Var<float>& b) {
          return fec::conv2d(x, w, b, {.padding = 1, .dilation = {1, 2}});
        });
      };
      auto c3 = [&] {
        return run_conv(13, {batch, 4, 6, 14, 13}, {6, 4, 3, 3, 3}, 6, [](const Var<float>& x, const Var<float>& w,
                                                                            const Var<float>& b) {
          return fec::conv3d(x, w, b, {.stride = {1, 2, 1}, .padding = 1});
        });
      };
      auto ct = [&] {
        return run_conv(14, {batch, 8, 17, 19}, {8, 3, 4, 4}, 3, [](const Var<float>& x, const Var<float>& w,
                                                                      const Var<float>& b) {
          return fec::conv_transpose2d(x, w, b, {.stride = 2, .padding = 1, .output_padding = 1});
        });
      };
      EXPECT_TRUE(all_bitwise_equal(with_threads(1, c1).t, with_threads(2, c1).t)) << "conv1d";
      EXPECT_TRUE(all_bitwise_equal(with_threads(1, c2).t, with_threads(2, c2).t)) << "conv2d";
      EXPECT_TRUE(all_bitwise_equal(with_threads(1, c3).t, with_threads(2, c3).t)) << "conv3d";
      EXPECT_TRUE(all_bitwise_equal(with_threads(1, ct).t, with_threads(2, ct).t)) << "conv_transpose2d";
    }
  }
  fec::set_conv_workspace_limit(before);
}

// The copies and scatters of slice, index_select and concat, sum_to (every broadcast's
// backward) and the softmax backward split across threads: the values and gradients of a
// graph through them do not depend on the thread count.
TEST(Determinism, LayoutOpsSumToAndSoftmaxBackwardIndependentOfThreadCount) {
  FEC_SKIP_WITHOUT_TWO_THREADS();
  auto compute = [] {
    fec::Generator g(21);
    // Sizes chosen so that each op splits across two threads (the grains of layout.hpp,
    // elementwise.hpp's sum_to and softmax.hpp).
    Var<float> x = fec::param(fec::randn<float>({16, 40, 600}, g));
    Var<float> col = fec::param(fec::randn<float>({40, 1}, g));   // sum_to over rows and columns
    Var<float> row = fec::param(fec::randn<float>({600}, g));     // sum_to over leading dims (a bias)
    Var<float> lone = fec::param(fec::randn<float>({16, 1, 1}, g));
    const Var<float> y = x * col + row + lone;
    std::vector<fec::index_t> picks;
    for (fec::index_t i = 0; i < 80; ++i) picks.push_back((i * 37) % 40);  // repeats accumulate
    const Var<float> parts[] = {fec::slice(y, 1, 3, 37, 2), fec::index_select(y, 1, picks),
                                fec::concat({y, x}, 2), fec::concat({y, x, y}, 0),
                                fec::softmax(y, 1), fec::log_softmax(y, 2)};
    Var<float> loss = fec::Var<float>(Tensor<float>::scalar(0));
    std::vector<Tensor<float>> out;
    for (const Var<float>& p : parts) {
      const Var<float> w(fec::randn<float>(p.shape(), g));
      loss = loss + fec::sum(p * w);
      out.push_back(p.value());
    }
    loss.backward();
    out.push_back(loss.value());
    for (const Var<float>* v : {&x, &col, &row, &lone}) out.push_back(v->grad());
    return out;
  };
  EXPECT_TRUE(all_bitwise_equal(with_threads(1, compute), with_threads(2, compute)));
}

// sum_to split across threads (kept rows, and columns for a bias) against a double reference,
// at shapes that take each of its paths.
TEST(Determinism, SumToMatchesADoubleReferenceOnEveryPath) {
  FEC_SKIP_WITHOUT_TWO_THREADS();
  fec::Generator gen(5);
  const std::vector<std::pair<fec::Shape, fec::Shape>> cases = {
      {{300, 700}, {700}}, {{300, 700}, {300, 1}}, {{4, 3, 5, 7}, {4, 1, 5, 1}},
      {{8, 60, 90}, {1, 60, 1}}, {{8, 60, 90}, {8, 1, 90}}, {{2, 3}, {1}}, {{5000}, {1}}};
  for (const auto& shapes : cases) {  // no structured binding: clang 14 cannot capture one in a lambda
    const fec::Shape &from = shapes.first, &to = shapes.second;
    const Tensor<float> g = fec::randn<float>(from, gen);
    const Tensor<float> got = with_threads(2, [&] { return fec::kernels::sum_to(g, to); });
    ASSERT_EQ(got.shape(), to);
    std::vector<double> want(static_cast<std::size_t>(got.numel()), 0.0);
    const fec::Shape to_full = [&] {  // `to` left-padded with ones to g's rank
      fec::Shape s(from.size() - to.size(), 1);
      s.insert(s.end(), to.begin(), to.end());
      return s;
    }();
    for (fec::index_t k = 0; k < g.numel(); ++k) {
      fec::index_t rem = k, o = 0, stride = 1;
      for (fec::index_t d = static_cast<fec::index_t>(from.size()) - 1; d >= 0; --d) {
        const fec::index_t i = rem % from[d];
        rem /= from[d];
        if (to_full[d] != 1) o += i * stride;
        stride *= to_full[d];
      }
      want[static_cast<std::size_t>(o)] += g[k];
    }
    for (fec::index_t k = 0; k < got.numel(); ++k)
      EXPECT_NEAR(got[k], want[static_cast<std::size_t>(k)], 1e-4 * (1 + std::abs(want[static_cast<std::size_t>(k)])))
          << fec::to_string(from) << " -> " << fec::to_string(to) << " at " << k;
    EXPECT_TRUE(fec::bitwise_equal(got, with_threads(1, [&] { return fec::kernels::sum_to(g, to); })));
  }
}

}  // namespace FEC_TEST_UNIT

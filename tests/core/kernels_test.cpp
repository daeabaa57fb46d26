// tests/core/kernels_test.cpp: the raw kernels under the ops (fec/kernels/): zip and
// broadcast_to against hand-indexed loops, the broadcast_to / sum_to round trip,
// permute against an index loop, slice / concat as inverses with their scatter
// counterparts, reductions, and gemm with transposes, leading dimensions, alpha and beta.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <numeric>
#include <string>

#include "fec/core/random.hpp"
#include "fec/kernels/elementwise.hpp"
#include "fec/kernels/gemm.hpp"
#include "fec/kernels/layout.hpp"
#include "fec/kernels/reduce.hpp"
#include "support/expect_error.hpp"

namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

using fec::index_t;
using fec::Shape;
using fec::Tensor;
namespace k = fec::kernels;

/// Flat index into `shape` of the multi-index `idx`, reading size-1 dims as broadcast.
index_t broadcast_index(const Shape& shape, const Shape& out, const std::vector<index_t>& idx) {
  index_t flat = 0;
  const std::size_t lead = out.size() - shape.size();
  for (std::size_t d = 0; d < shape.size(); ++d) flat = flat * shape[d] + (shape[d] == 1 ? 0 : idx[lead + d]);
  return flat;
}

/// Calls f(multi-index) over every element of `shape` in row-major order.
template <class F>
void for_each_index(const Shape& shape, F f) {
  std::vector<index_t> idx(shape.size(), 0);
  for (index_t n = 0; n < fec::numel(shape); ++n) {
    f(idx);
    for (index_t d = static_cast<index_t>(shape.size()) - 1; d >= 0; --d) {
      if (++idx[d] < shape[d]) break;
      idx[d] = 0;
    }
  }
}

TEST(Kernels, ZipAndBroadcastToAgainstIndexLoops) {
  fec::Generator g(1);
  const std::vector<std::pair<Shape, Shape>> cases{
      {{4, 1, 3}, {2, 1}}, {{2, 3}, {3}}, {{5, 1, 4}, {1, 3, 1}}, {{}, {2, 2}}, {{3, 1, 1, 2}, {1, 4, 5, 1}}};
  for (const auto& shapes : cases) {  // no structured binding: clang 14 cannot capture one in a lambda
    const Shape &sa = shapes.first, &sb = shapes.second;
    SCOPED_TRACE(fec::to_string(sa) + " and " + fec::to_string(sb));
    const Tensor<double> a = fec::randn<double>(sa, g), b = fec::randn<double>(sb, g);
    const Shape out = fec::broadcast_shapes(sa, sb, "t()");
    const Tensor<double> z = k::zip(a, b, [](double x, double y) { return x * 10 + y; }, "t()");
    const Tensor<double> ba = k::broadcast_to(a, out);
    ASSERT_EQ(z.shape(), out);
    index_t flat = 0;
    for_each_index(out, [&](const std::vector<index_t>& idx) {
      const double x = a[broadcast_index(sa, out, idx)], y = b[broadcast_index(sb, out, idx)];
      EXPECT_EQ(z[flat], x * 10 + y);
      EXPECT_EQ(ba[flat], x);
      ++flat;
    });
  }
}

TEST(Kernels, SumToUndoesBroadcastTo) {
  fec::Generator g(2);
  const std::vector<std::pair<Shape, Shape>> cases{
      {{3}, {2, 3}}, {{2, 1}, {4, 2, 3}}, {{}, {3, 4}}, {{1, 4, 1}, {2, 4, 5}}, {{2, 3}, {2, 3}}};
  for (const auto& shapes : cases) {  // no structured binding: clang 14 cannot capture one in a lambda
    const Shape &small = shapes.first, &big = shapes.second;
    SCOPED_TRACE(fec::to_string(small) + " -> " + fec::to_string(big));
    const Tensor<double> x = fec::randint<double>(small, g, -5, 5);
    const Tensor<double> s = k::sum_to(k::broadcast_to(x, big), small);
    const double copies = double(fec::numel(big) / fec::numel(small));
    ASSERT_EQ(s.shape(), small);
    for (index_t i = 0; i < x.numel(); ++i) EXPECT_EQ(s[i], x[i] * copies);  // integers: exact
    // sum_to of a general tensor against a hand accumulation.
    const Tensor<double> y = fec::randn<double>(big, g);
    const Tensor<double> sy = k::sum_to(y, small);
    Tensor<double> want = Tensor<double>::zeros(small);
    index_t flat = 0;
    for_each_index(big, [&](const std::vector<index_t>& idx) { want[broadcast_index(small, big, idx)] += y[flat++]; });
    for (index_t i = 0; i < want.numel(); ++i) EXPECT_NEAR(sy[i], want[i], 1e-12);
  }
  EXPECT_TRUE(fec::testing::throws_with<fec::ShapeError>(
      [] { k::sum_to(Tensor<double>::zeros({2, 3}), {4}); }, {"sum_to()", "[4]", "[2, 3]"}));
  EXPECT_TRUE(fec::testing::throws_with<fec::ShapeError>(
      [] { k::broadcast_to(Tensor<double>::zeros({2}), {3}); }, {"broadcast_to()", "[2]", "[3]"}));
}

TEST(Kernels, PermuteAgainstIndexLoop) {
  const Shape shape{2, 3, 4, 5};
  const Tensor<double> x = Tensor<double>::arange(fec::numel(shape)).reshape(shape);
  const std::vector<index_t> perm{2, 0, 3, 1};
  const Tensor<double> y = k::permute(x, perm);
  ASSERT_EQ(y.shape(), (Shape{4, 2, 5, 3}));
  index_t flat = 0;
  for_each_index(y.shape(), [&](const std::vector<index_t>& j) {
    std::vector<index_t> i(4);
    for (int d = 0; d < 4; ++d) i[perm[d]] = j[d];  // y[j] = x[i] with i[perm[d]] = j[d]
    EXPECT_EQ(y[flat++], x.at({i[0], i[1], i[2], i[3]}));
  });
  const auto inv = k::inverse_permutation(perm);
  EXPECT_TRUE(fec::bitwise_equal(k::permute(y, inv), x));
  EXPECT_EQ(k::permute(Tensor<double>::scalar(3), {}).item(), 3);
}

TEST(Kernels, SliceConcatInverseAndScatters) {
  fec::Generator g(3);
  const Tensor<double> a = fec::randn<double>({2, 1, 3}, g), b = fec::randn<double>({2, 2, 3}, g),
                       c = fec::randn<double>({2, 3, 3}, g);
  const Tensor<double> cat = k::concat<double>({&a, &b, &c}, 1);
  ASSERT_EQ(cat.shape(), (Shape{2, 6, 3}));
  EXPECT_TRUE(fec::bitwise_equal(k::slice(cat, 1, 0, 1, 1), a));
  EXPECT_TRUE(fec::bitwise_equal(k::slice(cat, 1, 1, 3, 1), b));
  EXPECT_TRUE(fec::bitwise_equal(k::slice(cat, 1, 3, 6, 1), c));
  // slice with step, and slice_scatter_add putting it back.
  const Tensor<double> x = Tensor<double>::arange(10);
  EXPECT_EQ(k::slice(x, 0, 1, 10, 3).to_vector(), (std::vector<double>{1, 4, 7}));
  Tensor<double> back = Tensor<double>::zeros({10});
  k::slice_scatter_add(back, k::slice(x, 0, 1, 10, 3), 0, 1, 3);
  EXPECT_EQ(back.to_vector(), (std::vector<double>{0, 1, 0, 0, 4, 0, 0, 7, 0, 0}));
  // index_select and index_add with repeats.
  const Tensor<double> m = Tensor<double>::arange(6).reshape({3, 2});
  const std::vector<index_t> idx{2, 2, 0};
  EXPECT_EQ(k::index_select(m, 0, idx).to_vector(), (std::vector<double>{4, 5, 4, 5, 0, 1}));
  EXPECT_EQ(k::index_select(m, 1, {1, 0}).to_vector(), (std::vector<double>{1, 0, 3, 2, 5, 4}));
  Tensor<double> acc = Tensor<double>::zeros({3, 2});
  k::index_add(acc, 0, idx, Tensor<double>::ones({3, 2}));
  EXPECT_EQ(acc.to_vector(), (std::vector<double>{1, 1, 0, 0, 2, 2}));
}

TEST(Kernels, ReductionsAgainstLoops) {
  fec::Generator g(4);
  const Tensor<double> x = fec::randn<double>({3, 4, 5}, g);
  for (index_t dim = 0; dim < 3; ++dim) {
    const Tensor<double> s = k::sum_dim(x, dim, false);
    const auto [mx, arg] = k::max_dim(x, dim, true);
    Shape rs = x.shape();
    rs[dim] = 1;
    ASSERT_EQ(mx.shape(), rs);
    Tensor<double> want = Tensor<double>::zeros(rs), best = Tensor<double>::full(rs, -1e300);
    index_t flat = 0;
    for_each_index(x.shape(), [&](const std::vector<index_t>& i) {
      std::vector<index_t> r = i;
      r[dim] = 0;
      const index_t o = (r[0] * rs[1] + r[1]) * rs[2] + r[2];
      want[o] += x[flat];
      best[o] = std::max(best[o], x[flat]);
      ++flat;
    });
    for (index_t i = 0; i < want.numel(); ++i) {
      EXPECT_NEAR(s[i], want[i], 1e-12);
      EXPECT_EQ(mx[i], best[i]);
    }
  }
  EXPECT_NEAR(k::sum_all(x), k::sum_dim(k::sum_dim(k::sum_dim(x, 2, false), 1, false), 0, false)[0], 1e-12);
}

TEST(Kernels, GemmTransposesLeadingDimsAlphaBeta) {
  fec::Generator g(5);
  const index_t m = 5, n = 4, kk = 3;
  for (bool ta : {false, true})
    for (bool tb : {false, true}) {
      SCOPED_TRACE(std::string(ta ? "A^T" : "A") + (tb ? " B^T" : " B"));
      // Stored with padding columns: leading dimension larger than the logical width.
      const index_t ar = ta ? kk : m, ac = ta ? m : kk, br = tb ? n : kk, bc = tb ? kk : n;
      const index_t lda = ac + 2, ldb = bc + 1, ldc = n + 3;
      const Tensor<double> a = fec::randn<double>({ar, lda}, g), b = fec::randn<double>({br, ldb}, g);
      Tensor<double> c = fec::randn<double>({m, ldc}, g);
      const Tensor<double> c0 = c.clone();
      k::gemm(ta, tb, m, n, kk, 2.0, a.data(), lda, b.data(), ldb, 0.5, c.data(), ldc);
      for (index_t i = 0; i < m; ++i)
        for (index_t j = 0; j < ldc; ++j) {
          if (j >= n) {
            EXPECT_EQ(c.at({i, j}), c0.at({i, j}));  // padding untouched
            continue;
          }
          double acc = 0;
          for (index_t p = 0; p < kk; ++p)
            acc += (ta ? a.at({p, i}) : a.at({i, p})) * (tb ? b.at({j, p}) : b.at({p, j}));
          EXPECT_NEAR(c.at({i, j}), 2.0 * acc + 0.5 * c0.at({i, j}), 1e-12);
        }
    }
  // k = 0: C = beta C.
  Tensor<double> c = Tensor<double>::full({2, 2}, 3);
  k::gemm<double>(false, false, 2, 2, 0, 1.0, nullptr, 1, nullptr, 2, 2.0, c.data(), 2);
  EXPECT_EQ(c.to_vector(), (std::vector<double>{6, 6, 6, 6}));
  k::gemm<double>(false, false, 2, 2, 0, 1.0, nullptr, 1, nullptr, 2, 0.0, c.data(), 2);
  EXPECT_EQ(c.to_vector(), (std::vector<double>{0, 0, 0, 0}));
}

// On Eigen's path, a split product (C cut into kGemmRowBlock-row blocks) packs op(B) once for all blocks; it
// must give the bits of the per-block products it replaces (one gemm_block per block, which
// packs op(B) itself). Shapes: depth and width past Eigen's cache blocks (several kc / mc
// panels), a short last block (m = 300) and one of a single row (m = 129), each transpose
// pair, beta 0, 1 and 0.5, leading dimensions past the logical width, float and double.
template <class T>
void expect_split_gemm_matches_per_block(index_t m, index_t n, index_t kk, T beta) {
  fec::Generator g(static_cast<std::uint64_t>(m * 7 + n * 3 + kk));
  for (bool ta : {false, true})
    for (bool tb : {false, true}) {
      SCOPED_TRACE(std::to_string(m) + "x" + std::to_string(n) + "x" + std::to_string(kk) + (ta ? " A^T" : " A") +
                   (tb ? " B^T" : " B") + " beta " + std::to_string(double(beta)));
      const index_t ar = ta ? kk : m, ac = ta ? m : kk, br = tb ? n : kk, bc = tb ? kk : n;
      const index_t lda = ac + 1, ldb = bc + 3, ldc = n + 2;
      const Tensor<T> a = fec::randn<T>({ar, lda}, g), b = fec::randn<T>({br, ldb}, g);
      Tensor<T> c = fec::randn<T>({m, ldc}, g);
      Tensor<T> want = c.clone();
      k::gemm(ta, tb, m, n, kk, T(1.5), a.data(), lda, b.data(), ldb, beta, c.data(), ldc);
      for (index_t r0 = 0; r0 < m; r0 += k::kGemmRowBlock) {
        const index_t rows = std::min(k::kGemmRowBlock, m - r0);
        k::detail::gemm_block(ta, tb, rows, n, kk, T(1.5), ta ? a.data() + r0 : a.data() + r0 * lda, lda, b.data(), ldb,
                              beta, want.data() + r0 * ldc, ldc);
      }
      index_t differing = 0;
      for (index_t i = 0; i < c.numel(); ++i) differing += c[i] != want[i] || std::signbit(c[i]) != std::signbit(want[i]);
      EXPECT_EQ(differing, 0);
    }
}

TEST(Kernels, SplitGemmGivesThePerBlockProductsBits) {
  // Eigen's path: float products would otherwise run the SIMD kernel (gemm_simd_test.cpp).
  const k::GemmIsa previous = k::set_gemm_isa(k::GemmIsa::portable);
  expect_split_gemm_matches_per_block<float>(256, 256, 256, 0.0f);
  expect_split_gemm_matches_per_block<float>(300, 700, 1100, 1.0f);
  expect_split_gemm_matches_per_block<float>(129, 90, 800, 0.5f);
  expect_split_gemm_matches_per_block<double>(192, 520, 600, 0.0);
  expect_split_gemm_matches_per_block<double>(130, 33, 400, 0.5);
  k::set_gemm_isa(previous);
}

}  // namespace FEC_TEST_UNIT

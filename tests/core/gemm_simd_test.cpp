// tests/core/gemm_simd_test.cpp: fec's SIMD float GEMM (kernels/gemm_simd.hpp) against a
// double-precision reference, for each kernel this CPU can run (AVX-512, AVX2+FMA): odd
// shapes (1, 7, 17 and sizes across the tile, row-block and depth-chunk edges), each
// transpose pair, alpha and beta (beta 0 must not read C: it holds NaN there), leading
// dimensions past the logical width (the padding stays untouched); results bitwise the same
// for 1 and 2 threads; and the dispatch: gemm() runs the CPU's best kernel, set_gemm_isa()
// caps it, and portable gives Eigen's bits; a prepacked left operand (GemmLhs) gives gemm()'s
// bits.
#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <limits>
#include <string>
#include <vector>

#include "fec/core/parallel.hpp"
#include "fec/core/random.hpp"
#include "fec/kernels/gemm.hpp"

namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

using fec::index_t;
using fec::Tensor;
namespace k = fec::kernels;

/// Restores the kernel cap when a test ends.
struct IsaCap {
  explicit IsaCap(k::GemmIsa isa) : previous(k::set_gemm_isa(isa)) {}
  ~IsaCap() { k::set_gemm_isa(previous); }
  IsaCap(const IsaCap&) = delete;
  IsaCap& operator=(const IsaCap&) = delete;
  k::GemmIsa previous;
};

/// The SIMD kernels this CPU runs.
std::vector<k::GemmIsa> simd_isas() {
  std::vector<k::GemmIsa> out;
  for (k::GemmIsa isa : {k::GemmIsa::avx512, k::GemmIsa::avx2})
    if (static_cast<int>(isa) <= static_cast<int>(k::detail::detected_gemm_isa())) out.push_back(isa);
  return out;
}

struct Operands {
  index_t m, n, kk, lda, ldb, ldc;
  bool ta, tb;
  Tensor<float> a, b, c;
};

Operands make_operands(index_t m, index_t n, index_t kk, bool ta, bool tb, std::uint64_t seed) {
  fec::Generator g(seed);
  const index_t ar = ta ? kk : m, ac = ta ? m : kk, br = tb ? n : kk, bc = tb ? kk : n;
  Operands o{m, n, kk, ac + 1, bc + 3, n + 2, ta, tb, {}, {}, {}};
  o.a = fec::randn<float>({ar, o.lda}, g);
  o.b = fec::randn<float>({br, o.ldb}, g);
  o.c = fec::randn<float>({m, o.ldc}, g);
  return o;
}

/// C after k::gemm(alpha, beta) checked against the double reference: every element within
/// 1e-5 of the sum of the magnitudes of its terms; the padding columns unchanged.
void expect_matches_reference(const Operands& o, float alpha, float beta, k::GemmIsa isa) {
  Tensor<float> c = o.c.clone();
  if (beta == 0.0f)  // beta 0 overwrites: whatever C holds must not reach the result
    for (index_t i = 0; i < o.m; ++i)
      for (index_t j = 0; j < o.n; ++j) c.data()[i * o.ldc + j] = std::numeric_limits<float>::quiet_NaN();
  ASSERT_TRUE(k::detail::simd_sgemm(isa, o.ta, o.tb, o.m, o.n, o.kk, alpha, o.a.data(), o.lda, o.b.data(), o.ldb, beta,
                                    c.data(), o.ldc));
  index_t bad = 0;
  for (index_t i = 0; i < o.m; ++i)
    for (index_t j = 0; j < o.ldc; ++j) {
      const float got = c.data()[i * o.ldc + j], before = o.c.data()[i * o.ldc + j];
      if (j >= o.n) {
        bad += got != before;
        continue;
      }
      double acc = 0, magnitude = 0;
      for (index_t p = 0; p < o.kk; ++p) {
        const double x = double(o.ta ? o.a.data()[p * o.lda + i] : o.a.data()[i * o.lda + p]) *
                         double(o.tb ? o.b.data()[j * o.ldb + p] : o.b.data()[p * o.ldb + j]);
        acc += x;
        magnitude += std::abs(x);
      }
      const double want = alpha * acc + (beta == 0.0f ? 0.0 : beta * double(before));
      const double tol = 1e-5 * (std::abs(alpha) * magnitude + std::abs(beta * before)) + 1e-6;
      bad += !(std::abs(double(got) - want) <= tol);  // NaN counts as bad
    }
  EXPECT_EQ(bad, 0);
}

TEST(SimdGemm, MatchesTheReferenceOnOddShapes) {
  const auto isas = simd_isas();
  if (isas.empty()) GTEST_SKIP() << "this CPU has neither AVX-512 nor AVX2+FMA";
  for (k::GemmIsa isa : isas)
    for (index_t m : {1, 7, 13, 17, 145, 300})
      for (index_t n : {1, 7, 17, 33, 40})
        for (index_t kk : {1, 7, 17, 257})
          for (bool ta : {false, true})
            for (bool tb : {false, true}) {
              SCOPED_TRACE(std::string(k::to_string(isa)) + " " + std::to_string(m) + "x" + std::to_string(n) + "x" +
                           std::to_string(kk) + (ta ? " A^T" : " A") + (tb ? " B^T" : " B"));
              const Operands o = make_operands(m, n, kk, ta, tb, static_cast<std::uint64_t>(m * 1000 + n * 10 + kk));
              expect_matches_reference(o, 1.0f, 0.0f, isa);
              expect_matches_reference(o, -1.5f, 1.0f, isa);
              expect_matches_reference(o, 0.75f, 0.5f, isa);
            }
}

TEST(SimdGemm, WideAndDeepProductsMatchTheReference) {
  // Several column blocks and depth chunks, a short last row block.
  for (k::GemmIsa isa : simd_isas())
    for (bool ta : {false, true})
      for (bool tb : {false, true}) {
        SCOPED_TRACE(std::string(k::to_string(isa)) + (ta ? " A^T" : " A") + (tb ? " B^T" : " B"));
        const Operands o = make_operands(300, 700, 600, ta, tb, 11);
        expect_matches_reference(o, 1.0f, 0.5f, isa);
      }
}

TEST(SimdGemm, ThreadCountDoesNotChangeTheBits) {
  const int threads = fec::num_threads();
  for (k::GemmIsa isa : simd_isas()) {
    // Few rows (tasks split the columns), many rows (tasks split the rows), deep (chunks).
    for (const auto& [m, n, kk] : std::vector<std::array<index_t, 3>>{{20, 1000, 300}, {600, 90, 80}, {150, 150, 900}}) {
      SCOPED_TRACE(std::string(k::to_string(isa)) + " " + std::to_string(m) + "x" + std::to_string(n) + "x" +
                   std::to_string(kk));
      const Operands o = make_operands(m, n, kk, false, true, 5);
      Tensor<float> one = o.c.clone(), two = o.c.clone();
      fec::set_num_threads(1);
      k::detail::simd_sgemm(isa, false, true, m, n, kk, 1.0f, o.a.data(), o.lda, o.b.data(), o.ldb, 0.5f, one.data(), o.ldc);
      fec::set_num_threads(2);
      k::detail::simd_sgemm(isa, false, true, m, n, kk, 1.0f, o.a.data(), o.lda, o.b.data(), o.ldb, 0.5f, two.data(), o.ldc);
      fec::set_num_threads(threads);
      EXPECT_TRUE(fec::bitwise_equal(one, two));
    }
  }
}

// C of one row block (m <= 144) with B not transposed reads B's full strips in place; stacking
// A on itself makes two row blocks, which pack every strip. Each row of C is summed in the
// same order either way, so the first m rows agree bitwise, on one thread and on two (the
// partial last strip is packed by one thread and read by another).
TEST(SimdGemm, BReadInPlaceGivesThePackedPathsBits) {
  const int threads = fec::num_threads();
  for (k::GemmIsa isa : simd_isas())
    for (const auto& [m, n, kk] : std::vector<std::array<index_t, 3>>{{100, 600, 300}, {64, 64, 64}, {13, 40, 7}})
      for (int t : {1, 2}) {
        SCOPED_TRACE(std::string(k::to_string(isa)) + " " + std::to_string(m) + "x" + std::to_string(n) + "x" +
                     std::to_string(kk) + " threads " + std::to_string(t));
        const Operands o = make_operands(m, n, kk, false, false, 17);
        Tensor<float> stacked = Tensor<float>::empty({2 * m, o.lda});
        for (index_t r = 0; r < 2 * m; ++r)
          for (index_t q = 0; q < o.lda; ++q) stacked.data()[r * o.lda + q] = o.a.data()[(r % m) * o.lda + q];
        Tensor<float> in_place = o.c.clone(), packed = Tensor<float>::zeros({2 * m, o.ldc});
        fec::set_num_threads(t);
        k::detail::simd_sgemm(isa, false, false, m, n, kk, 1.0f, o.a.data(), o.lda, o.b.data(), o.ldb, 0.0f,
                              in_place.data(), o.ldc);
        k::detail::simd_sgemm(isa, false, false, 2 * m, n, kk, 1.0f, stacked.data(), o.lda, o.b.data(), o.ldb, 0.0f,
                              packed.data(), o.ldc);
        fec::set_num_threads(threads);
        index_t differ = 0;
        for (index_t i = 0; i < m; ++i)
          for (index_t j = 0; j < n; ++j) differ += in_place.data()[i * o.ldc + j] != packed.data()[i * o.ldc + j];
        EXPECT_EQ(differ, 0);
      }
}

TEST(SimdGemm, GemmRunsTheBestKernelAndTheCapHolds) {
  const Operands o = make_operands(64, 48, 40, false, false, 3);
  const auto run = [&] {
    Tensor<float> c = o.c.clone();
    k::gemm(false, false, o.m, o.n, o.kk, 1.0f, o.a.data(), o.lda, o.b.data(), o.ldb, 0.0f, c.data(), o.ldc);
    return c;
  };
  EXPECT_EQ(k::gemm_isa(), k::detail::detected_gemm_isa());
  for (k::GemmIsa isa : simd_isas()) {  // gemm() gives the bits of the kernel it reports
    const IsaCap cap(isa);
    EXPECT_EQ(k::gemm_isa(), isa);
    Tensor<float> want = o.c.clone();
    k::detail::simd_sgemm(isa, false, false, o.m, o.n, o.kk, 1.0f, o.a.data(), o.lda, o.b.data(), o.ldb, 0.0f,
                          want.data(), o.ldc);
    EXPECT_TRUE(fec::bitwise_equal(run(), want)) << k::to_string(isa);
  }
  const IsaCap cap(k::GemmIsa::portable);  // Eigen's path
  EXPECT_EQ(k::gemm_isa(), k::GemmIsa::portable);
  Tensor<float> want = o.c.clone();
  k::detail::gemm_block(false, false, o.m, o.n, o.kk, 1.0f, o.a.data(), o.lda, o.b.data(), o.ldb, 0.0f, want.data(), o.ldc);
  EXPECT_TRUE(fec::bitwise_equal(run(), want));
}

TEST(SimdGemm, PrepackedLhsGivesGemmsBits) {
  // One packed op(A) against several op(B) of different widths (a convolution's weights against
  // its column blocks), both transposes, beta 0 and 1; and the fallbacks (a narrow C takes
  // gemm()'s transposed route, a double GemmLhs is gemm()) agree too.
  for (bool ta : {false, true}) {
    const Operands o = make_operands(70, 300, 600, ta, false, 21);
    const k::GemmLhs<float> lhs(ta, o.m, o.kk, o.a.data(), o.lda);
    for (const index_t n : {300, 33, 5})
      for (const float beta : {0.0f, 1.0f}) {
        SCOPED_TRACE(std::string(ta ? "A^T" : "A") + " n " + std::to_string(n) + " beta " + std::to_string(beta));
        Tensor<float> got = o.c.clone(), want = o.c.clone();
        lhs.product(false, n, 1.5f, o.b.data(), o.ldb, beta, got.data(), o.ldc);
        k::gemm(ta, false, o.m, n, o.kk, 1.5f, o.a.data(), o.lda, o.b.data(), o.ldb, beta, want.data(), o.ldc);
        EXPECT_TRUE(fec::bitwise_equal(got, want));
      }
  }
  fec::Generator g(4);
  const Tensor<double> a = fec::randn<double>({9, 8}, g), b = fec::randn<double>({8, 7}, g);
  Tensor<double> got = Tensor<double>::zeros({9, 7}), want = Tensor<double>::zeros({9, 7});
  k::GemmLhs<double>(false, 9, 8, a.data(), 8).product(false, 7, 1.0, b.data(), 7, 0.0, got.data(), 7);
  k::gemm(false, false, 9, 7, 8, 1.0, a.data(), 8, b.data(), 7, 0.0, want.data(), 7);
  EXPECT_TRUE(fec::bitwise_equal(got, want));
}

TEST(SimdGemm, OneLiveGemmLhsPerThread) {
  if (simd_isas().empty()) GTEST_SKIP() << "no SIMD kernel: GemmLhs packs nothing";
  const Operands o = make_operands(20, 40, 30, false, false, 2);
  const k::GemmLhs<float> first(false, o.m, o.kk, o.a.data(), o.lda);
  EXPECT_THROW(k::GemmLhs<float>(false, o.m, o.kk, o.a.data(), o.lda), fec::Error);
}

}  // namespace FEC_TEST_UNIT

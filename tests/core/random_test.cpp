// tests/core/random_test.cpp: the seeded Generator: reproducibility, independence of
// seeds, integer() bounds and uniformity (chi-square), normal moments, permutation,
// snapshot/restore and split, and the tensor samplers.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <set>

#include "fec/core/random.hpp"
#include "support/expect_error.hpp"

namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

using fec::Generator;

std::vector<std::uint64_t> draw(Generator& g, int n) {
  std::vector<std::uint64_t> v(n);
  for (auto& x : v) x = g();
  return v;
}

TEST(Generator, SameSeedSameSequenceDifferentSeedsDiffer) {
  Generator a(42), b(42), c(43);
  const auto sa = draw(a, 100), sb = draw(b, 100), sc = draw(c, 100);
  EXPECT_EQ(sa, sb);
  int equal = 0;
  for (int i = 0; i < 100; ++i) equal += sa[i] == sc[i];
  EXPECT_EQ(equal, 0);
  a.seed(42);
  EXPECT_EQ(draw(a, 100), sa);
  // Seed 0 is a valid seed (splitmix64 avoids the all-zero xoshiro state).
  Generator z(0);
  EXPECT_NE(z(), z());
}

// Pinned outputs: the engine and its seeding are part of fec's reproducibility promise
// (the same seed gives the same numbers on every platform and release).
TEST(Generator, PinnedStream) {
  Generator g(1);
  const auto first = draw(g, 3);
  Generator h(1);
  EXPECT_EQ(draw(h, 3), first);
  // splitmix64(1)'s first output is a published constant; xoshiro256**'s first output is
  // rotl(s1 * 5, 7) * 9 of that state.
  std::uint64_t x = 1;
  auto splitmix = [&x] {
    std::uint64_t z = (x += 0x9e3779b97f4a7c15ULL);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
    return z ^ (z >> 31);
  };
  splitmix();
  const std::uint64_t s1 = splitmix();
  EXPECT_EQ(first[0], std::rotl(s1 * 5, 7) * 9);
}

TEST(Generator, Uniform01Range) {
  Generator g(3);
  double lo = 1, hi = 0, sum = 0;
  for (int i = 0; i < 100000; ++i) {
    const double u = g.uniform01();
    ASSERT_GE(u, 0.0);
    ASSERT_LT(u, 1.0);
    lo = std::min(lo, u);
    hi = std::max(hi, u);
    sum += u;
  }
  EXPECT_LT(lo, 1e-3);
  EXPECT_GT(hi, 1 - 1e-3);
  EXPECT_NEAR(sum / 100000, 0.5, 0.005);
  for (int i = 0; i < 1000; ++i) {
    const double v = g.uniform(-3, -1);
    ASSERT_GE(v, -3);
    ASSERT_LT(v, -1);
  }
}

TEST(Generator, IntegerBoundsAndUniformity) {
  Generator g(7);
  // Bounds are inclusive and never exceeded, also for one-value and negative ranges.
  for (int i = 0; i < 1000; ++i) {
    const auto v = g.integer(-3, 2);
    ASSERT_GE(v, -3);
    ASSERT_LE(v, 2);
    ASSERT_EQ(g.integer(5, 5), 5);
  }
  const auto big = g.integer(std::numeric_limits<std::int64_t>::min(), std::numeric_limits<std::int64_t>::max());
  (void)big;  // the full range is accepted
  // Ranges wider than INT64_MAX (lo + offset used to overflow a signed integer, UB; the
  // sanitizer build flags it) stay in bounds and reach both halves.
  {
    const std::int64_t lo = std::numeric_limits<std::int64_t>::min() + 3, hi = std::numeric_limits<std::int64_t>::max() - 5;
    int negative = 0;
    for (int i = 0; i < 2000; ++i) {
      const auto v = g.integer(lo, hi);
      ASSERT_GE(v, lo);
      ASSERT_LE(v, hi);
      negative += v < 0;
    }
    EXPECT_NEAR(negative, 1000, 150);
  }
  EXPECT_TRUE(fec::testing::throws_with<fec::ValueError>([&] { g.integer(3, 2); }, {"integer()", "[3, 2]"}));
  // Chi-square over 10 bins of integer(0, 9) with 100000 draws: 9 degrees of freedom; the
  // 99.9% quantile is 27.9, so a fixed seed landing above 40 means a biased generator.
  const int bins = 10, n = 100000;
  std::vector<int> count(bins, 0);
  std::set<std::int64_t> seen;
  for (int i = 0; i < n; ++i) {
    const auto v = g.integer(0, bins - 1);
    ++count[static_cast<std::size_t>(v)];
    seen.insert(v);
  }
  double chi2 = 0;
  const double expected = double(n) / bins;
  for (int c : count) chi2 += (c - expected) * (c - expected) / expected;
  EXPECT_LT(chi2, 40.0);
  EXPECT_EQ(seen.size(), 10u);
  // A range that is not a power of two (Lemire's rejection path).
  std::vector<int> c3(3, 0);
  for (int i = 0; i < 30000; ++i) ++c3[static_cast<std::size_t>(g.integer(0, 2))];
  for (int c : c3) EXPECT_NEAR(c, 10000, 500);
}

TEST(Generator, NormalMoments) {
  Generator g(11);
  const int n = 100000;
  double s = 0, s2 = 0, s3 = 0, s4 = 0;
  for (int i = 0; i < n; ++i) {
    const double x = g.normal();
    s += x;
    s2 += x * x;
    s3 += x * x * x;
    s4 += x * x * x * x;
  }
  const double mean = s / n, var = s2 / n - mean * mean;
  EXPECT_NEAR(mean, 0.0, 0.015);  // 4.7 standard errors
  EXPECT_NEAR(std::sqrt(var), 1.0, 0.01);
  EXPECT_NEAR(s3 / n, 0.0, 0.05);  // skewness
  EXPECT_NEAR(s4 / n, 3.0, 0.1);   // kurtosis
  double t = 0, t2 = 0;
  for (int i = 0; i < n; ++i) {
    const double x = g.normal(5.0, 0.5);
    t += x;
    t2 += x * x;
  }
  EXPECT_NEAR(t / n, 5.0, 0.01);
  EXPECT_NEAR(std::sqrt(t2 / n - (t / n) * (t / n)), 0.5, 0.005);
}

TEST(Generator, PermutationIsAPermutation) {
  Generator g(5);
  for (fec::index_t n : {0, 1, 2, 17, 1000}) {
    auto p = g.permutation(n);
    ASSERT_EQ(static_cast<fec::index_t>(p.size()), n);
    std::vector<fec::index_t> sorted = p;
    std::sort(sorted.begin(), sorted.end());
    for (fec::index_t i = 0; i < n; ++i) ASSERT_EQ(sorted[i], i);
  }
  // Not the identity, and every position sees every value over many draws (n = 4).
  const auto p = g.permutation(1000);
  int fixed = 0;
  for (fec::index_t i = 0; i < 1000; ++i) fixed += p[i] == i;
  EXPECT_LT(fixed, 10);
  std::vector<std::vector<int>> hits(4, std::vector<int>(4, 0));
  for (int r = 0; r < 4000; ++r) {
    const auto q = g.permutation(4);
    for (int i = 0; i < 4; ++i) ++hits[i][q[i]];
  }
  for (auto& row : hits)
    for (int h : row) EXPECT_NEAR(h, 1000, 150);
  EXPECT_THROW(g.permutation(-1), fec::ValueError);
}

TEST(Generator, SnapshotRestoreReproducesTheStream) {
  Generator g(9);
  g.normal();  // leaves a spare Box-Muller value; the snapshot must carry it
  const auto snap = g.snapshot();
  std::vector<double> a;
  for (int i = 0; i < 7; ++i) a.push_back(g.normal());
  a.push_back(static_cast<double>(g.integer(0, 100)));
  g.restore(snap);
  EXPECT_EQ(g.snapshot(), snap);
  std::vector<double> b;
  for (int i = 0; i < 7; ++i) b.push_back(g.normal());
  b.push_back(static_cast<double>(g.integer(0, 100)));
  EXPECT_EQ(a, b);
  // Restoring into another generator reproduces it too.
  Generator other(12345);
  other.restore(snap);
  EXPECT_EQ(other.normal(), a[0]);
}

TEST(Generator, SplitGivesIndependentReproducibleStreams) {
  Generator a(1), b(1);
  Generator ca = a.split(), cb = b.split();
  EXPECT_EQ(draw(ca, 10), draw(cb, 10));
  EXPECT_EQ(draw(a, 10), draw(b, 10));
  Generator p(1);
  Generator child = p.split();
  EXPECT_NE(draw(child, 10), draw(p, 10));
}

TEST(Generator, TensorSamplers) {
  Generator g(2), h(2);
  const auto u = fec::rand_uniform<float>({1000}, g, -2, 3);
  for (float v : u.span()) {
    ASSERT_GE(v, -2.f);
    ASSERT_LT(v, 3.f);
  }
  EXPECT_TRUE(fec::bitwise_equal(u, fec::rand_uniform<float>({1000}, h, -2, 3)));
  const auto n = fec::randn<double>({20000}, g, 1.0, 2.0);
  const double mean = std::accumulate(n.span().begin(), n.span().end(), 0.0) / 20000;
  EXPECT_NEAR(mean, 1.0, 0.06);
  const auto r = fec::randint<float>({500}, g, 2, 4);
  std::set<float> vals(r.span().begin(), r.span().end());
  EXPECT_EQ(vals, (std::set<float>{2, 3, 4}));
  EXPECT_TRUE(fec::testing::throws_with<fec::ValueError>([&] { fec::randn<float>({2}, g, 0, -1); }, {"randn()", "-1"}));
  EXPECT_TRUE(fec::testing::throws_with<fec::ValueError>([&] { fec::rand_uniform<float>({2}, g, 1, 0); },
                                                         {"rand_uniform()"}));
}

}  // namespace FEC_TEST_UNIT

// clip_grad_norm_ / clip_grad_value_: torch parity (fixture from make_fixtures.py), the
// skip of undefined gradients, thread-count independence, and the option checks.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "fec/core/parallel.hpp"
#include "fec/core/random.hpp"
#include "fec/optim/clip_grad.hpp"
#include "support/fixtures.hpp"
#include "support/threads.hpp"

namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)
using fec::Tensor;
using fec::Var;
using fec::optim::clip_grad_norm_;
using fec::optim::clip_grad_value_;

const auto& clip_fixture() {
  static const auto f = fec::testing::load_fixture<double>("optim/clip.safetensors");
  return f;
}

std::vector<Var<double>> fixture_params() {
  const auto& f = clip_fixture();
  std::vector<Var<double>> ps;
  for (const char* g : {"g0", "g1"}) {
    Var<double> p = fec::param(Tensor<double>::zeros(fec::testing::fixture_entry(f, std::string("clip.grad.") + g).shape()));
    p.mutable_grad() = fec::testing::fixture_entry(f, std::string("clip.grad.") + g).clone();
    ps.push_back(p);
  }
  return ps;
}

TEST(ClipGradNorm, MatchesTorch) {
  const double inf = std::numeric_limits<double>::infinity();
  const struct {
    const char* name;
    double max_norm, norm_type;
  } cases[] = {{"l2", 1.0, 2.0}, {"inf", 0.5, inf}, {"l1", 2.0, 1.0}, {"l3", 1.5, 3.0}, {"noclip", 100.0, 2.0}};
  const auto& f = clip_fixture();
  for (const auto& c : cases) {
    SCOPED_TRACE(c.name);
    auto ps = fixture_params();
    const double total = clip_grad_norm_(ps, c.max_norm, c.norm_type);
    const std::string prefix = std::string("clip.") + c.name + ".";
    EXPECT_NEAR(total, fec::testing::fixture_entry(f, prefix + "total").item(), 1e-12 * total);
    EXPECT_TRUE(fec::testing::allclose(ps[0].grad(), fec::testing::fixture_entry(f, prefix + "g0"), 1e-12));
    EXPECT_TRUE(fec::testing::allclose(ps[1].grad(), fec::testing::fixture_entry(f, prefix + "g1"), 1e-12));
  }
}

TEST(ClipGradNorm, ClipsToMaxNormAndLeavesSmallGradientsBitwise) {
  Var<float> a = fec::param(Tensor<float>::zeros({2})), b = fec::param(Tensor<float>::zeros({1})),
             none = fec::param(Tensor<float>::zeros({3}));
  a.mutable_grad() = Tensor<float>::from({2}, {3.0f, 0.0f});
  b.mutable_grad() = Tensor<float>::from({1}, {4.0f});
  EXPECT_FLOAT_EQ(clip_grad_norm_<float>({a, none, b}, 1.0), 5.0f);  // none has no gradient: ignored
  EXPECT_FALSE(none.grad().defined());
  EXPECT_NEAR(a.grad()[0], 3.0 / (5 + 1e-6), 1e-7);
  EXPECT_NEAR(b.grad()[0], 4.0 / (5 + 1e-6), 1e-7);
  const Tensor<float> before = a.grad().clone();
  EXPECT_NEAR(clip_grad_norm_<float>({a, b}, 10.0), 1.0, 1e-6);
  EXPECT_TRUE(fec::bitwise_equal(a.grad(), before));  // coefficient >= 1: untouched
  EXPECT_EQ(clip_grad_norm_<float>({none}, 1.0), 0.0f);
}

TEST(ClipGradNorm, TotalDoesNotDependOnTheThreadCount) {
  FEC_SKIP_WITHOUT_TWO_THREADS();
  fec::Generator gen(11);
  Var<float> p = fec::param(Tensor<float>::zeros({300000}));
  const Tensor<float> g = fec::randn<float>({300000}, gen);
  float totals[2];
  const int saved = fec::num_threads();
  for (int threads : {1, 2}) {
    fec::set_num_threads(threads);
    p.mutable_grad() = g.clone();
    totals[threads - 1] = clip_grad_norm_<float>({p}, 1.0);
  }
  fec::set_num_threads(saved);
  EXPECT_EQ(totals[0], totals[1]);
  EXPECT_NEAR(totals[0], std::sqrt(300000.0), 0.01 * std::sqrt(300000.0));
}

TEST(ClipGradNorm, LongGradientsMatchASequentialSum) {
  // 2 blocks of 2^14 plus a tail of 5 (not a multiple of the 8 partial sums): every element,
  // the tail's included, must count. A lost element of the tail (values ~ N(0, 1)) moves the
  // L1 norm by ~1e-5 relative and the L2 norm by ~1e-5 too, far above the 1e-12 allowed.
  fec::Generator gen(3);
  const fec::index_t n = 2 * (fec::index_t{1} << 14) + 5;
  const Tensor<float> g = fec::randn<float>({n}, gen);
  long double l1 = 0, l2 = 0, l3 = 0;
  for (fec::index_t i = 0; i < n; ++i) {
    const long double a = std::abs(static_cast<long double>(g[i]));
    l1 += a;
    l2 += a * a;
    l3 += a * a * a;
  }
  const struct {
    double p;
    long double expect;
  } cases[] = {{1.0, l1}, {2.0, std::sqrt(l2)}, {3.0, std::cbrt(l3)}};
  for (const auto& c : cases) {
    SCOPED_TRACE(c.p);
    Var<float> p = fec::param(Tensor<float>::zeros({n}));
    p.mutable_grad() = g.clone();
    const double total = clip_grad_norm_<float>({p}, 1e30, c.p);  // no clipping: only the norm
    EXPECT_NEAR(total, static_cast<double>(c.expect), 1e-6 * static_cast<double>(c.expect));
    EXPECT_NEAR(fec::optim::detail::norm_of(g, c.p), static_cast<double>(c.expect), 1e-12 * static_cast<double>(c.expect));
  }
}

TEST(ClipGradNorm, NonFiniteNormsAndBadArguments) {
  Var<float> a = fec::param(Tensor<float>::zeros({2}));
  a.mutable_grad() = Tensor<float>::from({2}, {std::numeric_limits<float>::infinity(), 1.0f});
  EXPECT_THROW(clip_grad_norm_<float>({a}, 1.0, 2.0, /*error_if_nonfinite=*/true), fec::ValueError);
  EXPECT_EQ(a.grad()[1], 1.0f);  // unchanged by the rejected call
  EXPECT_TRUE(std::isinf(clip_grad_norm_<float>({a}, 1.0)));  // torch's default: scale anyway
  EXPECT_THROW(clip_grad_norm_<float>({a}, -1.0), fec::ValueError);
  EXPECT_THROW(clip_grad_norm_<float>({a}, 1.0, 0.0), fec::ValueError);
  EXPECT_THROW(clip_grad_norm_<float>({Var<float>()}, 1.0), fec::ValueError);
}

TEST(ClipGradValue, ClampsEveryElement) {
  Var<double> a = fec::param(Tensor<double>::zeros({4}));
  a.mutable_grad() = Tensor<double>::from({4}, {-3.0, -0.5, 0.2, 7.0});
  clip_grad_value_<double>({a, fec::param(Tensor<double>::zeros({1}))}, 1.0);
  EXPECT_TRUE(fec::bitwise_equal(a.grad(), Tensor<double>::from({4}, {-1.0, -0.5, 0.2, 1.0})));
  EXPECT_THROW(clip_grad_value_<double>({a}, -1.0), fec::ValueError);
}
}  // namespace FEC_TEST_UNIT

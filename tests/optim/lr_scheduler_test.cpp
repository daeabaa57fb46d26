// Learning-rate schedules: torch parity (fixture from make_fixtures.py), WarmupCosineLR
// against its closed form with min_lr, state round trip, and errors.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

#include "fec/optim/lr_scheduler.hpp"
#include "fec/optim/sgd.hpp"
#include "support/fixtures.hpp"

namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)
using fec::Tensor;
using fec::Var;
using namespace fec::optim;

/// A two-group SGD with base lrs 0.1 and 0.02, as in make_fixtures.py.
SGD<double> two_group_sgd() {
  return SGD<double>({{.params = {fec::param(Tensor<double>::zeros({1}))}, .lr = 0.1},
                      {.params = {fec::param(Tensor<double>::zeros({1}))}, .lr = 0.02}});
}

/// Compares the lrs at t = 0 (after construction) and after each step with sched.<name>.
void expect_sequence(LrScheduler& sched, SGD<double>& opt, const std::string& name) {
  SCOPED_TRACE(name);
  static const auto f = fec::testing::load_fixture<double>("optim/schedulers.safetensors");
  const Tensor<double>& want = fec::testing::fixture_entry(f, "sched." + name);
  for (fec::index_t t = 0; t < want.size(0); ++t) {
    if (t > 0) sched.step(opt);
    ASSERT_EQ(sched.last_step(), t);
    for (std::size_t g = 0; g < 2; ++g) {
      const double expected = want.at({t, static_cast<fec::index_t>(g)});
      EXPECT_NEAR(opt.lr(g), expected, 1e-12 * expected + 1e-15) << "t " << t << " group " << g;
      EXPECT_NEAR(sched.last_lr()[g], expected, 1e-12 * expected + 1e-15);
    }
  }
}

TEST(LrScheduler, StepLRMatchesTorch) {
  auto opt = two_group_sgd();
  StepLR sched(opt, {.step_size = 3, .gamma = 0.5});
  expect_sequence(sched, opt, "step");
}

TEST(LrScheduler, WarmupCosineWithoutWarmupIsTorchsCosineAnnealing) {
  auto opt = two_group_sgd();
  WarmupCosineLR sched(opt, {.warmup_steps = 0, .total_steps = 10, .min_lr = 1e-3});
  expect_sequence(sched, opt, "cosine");
}

TEST(LrScheduler, WarmupCosineWithZeroMinIsTransformersScheduleWithWarmup) {
  auto opt = two_group_sgd();
  WarmupCosineLR sched(opt, {.warmup_steps = 3, .total_steps = 12});
  expect_sequence(sched, opt, "warmup_cos");
}

TEST(LrScheduler, LambdaLRMatchesTorch) {
  auto opt = two_group_sgd();
  LambdaLR sched(opt, [](fec::index_t t) { return std::pow(0.9, static_cast<double>(t)); });
  expect_sequence(sched, opt, "lambda");
}

TEST(LrScheduler, WarmupCosineClosedForm) {
  // base 0.1, min_lr 0.01, warm-up 4, total 12.
  auto opt = two_group_sgd();
  WarmupCosineLR sched(opt, {.warmup_steps = 4, .total_steps = 12, .min_lr = 0.01});
  const double pi = std::numbers::pi;
  const std::pair<fec::index_t, double> points[] = {
      {0, 0.0},
      {1, 0.025},
      {2, 0.05},
      {4, 0.1},
      {6, 0.01 + 0.09 * (1 + std::cos(pi * 2 / 8)) / 2},
      {8, 0.055},  // half way: cos(pi / 2) = 0
      {11, 0.01 + 0.09 * (1 + std::cos(pi * 7 / 8)) / 2},
      {12, 0.01},
      {20, 0.01},
  };
  for (const auto& [t, lr] : points) {
    while (sched.last_step() < t) sched.step(opt);
    EXPECT_NEAR(opt.lr(0), lr, 1e-15) << "t " << t;
  }
  EXPECT_NEAR(opt.lr(1), 0.01, 1e-15);  // every group ends at min_lr
}

TEST(LrScheduler, StateRoundTripResumesTheSequence) {
  auto opt = two_group_sgd();
  WarmupCosineLR sched(opt, {.warmup_steps = 2, .total_steps = 10});
  for (int k = 0; k < 5; ++k) sched.step(opt);
  const auto state = sched.state_dict<double>();
  auto opt2 = two_group_sgd();
  opt2.set_lr(0.7);  // different lrs now: the base lrs come from the state
  WarmupCosineLR resumed(opt2, {.warmup_steps = 2, .total_steps = 10});
  resumed.load_state_dict(state);
  EXPECT_EQ(resumed.base_lrs(), sched.base_lrs());
  sched.step(opt);
  resumed.step(opt2);
  EXPECT_EQ(opt2.lr(0), opt.lr(0));
  EXPECT_EQ(opt2.lr(1), opt.lr(1));
  EXPECT_EQ(resumed.last_step(), 6);

  auto bad = state;
  bad.erase("base_lr.1");
  bad.emplace("base_lr.2", Tensor<double>::scalar(0.1));
  bad.insert_or_assign("last_step", Tensor<double>::scalar(-1));
  try {
    resumed.load_state_dict(bad);
    ADD_FAILURE() << "no error";
  } catch (const fec::ValueError& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find("WarmupCosineLR::load_state_dict()"), std::string::npos) << msg;
    EXPECT_NE(msg.find("base_lr.1: missing"), std::string::npos) << msg;
    EXPECT_NE(msg.find("base_lr.2: unexpected entry"), std::string::npos) << msg;
    EXPECT_NE(msg.find("last_step: expected one non-negative integer"), std::string::npos) << msg;
  }
  EXPECT_EQ(resumed.last_step(), 6);
}

TEST(LrScheduler, Errors) {
  auto opt = two_group_sgd();
  EXPECT_THROW(StepLR(opt, {.step_size = 0}), fec::ValueError);
  EXPECT_THROW(StepLR(opt, {.step_size = 2, .gamma = -1}), fec::ValueError);
  EXPECT_THROW(WarmupCosineLR(opt, {.warmup_steps = 5, .total_steps = 4}), fec::ValueError);
  EXPECT_THROW(WarmupCosineLR(opt, {.total_steps = 0}), fec::ValueError);
  EXPECT_THROW(WarmupCosineLR(opt, {.total_steps = 4, .min_lr = -1}), fec::ValueError);
  EXPECT_THROW(LambdaLR(opt, LambdaLR::Function{}), fec::ValueError);
  // A schedule that turns negative throws and leaves the lrs and the step as they were.
  LambdaLR bad(opt, [](fec::index_t t) { return 1.0 - 0.5 * static_cast<double>(t); });
  bad.step(opt);
  bad.step(opt);
  EXPECT_THROW(bad.step(opt), fec::ValueError);
  EXPECT_EQ(bad.last_step(), 2);
  EXPECT_EQ(opt.lr(0), 0.0);
  // The optimizer must have as many groups as at construction.
  SGD<double> one({fec::param(Tensor<double>::zeros({1}))}, {.lr = 0.1});
  StepLR sched(opt, {.step_size = 1});
  EXPECT_THROW(sched.step(one), fec::ValueError);
}
}  // namespace FEC_TEST_UNIT

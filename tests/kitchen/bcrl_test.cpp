// tests/kitchen/bcrl_test.cpp: the BC+RL task (kitchen/bcrl.hpp) reads its future from the
// condition's provider: the expert's demonstration of the same seed for GTFuture by default, a
// given provider for GenFuture and WrongFuture (refused without one), none for NoFuture.
#include <gtest/gtest.h>

#include "kitchen/bcrl.hpp"
#include "kitchen_test_util.hpp"
#include "support/expect_error.hpp"

namespace FEC_TEST_UNIT {

using fec::index_t;
using fec::Tensor;
using Policy = fec::kitchen::test::SmallBCPolicy;
namespace kitchen = fec::kitchen;
using fec::conditioning::FutureCondition;
using fec::testing::throws_with;

using fec::kitchen::test::small_bc_policy;

const kitchen::BCEvalOptions kOpt{.max_steps = 20, .record = {.width = 16, .height = 16}};

std::vector<float> g_of(const kitchen::ResidualKitchenTask<Policy>& task) {
  const auto o = task.observation();
  return {o.g.begin(), o.g.end()};
}

TEST(KitchenResidualTask, FutureComesFromTheProviderOfTheCondition) {
  Policy p = small_bc_policy();
  // GTFuture by default: the expert's demonstration of the seed, as a provider returning it gives.
  kitchen::ResidualKitchenTask<Policy> gt(p, kitchen::TaskId::open_drawer, 0, FutureCondition::gt_future, kOpt);
  gt.reset(3);
  std::vector<std::uint64_t> asked;
  kitchen::ResidualKitchenTask<Policy> same(p, kitchen::TaskId::open_drawer, 0, FutureCondition::gt_future, kOpt,
                                           [&](std::uint64_t seed) {
                                             asked.push_back(seed);
                                             return kitchen::record_episode(kitchen::TaskId::open_drawer, seed, kOpt.record);
                                           });
  same.reset(3);
  EXPECT_EQ(asked, std::vector<std::uint64_t>{3});
  EXPECT_EQ(g_of(gt), g_of(same));
  // WrongFuture: another task's demonstration changes g.
  kitchen::ResidualKitchenTask<Policy> wrong(p, kitchen::TaskId::open_drawer, 0, FutureCondition::wrong_future, kOpt,
                                            [&](std::uint64_t seed) {
                                              return kitchen::record_episode(kitchen::TaskId::close_drawer, seed, kOpt.record);
                                            });
  wrong.reset(3);
  EXPECT_NE(g_of(gt), g_of(wrong));
  // A step runs and reports its events; the next observation is the new decision's.
  std::vector<float> action(7, 0.f);
  const auto ev = wrong.step(action);
  EXPECT_FALSE(ev.broken);
  EXPECT_EQ(wrong.env().steps(), 1);
}

TEST(KitchenResidualTask, GeneratedAndWrongFuturesNeedAProvider) {
  Policy p = small_bc_policy();
  for (FutureCondition c : {FutureCondition::gen_future, FutureCondition::wrong_future})
    EXPECT_TRUE(throws_with<fec::ValueError>(
        [&] { kitchen::ResidualKitchenTask<Policy>(p, kitchen::TaskId::open_drawer, 0, c, kOpt); },
        {"ResidualKitchenTask()", std::string(fec::conditioning::to_string(c)), "FutureProvider"}));
  // NoFuture reads nothing: the null clip of the current frame.
  kitchen::ResidualKitchenTask<Policy> none(p, kitchen::TaskId::open_drawer, 0, FutureCondition::no_future, kOpt);
  none.reset(3);
  EXPECT_EQ(none.observation().g.size(), 5u);
}

}  // namespace FEC_TEST_UNIT

// tests/kitchen/bc_long_test.cpp (label long): the BC check, as kitchen_bc runs it:
// 50 expert demonstrations of each of open_drawer, close_drawer and turn_on_led, one BCPolicy
// trained on GT futures (frozen encoder, 80 epochs at most, early stopping), then 50 closed-loop
// episodes per task on held-out seeds under GTFuture: each task reaches at least 80% success.
// The NoFuture (null future) and WrongFuture figures are printed, and asserted below GTFuture's
// mean, the paper's Table I pattern. About 50 s on one core (OMP_NUM_THREADS=1).
#include <gtest/gtest.h>

#include <cstdio>

#include "kitchen/bc.hpp"

namespace FEC_TEST_UNIT {

namespace kitchen = fec::kitchen;
using fec::conditioning::FutureCondition;

TEST(KitchenBCLong, GTFutureReachesEightyPercentOnHeldOutSeeds) {
  const std::vector<kitchen::TaskId> tasks{kitchen::TaskId::open_drawer, kitchen::TaskId::close_drawer,
                                           kitchen::TaskId::turn_on_led};
  kitchen::KitchenBCPolicy policy = kitchen::make_kitchen_bc_policy(3, true, 0);
  fec::policy::BCDataset<float> data(policy);
  EXPECT_EQ(kitchen::record_bc_demos(policy, data, tasks, 50, false), 0);
  const auto tr = fec::policy::train_bc(policy, data, {.epochs = 80, .patience = 10, .seed = 0, .progress = false});
  const std::vector<FutureCondition> conds{FutureCondition::gt_future, FutureCondition::no_future,
                                           FutureCondition::wrong_future};
  const auto wins = kitchen::evaluate_bc(policy, tasks, 50, conds, false);
  double mean[3] = {0, 0, 0};
  for (std::size_t t = 0; t < tasks.size(); ++t) {
    std::printf("%-14s GTFuture %3d%%  NoFuture %3d%%  WrongFuture %3d%%\n",
                std::string(kitchen::task_name(tasks[t])).c_str(), 2 * wins[t][0], 2 * wins[t][1], 2 * wins[t][2]);
    EXPECT_GE(wins[t][0], 40) << kitchen::task_name(tasks[t]) << ": " << wins[t][0] << "/50 under GTFuture";
    for (int c = 0; c < 3; ++c) mean[c] += wins[t][c] / 150.0;
  }
  std::printf("trained %zu epochs in %.1f s\n", tr.history.size(), tr.seconds);
  EXPECT_LT(mean[1], mean[0]);
  EXPECT_LT(mean[2], mean[0]);
}

}  // namespace FEC_TEST_UNIT

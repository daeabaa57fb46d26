// Tests of kitchen/expert.hpp: every task's scripted expert succeeds on >= 95% of 100 seeds
// within 200 steps (the bar), never makes an invalid step, and is seedable.
#include <gtest/gtest.h>

#include <kitchen/env.hpp>
#include <kitchen/expert.hpp>

using namespace fec::kitchen;

namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

struct Rollout {
  bool success = false;
  bool invalid = false;
  int steps = 0;
  std::vector<Action> actions;
};

Rollout roll(TaskId task, std::uint64_t seed, ExpertOptions opt = {}) {
  KitchenEnv env({.task = std::string(task_name(task))});  // state only: no rendering
  opt.seed = seed;
  ScriptedExpert expert(task, opt);
  expert.reset(env.reset(seed).state);
  Rollout r;
  for (;;) {
    const Action a = expert.act(env.state());
    r.actions.push_back(a);
    const auto s = env.step(a);
    if (s.done()) {
      r.success = s.success;
      r.invalid = s.invalid;
      r.steps = env.steps();
      return r;
    }
  }
}

class ExpertSuccess : public ::testing::TestWithParam<TaskId> {};


TEST_P(ExpertSuccess, AtLeast95PercentOver100SeedsWithin200Steps) {
  const TaskId task = GetParam();
  int successes = 0, invalid = 0, longest = 0;
  for (std::uint64_t seed = 0; seed < 100; ++seed) {
    const Rollout r = roll(task, seed);
    successes += r.success;
    invalid += r.invalid;
    longest = std::max(longest, r.steps);
  }
  RecordProperty("successes", successes);
  EXPECT_GE(successes, 95) << task_name(task) << ": " << successes << "/100";
  EXPECT_EQ(invalid, 0) << task_name(task);
  EXPECT_LE(longest, 200);
}

INSTANTIATE_TEST_SUITE_P(AllTasks, ExpertSuccess,
                         ::testing::Values(TaskId::open_drawer, TaskId::close_drawer, TaskId::turn_on_lightbulb,
                                           TaskId::turn_off_lightbulb, TaskId::turn_on_led, TaskId::turn_off_led,
                                           TaskId::push_into_drawer, TaskId::move_slider_left,
                                           TaskId::robocasa_close_drawer, TaskId::robocasa_open_single_door),
                         [](const auto& info) { return std::string(task_name(info.param)); });

TEST(KitchenExpert, SeedableAndNoisy) {
  const Rollout a = roll(TaskId::open_drawer, 3), b = roll(TaskId::open_drawer, 3);
  EXPECT_EQ(a.actions, b.actions);
  // The same start with another expert noise seed gives other actions.
  KitchenEnv env({.task = "open_drawer"});
  const SceneState start = env.reset(3).state;
  ScriptedExpert e1(TaskId::open_drawer, {.seed = 1}), e2(TaskId::open_drawer, {.seed = 2});
  e1.reset(start);
  e2.reset(start);
  EXPECT_NE(e1.act(start), e2.act(start));
  // Without noise the expert still succeeds, and its actions are the plan's.
  const Rollout quiet = roll(TaskId::open_drawer, 3, {.action_noise = 0.0, .goal_jitter = 0.0, .yaw_jitter = 0.0});
  EXPECT_TRUE(quiet.success);
  EXPECT_NE(quiet.actions, a.actions);
}

TEST(KitchenExpert, ActionsAreValid) {
  const Rollout r = roll(TaskId::push_into_drawer, 7);
  for (const Action& a : r.actions) {
    for (int i = 0; i < 6; ++i) {
      EXPECT_GE(a[i], -1.0);
      EXPECT_LE(a[i], 1.0);
    }
    EXPECT_TRUE(a[6] == 1.0 || a[6] == -1.0);
  }
  EXPECT_THROW(ScriptedExpert(TaskId::open_drawer, {.action_noise = -1.0}), fec::ValueError);
  ScriptedExpert e(TaskId::open_drawer);
  EXPECT_THROW(e.act(sample_initial_state(TaskId::open_drawer, 0)), fec::Error);  // no reset
  EXPECT_THROW(e.reset(sample_initial_state(TaskId::robocasa_close_drawer, 0)), fec::ValueError);
}

}  // namespace FEC_TEST_UNIT

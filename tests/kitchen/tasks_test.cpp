// Tests of kitchen/tasks.hpp: names, instructions, preconditions, initial states, success rules
// (REFERENCES.md section 4).
#include <gtest/gtest.h>

#include <kitchen/tasks.hpp>

#include "kitchen_test_util.hpp"

using namespace fec::kitchen;

TEST(KitchenTasks, NamesAndScenes) {
  const std::vector<std::string> calvin_names = {"open_drawer", "close_drawer", "turn_on_lightbulb", "turn_off_lightbulb",
                                                 "turn_on_led", "turn_off_led", "push_into_drawer", "move_slider_left"};
  std::vector<std::string> got;
  for (TaskId t : tasks_of(SceneKind::calvin)) got.emplace_back(task_name(t));
  EXPECT_EQ(got, calvin_names);
  got.clear();
  for (TaskId t : tasks_of(SceneKind::robocasa)) got.emplace_back(task_name(t));
  EXPECT_EQ(got, (std::vector<std::string>{"CloseDrawer", "OpenSingleDoor"}));
  for (const auto& t : kTasks) EXPECT_EQ(task_from_name(t.name), t.id);
}

TEST(KitchenTasks, UnknownTaskListsTheValidOnes) {
  try {
    task_from_name("open_the_fridge");
    FAIL() << "expected ValueError";
  } catch (const fec::ValueError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("'open_the_fridge'"), std::string::npos) << m;
    for (const auto& t : kTasks) EXPECT_NE(m.find(std::string(t.name)), std::string::npos) << m;
  }
}

TEST(KitchenTasks, InstructionsAreCalvinsEvaluationStrings) {
  EXPECT_EQ(task_info(TaskId::open_drawer).instruction, "pull the handle to open the drawer");
  EXPECT_EQ(task_info(TaskId::close_drawer).instruction, "push the handle to close the drawer");
  EXPECT_EQ(task_info(TaskId::move_slider_left).instruction, "push the sliding door to the left side");
  EXPECT_EQ(task_info(TaskId::turn_on_lightbulb).instruction, "use the switch to turn on the light bulb");
  EXPECT_EQ(task_info(TaskId::turn_off_lightbulb).instruction, "use the switch to turn off the light bulb");
  EXPECT_EQ(task_info(TaskId::turn_on_led).instruction, "press the button to turn on the led light");
  EXPECT_EQ(task_info(TaskId::turn_off_led).instruction, "press the button to turn off the led light");
  EXPECT_EQ(task_info(TaskId::push_into_drawer).instruction, "slide the block that it falls into the drawer");
  EXPECT_EQ(task_info(TaskId::robocasa_close_drawer).instruction, "close the left drawer");
  EXPECT_EQ(task_info(TaskId::robocasa_open_single_door).instruction, "open the cabinet door");
  const auto v = instructions(TaskId::open_drawer);
  EXPECT_EQ(v, (std::vector<std::string_view>{"pull the handle to open the drawer", "open the drawer", "pull the drawer"}));
  EXPECT_EQ(instructions(TaskId::turn_on_lightbulb)[1], "turn on the yellow light");
  EXPECT_EQ(instructions(TaskId::turn_on_lightbulb)[2], "move up the switch");
  EXPECT_EQ(instructions(TaskId::turn_on_led)[1], "turn on the green light");
  EXPECT_EQ(instructions(TaskId::push_into_drawer)[1], "push the block into the drawer");
  EXPECT_EQ(instructions(TaskId::move_slider_left)[1], "move the sliding door to the left");
}

TEST(KitchenTasks, InitialStatesMeetPreconditionsAndRanges) {
  for (const auto& t : kTasks)
    for (std::uint64_t seed = 0; seed < 300; ++seed) {
      const SceneState s = sample_initial_state(t.id, seed);
      ASSERT_TRUE(precondition_holds(t.id, s)) << t.name << " seed " << seed;
      ASSERT_FALSE(task_success(t.id, s, s)) << t.name << " seed " << seed;
      ASSERT_EQ(s.scene, t.scene);
      ASSERT_TRUE(layout::workspace(s.scene).contains(s.ee.position));
      if (s.scene == SceneKind::calvin) {
        ASSERT_TRUE(calvin::kDrawer.contains(s.joints.drawer));
        ASSERT_TRUE(calvin::kSlider.contains(s.joints.slider));
        ASSERT_TRUE(calvin::kSwitch.contains(s.joints.light_switch));
        ASSERT_EQ(s.lightbulb, s.joints.light_switch > calvin::kSwitchThreshold);
        for (int b = 0; b < s.num_blocks; ++b)
          if (!s.blocks[b].in_drawer) {
            ASSERT_DOUBLE_EQ(s.blocks[b].position.z(), layout::kBlockHalf);
          }
      } else {
        ASSERT_TRUE(robocasa::kDrawer.contains(s.joints.drawer));
        ASSERT_TRUE(robocasa::kDoor.contains(s.joints.door));
      }
    }
  // RoboCasa's start distributions: drawer 90-100% open, door closed.
  for (std::uint64_t seed = 0; seed < 100; ++seed) {
    const double o = robocasa_drawer_opening(sample_initial_state(TaskId::robocasa_close_drawer, seed));
    EXPECT_GE(o, 0.9);
    EXPECT_LE(o, 1.0);
    EXPECT_EQ(sample_initial_state(TaskId::robocasa_open_single_door, seed).joints.door, 0.0);
  }
}

TEST(KitchenTasks, RandomScenesCoverEveryPrecondition) {
  for (SceneKind scene : {SceneKind::calvin, SceneKind::robocasa}) {
    fec::Generator g(11);
    std::vector<int> holds(kNumTasks, 0);
    bool some_block_in_drawer = false;
    for (int i = 0; i < 400; ++i) {
      const SceneState s = sample_scene(scene, g);
      for (TaskId t : tasks_of(scene)) holds[static_cast<int>(t)] += precondition_holds(t, s);
      for (int b = 0; b < s.num_blocks; ++b) some_block_in_drawer |= s.blocks[b].in_drawer;
    }
    for (TaskId t : tasks_of(scene)) {
      EXPECT_GT(holds[static_cast<int>(t)], 40) << task_name(t);   // holds in some scenes
      EXPECT_LT(holds[static_cast<int>(t)], 360) << task_name(t);  // and not in others
    }
    if (scene == SceneKind::calvin) {
      EXPECT_TRUE(some_block_in_drawer);
    }
  }
}

TEST(KitchenTasks, SameSeedSameStateOtherSeedOtherState) {
  using fec::kitchen::test::same_state;
  for (const auto& t : kTasks) {
    EXPECT_TRUE(same_state(sample_initial_state(t.id, 5), sample_initial_state(t.id, 5)));
    EXPECT_FALSE(same_state(sample_initial_state(t.id, 5), sample_initial_state(t.id, 6)));
  }
}

TEST(KitchenTasks, SuccessIsRelativeToTheStart) {
  SceneState start = test::calvin_state();
  start.joints.drawer = 0.05;
  SceneState now = start;
  now.joints.drawer = 0.05 + 0.119;
  EXPECT_FALSE(task_success(TaskId::open_drawer, start, now));
  now.joints.drawer = 0.05 + 0.121;
  EXPECT_TRUE(task_success(TaskId::open_drawer, start, now));
  // The same absolute opening from a more open start is not a success.
  SceneState open_start = start;
  open_start.joints.drawer = 0.10;
  EXPECT_FALSE(task_success(TaskId::open_drawer, open_start, now));

  start.joints.drawer = 0.20;
  now.joints.drawer = 0.20 - 0.121;
  EXPECT_TRUE(task_success(TaskId::close_drawer, start, now));
  now.joints.drawer = 0.20 - 0.119;
  EXPECT_FALSE(task_success(TaskId::close_drawer, start, now));

  start.joints.slider = 0.05;
  now = start;
  now.joints.slider = 0.05 + 0.149;
  EXPECT_FALSE(task_success(TaskId::move_slider_left, start, now));
  now.joints.slider = 0.05 + 0.151;
  EXPECT_TRUE(task_success(TaskId::move_slider_left, start, now));

  start.led = false;
  now = start;
  now.led = true;
  EXPECT_TRUE(task_success(TaskId::turn_on_led, start, now));
  EXPECT_FALSE(task_success(TaskId::turn_off_led, start, now));
  EXPECT_FALSE(task_success(TaskId::turn_on_led, now, now));  // already on at the start
  start.lightbulb = true;
  now = start;
  now.lightbulb = false;
  EXPECT_TRUE(task_success(TaskId::turn_off_lightbulb, start, now));
  EXPECT_FALSE(task_success(TaskId::turn_on_lightbulb, start, now));
}

TEST(KitchenTasks, PushIntoDrawerNeedsABlockFromTheTableNotTouched) {
  SceneState start = test::calvin_state();
  start.joints.drawer = 0.2;
  SceneState now = start;
  now.blocks[1].in_drawer = true;
  EXPECT_TRUE(task_success(TaskId::push_into_drawer, start, now));
  now.blocks[1].touched = true;  // the robot still touches it
  EXPECT_FALSE(task_success(TaskId::push_into_drawer, start, now));
  SceneState in_from_start = start;
  in_from_start.blocks[1].in_drawer = true;  // it was in the drawer already
  now.blocks[1].touched = false;
  EXPECT_FALSE(task_success(TaskId::push_into_drawer, in_from_start, now));
  SceneState touched_start = start;
  touched_start.blocks[1].touched = true;  // held by the robot at the start
  EXPECT_FALSE(task_success(TaskId::push_into_drawer, touched_start, now));
}

TEST(KitchenTasks, RoboCasaThresholds) {
  SceneState s = test::robocasa_state();
  s.joints.drawer = 0.049 * robocasa::kDrawer.hi;
  EXPECT_TRUE(task_success(TaskId::robocasa_close_drawer, s, s));
  s.joints.drawer = 0.051 * robocasa::kDrawer.hi;
  EXPECT_FALSE(task_success(TaskId::robocasa_close_drawer, s, s));
  s.joints.door = 0.9 * std::numbers::pi / 2;
  EXPECT_TRUE(task_success(TaskId::robocasa_open_single_door, s, s));
  s.joints.door = 0.89 * std::numbers::pi / 2;
  EXPECT_FALSE(task_success(TaskId::robocasa_open_single_door, s, s));
  EXPECT_GT(robocasa::kDoor.hi, std::numbers::pi / 2);  // "pi/2 and a bit beyond"
}

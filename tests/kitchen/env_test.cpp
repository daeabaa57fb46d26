// Tests of kitchen/env.hpp and fec/rl/env.hpp: the Environment concept, determinism, the step
// limit, success/timeout/invalid flags, and bad input that changes nothing.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include <fec/rl/env.hpp>
#include <kitchen/env.hpp>

#include "kitchen_test_util.hpp"

using namespace fec::kitchen;
using fec::kitchen::test::same_state;

static_assert(fec::rl::Environment<KitchenEnv>);

namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

// A fixed pseudo-random action sequence (no hidden state).
std::array<double, 7> wiggle(int k) {
  std::array<double, 7> a{};
  for (int i = 0; i < 7; ++i) a[i] = std::sin(0.37 * k + 1.3 * i) * 1.2;
  return a;
}


TEST(KitchenEnv, SameSeedAndActionsGiveSameStatesAndFrames) {
  for (const char* task : {"push_into_drawer", "OpenSingleDoor"}) {
    KitchenEnv a({.task = task, .render = true, .robot_free = true, .gripper_camera = true});
    KitchenEnv b({.task = task, .render = true, .robot_free = true, .gripper_camera = true});
    auto oa = a.reset(9), ob = b.reset(9);
    ASSERT_TRUE(same_state(oa.state, ob.state));
    ASSERT_EQ(oa.rgb, ob.rgb);
    for (int k = 0; k < 40 && !a.done(); ++k) {
      const auto ra = a.step(wiggle(k));
      const auto rb = b.step(wiggle(k));
      ASSERT_TRUE(same_state(ra.observation.state, rb.observation.state)) << task << " step " << k;
      ASSERT_EQ(ra.observation.rgb, rb.observation.rgb);
      ASSERT_EQ(ra.observation.robot_free_rgb, rb.observation.robot_free_rgb);
      ASSERT_EQ(ra.observation.gripper_rgb, rb.observation.gripper_rgb);
      ASSERT_EQ(ra.done, rb.done);
    }
    EXPECT_FALSE(same_state(a.reset(9).state, b.reset(10).state));
  }
}

TEST(KitchenEnv, ObservationFramesFollowTheOptions) {
  KitchenEnv plain({.task = "open_drawer"});
  const auto o = plain.reset(1);
  EXPECT_TRUE(o.rgb.rgb.empty());
  KitchenEnv big({.task = "open_drawer", .render = true, .width = 200, .height = 200, .gripper_camera = true});
  const auto ob = big.reset(1);
  EXPECT_EQ(ob.rgb.width, 200);
  EXPECT_EQ(ob.rgb.height, 200);
  EXPECT_EQ(ob.rgb.rgb.size(), 200u * 200u * 3u);
  EXPECT_EQ(ob.gripper_rgb.width, 84);
  EXPECT_TRUE(ob.robot_free_rgb.rgb.empty());
}

TEST(KitchenEnv, TimeoutAfterMaxStepsAndRewardIsLeftToTheRlCode) {
  KitchenEnv env({.task = "open_drawer"});
  EXPECT_EQ(env.options().max_steps, 200);
  EXPECT_EQ(env.action_dim(), 7u);
  env.reset(3);
  const std::array<double, 7> idle{0, 0, 0, 0, 0, 0, 1};
  fec::rl::StepResult<KitchenObservation> r;
  int steps = 0;
  do {
    r = env.step(idle);
    ++steps;
    EXPECT_EQ(r.reward, 0.0);
    EXPECT_FALSE(r.success);
  } while (!r.done);
  EXPECT_EQ(steps, 200);
  EXPECT_TRUE(r.timeout);
  EXPECT_FALSE(r.invalid);
  EXPECT_EQ(r.observation.step, 200);
  EXPECT_THROW(env.step(idle), fec::Error);  // the episode is over
  env.reset(3);
  EXPECT_NO_THROW(env.step(idle));
}

TEST(KitchenEnv, InvalidStepEndsTheEpisode) {
  KitchenEnv env({.task = "turn_on_led"});
  SceneState s = sample_initial_state(TaskId::turn_on_led, 0);
  s.ee.position = Vec3(0.0, 0.2, 0.005);
  env.reset_to(s);
  const auto r = env.step(std::array<double, 7>{0, 0, -1, 0, 0, 0, 1});
  EXPECT_TRUE(r.invalid);
  EXPECT_TRUE(r.done);
  EXPECT_FALSE(r.timeout);
  EXPECT_EQ(r.observation.state.ee.position, s.ee.position);
}

TEST(KitchenEnv, SuccessEndsTheEpisode) {
  KitchenEnv env({.task = "turn_on_led"});
  SceneState s = sample_initial_state(TaskId::turn_on_led, 0);
  const Vec3 c = layout::calvin_button_cap(0.0).center();
  s.ee.position = Vec3(c.x(), c.y(), 0.05);
  env.reset_to(s);
  const auto r = env.step(std::array<double, 7>{0, 0, -1, 0, 0, 0, 1});  // press 2 cm down
  EXPECT_TRUE(r.observation.state.led);
  EXPECT_TRUE(r.success);
  EXPECT_TRUE(r.done);
}

TEST(KitchenEnv, NonFiniteActionIsAnErrorAndChangesNothing) {
  KitchenEnv env({.task = "push_into_drawer"});
  env.reset(5);
  env.step(wiggle(0));
  const SceneState before = env.state();
  const int steps = env.steps();
  for (double bad : {std::numeric_limits<double>::quiet_NaN(), std::numeric_limits<double>::infinity(),
                     -std::numeric_limits<double>::infinity()}) {
    std::array<double, 7> a = wiggle(1);
    a[2] = bad;
    try {
      env.step(a);
      FAIL() << "expected ValueError";
    } catch (const fec::ValueError& e) {
      EXPECT_NE(std::string(e.what()).find("action[2]"), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find("KitchenEnv::step()"), std::string::npos) << e.what();
    }
    EXPECT_TRUE(same_state(env.state(), before));
    EXPECT_EQ(env.steps(), steps);
  }
  const std::array<double, 6> short_action{};
  EXPECT_THROW(env.step(short_action), fec::ValueError);
  EXPECT_TRUE(same_state(env.state(), before));
  EXPECT_NO_THROW(env.step(wiggle(1)));  // the episode goes on
}

TEST(KitchenEnv, BadOptionsAndNames) {
  try {
    KitchenEnv env({.task = "open_fridge"});
    FAIL() << "expected ValueError";
  } catch (const fec::ValueError& e) {
    EXPECT_NE(std::string(e.what()).find("open_drawer, close_drawer"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("OpenSingleDoor"), std::string::npos) << e.what();
  }
  EXPECT_THROW(KitchenEnv({.task = "open_drawer", .max_steps = 0}), fec::ValueError);
  EXPECT_THROW(KitchenEnv({.task = "open_drawer", .width = 0}), fec::ValueError);
  KitchenEnv env({.task = "CloseDrawer"});
  EXPECT_THROW(env.step(wiggle(0)), fec::Error);  // no reset yet
  EXPECT_THROW(env.reset_to(sample_initial_state(TaskId::open_drawer, 0)), fec::ValueError);  // wrong scene
}

TEST(KitchenEnv, SceneJsonIsTheCurrentState) {
  KitchenEnv env({.task = "move_slider_left"});
  env.reset(2);
  env.step(wiggle(3));
  EXPECT_EQ(env.scene_json(), to_json(env.state()));
  const auto again = to_json(scene_state_from_json(env.scene_json()));
  EXPECT_EQ(again["joints"], env.scene_json()["joints"]);
  EXPECT_EQ(again["blocks"], env.scene_json()["blocks"]);
  EXPECT_EQ(again["end_effector"]["position"], env.scene_json()["end_effector"]["position"]);
}

}  // namespace FEC_TEST_UNIT

// Tests of kitchen/env.hpp and fec/rl/env.hpp: the Environment concept, determinism, the step
// limit, gymnasium's terminated/truncated and the success/timeout/invalid info, action bounds,
// the observation reused in place, and bad input that changes nothing. (The allocation count of
// rendered steps is env_alloc_test.cpp, its own program.)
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

// Minimal environments for the concept: one returning by value (as Pendulum-v1 would), one
// whose bounds are an array returned by value (a span made from it would dangle).
struct ByValueEnv {
  using Observation = std::array<double, 3>;
  Observation reset(std::uint64_t) { return {}; }
  fec::rl::StepResult<Observation> step(std::span<const double>) { return {}; }
  std::size_t action_dim() const { return 1; }
  std::span<const double> action_low() const { return low_; }
  const std::array<double, 1>& action_high() const { return high_; }
  std::array<double, 1> low_{-2.0}, high_{2.0};
};
struct TemporaryBoundsEnv : ByValueEnv {
  std::array<double, 1> action_low() const { return low_; }
};
struct NoBoundsEnv {
  using Observation = int;
  Observation reset(std::uint64_t) { return 0; }
  fec::rl::StepResult<Observation> step(std::span<const double>) { return {}; }
  std::size_t action_dim() const { return 1; }
};
static_assert(fec::rl::Environment<ByValueEnv>);
static_assert(!fec::rl::Environment<TemporaryBoundsEnv>);
static_assert(!fec::rl::Environment<NoBoundsEnv>);

TEST(StepResult, DoneIsTerminatedOrTruncated) {
  fec::rl::StepResult<int> r;
  EXPECT_FALSE(r.done());
  r.truncated = true;
  EXPECT_TRUE(r.done());
  r.truncated = false;
  r.terminated = true;
  EXPECT_TRUE(r.done());
  // The info flags alone do not end an episode.
  fec::rl::StepResult<int> info;
  info.success = info.timeout = info.invalid = true;
  EXPECT_FALSE(info.done());
}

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
      ASSERT_EQ(ra.terminated, rb.terminated);
      ASSERT_EQ(ra.truncated, rb.truncated);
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

TEST(KitchenEnv, TimeoutTruncatesAfterMaxStepsAndRewardIsLeftToTheRlCode) {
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
    EXPECT_FALSE(r.terminated) << steps;
    EXPECT_EQ(r.truncated, steps == 200) << steps;
  } while (!r.done() && steps < 1000);
  EXPECT_EQ(steps, 200);
  EXPECT_TRUE(r.timeout);
  EXPECT_TRUE(r.truncated);    // a time limit: the next state still has a value (bootstrap)
  EXPECT_FALSE(r.terminated);
  EXPECT_TRUE(env.done());
  EXPECT_FALSE(r.invalid);
  EXPECT_EQ(r.observation.step, 200);
  EXPECT_THROW(env.step(idle), fec::Error);  // the episode is over
  env.reset(3);
  const auto& again = env.step(idle);  // a new episode starts with clear flags
  EXPECT_FALSE(again.truncated);
  EXPECT_FALSE(again.timeout);
  EXPECT_FALSE(again.done());
  EXPECT_EQ(again.observation.step, 1);
}

TEST(KitchenEnv, InvalidStepEndsTheEpisode) {
  KitchenEnv env({.task = "turn_on_led"});
  SceneState s = sample_initial_state(TaskId::turn_on_led, 0);
  s.ee.position = Vec3(0.0, 0.2, 0.005);
  env.reset_to(s);
  const auto r = env.step(std::array<double, 7>{0, 0, -1, 0, 0, 0, 1});
  EXPECT_TRUE(r.invalid);
  EXPECT_TRUE(r.terminated);  // a broken step is terminal
  EXPECT_FALSE(r.truncated);
  EXPECT_TRUE(r.done());
  EXPECT_TRUE(env.done());
  EXPECT_FALSE(r.timeout);
  EXPECT_EQ(r.observation.state.ee.position, s.ee.position);
}

TEST(KitchenEnv, LastStepFlagsFollowGymnasium) {
  // An invalid step at the limit is terminal and also at the limit (gymnasium's TimeLimit
  // sets truncated there too); a success at the limit is terminal and not a timeout.
  SceneState s = sample_initial_state(TaskId::turn_on_led, 0);
  s.ee.position = Vec3(0.0, 0.2, 0.005);
  KitchenEnv env({.task = "turn_on_led", .max_steps = 1});
  env.reset_to(s);
  const auto& bad = env.step(std::array<double, 7>{0, 0, -1, 0, 0, 0, 1});
  EXPECT_TRUE(bad.invalid);
  EXPECT_TRUE(bad.timeout);
  EXPECT_TRUE(bad.terminated);
  EXPECT_TRUE(bad.truncated);
  const Vec3 c = layout::calvin_button_cap(0.0).center();
  s.ee.position = Vec3(c.x(), c.y(), 0.05);
  env.reset_to(s);
  const auto& good = env.step(std::array<double, 7>{0, 0, -1, 0, 0, 0, 1});
  EXPECT_TRUE(good.success);
  EXPECT_FALSE(good.timeout);
  EXPECT_TRUE(good.terminated);
  EXPECT_FALSE(good.truncated);
  EXPECT_FALSE(good.invalid);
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
  EXPECT_TRUE(r.terminated);  // success is a terminal state: no bootstrapping
  EXPECT_FALSE(r.truncated);
  EXPECT_TRUE(r.done());
}

TEST(KitchenEnv, ActionBoundsAreTheClippingLimits) {
  const KitchenEnv env({.task = "move_slider_left"});
  ASSERT_EQ(env.action_low().size(), env.action_dim());
  ASSERT_EQ(env.action_high().size(), env.action_dim());
  for (std::size_t i = 0; i < env.action_dim(); ++i) {
    EXPECT_EQ(env.action_low()[i], -1.0) << i;
    EXPECT_EQ(env.action_high()[i], 1.0) << i;
  }
  // Beyond a bound an entry acts as the bound; inside, every value counts.
  auto after = [&](std::size_t dim, double value) {
    KitchenEnv e({.task = "move_slider_left"});
    e.reset(4);
    std::array<double, 7> a{0, 0, 0, 0, 0, 0, 1};
    a[dim] = value;
    return e.step(a).observation.state;
  };
  for (std::size_t dim = 0; dim < 6; ++dim) {
    const double lo = env.action_low()[dim], hi = env.action_high()[dim];
    EXPECT_TRUE(same_state(after(dim, hi), after(dim, 3.0 * hi))) << dim;
    EXPECT_TRUE(same_state(after(dim, lo), after(dim, 3.0 * lo))) << dim;
    EXPECT_FALSE(same_state(after(dim, hi), after(dim, 0.5 * hi))) << dim;
    EXPECT_FALSE(same_state(after(dim, lo), after(dim, 0.5 * lo))) << dim;
  }
  // The gripper entry: the low bound closes the gripper, the high bound opens it.
  EXPECT_TRUE(after(6, env.action_low()[6]).ee.closed);
  EXPECT_FALSE(after(6, env.action_high()[6]).ee.closed);
}

TEST(KitchenEnv, ObservationIsReusedInPlace) {
  KitchenEnv env({.task = "open_drawer", .render = true, .robot_free = true, .robot_mask = true, .object_ids = true});
  const KitchenObservation& first = env.reset(2);
  const KitchenObservation kept = first;  // a copy is independent of later steps
  const std::uint8_t* frame = first.rgb.rgb.data();
  const auto& r = env.step(wiggle(0));
  EXPECT_EQ(&r.observation, &first);              // the same object, updated
  EXPECT_EQ(r.observation.rgb.rgb.data(), frame);  // rendered into the same buffer
  EXPECT_EQ(r.observation.step, 1);
  EXPECT_NE(r.observation.rgb, kept.rgb);  // the arm moved
  EXPECT_EQ(kept.step, 0);
  Renderer renderer;
  const Camera cam = static_camera(SceneKind::calvin, 64, 64);
  EXPECT_EQ(kept.rgb, renderer.render(kept.state, cam, true));
  // The observation's extra planes are those of the renderer for the same state.
  Mask mask;
  ObjectIdImage ids;
  const Image rgb = renderer.render(r.observation.state, cam, true, {.robot_mask = &mask, .object_ids = &ids});
  EXPECT_EQ(r.observation.rgb, rgb);
  EXPECT_EQ(r.observation.robot_mask, mask);
  EXPECT_EQ(r.observation.object_ids, ids);
  EXPECT_EQ(r.observation.robot_mask.width, 64);
  EXPECT_EQ(r.observation.robot_mask.data.size(), 64u * 64u);
  // Without the options the planes stay empty.
  KitchenEnv plain({.task = "open_drawer", .render = true});
  EXPECT_TRUE(plain.reset(2).robot_mask.data.empty());
  EXPECT_TRUE(plain.step(wiggle(0)).observation.object_ids.data.empty());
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

// Tests for fec/grounding/rollout.hpp: the pinned mapping spec -> trajectory, limits,
// easing, lights, free bodies, and the completion check for every kitchen task.
#include <gtest/gtest.h>

#include <cmath>

#include "grounding_fixtures.hpp"

using namespace fec::grounding;
using fec::test::kitchen;
using fec::test::state_for;

namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

std::pair<Ontology, TaskSpec> spec_for(const std::string& task, const std::string& instance = {},
                                       SpecOptions opt = {}) {
  const std::string scene = fec::test::scene_of(task);
  Ontology oi = kitchen(scene).initialise(state_for(scene, task, true));
  TaskSpec s = canonical_spec(oi, *oi.find_task(task), instance, opt);
  return {oi, s};
}


TEST(Rollout, EasingCurves) {
  for (Easing e : {Easing::linear, Easing::smoothstep, Easing::min_jerk, Easing::cosine}) {
    EXPECT_EQ(ease(e, 0.0), 0.0);
    EXPECT_NEAR(ease(e, 1.0), 1.0, 1e-15);
    EXPECT_NEAR(ease(e, 0.5), 0.5, 1e-15);
    double prev = 0.0;
    for (int i = 1; i <= 100; ++i) {
      const double v = ease(e, i / 100.0);
      EXPECT_GE(v, prev);
      prev = v;
    }
  }
  EXPECT_NEAR(ease(Easing::min_jerk, 0.25), 10 * std::pow(0.25, 3) - 15 * std::pow(0.25, 4) + 6 * std::pow(0.25, 5), 1e-15);
  EXPECT_NEAR(ease(Easing::smoothstep, 0.25), 3 * 0.0625 - 2 * 0.015625, 1e-15);
  EXPECT_EQ(profile_fraction(Profile::press, Easing::linear, 0.5), 1.0);
  EXPECT_EQ(profile_fraction(Profile::press, Easing::linear, 1.0), 0.0);
}

// Pins the mapping: the same spec gives these exact joint values at every call.
TEST(Rollout, PinnedOpenDrawerTrajectory) {
  auto [oi, spec] = spec_for("open_drawer");
  const Rollout r = roll_out(spec, oi);
  ASSERT_EQ(r.joint.size(), 16u);
  ASSERT_EQ(r.frames.size(), 16u);
  // q_k = 0.22 * (10 s^3 - 15 s^4 + 6 s^5), s = k / 15.
  // Fractions computed independently (Python, 10 digits).
  const double fraction[16] = {0.0000000000, 0.0026745679, 0.0192158025, 0.0579200000, 0.1218686420, 0.2098765432, 0.3174400000, 0.4376849383, 0.5623150617, 0.6825600000, 0.7901234568, 0.8781313580, 0.9420800000, 0.9807841975, 0.9973254321, 1.0000000000};
  for (int k = 0; k < 16; ++k) EXPECT_NEAR(r.joint[k], 0.22 * fraction[k], 1e-11) << "frame " << k;
  for (int k = 0; k < 16; ++k) {
    const double s = k / 15.0;
    EXPECT_DOUBLE_EQ(r.joint[k], 0.22 * s * s * s * (10.0 + s * (-15.0 + 6.0 * s))) << k;
  }
  EXPECT_EQ(r.frames.back().joints.at("drawer"), 0.22);
  EXPECT_EQ(r.frames.back().joints.at("slider"), 0.0);  // nothing else moves
  const Rollout again = roll_out(spec, oi);
  EXPECT_EQ(again.joint, r.joint);
  EXPECT_EQ(again.to_json(), r.to_json());
}

TEST(Rollout, StaysWithinLimitsForEveryTaskAndEasing) {
  for (const std::string task : {"open_drawer", "close_drawer", "move_slider_left", "turn_on_lightbulb",
                                 "turn_off_lightbulb", "turn_on_led", "turn_off_led", "CloseDrawer", "OpenSingleDoor"})
    for (Easing e : {Easing::linear, Easing::smoothstep, Easing::min_jerk, Easing::cosine})
      for (int frames : {2, 7, 16, 33}) {
        auto [oi, spec] = spec_for(task, {}, {frames, e});
        const Rollout r = roll_out(spec, oi);
        ASSERT_EQ(static_cast<int>(r.joint.size()), frames);
        const auto [lo, hi] = *spec.constraints.joint_limits;
        for (double q : r.joint) {
          EXPECT_GE(q, lo);
          EXPECT_LE(q, hi);
        }
        EXPECT_EQ(r.joint.front(), spec.transition.from) << task;
        const double end = spec.transition.profile == Profile::reach ? spec.transition.to : spec.transition.from;
        EXPECT_NEAR(r.joint.back(), end, 1e-12) << task;
      }
}

TEST(Rollout, EveryKitchenTaskMeetsItsSuccessRule) {
  for (const std::string task : {"open_drawer", "close_drawer", "move_slider_left", "turn_on_lightbulb",
                                 "turn_off_lightbulb", "turn_on_led", "turn_off_led", "push_into_drawer", "CloseDrawer",
                                 "OpenSingleDoor"}) {
    auto [oi, spec] = spec_for(task, task == "push_into_drawer" ? "pink" : "");
    const Rollout r = roll_out(spec, oi);
    const auto done = check_completion(spec, *oi.state, r.frames.back());
    EXPECT_TRUE(done.success) << task << " " << done.to_json().dump();
    // At the start nothing is done yet.
    EXPECT_FALSE(check_completion(spec, *oi.state, r.frames.front()).success) << task;
  }
}

TEST(Rollout, ButtonPressTogglesTheLedOnce) {
  auto [oi, spec] = spec_for("turn_on_led");
  const Rollout r = roll_out(spec, oi);
  int toggles = 0;
  for (std::size_t k = 1; k < r.frames.size(); ++k)
    toggles += r.frames[k].lights.at("led") != r.frames[k - 1].lights.at("led");
  EXPECT_EQ(toggles, 1);
  EXPECT_TRUE(r.frames.back().lights.at("led"));
  EXPECT_EQ(r.joint.back(), 0.0);  // the spring returns the button
  double peak = 0.0;
  for (double q : r.joint) peak = std::max(peak, q);
  EXPECT_GT(peak, 0.01);
  EXPECT_LE(peak, 0.02);
}

TEST(Rollout, SwitchDrivesTheBulbWhilePastItsMidpoint) {
  auto [oi, spec] = spec_for("turn_on_lightbulb");
  const Rollout r = roll_out(spec, oi);
  for (std::size_t k = 0; k < r.frames.size(); ++k)
    EXPECT_EQ(r.frames[k].lights.at("lightbulb"), r.joint[k] > 0.044) << k;
}

TEST(Rollout, BlockTravelsIntoTheDrawer) {
  auto [oi, spec] = spec_for("push_into_drawer", "blue");
  const Rollout r = roll_out(spec, oi);
  EXPECT_TRUE(r.joint.empty());
  EXPECT_EQ(r.frames.front().blocks.at("blue").position, spec.transition.from_position);
  for (int i = 0; i < 3; ++i) EXPECT_NEAR(r.frames.back().blocks.at("blue").position[i], spec.transition.to_position[i], 1e-12);
  for (std::size_t k = 0; k + 1 < r.frames.size(); ++k) EXPECT_FALSE(r.frames[k].blocks.at("blue").in_drawer);
  // Slides at table height first, then drops: z leaves its start only after the slide phase.
  for (std::size_t k = 0; k < r.frames.size(); ++k) {
    const auto& p = r.frames[k].blocks.at("blue").position;
    if (r.phase[k] <= kSlidePhase) {
      EXPECT_EQ(p[2], spec.transition.from_position[2]) << k;
    }
    if (r.phase[k] >= kSlidePhase) {
      EXPECT_NEAR(p[0], spec.transition.to_position[0], 1e-12) << k;
      EXPECT_NEAR(p[1], spec.transition.to_position[1], 1e-12) << k;
    }
  }
  EXPECT_TRUE(r.frames.back().blocks.at("blue").in_drawer);
  EXPECT_EQ(r.frames.back().blocks.at("red"), oi.state->blocks.at("red"));  // others stay
}

TEST(Rollout, BlocksInTheDrawerRideWithIt) {
  auto s = state_for("calvin", "close_drawer", true);
  s.blocks["red"] = {{0.2, 0.10 - 0.2, -0.155}, true};
  const Ontology oi = kitchen("calvin").initialise(s);
  const TaskSpec spec = canonical_spec(oi, *oi.find_task("close_drawer"));
  const Rollout r = roll_out(spec, oi);
  // The drawer axis is -y: closing by 0.2 moves the block +0.2 in y.
  EXPECT_NEAR(r.frames.back().blocks.at("red").position[1], 0.10, 1e-12);
  EXPECT_EQ(r.frames.back().blocks.at("blue"), s.blocks.at("blue"));
}

TEST(Rollout, RefusesSpecsItCannotRollOut) {
  auto [oi, spec] = spec_for("open_drawer");
  auto bad = spec;
  bad.transition.to = 0.5;
  EXPECT_THROW(roll_out(bad, oi), fec::ValueError);
  bad = spec;
  bad.constraints.frames = 1;
  EXPECT_THROW(roll_out(bad, oi), fec::ValueError);
  bad = spec;
  bad.transition.joint = "hatch";
  EXPECT_THROW(roll_out(bad, oi), fec::ValueError);
  EXPECT_THROW(roll_out(spec, kitchen("calvin")), fec::ValueError);  // not initialised
  EXPECT_THROW(roll_out(spec, kitchen("robocasa").initialise(fec::test::default_state("robocasa"))), fec::ValueError);
}

TEST(Rollout, CompletionCheckFromAFinalState) {
  auto [oi, spec] = spec_for("open_drawer");
  auto end = *oi.state;
  end.joints["drawer"] = 0.11;
  auto report = check_completion(spec, *oi.state, end);
  EXPECT_FALSE(report.success);
  ASSERT_EQ(report.conditions.size(), 1u);
  EXPECT_NE(report.conditions[0].detail.find("0.11"), std::string::npos) << report.conditions[0].detail;
  end.joints["drawer"] = 0.13;
  EXPECT_TRUE(check_completion(spec, *oi.state, end).success);
}

}  // namespace FEC_TEST_UNIT

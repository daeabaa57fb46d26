// Tests of kitchen/robot.hpp and kitchen/contact.hpp: the action, workspace, invalid moves,
// grasp-and-follow with damping and limits, pressing, the button spring and LED toggling,
// the switch and bulb, blocks pushed over the table and into the drawer, the revolute door.
#include <gtest/gtest.h>

#include "kitchen_test_util.hpp"

using namespace fec::kitchen;
using namespace fec::kitchen::test;

TEST(KitchenRobot, ActionScalesAndClips) {
  SceneState s = calvin_state(Vec3(0.0, 0.1, 0.2));
  const std::array<double, 7> a{0.5, -5.0, 1.0, 1.0, -0.5, 9.0, -1.0};
  ASSERT_TRUE(apply_action(s, a));
  EXPECT_NEAR(s.ee.position.x(), 0.01, 1e-12);
  EXPECT_NEAR(s.ee.position.y(), 0.1 - 0.02, 1e-12);  // clipped to -1
  EXPECT_NEAR(s.ee.position.z(), 0.22, 1e-12);
  EXPECT_NEAR(s.ee.orientation.x(), 0.05, 1e-12);
  EXPECT_NEAR(s.ee.orientation.y(), -0.025, 1e-12);
  EXPECT_NEAR(s.ee.orientation.z(), 0.05, 1e-12);
  EXPECT_TRUE(s.ee.closed);
  EXPECT_LT(s.ee.opening, 1.0);
  for (int k = 0; k < 3; ++k) apply_action(s, a);
  EXPECT_EQ(s.ee.opening, 0.0);  // closed within 3 steps
}

TEST(KitchenRobot, WorkspaceClampsAndSolidsAreInvalid) {
  SceneState s = calvin_state(Vec3(0.0, 0.1, 0.41));
  apply_action(s, move(Vec3(0, 0, 0.02)));
  EXPECT_DOUBLE_EQ(s.ee.position.z(), layout::workspace(SceneKind::calvin).hi.z());
  // Driving down into the table top is refused and reported.
  s = calvin_state(Vec3(0.0, 0.1, 0.01));
  EXPECT_FALSE(apply_action(s, move(Vec3(0, 0, -0.02))));
  EXPECT_DOUBLE_EQ(s.ee.position.z(), 0.01);
  // In front of the table the arm may go below the table top (to reach the drawer handle).
  s = calvin_state(Vec3(0.0, -0.1, 0.01));
  EXPECT_TRUE(apply_action(s, move(Vec3(0, 0, -0.02))));
  EXPECT_NEAR(s.ee.position.z(), -0.01, 1e-12);
}

TEST(KitchenRobot, ArmReachesEveryPointOfTheWorkspace) {
  for (SceneKind scene : {SceneKind::calvin, SceneKind::robocasa}) {
    const ArmGeometry g = arm_geometry(scene);
    const Aabb ws = layout::workspace(scene);
    for (int corner = 0; corner < 8; ++corner)
      for (const Vec3& rpy : {Vec3(0, 0, 0), Vec3(kMaxTilt, kMaxTilt, 0), Vec3(-kMaxTilt, -kMaxTilt, 1.0),
                              Vec3(kMaxTilt, -kMaxTilt, -1.0)}) {
        EndEffector ee;
        ee.position = Vec3(corner & 1 ? ws.hi.x() : ws.lo.x(), corner & 2 ? ws.hi.y() : ws.lo.y(),
                           corner & 4 ? ws.hi.z() : ws.lo.z());
        ee.orientation = rpy;
        const ArmPose p = solve_arm(scene, ee);
        EXPECT_NEAR((p.elbow - p.shoulder).norm(), g.upper, 1e-9);
        EXPECT_NEAR((p.wrist - p.elbow).norm(), g.fore, 1e-9) << scene_name(scene) << " corner " << corner;
        EXPECT_NEAR((p.tcp - p.wrist).norm(), g.hand, 1e-9);
        // Elbow up: the elbow lies above the shoulder-wrist line, in the arm's vertical plane.
        const Vec3 v = p.wrist - p.shoulder, e = p.elbow - p.shoulder;
        const Vec3 horizontal = Vec3(v.x(), v.y(), 0.0).normalized();
        EXPECT_GT(v.dot(horizontal) * e.z() - v.z() * e.dot(horizontal), 0.0);
      }
  }
}

TEST(KitchenContact, GraspedDrawerFollowsWithDampingWithinLimits) {
  SceneState s = calvin_state();
  const Vec3 h = layout::handle_bar(s, Handle::drawer).center();
  drive_to(s, h + Vec3(0, -0.027, 0));
  EXPECT_EQ(s.joints.drawer, 0.0);  // approaching did not move it
  EXPECT_EQ(s.ee.holding, Handle::none);
  apply_action(s, move(Vec3::Zero(), -1.0));
  resolve_contacts(s, s.ee.position);
  ASSERT_EQ(s.ee.holding, Handle::drawer);
  // One 2 cm pull: the drawer closes 80% of the lag.
  const Vec3 before = s.ee.position;
  apply_action(s, move(Vec3(0, -0.02, 0), -1.0));
  resolve_contacts(s, before);
  EXPECT_NEAR(s.joints.drawer, kFollowGain * 0.02, 1e-12);
  // Keep pulling far past the limit: the drawer stops at 0.22 m and the grasp slips.
  drive_to(s, Vec3(h.x(), -0.33, h.z()), -1.0);
  EXPECT_DOUBLE_EQ(s.joints.drawer, calvin::kDrawer.hi);
  EXPECT_EQ(s.ee.holding, Handle::none);
}

TEST(KitchenContact, OpenGripperDoesNotDragTheDrawer) {
  SceneState s = calvin_state();
  const Vec3 h = layout::handle_bar(s, Handle::drawer).center();
  drive_to(s, h + Vec3(0, -0.027, 0));
  drive_to(s, h + Vec3(0, -0.15, 0));
  EXPECT_EQ(s.joints.drawer, 0.0);
}

TEST(KitchenContact, PushingTheHandleClosesTheDrawer) {
  SceneState s = calvin_state();
  s.joints.drawer = 0.2;
  const Vec3 h = layout::handle_bar(s, Handle::drawer).center();
  drive_to(s, Vec3(h.x(), h.y() - 0.06, 0.08));  // in front of the drawer, then down
  drive_to(s, h + Vec3(0, -0.06, 0));
  EXPECT_DOUBLE_EQ(s.joints.drawer, 0.2);
  drive_to(s, Vec3(h.x(), -0.08, h.z()));
  // The handle's front face stays one tip radius ahead of the tip.
  EXPECT_NEAR(layout::calvin_drawer_handle(s.joints.drawer).lo.y(), -0.08 + kTipRadius, 1e-9);
  drive_to(s, Vec3(h.x(), -0.02, h.z()));
  EXPECT_EQ(s.joints.drawer, 0.0);  // clamped at the lower limit
}

TEST(KitchenContact, ButtonTogglesTheLedOnEachPressAndSpringsBack) {
  SceneState s = calvin_state();
  const Vec3 c = layout::calvin_button_cap(0.0).center();
  const Vec3 above(c.x(), c.y(), 0.10), pressed(c.x(), c.y(), 0.035 - 0.015 + kTipRadius);
  EXPECT_FALSE(s.led);
  drive_to(s, above);
  drive_to(s, pressed);
  EXPECT_NEAR(s.joints.button, 0.015, 1e-9);
  EXPECT_TRUE(s.led);
  drive_to(s, above);
  for (int k = 0; k < 10; ++k) resolve_contacts(s, s.ee.position);
  EXPECT_EQ(s.joints.button, 0.0);  // the spring returned it
  EXPECT_TRUE(s.led);               // releasing does not toggle
  drive_to(s, pressed);
  EXPECT_FALSE(s.led);  // the second press toggles it off
  // A shallow press (below 0.01 m) toggles nothing.
  drive_to(s, above);
  for (int k = 0; k < 10; ++k) resolve_contacts(s, s.ee.position);
  drive_to(s, Vec3(c.x(), c.y(), 0.035 - 0.008 + kTipRadius));
  EXPECT_NEAR(s.joints.button, 0.008, 1e-9);
  EXPECT_FALSE(s.led);
}

TEST(KitchenContact, SwitchStaysWhereLeftAndDrivesTheBulb) {
  SceneState s = calvin_state();
  const Aabb lever = layout::calvin_switch_lever(0.0);
  const double x = lever.center().x(), y = lever.center().y();
  drive_to(s, Vec3(x, 0.30, 0.02));
  drive_to(s, Vec3(x, y, 0.02));
  drive_to(s, Vec3(x, y, 0.05 + 0.03 - kTipRadius));  // lever bottom pushed to 0.08: q = 0.03
  EXPECT_NEAR(s.joints.light_switch, 0.03, 1e-9);
  EXPECT_FALSE(s.lightbulb);
  drive_to(s, Vec3(x, y, 0.05 + 0.06 - kTipRadius));
  EXPECT_NEAR(s.joints.light_switch, 0.06, 1e-9);
  EXPECT_TRUE(s.lightbulb);
  drive_to(s, Vec3(x, 0.30, 0.02));
  for (int k = 0; k < 10; ++k) resolve_contacts(s, s.ee.position);
  EXPECT_NEAR(s.joints.light_switch, 0.06, 1e-9);  // no spring
  EXPECT_TRUE(s.lightbulb);
}

TEST(KitchenContact, SliderMovesWhenPushedSidewaysNotFromTheFront) {
  SceneState s = calvin_state();
  const Vec3 h = layout::handle_bar(s, Handle::slider).center();
  drive_to(s, Vec3(h.x() + 0.05, 0.30, h.z()));
  drive_to(s, Vec3(h.x() + 0.05, 0.385, h.z()));
  drive_to(s, Vec3(h.x() - 0.08, 0.385, h.z()));  // sweeps across the panel's front, past the handle
  EXPECT_GT(s.joints.slider, 0.09);
  s = calvin_state();
  drive_to(s, Vec3(h.x(), 0.30, h.z() + 0.08));
  drive_to(s, Vec3(h.x(), 0.39, h.z() + 0.08));  // presses on the panel's front above the handle
  EXPECT_EQ(s.joints.slider, 0.0);
}

TEST(KitchenContact, BlocksArePushedAndFallIntoTheOpenDrawer) {
  SceneState s = calvin_state();
  s.joints.drawer = 0.2;
  s.blocks[1].position = Vec3(0.2, 0.15, layout::kBlockHalf);
  drive_to(s, Vec3(0.2, 0.25, 0.10));
  drive_to(s, Vec3(0.2, 0.25, 0.02));
  drive_to(s, Vec3(0.2, 0.10, 0.02));
  EXPECT_NEAR(s.blocks[1].position.y(), 0.10 - kTipRadius - layout::kBlockHalf, 1e-9);
  EXPECT_TRUE(s.blocks[1].touched);
  EXPECT_FALSE(s.blocks[1].in_drawer);
  drive_to(s, Vec3(0.2, 0.03, 0.02));
  EXPECT_TRUE(s.blocks[1].in_drawer);
  drive_to(s, Vec3(0.2, 0.03, 0.15));
  EXPECT_FALSE(s.blocks[1].touched);
  EXPECT_NEAR(s.blocks[1].position.z(), layout::kDrawerFloorZ + layout::kBlockHalf, 1e-9);  // fell to the floor
  // It rides with the drawer: push the drawer in from 0.2 m to 0.1 m.
  const double y = s.blocks[1].position.y();
  const Vec3 h = layout::handle_bar(s, Handle::drawer).center();
  drive_to(s, Vec3(h.x(), -0.30, 0.08));
  drive_to(s, Vec3(h.x(), -0.30, h.z()));
  drive_to(s, Vec3(h.x(), -0.1 - 0.03 - kTipRadius, h.z()));
  EXPECT_NEAR(s.joints.drawer, 0.1, 1e-9);
  EXPECT_NEAR(s.blocks[1].position.y(), y + 0.1, 1e-9);
  EXPECT_TRUE(s.blocks[1].in_drawer);
}

TEST(KitchenContact, ClosedDrawerEdgeStopsBlocks) {
  SceneState s = calvin_state();
  s.blocks[1].position = Vec3(0.2, 0.10, layout::kBlockHalf);
  drive_to(s, Vec3(0.2, 0.2, 0.10));
  drive_to(s, Vec3(0.2, 0.2, 0.02));
  drive_to(s, Vec3(0.2, 0.02, 0.02));
  EXPECT_FALSE(s.blocks[1].in_drawer);
  EXPECT_GE(s.blocks[1].position.y(), 0.0);
}

TEST(KitchenContact, BlocksPushEachOther) {
  SceneState s = calvin_state();
  s.blocks[0].position = Vec3(0.0, 0.20, layout::kBlockHalf);
  s.blocks[1].position = Vec3(0.0, 0.13, layout::kBlockHalf);
  drive_to(s, Vec3(0.0, 0.28, 0.10));
  drive_to(s, Vec3(0.0, 0.28, 0.02));
  drive_to(s, Vec3(0.0, 0.16, 0.02));
  EXPECT_NEAR(s.blocks[0].position.y(), 0.16 - kTipRadius - layout::kBlockHalf, 1e-9);
  EXPECT_LE(s.blocks[1].position.y(), s.blocks[0].position.y() - 2 * layout::kBlockHalf + 1e-9);
}

TEST(KitchenContact, DoorFollowsAroundItsHinge) {
  SceneState s = robocasa_state();
  const HandleBar bar = layout::handle_bar(s, Handle::door);
  const Vec3 h = bar.center();
  drive_to(s, h + Vec3(0, -0.09, 0));
  drive_to(s, h + Vec3(0, -0.027, 0));
  apply_action(s, move(Vec3::Zero(), -1.0));
  resolve_contacts(s, s.ee.position);
  ASSERT_EQ(s.ee.holding, Handle::door);
  const Vec3 hinge(layout::kDoorHingeX, layout::kDoorHingeY, h.z());
  const double radius = (s.ee.position - hinge).norm();
  for (int k = 0; k < 80; ++k) {
    const double ahead = s.joints.door + 0.15 + layout::robocasa_door_handle_lead();
    const Vec3 p = hinge + radius * layout::robocasa_door_u(ahead);
    Vec3 d = p - s.ee.position;
    for (int i = 0; i < 3; ++i) d[i] = std::clamp(d[i], -kPositionStep, kPositionStep);
    const Vec3 before = s.ee.position;
    apply_action(s, move(d, -1.0));
    resolve_contacts(s, before);
  }
  EXPECT_DOUBLE_EQ(s.joints.door, robocasa::kDoor.hi);  // followed to the limit, no further
  EXPECT_GE(s.joints.door, kRoboCasaDoorOpen);
}

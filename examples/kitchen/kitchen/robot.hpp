// kitchen/robot.hpp: the arm. The 7-D relative action of CALVIN (REFERENCES.md section 4) moves
// the end effector; an analytic inverse kinematics places a simple articulated arm (base yaw,
// shoulder, elbow, wrist, two-finger gripper) under it so frames show an arm, not a floating hand.
//
// Action a in R^7: a[0..2] position delta in units of 0.02 m, a[3..5] roll/pitch/yaw delta in
// units of 0.05 rad, each clipped to [-1, 1]; a[6] gripper: >= 0 open, < 0 close (CALVIN sends
// +1 / -1). The tool centre point is clamped to the scene's workspace box; a move that would put
// it inside a static body is refused (the point stays) and the step is reported invalid.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <span>

#include <Eigen/Geometry>

#include "kitchen/layout.hpp"

namespace fec::kitchen {

inline constexpr int kActionDim = 7;
/// Bounds of the meaningful action: every entry is clipped to them (the gripper entry only
/// reads its sign).
inline constexpr std::array<double, kActionDim> kActionLow{-1, -1, -1, -1, -1, -1, -1};
inline constexpr std::array<double, kActionDim> kActionHigh{1, 1, 1, 1, 1, 1, 1};
inline constexpr double kPositionStep = 0.02;     ///< metres per action unit
inline constexpr double kOrientationStep = 0.05;  ///< radians per action unit
inline constexpr double kGripperSpeed = 0.34;     ///< opening change per step (closes in 3 steps)
inline constexpr double kMaxTilt = 0.6;           ///< |roll|, |pitch| limit (rad)
inline constexpr double kMaxYaw = std::numbers::pi / 2.0;

/// Link lengths of the arm (metres).
struct ArmGeometry {
  double shoulder_height = 0.30;  ///< base to shoulder
  double upper = 0.56;            ///< shoulder to elbow
  double fore = 0.56;             ///< elbow to wrist
  double hand = 0.13;             ///< wrist to tool centre point
};

/// The arm of each scene: long enough that every point of the workspace, at every allowed
/// tilt, is within reach (tests check the corners).
inline ArmGeometry arm_geometry(SceneKind scene) {
  ArmGeometry g;
  if (scene == SceneKind::robocasa) g.upper = g.fore = 0.60;
  return g;
}

/// Joint positions of the arm for a given end effector, for the renderer and the gripper camera.
struct ArmPose {
  Vec3 base, shoulder, elbow, wrist, tcp;
  Eigen::Matrix3d tool;  ///< columns: finger axis, camera-up axis, approach axis (wrist -> tcp)
  double opening = 1.0;
};

/// Tool frame for roll/pitch/yaw relative to "pointing down, fingers along x".
inline Eigen::Matrix3d tool_rotation(const Vec3& rpy) {
  using Eigen::AngleAxisd;
  const Eigen::Matrix3d down = AngleAxisd(std::numbers::pi, Vec3::UnitX()).toRotationMatrix();
  return (AngleAxisd(rpy.z(), Vec3::UnitZ()) * AngleAxisd(rpy.y(), Vec3::UnitY()) * AngleAxisd(rpy.x(), Vec3::UnitX()))
             .toRotationMatrix() *
         down;
}

/// Analytic IK: base yaw towards the wrist, then the two-link shoulder-elbow triangle in that
/// vertical plane (elbow up). An out-of-reach wrist is put at the nearest reachable distance.
inline ArmPose solve_arm(SceneKind scene, const EndEffector& ee) {
  const ArmGeometry g = arm_geometry(scene);
  ArmPose p;
  p.base = layout::robot_base(scene);
  p.shoulder = p.base + Vec3(0, 0, g.shoulder_height);
  p.tcp = ee.position;
  p.tool = tool_rotation(ee.orientation);
  p.opening = ee.opening;
  p.wrist = p.tcp - g.hand * p.tool.col(2);
  const Vec3 d = p.wrist - p.shoulder;
  const double r = std::hypot(d.x(), d.y());
  const Vec3 dir = r > 1e-9 ? Vec3(d.x() / r, d.y() / r, 0.0) : Vec3(0, 1, 0);
  const double reach = std::clamp(std::hypot(r, d.z()), std::abs(g.upper - g.fore) + 1e-6, g.upper + g.fore - 1e-6);
  const double elevation = std::atan2(d.z(), r);
  const double cos_a = (g.upper * g.upper + reach * reach - g.fore * g.fore) / (2.0 * g.upper * reach);
  const double a = std::acos(std::clamp(cos_a, -1.0, 1.0));
  p.elbow = p.shoulder + g.upper * (std::cos(elevation + a) * dir + std::sin(elevation + a) * Vec3::UnitZ());
  return p;
}

/// Throws ValueError unless `action` has 7 finite entries; `call` names the caller.
inline void check_action(std::span<const double> action, std::string_view call) {
  FEC_CHECK(action.size() == kActionDim, ValueError, call, ": expected a 7-D action (dx, dy, dz, droll, dpitch, dyaw, gripper), got ",
            action.size(), " values");
  for (std::size_t i = 0; i < action.size(); ++i)
    FEC_CHECK(std::isfinite(action[i]), ValueError, call, ": action[", i, "] is ", action[i],
              "; expected finite values (clipped to [-1, 1]); the state is unchanged");
}

/// Moves the end effector by a checked action. Returns false when the move was refused because
/// the tool centre point would enter a static body (an invalid step).
inline bool apply_action(SceneState& s, std::span<const double> action) {
  auto unit = [&](int i) { return std::clamp(action[i], -1.0, 1.0); };
  EndEffector& ee = s.ee;
  const Vec3 target =
      layout::workspace(s.scene).clamp(ee.position + kPositionStep * Vec3(unit(0), unit(1), unit(2)));
  bool valid = true;
  for (const Aabb& solid : layout::static_solids(s.scene))
    if (solid.contains(target)) valid = false;
  if (valid) ee.position = target;
  ee.orientation += kOrientationStep * Vec3(unit(3), unit(4), unit(5));
  ee.orientation.x() = std::clamp(ee.orientation.x(), -kMaxTilt, kMaxTilt);
  ee.orientation.y() = std::clamp(ee.orientation.y(), -kMaxTilt, kMaxTilt);
  ee.orientation.z() = std::clamp(ee.orientation.z(), -kMaxYaw, kMaxYaw);
  ee.closed = action[6] < 0.0;
  ee.opening = std::clamp(ee.opening + (ee.closed ? -kGripperSpeed : kGripperSpeed), 0.0, 1.0);
  return valid;
}

}  // namespace fec::kitchen

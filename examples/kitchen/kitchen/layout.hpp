// kitchen/layout.hpp: where everything is. The one place that holds the geometry of both
// scenes (static furniture, moving parts at a given joint value, handles, workspace, robot base),
// read by the contact model, the renderer and the experts alike.
//
// Frame: x to the robot's right, y away from the robot, z up; metres. CALVIN's table top is at
// z = 0 with its front edge at y = 0; the drawer slides out towards the robot (-y). RoboCasa's
// counter top is at z = 0.04 with the cabinet front at y = 0.25.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <span>

#include "kitchen/scene.hpp"

namespace fec::kitchen {

/// Axis-aligned box.
struct Aabb {
  Vec3 lo = Vec3::Zero();
  Vec3 hi = Vec3::Zero();

  Vec3 center() const { return 0.5 * (lo + hi); }
  Vec3 half() const { return 0.5 * (hi - lo); }
  bool contains(const Vec3& p) const {
    return p.x() > lo.x() && p.x() < hi.x() && p.y() > lo.y() && p.y() < hi.y() && p.z() > lo.z() &&
           p.z() < hi.z();
  }
  Aabb shifted(const Vec3& d) const { return {lo + d, hi + d}; }
  Vec3 clamp(const Vec3& p) const { return p.cwiseMax(lo).cwiseMin(hi); }
  /// Distance from p to the box (0 inside).
  double distance(const Vec3& p) const { return (p - clamp(p)).norm(); }
};

inline Aabb box(double x0, double x1, double y0, double y1, double z0, double z1) {
  return {Vec3(x0, y0, z0), Vec3(x1, y1, z1)};
}

/// A handle bar the gripper can close around: the segment a..b.
struct HandleBar {
  Vec3 a = Vec3::Zero();
  Vec3 b = Vec3::Zero();
  Vec3 center() const { return 0.5 * (a + b); }
  double distance(const Vec3& p) const {
    const Vec3 d = b - a;
    const double t = std::clamp((p - a).dot(d) / d.squaredNorm(), 0.0, 1.0);
    return (p - (a + t * d)).norm();
  }
};

namespace layout {

inline constexpr double kBlockHalf = 0.025;       ///< blocks are 5 cm cubes
inline constexpr double kFloorZ = -0.70;

// ---- CALVIN desk ----------------------------------------------------------------------------
inline constexpr double kTableTop = 0.0;
inline Aabb calvin_table_top() { return box(-0.60, 0.60, 0.00, 0.60, -0.04, 0.00); }
/// Drawer housing under the table top (visual; the robot treats everything below the top as solid).
inline Aabb calvin_drawer_housing() { return box(0.02, 0.38, 0.02, 0.58, -0.24, -0.04); }
inline Aabb calvin_shelf_body() { return box(-0.55, 0.55, 0.42, 0.60, 0.00, 0.30); }
inline Aabb calvin_shelf_top() { return box(-0.58, 0.58, 0.38, 0.60, 0.30, 0.33); }
/// The dark cubby behind the sliding door.
inline Aabb calvin_shelf_opening() { return box(-0.22, 0.34, 0.415, 0.421, 0.04, 0.26); }
inline Aabb calvin_button_base() { return box(-0.39, -0.31, 0.11, 0.19, 0.00, 0.015); }
inline Aabb calvin_led() { return box(-0.375, -0.325, 0.25, 0.29, 0.00, 0.018); }
inline Aabb calvin_switch_rail() { return box(0.445, 0.475, 0.41, 0.42, 0.03, 0.17); }
inline Aabb calvin_bulb_socket() { return box(0.37, 0.43, 0.47, 0.53, 0.33, 0.355); }
inline Vec3 calvin_bulb_center() { return {0.40, 0.50, 0.385}; }
inline constexpr double kBulbRadius = 0.032;

/// Drawer front plate at opening q (the drawer moves by -q along y).
inline Aabb calvin_drawer_front(double q) { return box(0.05, 0.35, -q, -q + 0.02, -0.20, -0.05); }
/// Drawer tray (bottom, sides, back) at opening q, for the renderer.
inline std::array<Aabb, 4> calvin_drawer_tray(double q) {
  return {box(0.05, 0.35, -q + 0.02, -q + 0.40, -0.20, -0.18), box(0.05, 0.07, -q + 0.02, -q + 0.40, -0.18, -0.07),
          box(0.33, 0.35, -q + 0.02, -q + 0.40, -0.18, -0.07), box(0.07, 0.33, -q + 0.38, -q + 0.40, -0.18, -0.07)};
}
inline Aabb calvin_drawer_handle(double q) { return box(0.14, 0.26, -q - 0.03, -q - 0.01, -0.135, -0.115); }
/// Where a block in the drawer may be (its centre), at opening q.
inline Aabb calvin_drawer_interior(double q) {
  return box(0.07 + kBlockHalf, 0.33 - kBlockHalf, -q + 0.02 + kBlockHalf, -q + 0.38 - kBlockHalf,
             -0.18 + kBlockHalf, 0.05);
}
inline constexpr double kDrawerFloorZ = -0.18;

/// Sliding door: centre x = 0.20 - q (left = high value).
inline double calvin_slider_x(double q) { return 0.20 - q; }
inline Aabb calvin_slider_panel(double q) {
  const double c = calvin_slider_x(q);
  return box(c - 0.13, c + 0.13, 0.40, 0.42, 0.04, 0.26);
}
inline Aabb calvin_slider_handle(double q) {
  const double c = calvin_slider_x(q);
  return box(c - 0.01, c + 0.01, 0.37, 0.40, 0.09, 0.21);
}
inline Aabb calvin_button_cap(double q) { return box(-0.375, -0.325, 0.125, 0.175, 0.015 - q, 0.035 - q); }
inline Aabb calvin_switch_lever(double q) { return box(0.44, 0.48, 0.37, 0.41, 0.05 + q, 0.07 + q); }

/// Where blocks start (their centres) on the table top.
inline Aabb calvin_block_area() { return box(-0.22, 0.38, 0.05, 0.30, kBlockHalf, kBlockHalf); }
/// Where block centres may go on the table (the shelf stops them at the back).
inline Aabb calvin_table_area() {
  return box(-0.58, 0.58, 0.0, 0.40 - kBlockHalf, kBlockHalf, kBlockHalf);
}

// ---- RoboCasa cabinet -----------------------------------------------------------------------
inline Aabb robocasa_counter() { return box(-0.50, 0.50, 0.20, 0.70, 0.00, 0.04); }
inline Aabb robocasa_body() { return box(-0.48, 0.48, 0.25, 0.70, kFloorZ, 0.00); }
/// Fixed panel under the drawer (left) and the plinth, for the renderer.
inline Aabb robocasa_left_panel() { return box(-0.46, -0.04, 0.235, 0.25, -0.60, -0.18); }
inline Aabb robocasa_drawer_front(double q) { return box(-0.46, -0.04, 0.23 - q, 0.25 - q, -0.16, -0.02); }
inline std::array<Aabb, 4> robocasa_drawer_tray(double q) {
  return {box(-0.45, -0.05, 0.25 - q, 0.62 - q, -0.15, -0.14), box(-0.45, -0.43, 0.25 - q, 0.62 - q, -0.14, -0.05),
          box(-0.07, -0.05, 0.25 - q, 0.62 - q, -0.14, -0.05), box(-0.43, -0.07, 0.60 - q, 0.62 - q, -0.14, -0.05)};
}
inline Aabb robocasa_drawer_handle(double q) { return box(-0.31, -0.19, 0.20 - q, 0.22 - q, -0.10, -0.08); }

/// Hinged door: vertical axis through (kDoorHingeX, kDoorHingeY); at angle q the door runs from
/// the hinge along u(q) = (cos q, -sin q) (q = 0: flush along +x; q = pi/2: towards the robot).
inline constexpr double kDoorHingeX = 0.04;
inline constexpr double kDoorHingeY = 0.24;
inline constexpr double kDoorWidth = 0.42;
inline constexpr double kDoorThickness = 0.02;
inline constexpr double kDoorZ0 = -0.60;
inline constexpr double kDoorZ1 = -0.03;
inline constexpr double kDoorHandleAlong = 0.38;  ///< handle distance from the hinge along the door
inline constexpr double kDoorHandleOut = 0.025;   ///< handle distance in front of the door's mid-plane
inline Vec3 robocasa_door_u(double q) { return {std::cos(q), -std::sin(q), 0.0}; }
/// The door's outward normal (towards the robot when closed).
inline Vec3 robocasa_door_n(double q) { return {-std::sin(q), -std::cos(q), 0.0}; }
inline Vec3 robocasa_hinge() { return {kDoorHingeX, kDoorHingeY, 0.0}; }
/// Angle of the handle around the hinge ahead of the door itself: atan(out / along).
inline double robocasa_door_handle_lead() { return std::atan2(kDoorHandleOut, kDoorHandleAlong); }

// ---- handles, solids, workspace, robot --------------------------------------------------------

inline HandleBar handle_bar(const SceneState& s, Handle h) {
  auto horizontal = [](const Aabb& b) {
    const Vec3 c = b.center();
    return HandleBar{{b.lo.x(), c.y(), c.z()}, {b.hi.x(), c.y(), c.z()}};
  };
  auto vertical = [](const Aabb& b) {
    const Vec3 c = b.center();
    return HandleBar{{c.x(), c.y(), b.lo.z()}, {c.x(), c.y(), b.hi.z()}};
  };
  switch (h) {
    case Handle::drawer:
      return horizontal(s.scene == SceneKind::calvin ? calvin_drawer_handle(s.joints.drawer)
                                                     : robocasa_drawer_handle(s.joints.drawer));
    case Handle::slider: return vertical(calvin_slider_handle(s.joints.slider));
    case Handle::door: {
      const double q = s.joints.door;
      const Vec3 p = robocasa_hinge() + kDoorHandleAlong * robocasa_door_u(q) + kDoorHandleOut * robocasa_door_n(q);
      return {{p.x(), p.y(), -0.30}, {p.x(), p.y(), -0.14}};
    }
    case Handle::none: break;
  }
  fail<ValueError>("handle_bar(): no handle 'none'");
}

/// Handles a scene offers to the gripper.
inline std::span<const Handle> handles(SceneKind s) {
  static constexpr std::array<Handle, 2> calvin_handles{Handle::drawer, Handle::slider};
  static constexpr std::array<Handle, 2> robocasa_handles{Handle::drawer, Handle::door};
  return s == SceneKind::calvin ? std::span<const Handle>(calvin_handles) : std::span<const Handle>(robocasa_handles);
}

/// Static bodies the tool centre point may not enter (a step that would is invalid).
inline std::span<const Aabb> static_solids(SceneKind s) {
  static const std::array<Aabb, 6> calvin_solids{box(-0.60, 0.60, 0.00, 0.60, -1.0, kTableTop), calvin_shelf_body(),
                                                 calvin_shelf_top(), calvin_button_base(), calvin_led(),
                                                 box(0.36, 0.44, 0.46, 0.54, 0.33, 0.42)};
  static const std::array<Aabb, 2> robocasa_solids{robocasa_counter(), robocasa_body()};
  return s == SceneKind::calvin ? std::span<const Aabb>(calvin_solids) : std::span<const Aabb>(robocasa_solids);
}

/// Box the tool centre point is clamped to.
inline Aabb workspace(SceneKind s) {
  return s == SceneKind::calvin ? box(-0.50, 0.52, -0.34, 0.40, -0.16, 0.42) : box(-0.50, 0.55, -0.32, 0.22, -0.35, 0.30);
}

/// Where the arm stands (top of its pedestal).
inline Vec3 robot_base(SceneKind s) {
  return s == SceneKind::calvin ? Vec3(-0.10, -0.40, 0.0) : Vec3(0.25, -0.50, -0.30);
}

}  // namespace layout
}  // namespace fec::kitchen

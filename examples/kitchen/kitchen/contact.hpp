// kitchen/contact.hpp: the analytic contact model, no physics engine. After the arm has moved,
// resolve_contacts() updates joints, lights and blocks from where the tool centre point (a
// sphere of radius kTipRadius) is and where it came from. The equations are in
// examples/kitchen/README.md ("Contact model"); the CALVIN rules (LED toggles on each rising
// edge of the button past 0.01 m, bulb on while the switch is past 0.044 m) follow
// REFERENCES.md section 4.
#pragma once

#include <algorithm>
#include <cmath>
#include <numbers>

#include "kitchen/layout.hpp"

namespace fec::kitchen {

inline constexpr double kTipRadius = 0.015;     ///< contact sphere around the tool centre point
inline constexpr double kGraspRadius = 0.03;    ///< closed gripper this close to a handle bar holds it
inline constexpr double kGraspBreak = 0.05;     ///< a held handle further than this slips out
inline constexpr double kFollowGain = 0.8;      ///< damping: a held joint closes 80% of its lag per step
inline constexpr double kButtonSpring = 0.004;  ///< the button springs back this far per step (m)
inline constexpr double kFallStep = 0.03;       ///< a block falls this far per step (m)
inline constexpr double kTouchMargin = 0.001;   ///< contact tolerance for the "touched" flags

namespace detail {

enum class JointId { drawer, slider, button, light_switch, door };

inline double& joint(SceneState& s, JointId j) {
  switch (j) {
    case JointId::drawer: return s.joints.drawer;
    case JointId::slider: return s.joints.slider;
    case JointId::button: return s.joints.button;
    case JointId::light_switch: return s.joints.light_switch;
    case JointId::door: return s.joints.door;
  }
  return s.joints.drawer;
}

inline JointRange joint_range(SceneKind scene, JointId j) {
  switch (j) {
    case JointId::drawer: return scene == SceneKind::calvin ? calvin::kDrawer : robocasa::kDrawer;
    case JointId::slider: return calvin::kSlider;
    case JointId::button: return calvin::kButton;
    case JointId::light_switch: return calvin::kSwitch;
    case JointId::door: return robocasa::kDoor;
  }
  return calvin::kDrawer;
}

inline JointId joint_of(Handle h) {
  return h == Handle::slider ? JointId::slider : (h == Handle::door ? JointId::door : JointId::drawer);
}

/// Unit vector along which a prismatic joint's value increases, as (axis index, sign).
struct Axis {
  int index;
  double sign;
  Vec3 vec() const { return sign * Vec3::Unit(index); }
};

inline Axis prismatic_axis(JointId j) {
  switch (j) {
    case JointId::drawer: return {1, -1.0};       // pulled out towards the robot
    case JointId::slider: return {0, -1.0};       // left is high
    case JointId::button: return {2, -1.0};       // pressed down
    case JointId::light_switch: return {2, 1.0};  // up
    case JointId::door: break;
  }
  return {1, -1.0};
}

/// A part box of a joint at value q.
using PartBox = Aabb (*)(double);

struct Pusher {
  JointId joint;
  PartBox part;
};

inline std::span<const Pusher> pushers(SceneKind scene) {
  static constexpr std::array<Pusher, 6> calvin_pushers{{{JointId::drawer, layout::calvin_drawer_front},
                                                         {JointId::drawer, layout::calvin_drawer_handle},
                                                         {JointId::slider, layout::calvin_slider_panel},
                                                         {JointId::slider, layout::calvin_slider_handle},
                                                         {JointId::button, layout::calvin_button_cap},
                                                         {JointId::light_switch, layout::calvin_switch_lever}}};
  static constexpr std::array<Pusher, 2> robocasa_pushers{{{JointId::drawer, layout::robocasa_drawer_front},
                                                           {JointId::drawer, layout::robocasa_drawer_handle}}};
  return scene == SceneKind::calvin ? std::span<const Pusher>(calvin_pushers) : std::span<const Pusher>(robocasa_pushers);
}

/// Coordinate of the end effector along a held joint: metres along the axis, or its angle
/// around the door hinge (same sense as the door angle).
inline double held_coordinate(JointId j, const Vec3& e) {
  if (j == JointId::door) {
    const Vec3 h = layout::robocasa_hinge();
    return std::atan2(-(e.y() - h.y()), e.x() - h.x());
  }
  return prismatic_axis(j).vec().dot(e);
}

inline double wrap_angle(double a) { return std::remainder(a, 2.0 * std::numbers::pi); }

/// Pushes a prismatic part out of the tip sphere along its axis (see README, "pressing").
/// Returns whether the part moved.
inline bool push_part(SceneState& s, const Pusher& p, const Vec3& e, const Vec3& e_prev) {
  double& q = joint(s, p.joint);
  const Aabb b = p.part(q);
  if (b.distance(e) >= kTipRadius) return false;
  const Axis ax = prismatic_axis(p.joint);
  const Vec3 c = b.center();
  const Vec3 h = b.half();
  const int i = ax.index;
  const double s_prev = ax.sign * (e_prev[i] - c[i]);
  if (std::abs(s_prev) < h[i]) return false;  // came along a side face: it slides, no push
  double perp2 = 0.0;
  for (int k = 0; k < 3; ++k)
    if (k != i) {
      const double out = std::max(0.0, std::abs(e[k] - c[k]) - h[k]);
      perp2 += out * out;
    }
  const double gap = std::sqrt(std::max(0.0, kTipRadius * kTipRadius - perp2));
  const double s_now = ax.sign * (e[i] - c[i]);
  const double delta = s_prev < 0.0 ? s_now + h[i] + gap : s_now - h[i] - gap;
  if ((s_prev < 0.0 && delta <= 0.0) || (s_prev > 0.0 && delta >= 0.0)) return false;
  const double q_new = joint_range(s.scene, p.joint).clamp(q + delta);
  const bool moved = q_new != q;
  q = q_new;
  return moved;
}

inline void update_grasp(SceneState& s) {
  EndEffector& ee = s.ee;
  if (!ee.closed) {
    ee.holding = Handle::none;
    return;
  }
  if (ee.holding == Handle::none) {
    double best = kGraspRadius;
    for (Handle h : layout::handles(s.scene)) {
      const double d = layout::handle_bar(s, h).distance(ee.position);
      if (d < best) {
        best = d;
        ee.holding = h;
      }
    }
    if (ee.holding == Handle::none) return;
    const JointId j = joint_of(ee.holding);
    ee.grasp_offset = joint(s, j) - held_coordinate(j, ee.position);
  }
  const JointId j = joint_of(ee.holding);
  double& q = joint(s, j);
  double lag = held_coordinate(j, ee.position) + ee.grasp_offset - q;
  if (j == JointId::door) lag = wrap_angle(lag);
  q = joint_range(s.scene, j).clamp(q + kFollowGain * lag);
  if (layout::handle_bar(s, ee.holding).distance(ee.position) > kGraspBreak) ee.holding = Handle::none;
}

/// Pushes a block on the table out of the tip's horizontal cross-section. Returns whether it moved.
inline bool push_block(Block& b, const Vec3& e, const Vec3& e_prev) {
  const double hb = layout::kBlockHalf;
  const Vec3 lo = b.position.array() - hb;
  const Vec3 hi = b.position.array() + hb;
  const Aabb cube{lo, hi};
  if (cube.distance(e) >= kTipRadius) return false;
  if (e_prev.z() - kTipRadius >= hi.z() - 1e-9) return false;  // resting on top: no sideways push
  const double above = std::max(0.0, e.z() - hi.z());
  const double r = std::sqrt(std::max(0.0, kTipRadius * kTipRadius - above * above));
  const double cx = std::clamp(e.x(), lo.x(), hi.x());
  const double cy = std::clamp(e.y(), lo.y(), hi.y());
  const double dx = cx - e.x();
  const double dy = cy - e.y();
  const double dist = std::hypot(dx, dy);
  if (dist > 1e-12) {
    const double push = r - dist;
    if (push <= 0.0) return false;
    b.position.x() += push * dx / dist;
    b.position.y() += push * dy / dist;
    return true;
  }
  // The tip's centre is inside the cube's footprint: push out along the shallower axis.
  const double ox = hb + r - std::abs(e.x() - b.position.x());
  const double oy = hb + r - std::abs(e.y() - b.position.y());
  if (ox < oy)
    b.position.x() += (b.position.x() >= e.x() ? ox : -ox);
  else
    b.position.y() += (b.position.y() >= e.y() ? oy : -oy);
  return true;
}

/// Separates two blocks on the table; the one the robot pushed this step pushes the other.
inline void separate_blocks(Block& a, Block& b, bool a_pushed, bool b_pushed) {
  const double size = 2.0 * layout::kBlockHalf;
  const double dx = b.position.x() - a.position.x();
  const double dy = b.position.y() - a.position.y();
  const double ox = size - std::abs(dx);
  const double oy = size - std::abs(dy);
  if (ox <= 0.0 || oy <= 0.0) return;
  const double share_b = a_pushed == b_pushed ? 0.5 : (a_pushed ? 1.0 : 0.0);
  if (ox < oy) {
    const double sx = dx >= 0.0 ? ox : -ox;
    b.position.x() += share_b * sx;
    a.position.x() -= (1.0 - share_b) * sx;
  } else {
    const double sy = dy >= 0.0 ? oy : -oy;
    b.position.y() += share_b * sy;
    a.position.y() -= (1.0 - share_b) * sy;
  }
}

inline bool touches(const Block& b, const Vec3& e) {
  const Aabb cube{b.position.array() - layout::kBlockHalf, b.position.array() + layout::kBlockHalf};
  return cube.distance(e) < kTipRadius + kTouchMargin;
}

inline void update_blocks(SceneState& s, const Vec3& e_prev, double drawer_delta) {
  const Vec3& e = s.ee.position;
  std::array<bool, kMaxBlocks> pushed{};
  for (int i = 0; i < s.num_blocks; ++i) {
    Block& b = s.blocks[i];
    if (b.in_drawer) {
      b.position.y() -= drawer_delta;  // rides with the drawer
      b.position.z() = std::max(layout::kDrawerFloorZ + layout::kBlockHalf, b.position.z() - kFallStep);
      b.position = layout::calvin_drawer_interior(s.joints.drawer).clamp(b.position);
    } else {
      pushed[i] = push_block(b, e, e_prev);
    }
  }
  for (int pass = 0; pass < 2; ++pass)
    for (int i = 0; i < s.num_blocks; ++i)
      for (int k = i + 1; k < s.num_blocks; ++k)
        if (!s.blocks[i].in_drawer && !s.blocks[k].in_drawer)
          separate_blocks(s.blocks[i], s.blocks[k], pushed[i], pushed[k]);
  const double q = s.joints.drawer;
  const Aabb interior = layout::calvin_drawer_interior(q);
  const bool drawer_fits_block = q - 0.02 >= 2.0 * layout::kBlockHalf;
  for (int i = 0; i < s.num_blocks; ++i) {
    Block& b = s.blocks[i];
    if (!b.in_drawer) {
      // Past the table's front edge: over the open drawer it falls in, elsewhere the edge stops it.
      if (b.position.y() < 0.0 && drawer_fits_block && b.position.x() >= interior.lo.x() &&
          b.position.x() <= interior.hi.x() && b.position.y() >= interior.lo.y()) {
        b.in_drawer = true;
        b.position.y() = std::min(b.position.y(), interior.hi.y());
      } else {
        b.position = layout::calvin_table_area().clamp(b.position);
      }
    }
    b.touched = touches(b, e);
  }
}

}  // namespace detail

/// Updates joints, lights and blocks after the end effector moved from `ee_prev` to
/// `s.ee.position`: grasp and follow, pressing, the button's spring, the lights, the blocks.
inline void resolve_contacts(SceneState& s, const Vec3& ee_prev) {
  using namespace detail;
  const double drawer_before = s.joints.drawer;
  const double button_before = s.joints.button;
  update_grasp(s);
  if (s.scene == SceneKind::calvin) s.joints.button = std::max(0.0, s.joints.button - kButtonSpring);
  const JointId held = s.ee.holding == Handle::none ? JointId::button : joint_of(s.ee.holding);
  for (const Pusher& p : pushers(s.scene))
    if (s.ee.holding == Handle::none || p.joint != held) push_part(s, p, s.ee.position, ee_prev);
  if (s.scene == SceneKind::calvin) {
    if (button_before <= calvin::kButtonThreshold && s.joints.button > calvin::kButtonThreshold) s.led = !s.led;
    s.lightbulb = s.joints.light_switch > calvin::kSwitchThreshold;
    update_blocks(s, ee_prev, s.joints.drawer - drawer_before);
  }
}

}  // namespace fec::kitchen

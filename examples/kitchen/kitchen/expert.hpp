// kitchen/expert.hpp: a scripted, noisy, seedable expert for each task, the source of the
// demonstration datasets (dataset.hpp). Each task is a short sequence of phases (approach,
// grasp or touch, pull / push / press along the part's motion, release); every phase computes
// its goal from the current scene state, so the expert recovers when a grasp slips or a block
// drifts. Gaussian noise on the action and a per-episode jitter on the goals make the
// demonstrations differ from seed to seed.
#pragma once

#include <array>
#include <cmath>
#include <cstdint>

#include "kitchen/contact.hpp"
#include "kitchen/robot.hpp"
#include "kitchen/tasks.hpp"

namespace fec::kitchen {

struct ExpertOptions {
  double action_noise = 0.1;     ///< std of Gaussian noise on the arm action (units; 0.1 = 2 mm)
  double goal_jitter = 0.004;    ///< per-episode uniform offset of the goals (m), each axis
  double yaw_jitter = 0.15;      ///< per-episode uniform yaw goal (rad)
  std::uint64_t seed = 0;
};

using Action = std::array<double, kActionDim>;

class ScriptedExpert {
 public:
  explicit ScriptedExpert(TaskId task, ExpertOptions options = {})
      : task_(task), options_(options), rng_(options.seed) {
    FEC_CHECK(options.action_noise >= 0.0 && options.goal_jitter >= 0.0 && options.yaw_jitter >= 0.0, ValueError,
              "ScriptedExpert(): noise and jitter must be >= 0, got ", options.action_noise, ", ", options.goal_jitter,
              ", ", options.yaw_jitter);
  }

  /// Starts an episode from `start` (the state reset() returned); draws this episode's jitter.
  void reset(const SceneState& start) {
    FEC_CHECK(start.scene == task_info(task_).scene, ValueError, "ScriptedExpert::reset(): task ", task_name(task_),
              " needs a ", scene_name(task_info(task_).scene), " state");
    start_ = start;
    phase_ = 0;
    wait_ = 0;
    const double j = options_.goal_jitter;
    jitter_ = Vec3(rng_.uniform(-j, j), rng_.uniform(-j, j), rng_.uniform(-j, j));
    yaw_ = rng_.uniform(-options_.yaw_jitter, options_.yaw_jitter);
    block_ = pick_block(start);
    started_ = true;
  }

  /// The next action for state `s`.
  Action act(const SceneState& s) {
    FEC_CHECK(started_, Error, "ScriptedExpert::act(): call reset() first");
    Goal goal = plan(s);
    Action a{};
    const Vec3 d = (goal.position - s.ee.position) / kPositionStep;
    for (int i = 0; i < 3; ++i) a[i] = std::clamp(d[i] + options_.action_noise * rng_.normal(), -1.0, 1.0);
    const Vec3 rpy_goal(0.0, 0.0, yaw_);
    const Vec3 r = (rpy_goal - s.ee.orientation) / kOrientationStep;
    for (int i = 0; i < 3; ++i) a[3 + i] = std::clamp(r[i] + options_.action_noise * rng_.normal(), -1.0, 1.0);
    a[6] = goal.close ? -1.0 : 1.0;
    return a;
  }

  int phase() const { return phase_; }
  TaskId task() const { return task_; }

 private:
  struct Goal {
    Vec3 position;
    bool close;
  };
  struct Step {
    Goal goal;
    bool complete;
  };

  /// The block push_into_drawer moves: the one on the table nearest to the drawer's mouth.
  static int pick_block(const SceneState& s) {
    int best = -1;
    double best_cost = 1e9;
    for (int b = 0; b < s.num_blocks; ++b) {
      if (s.blocks[b].in_drawer) continue;
      const Vec3& p = s.blocks[b].position;
      const double cost = std::abs(p.x() - std::clamp(p.x(), 0.13, 0.27)) + p.y();
      if (cost < best_cost) {
        best_cost = cost;
        best = b;
      }
    }
    return best;
  }

  Goal plan(const SceneState& s) {
    if (grasp_lost(s)) {
      phase_ = 1;  // back to the pre-grasp pose
      wait_ = 0;
    }
    for (int guard = 0; guard < 8; ++guard) {
      const Step st = phase_step(s);
      if (!st.complete) return st.goal;
      ++phase_;
      wait_ = 0;
    }
    return phase_step(s).goal;
  }

  /// A pulling phase that no longer holds its handle starts over from the approach.
  bool grasp_lost(const SceneState& s) const {
    const bool pulling = (task_ == TaskId::open_drawer || task_ == TaskId::robocasa_open_single_door) && phase_ == 4;
    return pulling && s.ee.holding == Handle::none;
  }

  Step phase_step(const SceneState& s) {
    const Vec3 e = s.ee.position;
    auto go = [&](const Vec3& p, bool close, double tol = 0.01) { return Step{{p, close}, (e - p).norm() < tol}; };
    auto hold = [&](const Vec3& p, bool close, int steps) { return Step{{p, close}, ++wait_ > steps}; };
    auto until = [&](const Vec3& p, bool close, bool condition) { return Step{{p, close}, condition}; };
    auto stay = [&](const Vec3& p, bool close) { return Step{{p, close}, false}; };
    const Vec3 jx(jitter_.x(), 0.0, jitter_.z());  // no jitter towards a handle: the grasp needs it
    constexpr double front = 0.027;                // tip centre in front of a handle bar when grasping
    switch (task_) {
      case TaskId::open_drawer: {
        const Vec3 h = layout::handle_bar(s, Handle::drawer).center() + jx;
        const Vec3 grasp(h.x(), h.y() - front, h.z());
        switch (phase_) {
          case 0: return go({h.x(), h.y() - 0.10, 0.08}, false, 0.02);
          case 1: return go({h.x(), h.y() - 0.07, h.z()}, false);
          case 2: return go(grasp, false, 0.005);
          case 3: return hold(grasp, true, 2);
          case 4: return until({h.x(), -calvin::kDrawer.hi - 0.03 - front, h.z()}, true,
                               s.joints.drawer > start_.joints.drawer + 0.16 || s.joints.drawer >= calvin::kDrawer.hi - 0.005);
          default: return stay({h.x(), h.y() - 0.08, h.z()}, false);
        }
      }
      case TaskId::close_drawer: {
        const Vec3 h = layout::handle_bar(s, Handle::drawer).center() + jx;
        switch (phase_) {
          case 0: return go({h.x(), h.y() - 0.10, 0.08}, false, 0.02);
          case 1: return go({h.x(), h.y() - 0.06, h.z()}, false);
          case 2: return until({h.x(), -0.03, h.z()}, false, s.joints.drawer < 0.01);
          default: return stay({h.x(), h.y() - 0.08, h.z()}, false);
        }
      }
      case TaskId::move_slider_left: {
        const Vec3 h = layout::handle_bar(s, Handle::slider).center() + jx;
        const double target_x = layout::calvin_slider_x(std::min(start_.joints.slider + 0.21, calvin::kSlider.hi));
        switch (phase_) {
          case 0: return go({h.x() + 0.06, 0.30, h.z()}, false, 0.015);
          case 1: return go({h.x() + 0.045, 0.385, h.z()}, false, 0.008);
          case 2: return until({target_x + 0.022, 0.385, h.z()}, false,
                               s.joints.slider > start_.joints.slider + 0.18 || s.joints.slider >= calvin::kSlider.hi - 0.005);
          default: return stay({h.x() + 0.05, 0.30, h.z()}, false);
        }
      }
      case TaskId::turn_on_lightbulb:
      case TaskId::turn_off_lightbulb: {
        const Aabb lever = layout::calvin_switch_lever(s.joints.light_switch);
        const double x = lever.center().x() + jitter_.x(), y = lever.center().y();
        const bool up = task_ == TaskId::turn_on_lightbulb;
        // Push from below to switch on, from above to switch off.
        const double contact_z = up ? lever.lo.z() - kTipRadius - 0.012 : lever.hi.z() + kTipRadius + 0.012;
        const double final_q = up ? 0.078 : 0.010;
        const double push_z = up ? layout::calvin_switch_lever(final_q).lo.z() - kTipRadius
                                 : layout::calvin_switch_lever(final_q).hi.z() + kTipRadius;
        switch (phase_) {
          case 0: return go({x, 0.30, contact_z}, false, 0.015);
          case 1: return go({x, y, contact_z}, false, 0.006);
          case 2: return until({x, y, push_z}, false, up ? s.joints.light_switch > 0.07 : s.joints.light_switch < 0.02);
          default: return stay({x, 0.30, push_z}, false);
        }
      }
      case TaskId::turn_on_led:
      case TaskId::turn_off_led: {
        const Aabb cap = layout::calvin_button_cap(0.0);
        const Vec3 c = cap.center() + jx;
        const double press_z = cap.hi.z() - 0.017 + kTipRadius;
        switch (phase_) {
          case 0: return go({c.x(), c.y(), 0.10}, false, 0.015);
          case 1: return until({c.x(), c.y(), press_z}, false, s.joints.button > 0.014);
          default: return stay({c.x(), c.y(), 0.12}, false);
        }
      }
      case TaskId::push_into_drawer: return push_block_step(s, go, until, stay);
      case TaskId::robocasa_close_drawer: {
        const Vec3 h = layout::handle_bar(s, Handle::drawer).center() + jx;
        switch (phase_) {
          case 0: return go({h.x(), h.y() - 0.08, h.z()}, false, 0.015);
          case 1: return until({h.x(), 0.20, h.z()}, false, robocasa_drawer_opening(s) < 0.02);
          default: return stay({h.x(), h.y() - 0.08, h.z()}, false);
        }
      }
      case TaskId::robocasa_open_single_door: {
        const double q = s.joints.door;
        const Vec3 h = layout::handle_bar(s, Handle::door).center() + Vec3(0, 0, jitter_.z());
        const Vec3 n = layout::robocasa_door_n(q);
        const Vec3 grasp = h + front * n;
        switch (phase_) {
          case 0: return go(h + 0.09 * n, false, 0.015);
          case 1: return go(h + 0.05 * n, false);
          case 2: return go(grasp, false, 0.005);
          case 3: return hold(grasp, true, 2);
          case 4: {
            // Lead the handle around the hinge, 0.25 rad ahead, at the grasp radius.
            const Vec3 hinge = layout::robocasa_hinge() + Vec3(0, 0, h.z());
            const double ahead = std::min(q + 0.25, robocasa::kDoor.hi) + layout::robocasa_door_handle_lead();
            const double radius = (e - hinge).norm();
            const Vec3 p = hinge + radius * layout::robocasa_door_u(ahead);
            return until({p.x(), p.y(), h.z()}, true, q > 1.52);
          }
          default: return stay(h + 0.08 * n, false);
        }
      }
    }
    return stay(e, false);
  }

  template <class Go, class Until, class Stay>
  Step push_block_step(const SceneState& s, Go go, Until until, Stay stay) {
    if (block_ < 0) return stay(s.ee.position, false);
    const Block& b = s.blocks[block_];
    const Vec3 p = b.position;
    const double reach = layout::kBlockHalf + kTipRadius;  // tip centre to block centre at contact
    constexpr double low = 0.02, high = 0.10;
    const Vec3 e = s.ee.position;
    if (phase_ == 6 && !b.in_drawer && p.y() <= 0.0) phase_ = 0;  // stopped by the edge: line up again
    switch (phase_) {
      case 0: {
        target_x_ = std::clamp(p.x(), 0.13, 0.27) + jitter_.x();
        side_ = target_x_ > p.x() ? 1.0 : -1.0;
        if (std::abs(p.x() - target_x_) < 0.012) {
          phase_ = 3;  // already in line with the drawer: straight to the push along -y
          return Step{{e, false}, true};
        }
        return go({p.x() - side_ * (reach + 0.02), p.y(), high}, false, 0.015);
      }
      case 1: return go({p.x() - side_ * (reach + 0.02), p.y(), low}, false, 0.008);
      case 2:
        return until({target_x_ - side_ * (reach - 0.002), p.y(), low}, false, side_ * (p.x() - target_x_) > -0.006);
      case 3: return go({e.x(), e.y(), high}, false, 0.015);
      case 4: return go({p.x(), p.y() + reach + 0.025, high}, false, 0.015);
      case 5: return go({p.x(), p.y() + reach + 0.025, low}, false, 0.008);
      case 6: return until({p.x(), -0.02, low}, false, b.in_drawer);
      default: return stay({e.x(), e.y(), 0.14}, false);
    }
  }

  TaskId task_;
  ExpertOptions options_;
  Generator rng_;
  SceneState start_;
  int phase_ = 0;
  int wait_ = 0;
  Vec3 jitter_ = Vec3::Zero();
  double yaw_ = 0.0;
  int block_ = -1;
  double target_x_ = 0.0;
  double side_ = 1.0;
  bool started_ = false;
};

}  // namespace fec::kitchen

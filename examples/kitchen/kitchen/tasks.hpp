// kitchen/tasks.hpp: the ten tasks (eight CALVIN, two RoboCasa): names, instructions,
// preconditions, seeded initial states and success rules, as REFERENCES.md section 4 gives them.
// CALVIN success is measured relative to the state at the start of the task; RoboCasa's is
// absolute (normalised drawer opening <= 0.05; door hinge >= 0.9 of pi/2).
#pragma once

#include <array>
#include <cstdint>
#include <numbers>
#include <string>
#include <string_view>
#include <vector>

#include "fec/core/random.hpp"
#include "kitchen/layout.hpp"

namespace fec::kitchen {

enum class TaskId {
  open_drawer,
  close_drawer,
  turn_on_lightbulb,
  turn_off_lightbulb,
  turn_on_led,
  turn_off_led,
  push_into_drawer,
  move_slider_left,
  robocasa_close_drawer,
  robocasa_open_single_door,
};
inline constexpr int kNumTasks = 10;

/// What a task is called and how it is asked for.
struct TaskInfo {
  TaskId id;
  std::string_view name;
  SceneKind scene;
  std::string_view instruction;                   ///< the evaluation string
  std::array<std::string_view, 4> variants;       ///< training variants (empty entries unused)
};

/// CALVIN strings are REFERENCES.md's evaluation strings and training variants; the "off"
/// variants mirror the "on" ones. RoboCasa's evaluation strings are the benchmark's.
inline constexpr std::array<TaskInfo, kNumTasks> kTasks{{
    {TaskId::open_drawer, "open_drawer", SceneKind::calvin, "pull the handle to open the drawer",
     {"open the drawer", "pull the drawer", "", ""}},
    {TaskId::close_drawer, "close_drawer", SceneKind::calvin, "push the handle to close the drawer",
     {"close the drawer", "push the drawer", "", ""}},
    {TaskId::turn_on_lightbulb, "turn_on_lightbulb", SceneKind::calvin, "use the switch to turn on the light bulb",
     {"turn on the yellow light", "move up the switch", "", ""}},
    {TaskId::turn_off_lightbulb, "turn_off_lightbulb", SceneKind::calvin, "use the switch to turn off the light bulb",
     {"turn off the yellow light", "move down the switch", "", ""}},
    {TaskId::turn_on_led, "turn_on_led", SceneKind::calvin, "press the button to turn on the led light",
     {"turn on the green light", "", "", ""}},
    {TaskId::turn_off_led, "turn_off_led", SceneKind::calvin, "press the button to turn off the led light",
     {"turn off the green light", "", "", ""}},
    {TaskId::push_into_drawer, "push_into_drawer", SceneKind::calvin, "slide the block that it falls into the drawer",
     {"push the block into the drawer", "", "", ""}},
    {TaskId::move_slider_left, "move_slider_left", SceneKind::calvin, "push the sliding door to the left side",
     {"move the sliding door to the left", "", "", ""}},
    {TaskId::robocasa_close_drawer, "CloseDrawer", SceneKind::robocasa, "close the left drawer",
     {"close the drawer", "", "", ""}},
    {TaskId::robocasa_open_single_door, "OpenSingleDoor", SceneKind::robocasa, "open the cabinet door",
     {"open the door", "", "", ""}},
}};

inline const TaskInfo& task_info(TaskId t) { return kTasks[static_cast<int>(t)]; }
inline std::string_view task_name(TaskId t) { return task_info(t).name; }

/// All instructions of a task: the evaluation string first, then the training variants.
inline std::vector<std::string_view> instructions(TaskId t) {
  std::vector<std::string_view> out{task_info(t).instruction};
  for (auto v : task_info(t).variants)
    if (!v.empty()) out.push_back(v);
  return out;
}

inline std::string valid_task_names() {
  std::string out;
  for (const auto& t : kTasks) out += (out.empty() ? "" : ", ") + std::string(t.name);
  return out;
}

/// Task by its exact name; an unknown name is a ValueError that lists the valid ones.
inline TaskId task_from_name(std::string_view name) {
  for (const auto& t : kTasks)
    if (t.name == name) return t.id;
  fail<ValueError>("task_from_name(): unknown task '", name, "'; valid tasks: ", valid_task_names());
}

/// Tasks of one scene.
inline std::vector<TaskId> tasks_of(SceneKind scene) {
  std::vector<TaskId> out;
  for (const auto& t : kTasks)
    if (t.scene == scene) out.push_back(t.id);
  return out;
}

// ---- thresholds (REFERENCES.md section 4) ----------------------------------------------------
inline constexpr double kDrawerMoveSuccess = 0.12;   ///< open/close_drawer: moved by more than this
inline constexpr double kSliderMoveSuccess = 0.15;   ///< move_slider_left: increased by more than this
inline constexpr double kRoboCasaDrawerClosed = 0.05;  ///< CloseDrawer: normalised opening <= this
inline constexpr double kRoboCasaDoorOpen = 0.9 * std::numbers::pi / 2.0;  ///< OpenSingleDoor: hinge >= this
/// Preconditions: the drawer counts as closed below, open above these openings (m); the slider
/// is "on the right" below kSliderRight. They leave room for the success margins above.
inline constexpr double kDrawerClosedMax = 0.05;
inline constexpr double kDrawerOpenMin = 0.15;
inline constexpr double kSliderRight = 0.10;

inline double robocasa_drawer_opening(const SceneState& s) { return s.joints.drawer / robocasa::kDrawer.hi; }

inline bool block_on_table(const SceneState& s) {
  for (int b = 0; b < s.num_blocks; ++b)
    if (!s.blocks[b].in_drawer) return true;
  return false;
}

/// Whether the task can start from this state (REFERENCES.md: open_drawer needs the drawer
/// closed, close_drawer open, move_slider_left the slider on the right, push_into_drawer the
/// drawer open and a block on the table; a light task needs the light in the other state).
inline bool precondition_holds(TaskId t, const SceneState& s) {
  if (s.scene != task_info(t).scene) return false;
  switch (t) {
    case TaskId::open_drawer: return s.joints.drawer <= kDrawerClosedMax;
    case TaskId::close_drawer: return s.joints.drawer >= kDrawerOpenMin;
    case TaskId::turn_on_lightbulb: return !s.lightbulb;
    case TaskId::turn_off_lightbulb: return s.lightbulb;
    case TaskId::turn_on_led: return !s.led;
    case TaskId::turn_off_led: return s.led;
    case TaskId::push_into_drawer: return s.joints.drawer >= kDrawerOpenMin && block_on_table(s);
    case TaskId::move_slider_left: return s.joints.slider <= kSliderRight;
    case TaskId::robocasa_close_drawer: return robocasa_drawer_opening(s) > kRoboCasaDrawerClosed;
    case TaskId::robocasa_open_single_door: return s.joints.door < kRoboCasaDoorOpen;
  }
  return false;
}

/// The task's success rule, relative to `start` (the state when the task began).
inline bool task_success(TaskId t, const SceneState& start, const SceneState& now) {
  switch (t) {
    case TaskId::open_drawer: return now.joints.drawer - start.joints.drawer > kDrawerMoveSuccess;
    case TaskId::close_drawer: return start.joints.drawer - now.joints.drawer > kDrawerMoveSuccess;
    case TaskId::turn_on_lightbulb: return !start.lightbulb && now.lightbulb;
    case TaskId::turn_off_lightbulb: return start.lightbulb && !now.lightbulb;
    case TaskId::turn_on_led: return !start.led && now.led;
    case TaskId::turn_off_led: return start.led && !now.led;
    case TaskId::push_into_drawer:
      // A block that started on the table (touched only by the table, not by the robot) ends
      // inside the drawer, not touched by the robot.
      for (int b = 0; b < now.num_blocks; ++b)
        if (!start.blocks[b].in_drawer && !start.blocks[b].touched && now.blocks[b].in_drawer && !now.blocks[b].touched)
          return true;
      return false;
    case TaskId::move_slider_left: return now.joints.slider - start.joints.slider > kSliderMoveSuccess;
    case TaskId::robocasa_close_drawer: return robocasa_drawer_opening(now) <= kRoboCasaDrawerClosed;
    case TaskId::robocasa_open_single_door: return now.joints.door >= kRoboCasaDoorOpen;
  }
  return false;
}

// ---- seeded initial states --------------------------------------------------------------------

namespace detail {

inline Vec3 uniform_in(Generator& g, const Aabb& b) {
  return {g.uniform(b.lo.x(), b.hi.x()), g.uniform(b.lo.y(), b.hi.y()), g.uniform(b.lo.z(), b.hi.z())};
}

inline void place_blocks(SceneState& s, Generator& g) {
  const Aabb area = layout::calvin_block_area();
  for (int b = 0; b < s.num_blocks; ++b) {
    for (int attempt = 0;; ++attempt) {
      Vec3 p = uniform_in(g, area);
      bool clear = true;
      for (int k = 0; k < b; ++k)
        if (!s.blocks[k].in_drawer && (s.blocks[k].position - p).norm() < 0.09) clear = false;
      if (clear || attempt > 100) {
        s.blocks[b].position = p;
        break;
      }
    }
  }
}

inline void set_switch(SceneState& s, double q) {
  s.joints.light_switch = q;
  s.lightbulb = q > calvin::kSwitchThreshold;
}

inline void set_drawer_closed(SceneState& s, Generator& g) { s.joints.drawer = g.uniform(0.0, 0.03); }
inline void set_drawer_open(SceneState& s, Generator& g) { s.joints.drawer = g.uniform(0.17, calvin::kDrawer.hi); }

}  // namespace detail

/// A random state of a scene: drawer open or closed, slider left or right, LED and bulb on or
/// off, blocks at random on the table (sometimes one already in an open drawer), the end
/// effector near its home pose with the gripper open. Covers every task's precondition.
inline SceneState sample_scene(SceneKind scene, Generator& g) {
  using namespace detail;
  SceneState s;
  s.scene = scene;
  s.num_blocks = num_blocks_of(scene);
  if (scene == SceneKind::calvin) {
    if (g.uniform01() < 0.5) set_drawer_open(s, g); else set_drawer_closed(s, g);
    s.joints.slider = g.uniform01() < 0.5 ? g.uniform(0.0, 0.08) : g.uniform(0.20, calvin::kSlider.hi);
    set_switch(s, g.uniform01() < 0.5 ? g.uniform(0.0, 0.02) : g.uniform(0.065, calvin::kSwitch.hi));
    s.led = g.uniform01() < 0.5;
    place_blocks(s, g);
    if (s.joints.drawer >= kDrawerOpenMin && g.uniform01() < 0.2) {
      Block& b = s.blocks[static_cast<std::size_t>(g.integer(0, kMaxBlocks - 1))];
      const Aabb in = layout::calvin_drawer_interior(s.joints.drawer);
      b.position = uniform_in(g, box(in.lo.x(), in.hi.x(), in.lo.y(), in.hi.y(), in.lo.z(), in.lo.z()));
      b.in_drawer = true;
    }
    s.ee.position = Vec3(0.0, 0.05, 0.22) + uniform_in(g, box(-0.06, 0.06, -0.04, 0.04, -0.04, 0.04));
  } else {
    s.joints.drawer = g.uniform01() < 0.5 ? 0.0 : g.uniform(0.9, 1.0) * robocasa::kDrawer.hi;
    s.joints.door = g.uniform01() < 0.5 ? 0.0 : g.uniform(0.3, robocasa::kDoor.hi);
    s.ee.position = Vec3(0.0, -0.08, 0.12) + uniform_in(g, box(-0.06, 0.06, -0.04, 0.04, -0.04, 0.04));
  }
  s.ee.orientation = Vec3(0.0, 0.0, g.uniform(-0.2, 0.2));
  return s;
}

/// A seeded initial state for a task: a random scene with the task's precondition enforced
/// (RoboCasa: CloseDrawer's drawer 90-100% open, OpenSingleDoor's door closed).
inline SceneState sample_initial_state(TaskId t, std::uint64_t seed) {
  using namespace detail;
  Generator g(seed);
  SceneState s = sample_scene(task_info(t).scene, g);
  switch (t) {
    case TaskId::open_drawer:
      if (!precondition_holds(t, s)) {
        set_drawer_closed(s, g);
        for (auto& b : s.blocks) b.in_drawer = false;
        place_blocks(s, g);
      }
      break;
    case TaskId::close_drawer: if (!precondition_holds(t, s)) set_drawer_open(s, g); break;
    case TaskId::turn_on_lightbulb: set_switch(s, g.uniform(0.0, 0.02)); break;
    case TaskId::turn_off_lightbulb: set_switch(s, g.uniform(0.065, calvin::kSwitch.hi)); break;
    case TaskId::turn_on_led: s.led = false; break;
    case TaskId::turn_off_led: s.led = true; break;
    case TaskId::push_into_drawer:
      if (!precondition_holds(t, s)) {
        set_drawer_open(s, g);
        for (auto& b : s.blocks) b.in_drawer = false;
        place_blocks(s, g);
      }
      break;
    case TaskId::move_slider_left: if (!precondition_holds(t, s)) s.joints.slider = g.uniform(0.0, 0.08); break;
    case TaskId::robocasa_close_drawer: s.joints.drawer = g.uniform(0.9, 1.0) * robocasa::kDrawer.hi; break;
    case TaskId::robocasa_open_single_door: s.joints.door = 0.0; break;
  }
  return s;
}

}  // namespace fec::kitchen

// kitchen/env.hpp: KitchenEnv, one task of the analytic kitchen as a fec::rl::Environment.
//
// reset(seed) samples the task's initial state; step(action) applies the 7-D CALVIN action
// (robot.hpp), resolves contacts (contact.hpp) and checks the task's success rule relative to
// the start state (tasks.hpp). In gymnasium's terms (fec/rl/env.hpp): success and an invalid
// step terminate the episode (terminal states, no bootstrapping); the step limit (200 by
// default, as the paper's episodes) truncates it. The info flags success, timeout and invalid
// say which; the reward is left at 0 because the library's RL code computes the paper's
// Eqs. 14-15 from them.
//
// The observation is kept in the environment and rendered into in place: reset() and step()
// return const references to it, valid until the next reset() or step(), so a rendered step
// allocates nothing once the frames have their size (tests/kitchen/env_alloc_test.cpp).
#pragma once

#include <cstdint>
#include <span>
#include <string>

#include "fec/rl/env.hpp"
#include "kitchen/contact.hpp"
#include "kitchen/renderer.hpp"
#include "kitchen/tasks.hpp"

namespace fec::kitchen {

struct KitchenOptions {
  std::string task = "open_drawer";  ///< one of tasks.hpp's names
  int max_steps = 200;               ///< control steps before a timeout
  bool render = false;               ///< fill the observation's frames (off: state only, fast)
  int width = 64;                    ///< static camera size
  int height = 64;
  bool robot_free = false;           ///< also render the static view without the arm
  bool robot_mask = false;           ///< also give the static view's robot mask
  bool object_ids = false;           ///< also give the static view's per-pixel object ids
  bool gripper_camera = false;       ///< also render the gripper camera
  int gripper_width = 84;
  int gripper_height = 84;
  Shading shading = Shading::lambert;
};

/// What the environment shows after reset() and each step().
struct KitchenObservation {
  SceneState state;
  Image rgb;             ///< static camera, with the arm (empty unless options.render)
  Image robot_free_rgb;  ///< static camera, no arm (empty unless render and robot_free)
  Image gripper_rgb;     ///< gripper camera (empty unless render and gripper_camera)
  Mask robot_mask;       ///< 1 where rgb shows the robot (empty unless render and robot_mask)
  ObjectIdImage object_ids;  ///< the object each pixel of rgb shows (empty unless render and object_ids)
  int step = 0;
};

class KitchenEnv {
 public:
  using Observation = KitchenObservation;

  explicit KitchenEnv(KitchenOptions options = {})
      : options_(std::move(options)), task_(task_from_name(options_.task)), renderer_({options_.shading}) {
    FEC_CHECK(options_.max_steps > 0, ValueError, "KitchenEnv(): max_steps must be > 0, got ", options_.max_steps);
    check_size(options_.width, options_.height, "width/height");
    check_size(options_.gripper_width, options_.gripper_height, "gripper_width/gripper_height");
  }

  /// Starts an episode from the task's seeded initial state. The observation is the
  /// environment's own, overwritten by the next reset() or step(): copy what you keep.
  const Observation& reset(std::uint64_t seed) { return reset_to(sample_initial_state(task_, seed)); }

  /// Starts an episode from a given state (it must be of the task's scene).
  const Observation& reset_to(const SceneState& start) {
    FEC_CHECK(start.scene == task_info(task_).scene, ValueError, "KitchenEnv::reset_to(): task ", task_name(task_),
              " runs in scene ", scene_name(task_info(task_).scene), ", got a ", scene_name(start.scene), " state");
    state_ = start;
    start_ = start;
    steps_ = 0;
    done_ = false;
    started_ = true;
    result_.reward = 0.0;
    result_.terminated = result_.truncated = false;
    result_.success = result_.timeout = result_.invalid = false;
    observe();
    return result_.observation;
  }

  /// One control step. A non-finite or wrongly sized action is a ValueError and changes nothing.
  /// The result is the environment's own, overwritten by the next reset() or step() (its frames
  /// are rendered in place): copy what you keep.
  const rl::StepResult<Observation>& step(std::span<const double> action) {
    FEC_CHECK(started_, Error, "KitchenEnv::step(): call reset() first");
    FEC_CHECK(!done_, Error, "KitchenEnv::step(): the episode is over (step ", steps_, "); call reset()");
    check_action(action, "KitchenEnv::step()");
    const Vec3 before = state_.ee.position;
    const bool valid = apply_action(state_, action);
    resolve_contacts(state_, before);
    ++steps_;
    rl::StepResult<Observation>& r = result_;
    r.success = task_success(task_, start_, state_);
    r.invalid = !valid;
    r.timeout = !r.success && steps_ >= options_.max_steps;
    // Success and a broken step are terminal; the step limit only cuts the episode. On an
    // invalid last step both hold, as with gymnasium's TimeLimit wrapper.
    r.terminated = r.success || r.invalid;
    r.truncated = r.timeout;
    done_ = r.done();
    observe();
    return r;
  }

  std::size_t action_dim() const { return kActionDim; }
  /// Every entry is clipped to [-1, 1] (robot.hpp); the gripper entry means open (>= 0) or
  /// close (< 0), CALVIN sends +-1.
  std::span<const double> action_low() const { return kActionLow; }
  std::span<const double> action_high() const { return kActionHigh; }
  TaskId task() const { return task_; }
  std::string_view instruction() const { return task_info(task_).instruction; }
  const SceneState& state() const { return state_; }
  /// The latest observation (of reset() or the last step()).
  const Observation& observation() const { return result_.observation; }
  const SceneState& start_state() const { return start_; }
  int steps() const { return steps_; }
  bool done() const { return done_; }
  const KitchenOptions& options() const { return options_; }
  /// The current scene state as JSON, for the task-grounding step.
  nlohmann::json scene_json() const { return to_json(state_); }

 private:
  static void check_size(int w, int h, const char* what) {
    FEC_CHECK(w > 0 && h > 0 && w <= 4096 && h <= 4096, ValueError, "KitchenEnv(): ", what, " must be in 1..4096, got ",
              w, "x", h);
  }

  // Fills result_.observation in place: the frames' buffers are reused across steps.
  void observe() {
    Observation& o = result_.observation;
    o.state = state_;
    o.step = steps_;
    if (options_.render) {
      const Camera cam = static_camera(state_.scene, options_.width, options_.height);
      renderer_.render_into(state_, cam, true, o.rgb,
                            {.robot_mask = options_.robot_mask ? &o.robot_mask : nullptr,
                             .object_ids = options_.object_ids ? &o.object_ids : nullptr});
      if (options_.robot_free) renderer_.render_into(state_, cam, false, o.robot_free_rgb);
      if (options_.gripper_camera)
        renderer_.render_into(state_, gripper_camera(state_, options_.gripper_width, options_.gripper_height), true,
                              o.gripper_rgb);
    }
  }

  KitchenOptions options_;
  TaskId task_;
  Renderer renderer_;
  SceneState state_;
  SceneState start_;
  rl::StepResult<Observation> result_;  // the observation and flags handed out by reference
  int steps_ = 0;
  bool done_ = false;
  bool started_ = false;
};

static_assert(rl::Environment<KitchenEnv>, "KitchenEnv must satisfy fec::rl::Environment");

}  // namespace fec::kitchen

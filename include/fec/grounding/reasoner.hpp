// fec/grounding/reasoner.hpp: the Reasoner interface (command + initialised ontology ->
// TaskSpec), the grounding result and error types, and the two rules every reasoner shares:
// how a chosen task becomes its canonical spec (canonical_spec) and what a spec must satisfy
// to be accepted (check_spec). Paper Sec. III-C: the reasoner fills the task-grounding schema
// from the command and the initialised scene state; the result maps deterministically to the
// digital-twin rollout, so a spec is only accepted when its rollout meets its success rule.
#pragma once

#include <cmath>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

#include "fec/core/error.hpp"
#include "fec/grounding/detail/text.hpp"
#include "fec/grounding/ontology.hpp"
#include "fec/grounding/rollout.hpp"
#include "fec/grounding/task_spec.hpp"

namespace fec::grounding {

/// Why a command could not be grounded.
enum class GroundingErrorKind { unrecognised, ambiguous, precondition };

inline std::string_view to_string(GroundingErrorKind k) {
  constexpr std::string_view n[] = {"unrecognised", "ambiguous", "precondition"};
  return n[static_cast<int>(k)];
}

/// A command the reasoner cannot turn into a spec: nothing matches, several tasks match
/// equally (candidates listed), or the matched task's precondition does not hold in the scene.
class GroundingError : public ValueError {
 public:
  GroundingError(GroundingErrorKind kind, std::string command, const std::string& message,
                 std::vector<std::string> candidates = {})
      : ValueError(message), kind_(kind), command_(std::move(command)), candidates_(std::move(candidates)) {}

  GroundingErrorKind kind() const { return kind_; }
  const std::string& command() const { return command_; }
  const std::vector<std::string>& candidates() const { return candidates_; }

  nlohmann::json to_json() const {
    return {{"command", detail::bounded_text(command_)}, {"error", std::string(to_string(kind_))},
            {"message", what()}, {"candidates", candidates_}};
  }

 private:
  GroundingErrorKind kind_;
  std::string command_;
  std::vector<std::string> candidates_;
};

/// A grounded command: the spec and which path produced it ("rule", "http", or
/// "rule_fallback" when a model's answer was refused and the rule reasoner answered).
struct Grounding {
  TaskSpec spec;
  std::string source;
  std::string fallback_reason;  ///< why the model's answer was refused (fallback only)
  int attempts = 0;             ///< HTTP requests made (0 for the rule reasoner alone)
  bool resolved_by_state = false;  ///< several tasks matched and the scene state decided

  nlohmann::json to_json() const {
    nlohmann::json j = {{"spec", spec.to_json()}, {"source", source}, {"attempts", attempts},
                        {"resolved_by_state", resolved_by_state}};
    if (!fallback_reason.empty()) j["fallback_reason"] = fallback_reason;
    return j;
  }
};

/// Command + initialised ontology -> TaskSpec.
class Reasoner {
 public:
  virtual ~Reasoner() = default;
  /// Throws GroundingError when the command cannot be grounded in this scene.
  virtual Grounding ground(std::string_view command, const Ontology& ontology) const = 0;
  virtual std::string name() const = 0;
};

/// Overrides of the scene's rollout defaults.
struct SpecOptions {
  std::optional<int> frames;
  std::optional<Easing> easing;
};

/// The preconditions of a task (instance bound) that fail in the ontology's state, each
/// with what was found; empty when the task can run.
inline std::vector<std::string> failed_preconditions(const Ontology& ontology, const Task& task,
                                                     std::string_view instance = {}) {
  const SceneState& s = ontology.current_state("failed_preconditions()");
  std::vector<std::string> out;
  for (const auto& c : task.preconditions) {
    const Condition bound = instance.empty() ? ontology.resolve(c) : ontology.resolve(c).bound_to(instance);
    const auto r = evaluate(bound, s);
    if (!r.holds) out.push_back(bound.state + " " + std::string(to_string(bound.op)) + " " +
                                bound.value.dump() + " (" + r.detail + ")");
  }
  return out;
}

/// Where a free body ends: the target object's container point at its joint's current value.
inline std::array<double, 3> container_point(const Ontology& ontology, const Task& task) {
  constexpr std::string_view call = "container_point()";
  const Object* target = ontology.find_object(task.target_object);
  FEC_CHECK(target && target->container, ValueError, call, ": task ", task.name, "'s target object '",
            task.target_object, "' has no container");
  const Joint* j = ontology.find_joint(target->container->joint);
  FEC_CHECK(j, ValueError, call, ": container joint '", target->container->joint, "' is unknown");
  const double q = ontology.current_state(call).joints.at(j->name);
  std::array<double, 3> p = target->container->anchor;
  for (std::size_t i = 0; i < 3; ++i) p[i] += j->axis[i] * q;
  return p;
}

/// The spec a task grounds to in the ontology's current state (instance: the block a
/// free-body task moves). Preconditions are not checked here; see failed_preconditions().
inline TaskSpec canonical_spec(const Ontology& ontology, const Task& task, std::string_view instance = {},
                               const SpecOptions& options = {}) {
  constexpr std::string_view call = "canonical_spec()";
  const SceneState& s = ontology.current_state(call);
  TaskSpec spec;
  spec.task = task.name;
  spec.scene = ontology.scene;
  spec.object = task.object;
  spec.interaction_part = task.interaction_part;
  spec.target_object = task.target_object;
  spec.motion_type = task.motion_type;
  spec.caption = task.caption;
  spec.constraints.frames = options.frames.value_or(ontology.rollout.frames);
  spec.constraints.easing = options.easing.value_or(ontology.rollout.easing);
  FEC_CHECK(spec.constraints.frames >= 2 && spec.constraints.frames <= Ontology::kMaxFrames, ValueError,
            call, ": frames must be in [2, ", Ontology::kMaxFrames, "], got ", spec.constraints.frames);
  auto& tr = spec.transition;
  tr.kind = task.transition.kind;
  tr.profile = task.transition.profile;
  tr.from_state = task.transition.from_state;
  tr.to_state = task.transition.to_state;
  if (tr.kind == TransitionKind::joint) {
    const Joint* j = ontology.find_joint(task.transition.joint);
    FEC_CHECK(j && j->has_limits(), ValueError, call, ": task ", task.name, " moves joint '",
              task.transition.joint, "', which is unknown or has no limits");
    tr.joint = j->name;
    tr.from = s.joints.at(j->name);
    tr.to = ontology.target_value(task.transition);
    spec.constraints.joint_limits = std::array<double, 2>{*j->lower, *j->upper};
  } else {
    FEC_CHECK(!instance.empty(), ValueError, call, ": task ", task.name, " moves a free body; name the instance");
    auto it = s.blocks.find(std::string(instance));
    FEC_CHECK(it != s.blocks.end(), ValueError, call, ": the scene has no block '", instance, "'");
    spec.instance = std::string(instance);
    tr.body = spec.instance;
    tr.from_position = it->second.position;
    tr.to_position = container_point(ontology, task);
  }
  for (const auto& c : task.success) {
    const Condition r = ontology.resolve(c);
    spec.success.push_back(instance.empty() ? r : r.bound_to(instance));
  }
  return spec;
}

/// Accepts a spec only if it is what the ontology allows in this state: known task of this
/// scene; object, part, target, transition kind, joint or body, profile, joint limits and
/// success rule as the ontology says; start value equal to the scene's; target within
/// limits; preconditions holding; and a rollout that meets the success rule.
/// ValueError naming the field otherwise.
inline void check_spec(const TaskSpec& spec, const Ontology& ontology) {
  constexpr std::string_view call = "check_spec()";
  FEC_CHECK(spec.scene == ontology.scene, ValueError, call, ": field 'scene' is '", spec.scene,
            "', the scene is '", ontology.scene, "'");
  const Task* task = ontology.find_task(spec.task);
  FEC_CHECK(task, ValueError, call, ": field 'task': '", spec.task, "' is not a task of scene ", ontology.scene);
  const Object* object = ontology.find_object(task->object);
  FEC_CHECK(object, ValueError, call, ": task ", task->name, " names unknown object '", task->object, "'");
  if (task->transition.kind == TransitionKind::free_body) {
    FEC_CHECK(std::find(object->instances.begin(), object->instances.end(), spec.instance) != object->instances.end(),
              ValueError, call, ": field 'instance': '", spec.instance, "' is not an instance of ", object->name);
  } else {
    FEC_CHECK(spec.instance.empty() || spec.instance == object->name, ValueError, call,
              ": field 'instance' must be empty for ", task->name, ", got '", spec.instance, "'");
  }
  SpecOptions opt{spec.constraints.frames, spec.constraints.easing};
  const TaskSpec expected = canonical_spec(ontology, *task, spec.instance, opt);
  auto same = [&](const std::string& field, const std::string& got, const std::string& want) {
    FEC_CHECK(got == want, ValueError, call, ": field '", field, "' is '", got, "', task ", task->name,
              " needs '", want, "'");
  };
  same("object", spec.object, expected.object);
  same("interaction_part", spec.interaction_part, expected.interaction_part);
  same("target_object", spec.target_object, expected.target_object);
  same("transition.kind", std::string(to_string(spec.transition.kind)), std::string(to_string(expected.transition.kind)));
  same("transition.profile", std::string(to_string(spec.transition.profile)),
       std::string(to_string(expected.transition.profile)));
  const auto& tr = spec.transition;
  if (tr.kind == TransitionKind::joint) {
    same("transition.joint", tr.joint, expected.transition.joint);
    const auto [lo, hi] = *expected.constraints.joint_limits;
    const double tol = 1e-3 * (hi - lo);
    FEC_CHECK(spec.constraints.joint_limits &&
                  std::abs((*spec.constraints.joint_limits)[0] - lo) <= tol &&
                  std::abs((*spec.constraints.joint_limits)[1] - hi) <= tol,
              ValueError, call, ": field 'constraints.joint_limits' must be [", lo, ", ", hi, "] for joint ",
              tr.joint);
    FEC_CHECK(std::abs(tr.from - expected.transition.from) <= tol, ValueError, call,
              ": field 'transition.from' is ", tr.from, ", the scene has ", tr.joint, " = ", expected.transition.from);
    FEC_CHECK(tr.to >= lo && tr.to <= hi, ValueError, call, ": field 'transition.to' is ", tr.to,
              ", outside the limits [", lo, ", ", hi, "] of ", tr.joint);
  } else {
    same("transition.body", tr.body, expected.transition.body);
    FEC_CHECK(!spec.constraints.joint_limits, ValueError, call,
              ": field 'constraints.joint_limits' must be null for a free-body transition");
    for (std::size_t i = 0; i < 3; ++i) {
      FEC_CHECK(std::abs(tr.from_position[i] - expected.transition.from_position[i]) <= 1e-3, ValueError, call,
                ": field 'transition.from' differs from the position of block ", tr.body, " in the scene");
      FEC_CHECK(std::abs(tr.to_position[i] - expected.transition.to_position[i]) <= 1e-3, ValueError, call,
                ": field 'transition.to' is not inside the ", expected.target_object);
    }
  }
  FEC_CHECK(spec.success == expected.success, ValueError, call, ": field 'success' does not match task ",
            task->name, "'s rule");
  const auto failed = failed_preconditions(ontology, *task, spec.instance);
  FEC_CHECK(failed.empty(), ValueError, call, ": task ", task->name, "'s precondition fails: ",
            failed.empty() ? std::string() : failed.front());
  const Rollout r = roll_out(spec, ontology);
  const auto done = check_completion(spec, r.frames.front(), r.frames.back());
  FEC_CHECK(done.success, ValueError, call, ": field 'transition': the rollout does not meet the success rule (",
            done.conditions.empty() ? std::string() : done.conditions.back().detail, ")");
}

}  // namespace fec::grounding

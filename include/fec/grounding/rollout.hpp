// fec/grounding/rollout.hpp: TaskSpec -> robot-free digital-twin rollout.
//
// Paper Sec. III-C ("Robot-Free Digital Twin Articulation Video"): the structured spec is
// mapped deterministically to the intended object motion, with no robot in it. Frame k of
// T has phase s_k = k / (T - 1); the moving joint follows q_k = from + (to - from) * p(s_k),
// with p = ease(s) for "reach" and ease(1 - |2s - 1|) for "press" (push and spring back,
// the CALVIN button), clamped to the spec's joint limits. Lights driven by that joint follow
// the ontology's light rules (toggle on each rising edge past the threshold, or on while past
// it), blocks inside a container move with its joint, and a free body (push_into_drawer)
// slides horizontally from -> above to (eased over the first kSlidePhase of the clip), then
// drops to `to` (eased over the rest), and is in the drawer at the last frame. The same spec and initial
// state give the same frames at every call. check_completion() evaluates the spec's success
// rule on a start and an end state (the optional completion check of the paper).
#pragma once

#include <algorithm>
#include <cmath>
#include <numbers>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "fec/core/error.hpp"
#include "fec/grounding/condition.hpp"
#include "fec/grounding/ontology.hpp"
#include "fec/grounding/scene_state.hpp"
#include "fec/grounding/task_spec.hpp"

namespace fec::grounding {

/// An easing curve on [0, 1] with ease(0) = 0 and ease(1) = 1, monotone in between.
inline double ease(Easing e, double s) {
  s = std::clamp(s, 0.0, 1.0);
  switch (e) {
    case Easing::linear: return s;
    case Easing::smoothstep: return s * s * (3.0 - 2.0 * s);
    case Easing::min_jerk: return s * s * s * (10.0 + s * (-15.0 + 6.0 * s));
    case Easing::cosine: return 0.5 * (1.0 - std::cos(std::numbers::pi * s));
  }
  return s;
}

/// Fraction of the way from `from` to `to` at phase s for a motion profile.
inline double profile_fraction(Profile p, Easing e, double s) {
  return p == Profile::reach ? ease(e, s) : ease(e, 1.0 - std::abs(2.0 * s - 1.0));
}

/// The rollout: per-frame phase, the moving joint's value (empty for a free body) and the
/// whole scene state of each frame.
struct Rollout {
  std::vector<double> phase;
  std::vector<double> joint;
  std::vector<SceneState> frames;

  nlohmann::json to_json() const {
    nlohmann::json f = nlohmann::json::array();
    for (const auto& s : frames) f.push_back(s.to_json());
    return {{"phase", phase}, {"joint", joint}, {"frames", f}};
  }
};

/// A free body slides horizontally during this first part of the phase, then drops (it is
/// pushed over the table edge and falls into the drawer, instead of cutting through the edge).
inline constexpr double kSlidePhase = 0.75;

/// Maps a spec to T frames, starting from the ontology's initial scene state.
inline Rollout roll_out(const TaskSpec& spec, const Ontology& ontology) {
  constexpr std::string_view call = "roll_out()";
  const SceneState& start = ontology.current_state(call);
  FEC_CHECK(spec.scene == ontology.scene, ValueError, call, ": the spec is for scene '", spec.scene,
            "', the ontology for '", ontology.scene, "'");
  const int T = spec.constraints.frames;
  FEC_CHECK(T >= 2 && T <= Ontology::kMaxFrames, ValueError, call, ": constraints.frames must be in [2, ",
            Ontology::kMaxFrames, "], got ", T);
  const auto& tr = spec.transition;
  const Easing easing = spec.constraints.easing;

  Rollout r;
  r.phase.resize(static_cast<std::size_t>(T));
  for (int k = 0; k < T; ++k) r.phase[static_cast<std::size_t>(k)] = static_cast<double>(k) / (T - 1);

  if (tr.kind == TransitionKind::joint) {
    FEC_CHECK(start.joints.count(tr.joint), ValueError, call, ": the scene has no joint '", tr.joint, "'");
    FEC_CHECK(spec.constraints.joint_limits.has_value(), ValueError, call,
              ": a joint transition needs constraints.joint_limits");
    const auto [lo, hi] = *spec.constraints.joint_limits;
    FEC_CHECK(tr.from >= lo && tr.from <= hi && tr.to >= lo && tr.to <= hi, ValueError, call,
              ": transition ", tr.joint, " ", tr.from, " -> ", tr.to, " leaves the joint limits [", lo, ", ",
              hi, "]");
    const Object* container_owner = nullptr;
    for (const auto& ob : ontology.objects)
      if (ob.container && ob.container->joint == tr.joint) container_owner = &ob;
    const Joint* joint = ontology.find_joint(tr.joint);
    SceneState s = start;
    s.joints[tr.joint] = tr.from;
    for (int k = 0; k < T; ++k) {
      const double f = profile_fraction(tr.profile, easing, r.phase[static_cast<std::size_t>(k)]);
      const double q = std::clamp(tr.from + (tr.to - tr.from) * f, lo, hi);
      const double q_prev = s.joints[tr.joint];
      s.joints[tr.joint] = q;
      for (const auto& l : ontology.lights) {
        if (l.joint != tr.joint) continue;
        if (l.mode == LightMode::level) s.lights[l.name] = l.level_on(q);
        else if (k > 0 && q_prev <= l.threshold && q > l.threshold) s.lights[l.name] = !s.lights[l.name];
      }
      if (container_owner && joint) {
        // Blocks in the drawer ride with it: offset along the joint axis from frame 0.
        for (auto& [name, b] : s.blocks) {
          if (!b.in_drawer) continue;
          const auto& b0 = start.blocks.at(name);
          for (int i = 0; i < 3; ++i)
            b.position[static_cast<std::size_t>(i)] =
                b0.position[static_cast<std::size_t>(i)] + joint->axis[static_cast<std::size_t>(i)] * (q - tr.from);
        }
      }
      r.joint.push_back(q);
      r.frames.push_back(s);
    }
  } else {
    FEC_CHECK(start.blocks.count(tr.body), ValueError, call, ": the scene has no block '", tr.body, "'");
    FEC_CHECK(tr.profile == Profile::reach, ValueError, call,
              ": a free-body transition moves with profile 'reach', got '", to_string(tr.profile), "'");
    SceneState s = start;
    for (int k = 0; k < T; ++k) {
      const double ph = r.phase[static_cast<std::size_t>(k)];
      const double f_xy = ease(easing, ph / kSlidePhase);
      const double f_z = ease(easing, (ph - kSlidePhase) / (1.0 - kSlidePhase));
      auto& b = s.blocks[tr.body];
      for (std::size_t i = 0; i < 3; ++i)
        b.position[i] = tr.from_position[i] + (tr.to_position[i] - tr.from_position[i]) * (i < 2 ? f_xy : f_z);
      b.in_drawer = k == T - 1;
      r.frames.push_back(s);
    }
  }
  return r;
}

/// The completion check: every success condition, start (task start) against end.
struct CompletionReport {
  bool success = false;
  std::vector<ConditionResult> conditions;

  nlohmann::json to_json() const {
    nlohmann::json c = nlohmann::json::array();
    for (const auto& x : conditions) c.push_back({{"holds", x.holds}, {"detail", x.detail}});
    return {{"success", success}, {"conditions", c}};
  }
};

inline CompletionReport check_completion(const TaskSpec& spec, const SceneState& start,
                                         const SceneState& end) {
  CompletionReport r;
  r.success = !spec.success.empty();
  for (const auto& c : spec.success) {
    r.conditions.push_back(evaluate(c, start, end));
    r.success = r.success && r.conditions.back().holds;
  }
  return r;
}

}  // namespace fec::grounding

// fec/grounding/task_spec.hpp: the structured task specification a reasoner produces.
//
// Paper Sec. III-C: "a compact structured task specification, including the manipulated
// object, relevant interaction part, desired state transition, and rollout constraints",
// which is then mapped deterministically to the digital-twin rollout (rollout.hpp). The
// JSON form is checked against TaskSpec::schema() (the same document the HTTP reasoner
// sends as the structured-output schema); a violation is a ParseError naming the field.
//
//   {"task":"open_drawer", "scene":"calvin", "object":"drawer", "instance":null,
//    "interaction_part":"drawer_handle", "target_object":null, "motion_type":"...",
//    "transition":{"kind":"joint", "joint":"drawer", "body":null, "from":0.0, "to":0.22,
//                  "profile":"reach", "from_state":"closed", "to_state":"open"},
//    "constraints":{"joint_limits":[0.0,0.22], "frames":16, "easing":"min_jerk"},
//    "success":[{"state":"joints.drawer", "op":"increase_by", "value":0.12}],
//    "caption":"..."}
// A free-body transition (push_into_drawer) names the body and gives 3-D positions:
//   "transition":{"kind":"free_body", "joint":null, "body":"red", "from":[x,y,z], "to":[x,y,z], ...}
#pragma once

#include <array>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "fec/grounding/condition.hpp"
#include "fec/grounding/detail/json_access.hpp"
#include "fec/grounding/detail/json_schema.hpp"
#include "fec/grounding/ontology.hpp"

namespace fec::grounding {

/// The desired state transition: a joint from -> to, or a free body from -> to (positions).
struct Transition {
  TransitionKind kind = TransitionKind::joint;
  std::string joint;  ///< kind joint
  std::string body;   ///< kind free_body: the block
  double from = 0.0, to = 0.0;
  std::array<double, 3> from_position{}, to_position{};
  Profile profile = Profile::reach;
  std::string from_state, to_state;

  friend bool operator==(const Transition&, const Transition&) = default;
};

/// Rollout constraints: the moving joint's limits (none for a free body), T and easing.
struct RolloutConstraints {
  std::optional<std::array<double, 2>> joint_limits;
  int frames = 16;
  Easing easing = Easing::min_jerk;

  friend bool operator==(const RolloutConstraints&, const RolloutConstraints&) = default;
};

struct TaskSpec {
  std::string task, scene, object;
  std::string instance;  ///< the block a free-body task moves; empty otherwise
  std::string interaction_part, target_object, motion_type;
  Transition transition;
  RolloutConstraints constraints;
  std::vector<Condition> success;  ///< all must hold (absolute values, instances bound)
  std::string caption;

  friend bool operator==(const TaskSpec&, const TaskSpec&) = default;

  /// The JSON Schema of a spec. Strings are bounded so a hostile document cannot be large.
  static const nlohmann::json& schema() {
    static const nlohmann::json s = [] {
      using nlohmann::json;
      const json name = {{"type", "string"}, {"minLength", 1}, {"maxLength", 64}};
      const json opt_name = {{"type", json::array({"string", "null"})}, {"maxLength", 64}};
      const json text = {{"type", "string"}, {"maxLength", 300}};
      const json num = {{"type", "number"}, {"minimum", -1e6}, {"maximum", 1e6}};
      const json point = {{"type", json::array({"number", "array"})}, {"minimum", -1e6},
                          {"maximum", 1e6}, {"minItems", 3}, {"maxItems", 3}, {"items", num}};
      json easings = json::array(), profiles = json::array(), kinds = json::array(),
           ops = json::array();
      for (auto e : detail::kEasings) easings.push_back(std::string(e));
      for (auto p : detail::kProfiles) profiles.push_back(std::string(p));
      for (auto k : detail::kTransitionKinds) kinds.push_back(std::string(k));
      for (int i = 0; i <= static_cast<int>(ConditionOp::becomes); ++i)
        ops.push_back(std::string(to_string(static_cast<ConditionOp>(i))));
      const json transition = {
          {"type", "object"},
          {"additionalProperties", false},
          {"required", {"kind", "joint", "body", "from", "to", "profile", "from_state", "to_state"}},
          {"properties",
           {{"kind", {{"type", "string"}, {"enum", kinds}}},
            {"joint", opt_name},
            {"body", opt_name},
            {"from", point},
            {"to", point},
            {"profile", {{"type", "string"}, {"enum", profiles}}},
            {"from_state", text},
            {"to_state", text}}}};
      const json constraints = {
          {"type", "object"},
          {"additionalProperties", false},
          {"required", {"joint_limits", "frames", "easing"}},
          {"properties",
           {{"joint_limits",
             {{"type", json::array({"array", "null"})}, {"minItems", 2}, {"maxItems", 2}, {"items", num}}},
            {"frames", {{"type", "integer"}, {"minimum", 2}, {"maximum", Ontology::kMaxFrames}}},
            {"easing", {{"type", "string"}, {"enum", easings}}}}}};
      const json condition = {
          {"type", "object"},
          {"additionalProperties", false},
          {"required", {"state", "op", "value"}},
          {"properties",
           {{"state", {{"type", "string"}, {"minLength", 1}, {"maxLength", 96}}},
            {"op", {{"type", "string"}, {"enum", ops}}},
            {"value", {{"type", json::array({"number", "boolean"})}, {"minimum", -1e6}, {"maximum", 1e6}}}}}};
      return json{
          {"$schema", "https://json-schema.org/draft/2020-12/schema"},
          {"title", "fec task specification"},
          {"type", "object"},
          {"additionalProperties", false},
          {"required", {"task", "scene", "object", "instance", "interaction_part", "target_object",
                        "motion_type", "transition", "constraints", "success", "caption"}},
          {"properties",
           {{"task", name},
            {"scene", name},
            {"object", name},
            {"instance", opt_name},
            {"interaction_part", name},
            {"target_object", opt_name},
            {"motion_type", text},
            {"transition", transition},
            {"constraints", constraints},
            {"success", {{"type", "array"}, {"minItems", 1}, {"maxItems", 8}, {"items", condition}}},
            {"caption", {{"type", "string"}, {"minLength", 1}, {"maxLength", 300}}}}}};
    }();
    return s;
  }

  /// Reads a spec; ParseError naming the field when it breaks the schema.
  static TaskSpec from_json(const nlohmann::json& j) {
    using namespace detail;
    constexpr std::string_view call = "TaskSpec::from_json()";
    validate_schema(call, schema(), j, "");
    TaskSpec s;
    auto opt = [&](const nlohmann::json& v) { return v.is_null() ? std::string() : v.get<std::string>(); };
    s.task = j["task"];
    s.scene = j["scene"];
    s.object = j["object"];
    s.instance = opt(j["instance"]);
    s.interaction_part = j["interaction_part"];
    s.target_object = opt(j["target_object"]);
    s.motion_type = j["motion_type"];
    s.caption = j["caption"];
    const auto& t = j["transition"];
    auto& tr = s.transition;
    tr.kind = parse_enum<TransitionKind>(call, t["kind"], "transition.kind", kTransitionKinds);
    tr.profile = parse_enum<Profile>(call, t["profile"], "transition.profile", kProfiles);
    tr.from_state = t["from_state"];
    tr.to_state = t["to_state"];
    if (tr.kind == TransitionKind::joint) {
      FEC_CHECK(t["joint"].is_string() && !t["joint"].get<std::string>().empty(), ParseError, call,
                ": field 'transition.joint' must name the joint of a joint transition, got ",
                preview(t["joint"]));
      tr.joint = t["joint"];
      tr.from = as_number(call, t["from"], "transition.from");
      tr.to = as_number(call, t["to"], "transition.to");
    } else {
      FEC_CHECK(t["body"].is_string() && !t["body"].get<std::string>().empty(), ParseError, call,
                ": field 'transition.body' must name the body of a free_body transition, got ",
                preview(t["body"]));
      tr.body = t["body"];
      tr.from_position = as_vec3(call, t["from"], "transition.from");
      tr.to_position = as_vec3(call, t["to"], "transition.to");
    }
    const auto& c = j["constraints"];
    if (!c["joint_limits"].is_null()) {
      const double lo = c["joint_limits"][0], hi = c["joint_limits"][1];
      FEC_CHECK(lo < hi, ParseError, call, ": field 'constraints.joint_limits' must be [lower, upper] with ",
                "lower < upper, got ", preview(c["joint_limits"]));
      s.constraints.joint_limits = std::array<double, 2>{lo, hi};
    }
    s.constraints.frames = c["frames"].get<int>();
    s.constraints.easing = parse_enum<Easing>(call, c["easing"], "constraints.easing", kEasings);
    for (std::size_t i = 0; i < j["success"].size(); ++i)
      s.success.push_back(Condition::from_json(j["success"][i], "success." + std::to_string(i), call));
    for (std::size_t i = 0; i < s.success.size(); ++i)
      FEC_CHECK(!s.success[i].normalized, ParseError, call, ": field 'success.", i,
                "' must carry an absolute value");
    return s;
  }

  /// Parses JSON text (bounded nesting) and reads the spec.
  static TaskSpec parse(std::string_view text) {
    return from_json(detail::parse_bounded("TaskSpec::parse()", text, "the task spec"));
  }

  nlohmann::json to_json() const {
    using nlohmann::json;
    auto opt = [](const std::string& v) { return v.empty() ? json(nullptr) : json(v); };
    json t = {{"kind", std::string(to_string(transition.kind))},
              {"profile", std::string(to_string(transition.profile))},
              {"from_state", transition.from_state},
              {"to_state", transition.to_state}};
    if (transition.kind == TransitionKind::joint) {
      t["joint"] = transition.joint;
      t["body"] = nullptr;
      t["from"] = transition.from;
      t["to"] = transition.to;
    } else {
      const auto& a = transition.from_position;
      const auto& b = transition.to_position;
      t["joint"] = nullptr;
      t["body"] = transition.body;
      t["from"] = {a[0], a[1], a[2]};
      t["to"] = {b[0], b[1], b[2]};
    }
    json c = {{"frames", constraints.frames}, {"easing", std::string(to_string(constraints.easing))}};
    c["joint_limits"] = constraints.joint_limits
                            ? json::array({(*constraints.joint_limits)[0], (*constraints.joint_limits)[1]})
                            : json(nullptr);
    json suc = json::array();
    for (const auto& x : success) suc.push_back(x.to_json());
    return {{"task", task},
            {"scene", scene},
            {"object", object},
            {"instance", opt(instance)},
            {"interaction_part", interaction_part},
            {"target_object", opt(target_object)},
            {"motion_type", motion_type},
            {"transition", t},
            {"constraints", c},
            {"success", suc},
            {"caption", caption}};
  }
};

}  // namespace fec::grounding

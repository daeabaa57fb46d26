// fec/grounding/ontology.hpp: the task ontology of one scene, read from JSON.
//
// Paper Sec. III-C ("Task Grounding and DT Goal Determination") and the authors' ontology
// file (REFERENCES.md section 5): objects with joints, instances and parts (each part with
// a state kind continuous / binary / free body, affordances, related tasks and effects) and
// tasks with aliases, object, interaction part, target object, motion type, success rule and
// a caption for the future clip. fec adds what the reference left out: each task's desired
// transition (which joint or body moves, to which target, with which motion profile), its
// preconditions, and the vocabulary the rule reasoner scores (object words, motion keywords,
// contrary words), all in the file rather than in code.
//
// A file holds several scenes: {"name":..., "scenes": {"calvin": {...}, "robocasa": {...}}}.
// Ontology::from_json() checks structure (types, required fields) and throws ParseError naming
// the field; references between entries (parts, joints, limits, aliases, task names) are
// checked by the lint pass (lint.hpp), which load_ontology() runs. initialise() binds the
// ontology to the current scene state, so a reasoner sees the scene as it is.
#pragma once

#include <array>
#include <cmath>
#include <map>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

#include "fec/grounding/condition.hpp"
#include "fec/grounding/detail/json_access.hpp"
#include "fec/grounding/scene_state.hpp"

namespace fec::grounding {

enum class StateKind { continuous, binary, free_body, none };
enum class JointType { prismatic, revolute };
enum class LightMode { toggle, level };
enum class TransitionKind { joint, free_body };
enum class Profile { reach, press };
enum class Easing { linear, smoothstep, min_jerk, cosine };

namespace detail {

template <class E, std::size_t N>
E parse_enum(std::string_view call, const nlohmann::json& v, std::string_view path,
             const std::array<std::string_view, N>& names) {
  const std::string s = as_string(call, v, path);
  for (std::size_t i = 0; i < N; ++i)
    if (names[i] == s) return static_cast<E>(i);
  std::string list;
  for (auto n : names) list += (list.empty() ? "" : ", ") + std::string(n);
  fail<ParseError>(call, ": field '", path, "' must be one of ", list, "; got \"", s, "\"");
}

inline constexpr std::array<std::string_view, 4> kStateKinds = {"continuous", "binary",
                                                                "free_body", "none"};
inline constexpr std::array<std::string_view, 2> kJointTypes = {"prismatic", "revolute"};
inline constexpr std::array<std::string_view, 2> kLightModes = {"toggle", "level"};
inline constexpr std::array<std::string_view, 2> kTransitionKinds = {"joint", "free_body"};
inline constexpr std::array<std::string_view, 2> kProfiles = {"reach", "press"};
inline constexpr std::array<std::string_view, 4> kEasings = {"linear", "smoothstep", "min_jerk",
                                                             "cosine"};

}  // namespace detail

inline std::string_view to_string(StateKind v) { return detail::kStateKinds[static_cast<int>(v)]; }
inline std::string_view to_string(JointType v) { return detail::kJointTypes[static_cast<int>(v)]; }
inline std::string_view to_string(LightMode v) { return detail::kLightModes[static_cast<int>(v)]; }
inline std::string_view to_string(TransitionKind v) {
  return detail::kTransitionKinds[static_cast<int>(v)];
}
inline std::string_view to_string(Profile v) { return detail::kProfiles[static_cast<int>(v)]; }
inline std::string_view to_string(Easing v) { return detail::kEasings[static_cast<int>(v)]; }

/// "linear", "smoothstep", "min_jerk" or "cosine"; ValueError listing them otherwise.
inline Easing easing_from_name(std::string_view name) {
  for (std::size_t i = 0; i < detail::kEasings.size(); ++i)
    if (detail::kEasings[i] == name) return static_cast<Easing>(i);
  fail<ValueError>("easing_from_name(): unknown easing '", name, "'; valid: linear, smoothstep, min_jerk, cosine");
}

/// A one-degree-of-freedom joint; its name is the key in the scene state's "joints".
struct Joint {
  std::string name;
  JointType type = JointType::prismatic;
  std::array<double, 3> axis{1.0, 0.0, 0.0};
  std::optional<double> lower, upper;  ///< metres (prismatic) or radians (revolute)
  std::string description;

  bool has_limits() const { return lower && upper && *lower < *upper; }
};

/// An interaction part of an object (handle, front, button surface, block body, ...).
struct Part {
  std::string name;
  std::string description;
  StateKind state = StateKind::none;
  std::string joint;  ///< the joint whose value is this part's state (continuous / binary)
  std::vector<std::string> words, affordances, related_tasks;
  std::map<std::string, std::string> effects;  ///< task name -> what the task does to it
};

/// Where a free body ends inside a container: `anchor` at joint value 0, moving along the
/// container joint's axis with the joint.
struct Container {
  std::string joint;
  std::array<double, 3> anchor{};
};

struct Object {
  std::string name, cls, description;
  std::vector<std::string> words;      ///< nouns that name the object ("drawer", "bulb")
  std::vector<std::string> instances;  ///< named instances (block colours = scene blocks)
  std::vector<Joint> joints;
  std::vector<Part> parts;
  std::optional<Container> container;
};

/// A light driven by a joint: "toggle" flips on each rising edge past the threshold (CALVIN
/// button -> LED), "level" is on while the joint is past it (switch -> lightbulb).
struct LightRule {
  std::string name, object, joint;
  LightMode mode = LightMode::level;
  double threshold = 0.0;

  bool level_on(double q) const { return q > threshold; }
};

/// Where the moving joint goes: to a limit or to a value.
struct JointTarget {
  enum class Kind { lower, upper, value } kind = Kind::upper;
  double value = 0.0;
};

/// What a task does to the scene: a joint moves to a target (reach, or press and release),
/// or a free body (an instance of the task's object) moves into the target object's container.
struct TransitionRule {
  TransitionKind kind = TransitionKind::joint;
  std::string joint;
  JointTarget target;
  Profile profile = Profile::reach;
  std::string from_state, to_state;  ///< names of the states ("closed" -> "open")
};

struct Task {
  std::string name;
  std::vector<std::string> aliases;   ///< full commands, e.g. CALVIN's instruction strings
  std::vector<std::string> keywords;  ///< motion words that support this task
  std::vector<std::string> contrary;  ///< motion words that speak against it
  std::string object, interaction_part, target_object, motion_type;
  TransitionRule transition;
  std::vector<Condition> preconditions, success;
  std::string success_text, caption;
};

/// Rollout defaults of a scene: T frames (the paper's T = 16) and the easing curve.
struct RolloutDefaults {
  int frames = 16;
  Easing easing = Easing::min_jerk;
};

struct Ontology {
  std::string name;
  std::string scene;
  RolloutDefaults rollout;
  std::vector<Object> objects;
  std::vector<LightRule> lights;
  std::vector<Task> tasks;
  std::optional<SceneState> state;  ///< set by initialise()

  static constexpr int kMaxFrames = 256;

  /// The scene names a file holds.
  static std::vector<std::string> scenes(const nlohmann::json& file) {
    constexpr std::string_view call = "Ontology::scenes()";
    const auto& sc = detail::require_object(call, detail::require(call, file, "scenes", ""), "scenes");
    std::vector<std::string> out;
    for (const auto& [k, v] : sc.items()) out.push_back(k);
    return out;
  }

  /// Reads scene `scene` of an ontology file; ParseError naming the field on bad structure.
  static Ontology from_json(const nlohmann::json& file, std::string_view scene) {
    using namespace detail;
    constexpr std::string_view call = "Ontology::from_json()";
    require_object(call, file, "<root>");
    const auto& scenes = require_object(call, require(call, file, "scenes", ""), "scenes");
    const std::string sp = join_path("scenes", scene);
    auto it = scenes.find(std::string(scene));
    if (it == scenes.end()) {
      std::string have;
      for (const auto& [k, v] : scenes.items()) have += (have.empty() ? "" : ", ") + k;
      fail<ParseError>(call, ": no scene '", scene, "' in the file (scenes: ", have, ")");
    }
    const auto& s = require_object(call, *it, sp);
    Ontology o;
    o.name = opt_string(call, file, "name", "", "ontology");
    o.scene = std::string(scene);
    if (auto r = s.find("rollout"); r != s.end()) {
      const auto rp = join_path(sp, "rollout");
      require_object(call, *r, rp);
      if (auto f = r->find("frames"); f != r->end()) o.rollout.frames = parse_frames(call, *f, join_path(rp, "frames"));
      if (auto e = r->find("easing"); e != r->end())
        o.rollout.easing = parse_enum<Easing>(call, *e, join_path(rp, "easing"), kEasings);
    }
    const auto op = join_path(sp, "objects");
    for (const auto& [name, v] : require_object(call, require(call, s, "objects", sp), op).items())
      o.objects.push_back(parse_object(name, v, join_path(op, name)));
    if (auto l = s.find("lights"); l != s.end()) {
      const auto lp = join_path(sp, "lights");
      for (const auto& [name, v] : require_object(call, *l, lp).items()) {
        const auto p = join_path(lp, name);
        LightRule lr;
        lr.name = name;
        lr.object = as_string(call, require(call, v, "object", p), join_path(p, "object"));
        lr.joint = as_string(call, require(call, v, "joint", p), join_path(p, "joint"));
        lr.mode = parse_enum<LightMode>(call, require(call, v, "mode", p), join_path(p, "mode"), kLightModes);
        lr.threshold = as_number(call, require(call, v, "threshold", p), join_path(p, "threshold"));
        o.lights.push_back(lr);
      }
    }
    const auto tp = join_path(sp, "tasks");
    for (const auto& [name, v] : require_object(call, require(call, s, "tasks", sp), tp).items())
      o.tasks.push_back(parse_task(name, v, join_path(tp, name)));
    return o;
  }

  /// The scene's JSON document (the value under "scenes.<scene>").
  nlohmann::json to_json() const {
    nlohmann::json s;
    s["rollout"] = {{"frames", rollout.frames}, {"easing", std::string(to_string(rollout.easing))}};
    s["objects"] = nlohmann::json::object();
    for (const auto& ob : objects) {
      nlohmann::json j = {{"class", ob.cls}, {"description", ob.description}, {"words", ob.words},
                          {"instances", ob.instances}};
      j["joints"] = nlohmann::json::object();
      for (const auto& jt : ob.joints) {
        nlohmann::json jj = {{"type", std::string(to_string(jt.type))},
                             {"axis", {jt.axis[0], jt.axis[1], jt.axis[2]}},
                             {"description", jt.description}};
        if (jt.lower && jt.upper) jj["limits"] = {*jt.lower, *jt.upper};
        j["joints"][jt.name] = jj;
      }
      j["parts"] = nlohmann::json::object();
      for (const auto& p : ob.parts) {
        nlohmann::json pj = {{"description", p.description}, {"state", std::string(to_string(p.state))},
                             {"words", p.words}, {"affordances", p.affordances},
                             {"related_tasks", p.related_tasks}, {"effects", p.effects}};
        if (!p.joint.empty()) pj["joint"] = p.joint;
        j["parts"][p.name] = pj;
      }
      if (ob.container)
        j["container"] = {{"joint", ob.container->joint},
                          {"anchor", {ob.container->anchor[0], ob.container->anchor[1], ob.container->anchor[2]}}};
      s["objects"][ob.name] = j;
    }
    s["lights"] = nlohmann::json::object();
    for (const auto& l : lights)
      s["lights"][l.name] = {{"object", l.object}, {"joint", l.joint},
                             {"mode", std::string(to_string(l.mode))}, {"threshold", l.threshold}};
    s["tasks"] = nlohmann::json::object();
    for (const auto& t : tasks) {
      nlohmann::json tr = {{"kind", std::string(to_string(t.transition.kind))},
                           {"profile", std::string(to_string(t.transition.profile))},
                           {"from_state", t.transition.from_state},
                           {"to_state", t.transition.to_state}};
      if (t.transition.kind == TransitionKind::joint) {
        tr["joint"] = t.transition.joint;
        switch (t.transition.target.kind) {
          case JointTarget::Kind::lower: tr["target"] = "lower"; break;
          case JointTarget::Kind::upper: tr["target"] = "upper"; break;
          case JointTarget::Kind::value: tr["target"] = t.transition.target.value; break;
        }
      }
      nlohmann::json pre = nlohmann::json::array(), suc = nlohmann::json::array();
      for (const auto& c : t.preconditions) pre.push_back(c.to_json());
      for (const auto& c : t.success) suc.push_back(c.to_json());
      nlohmann::json tj = {{"aliases", t.aliases}, {"keywords", t.keywords}, {"contrary", t.contrary},
                           {"object", t.object}, {"interaction_part", t.interaction_part},
                           {"motion_type", t.motion_type}, {"transition", tr},
                           {"preconditions", pre}, {"success", suc},
                           {"success_text", t.success_text}, {"caption", t.caption}};
      if (!t.target_object.empty()) tj["target_object"] = t.target_object;
      s["tasks"][t.name] = tj;
    }
    return s;
  }

  /// A whole file holding this scene alone.
  nlohmann::json to_file_json() const {
    return {{"name", name}, {"scenes", {{scene, to_json()}}}};
  }

  const Object* find_object(std::string_view n) const { return find_named(objects, n); }
  const Task* find_task(std::string_view n) const { return find_named(tasks, n); }
  const LightRule* find_light(std::string_view n) const { return find_named(lights, n); }
  const Joint* find_joint(std::string_view n) const {
    for (const auto& ob : objects)
      if (const Joint* j = find_named(ob.joints, n)) return j;
    return nullptr;
  }
  /// The object owning a joint, or nullptr.
  const Object* owner_of_joint(std::string_view n) const {
    for (const auto& ob : objects)
      if (find_named(ob.joints, n)) return &ob;
    return nullptr;
  }
  static const Part* find_part(const Object& ob, std::string_view n) { return find_named(ob.parts, n); }

  /// True when the task moves a free body (a block) rather than a joint.
  bool has_free_body(const Object& ob) const {
    for (const auto& p : ob.parts)
      if (p.state == StateKind::free_body) return true;
    return false;
  }

  /// A joint target as a value within the joint's limits.
  double target_value(const TransitionRule& tr) const {
    const Joint* j = find_joint(tr.joint);
    FEC_CHECK(j && j->has_limits(), ValueError, "Ontology::target_value(): joint '", tr.joint,
              "' is unknown or has no limits in scene ", scene);
    switch (tr.target.kind) {
      case JointTarget::Kind::lower: return *j->lower;
      case JointTarget::Kind::upper: return *j->upper;
      case JointTarget::Kind::value: return tr.target.value;
    }
    return tr.target.value;
  }

  /// A condition with a normalised value turned into an absolute one.
  Condition resolve(const Condition& c) const {
    if (!c.normalized) return c;
    const Joint* j = find_joint(c.subject());
    FEC_CHECK(j && j->has_limits(), ValueError, "Ontology::resolve(): ", c.state,
              " is normalised but joint '", c.subject(), "' is unknown or has no limits");
    Condition out = c;
    out.normalized = false;
    const double f = c.value.get<double>();
    const double range = *j->upper - *j->lower;
    out.value = is_relative(c.op) ? f * range : *j->lower + f * range;
    return out;
  }

  /// A copy bound to `s`, the scene as it is at task start. ValueError when the state is of
  /// another scene, lacks a joint, light or block of the ontology, puts a joint outside its
  /// limits or a level light against its joint. The ontology itself is left unchanged.
  Ontology initialise(const SceneState& s) const {
    constexpr std::string_view call = "Ontology::initialise()";
    constexpr double kTol = 1e-9;
    FEC_CHECK(s.scene == scene, ValueError, call, ": the ontology is for scene '", scene,
              "', the state is of scene '", s.scene, "'");
    for (const auto& ob : objects) {
      for (const auto& j : ob.joints) {
        auto it = s.joints.find(j.name);
        FEC_CHECK(it != s.joints.end(), ValueError, call, ": the state has no 'joints.", j.name, "'");
        if (j.has_limits())
          FEC_CHECK(it->second >= *j.lower - kTol && it->second <= *j.upper + kTol, ValueError, call,
                    ": joints.", j.name, " = ", it->second, " is outside its limits [", *j.lower, ", ",
                    *j.upper, "]");
      }
      if (has_free_body(ob))
        for (const auto& inst : ob.instances)
          FEC_CHECK(s.blocks.count(inst), ValueError, call, ": the state has no 'blocks.", inst, "'");
    }
    for (const auto& l : lights) {
      auto it = s.lights.find(l.name);
      FEC_CHECK(it != s.lights.end(), ValueError, call, ": the state has no 'lights.", l.name, "'");
      auto jt = s.joints.find(l.joint);
      if (l.mode == LightMode::level && jt != s.joints.end())
        FEC_CHECK(l.level_on(jt->second) == it->second, ValueError, call, ": lights.", l.name, " = ",
                  it->second ? "true" : "false", " disagrees with joints.", l.joint, " = ", jt->second,
                  " (on while above ", l.threshold, ")");
    }
    Ontology out = *this;
    out.state = s;
    return out;
  }

  bool initialised() const { return state.has_value(); }

  const SceneState& current_state(std::string_view call) const {
    FEC_CHECK(state.has_value(), ValueError, call,
              ": the ontology is not initialised; call Ontology::initialise(scene_state) first");
    return *state;
  }

 private:
  template <class T>
  static const T* find_named(const std::vector<T>& v, std::string_view n) {
    for (const auto& x : v)
      if (x.name == n) return &x;
    return nullptr;
  }

  static int parse_frames(std::string_view call, const nlohmann::json& v, std::string_view path) {
    const double f = detail::as_number(call, v, path);
    FEC_CHECK(f == std::floor(f) && f >= 2 && f <= kMaxFrames, ParseError, call, ": field '", path,
              "' must be an integer in [2, ", kMaxFrames, "], got ", detail::preview(v));
    return static_cast<int>(f);
  }

  static Object parse_object(const std::string& name, const nlohmann::json& v, const std::string& p) {
    using namespace detail;
    constexpr std::string_view call = "Ontology::from_json()";
    require_object(call, v, p);
    Object ob;
    ob.name = name;
    ob.cls = opt_string(call, v, "class", p, name);
    ob.description = opt_string(call, v, "description", p);
    ob.words = opt_strings(call, v, "words", p);
    ob.instances = opt_strings(call, v, "instances", p);
    if (auto js = v.find("joints"); js != v.end()) {
      const auto jp = join_path(p, "joints");
      for (const auto& [jn, jv] : require_object(call, *js, jp).items()) {
        const auto q = join_path(jp, jn);
        require_object(call, jv, q);
        Joint j;
        j.name = jn;
        j.type = parse_enum<JointType>(call, require(call, jv, "type", q), join_path(q, "type"), kJointTypes);
        if (auto a = jv.find("axis"); a != jv.end()) j.axis = as_vec3(call, *a, join_path(q, "axis"));
        if (auto l = jv.find("limits"); l != jv.end() && !l->is_null()) {
          const auto lp = join_path(q, "limits");
          FEC_CHECK(l->is_array() && l->size() == 2, ParseError, call, ": field '", lp,
                    "' must be [lower, upper], got ", preview(*l));
          j.lower = as_number(call, (*l)[0], join_path(lp, "0"));
          j.upper = as_number(call, (*l)[1], join_path(lp, "1"));
        }
        j.description = opt_string(call, jv, "description", q);
        ob.joints.push_back(j);
      }
    }
    if (auto ps = v.find("parts"); ps != v.end()) {
      const auto pp = join_path(p, "parts");
      for (const auto& [pn, pv] : require_object(call, *ps, pp).items()) {
        const auto q = join_path(pp, pn);
        require_object(call, pv, q);
        Part part;
        part.name = pn;
        part.description = opt_string(call, pv, "description", q);
        if (auto st = pv.find("state"); st != pv.end())
          part.state = parse_enum<StateKind>(call, *st, join_path(q, "state"), kStateKinds);
        part.joint = opt_string(call, pv, "joint", q);
        part.words = opt_strings(call, pv, "words", q);
        part.affordances = opt_strings(call, pv, "affordances", q);
        part.related_tasks = opt_strings(call, pv, "related_tasks", q);
        if (auto ef = pv.find("effects"); ef != pv.end())
          for (const auto& [tn, tv] : require_object(call, *ef, join_path(q, "effects")).items())
            part.effects[tn] = as_string(call, tv, join_path(join_path(q, "effects"), tn));
        ob.parts.push_back(part);
      }
    }
    if (auto c = v.find("container"); c != v.end()) {
      const auto cp = join_path(p, "container");
      require_object(call, *c, cp);
      ob.container = Container{as_string(call, require(call, *c, "joint", cp), join_path(cp, "joint")),
                               as_vec3(call, require(call, *c, "anchor", cp), join_path(cp, "anchor"))};
    }
    return ob;
  }

  static Task parse_task(const std::string& name, const nlohmann::json& v, const std::string& p) {
    using namespace detail;
    constexpr std::string_view call = "Ontology::from_json()";
    require_object(call, v, p);
    Task t;
    t.name = name;
    t.aliases = opt_strings(call, v, "aliases", p);
    t.keywords = opt_strings(call, v, "keywords", p);
    t.contrary = opt_strings(call, v, "contrary", p);
    t.object = as_string(call, require(call, v, "object", p), join_path(p, "object"));
    t.interaction_part = as_string(call, require(call, v, "interaction_part", p), join_path(p, "interaction_part"));
    t.target_object = opt_string(call, v, "target_object", p);
    t.motion_type = opt_string(call, v, "motion_type", p);
    t.success_text = opt_string(call, v, "success_text", p);
    t.caption = as_string(call, require(call, v, "caption", p), join_path(p, "caption"));
    const auto trp = join_path(p, "transition");
    const auto& tr = require_object(call, require(call, v, "transition", p), trp);
    t.transition.kind = parse_enum<TransitionKind>(call, require(call, tr, "kind", trp),
                                                   join_path(trp, "kind"), kTransitionKinds);
    if (auto pr = tr.find("profile"); pr != tr.end())
      t.transition.profile = parse_enum<Profile>(call, *pr, join_path(trp, "profile"), kProfiles);
    t.transition.from_state = opt_string(call, tr, "from_state", trp);
    t.transition.to_state = opt_string(call, tr, "to_state", trp);
    if (t.transition.kind == TransitionKind::joint) {
      t.transition.joint = as_string(call, require(call, tr, "joint", trp), join_path(trp, "joint"));
      const auto& tg = require(call, tr, "target", trp);
      const auto tgp = join_path(trp, "target");
      if (tg.is_string()) {
        const auto s = tg.get<std::string>();
        FEC_CHECK(s == "lower" || s == "upper", ParseError, call, ": field '", tgp,
                  "' must be \"lower\", \"upper\" or a number, got \"", s, "\"");
        t.transition.target.kind = s == "lower" ? JointTarget::Kind::lower : JointTarget::Kind::upper;
      } else {
        t.transition.target = {JointTarget::Kind::value, as_number(call, tg, tgp)};
      }
    }
    auto conditions = [&](std::string_view key, bool required) {
      std::vector<Condition> out;
      const auto cp = join_path(p, key);
      auto it = v.find(std::string(key));
      if (it == v.end()) {
        FEC_CHECK(!required, ParseError, call, ": missing field '", cp, "'");
        return out;
      }
      FEC_CHECK(it->is_array(), ParseError, call, ": field '", cp, "' must be an array of conditions, got ",
                preview(*it));
      for (std::size_t i = 0; i < it->size(); ++i)
        out.push_back(Condition::from_json((*it)[i], join_path(cp, std::to_string(i)), call));
      return out;
    };
    t.preconditions = conditions("preconditions", false);
    t.success = conditions("success", true);
    FEC_CHECK(!t.success.empty(), ParseError, call, ": field '", join_path(p, "success"),
              "' must hold at least one condition");
    for (std::size_t i = 0; i < t.preconditions.size(); ++i)
      FEC_CHECK(!is_relative(t.preconditions[i].op), ParseError, call, ": field '",
                join_path(join_path(p, "preconditions"), std::to_string(i)),
                "' must be an absolute condition (lt, le, gt, ge, eq, ne), got ",
                to_string(t.preconditions[i].op));
    return t;
  }
};

}  // namespace fec::grounding

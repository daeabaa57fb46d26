// fec/grounding/condition.hpp: the small rule language for preconditions and success.
//
// A condition names a scene-state value and compares it:
//   {"state":"joints.drawer", "op":"increase_by", "value":0.12}        (success, relative)
//   {"state":"lights.led", "op":"becomes", "value":true}                (0 -> 1 transition)
//   {"state":"blocks.*.in_drawer", "op":"eq", "value":false}            (some block on table)
//   {"state":"joints.drawer", "op":"gt", "value":0.05, "normalized":true} (fraction of range)
// Absolute ops (lt, le, gt, ge, eq, ne) read one state; relative ops (increase_by,
// decrease_by, becomes) compare the state at the start of the task with a later one, as the
// CALVIN task oracle does (REFERENCES.md section 4). "*" matches any block; a reasoner
// replaces it by the chosen instance. Normalised values are resolved against joint limits
// by the ontology before evaluation.
#pragma once

#include <algorithm>
#include <cmath>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

#include "fec/grounding/detail/json_access.hpp"
#include "fec/grounding/scene_state.hpp"

namespace fec::grounding {

enum class ConditionOp { lt, le, gt, ge, eq, ne, increase_by, decrease_by, becomes };

inline constexpr std::string_view to_string(ConditionOp op) {
  constexpr std::string_view names[] = {"lt", "le", "gt", "ge", "eq",
                                        "ne", "increase_by", "decrease_by", "becomes"};
  return names[static_cast<int>(op)];
}

inline bool is_relative(ConditionOp op) {
  return op == ConditionOp::increase_by || op == ConditionOp::decrease_by ||
         op == ConditionOp::becomes;
}

/// The outcome of one condition, with a sentence saying what was compared.
struct ConditionResult {
  bool holds = false;
  std::string detail;
};

struct Condition {  // NOLINT(bugprone-exception-escape): clang-tidy 14 flags its implicit members
  std::string state;           ///< "joints.<name>", "lights.<name>", "blocks.<name|*>.in_drawer"
  ConditionOp op = ConditionOp::eq;
  nlohmann::json value;        ///< a number, or a boolean for lights and in_drawer
  bool normalized = false;     ///< value is a fraction of the joint's range

  friend bool operator==(const Condition&, const Condition&) = default;

  static Condition from_json(const nlohmann::json& j, std::string_view path,
                             std::string_view call = "Condition::from_json()") {
    using namespace detail;
    require_object(call, j, path);
    Condition c;
    c.state = as_string(call, require(call, j, "state", path), join_path(path, "state"));
    const std::string op = as_string(call, require(call, j, "op", path), join_path(path, "op"));
    bool known = false;
    for (int i = 0; i <= static_cast<int>(ConditionOp::becomes); ++i)
      if (to_string(static_cast<ConditionOp>(i)) == op) {
        c.op = static_cast<ConditionOp>(i);
        known = true;
      }
    FEC_CHECK(known, ParseError, call, ": field '", join_path(path, "op"),
              "' must be one of lt, le, gt, ge, eq, ne, increase_by, decrease_by, becomes; got \"",
              op, "\"");
    c.value = require(call, j, "value", path);
    if (auto it = j.find("normalized"); it != j.end())
      c.normalized = as_bool(call, *it, join_path(path, "normalized"));
    c.check(call, path);
    return c;
  }

  nlohmann::json to_json() const {
    nlohmann::json j = {{"state", state}, {"op", std::string(to_string(op))}, {"value", value}};
    if (normalized) j["normalized"] = true;
    return j;
  }

  /// "joints", "lights" or "blocks".
  std::string section() const { return state.substr(0, state.find('.')); }
  /// The joint, light or block named by the path ("*" for any block).
  std::string subject() const {
    const auto a = state.find('.');
    const auto b = state.find('.', a + 1);
    return state.substr(a + 1, b == std::string::npos ? std::string::npos : b - a - 1);
  }
  bool boolean_valued() const { return section() != "joints"; }

  /// The same condition with "*" replaced by a block name.
  Condition bound_to(std::string_view block) const {
    Condition c = *this;
    if (section() == "blocks" && subject() == "*")
      c.state = "blocks." + std::string(block) + ".in_drawer";
    return c;
  }

  /// Structure of the path and the value's type; ParseError naming `path` otherwise.
  void check(std::string_view call, std::string_view path) const {
    using detail::join_path;
    const auto sp = join_path(path, "state");
    const auto vp = join_path(path, "value");
    const std::string sec = section();
    const auto dots = std::count(state.begin(), state.end(), '.');
    const bool shape_ok = (sec == "joints" || sec == "lights") ? dots == 1 && !subject().empty()
                          : sec == "blocks" ? dots == 2 && !subject().empty() &&
                                                  state.ends_with(".in_drawer")
                                            : false;
    FEC_CHECK(shape_ok, ParseError, call, ": field '", sp,
              "' must be joints.<name>, lights.<name> or blocks.<name|*>.in_drawer; got \"", state,
              "\"");
    if (boolean_valued()) {
      FEC_CHECK(value.is_boolean(), ParseError, call, ": field '", vp, "' must be true or false for ",
                state, ", got ", detail::preview(value));
      FEC_CHECK(op == ConditionOp::eq || op == ConditionOp::ne || op == ConditionOp::becomes,
                ParseError, call, ": field '", join_path(path, "op"), "' must be eq, ne or becomes for ",
                state, ", got ", to_string(op));
      FEC_CHECK(!normalized, ParseError, call, ": field '", join_path(path, "normalized"),
                "' only applies to joints");
    } else {
      detail::as_number(call, value, vp);
      FEC_CHECK(op != ConditionOp::becomes, ParseError, call, ": field '", join_path(path, "op"),
                "' 'becomes' applies to lights and blocks, not ", state);
      if (op == ConditionOp::increase_by || op == ConditionOp::decrease_by)
        FEC_CHECK(value.get<double>() >= 0.0, ParseError, call, ": field '", vp,
                  "' must be >= 0 for ", to_string(op), ", got ", value.get<double>());
    }
  }
};

namespace detail {

inline std::optional<nlohmann::json> read_state(const SceneState& s, const std::string& section,
                                                const std::string& name) {
  if (section == "joints") {
    if (auto it = s.joints.find(name); it != s.joints.end()) return nlohmann::json(it->second);
  } else if (section == "lights") {
    if (auto it = s.lights.find(name); it != s.lights.end()) return nlohmann::json(it->second);
  } else if (auto it = s.blocks.find(name); it != s.blocks.end()) {
    return nlohmann::json(it->second.in_drawer);
  }
  return std::nullopt;
}

inline bool compare(ConditionOp op, const nlohmann::json& a, const nlohmann::json& b) {
  if (a.is_boolean()) {
    return op == ConditionOp::eq ? a == b : a != b;
  }
  const double x = a.get<double>(), y = b.get<double>();
  switch (op) {
    case ConditionOp::lt: return x < y;
    case ConditionOp::le: return x <= y;
    case ConditionOp::gt: return x > y;
    case ConditionOp::ge: return x >= y;
    case ConditionOp::eq: return x == y;
    case ConditionOp::ne: return x != y;
    default: return false;
  }
}

/// The subjects a path reads: itself, or every block for "*".
inline std::vector<std::string> subjects(const Condition& c, const SceneState& s) {
  if (c.section() == "blocks" && c.subject() == "*") {
    std::vector<std::string> out;
    for (const auto& [name, b] : s.blocks) out.push_back(name);
    return out;
  }
  return {c.subject()};
}

[[noreturn]] inline void missing(const Condition& c, std::string_view call, const std::string& name) {
  fail<ValueError>(call, ": the scene state has no ", c.section(), " entry '", name,
                   "' (condition on ", c.state, ")");
}

}  // namespace detail

/// An absolute condition on one state. ValueError when the state lacks the entry.
inline ConditionResult evaluate(const Condition& c, const SceneState& now) {
  constexpr std::string_view call = "evaluate()";
  FEC_CHECK(!is_relative(c.op), ValueError, call, ": ", c.state, " ", to_string(c.op),
            " compares two states; pass the start and the end state");
  FEC_CHECK(!c.normalized, ValueError, call, ": ", c.state,
            " has a normalised value; resolve it with Ontology::resolve() first");
  ConditionResult r;
  for (const auto& name : detail::subjects(c, now)) {
    auto v = detail::read_state(now, c.section(), name);
    if (!v) detail::missing(c, call, name);
    if (detail::compare(c.op, *v, c.value)) {
      r.holds = true;
      r.detail = c.section() + "." + name + " = " + v->dump() + " " + std::string(to_string(c.op)) +
                 " " + c.value.dump();
      return r;
    }
    r.detail = c.section() + "." + name + " = " + v->dump() + ", needs " +
               std::string(to_string(c.op)) + " " + c.value.dump();
  }
  if (r.detail.empty()) r.detail = "no " + c.section() + " in the scene";
  return r;
}

/// Any condition, relative ones comparing `start` (task start) with `end`.
inline ConditionResult evaluate(const Condition& c, const SceneState& start, const SceneState& end) {
  constexpr std::string_view call = "evaluate()";
  if (!is_relative(c.op)) return evaluate(c, end);
  FEC_CHECK(!c.normalized, ValueError, call, ": ", c.state,
            " has a normalised value; resolve it with Ontology::resolve() first");
  ConditionResult r;
  for (const auto& name : detail::subjects(c, start)) {
    auto a = detail::read_state(start, c.section(), name);
    auto b = detail::read_state(end, c.section(), name);
    if (!a) detail::missing(c, call, name);
    if (!b) detail::missing(c, call, name);
    bool holds = false;
    std::string what;
    if (c.op == ConditionOp::becomes) {
      holds = *a != c.value && *b == c.value;
      what = a->dump() + " -> " + b->dump() + ", needs -> " + c.value.dump();
    } else {
      const double d = b->get<double>() - a->get<double>();
      const double need = c.value.get<double>();
      holds = c.op == ConditionOp::increase_by ? d > need : -d > need;
      what = a->dump() + " -> " + b->dump() + " (" + std::string(to_string(c.op)) + " " +
             c.value.dump() + " needed)";
    }
    r.detail = c.section() + "." + name + ": " + what;
    if (holds) {
      r.holds = true;
      return r;
    }
  }
  return r;
}

}  // namespace fec::grounding

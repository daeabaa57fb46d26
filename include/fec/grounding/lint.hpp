// fec/grounding/lint.hpp: the rule-based lint pass over an ontology, and loading with it.
//
// Paper Sec. III-C: "When verification fails to parse, the system falls back to the
// sanitized ontology produced by the rule-based lint pass." lint() checks the references
// inside one scene's ontology and returns a report plus a sanitised copy:
//   missing_limits / bad_axis / duplicate_joint   joint removed (tasks on it go with it)
//   unknown_joint        part link cleared, container or light removed, task removed
//   unknown_object       task removed (object or target object not in the scene)
//   unknown_part         task's interaction part replaced by a part listing the task in its
//                        related_tasks, else the task removed
//   bad_transition       free-body task without instances or container, target off limits
//   unknown_state_ref    a condition names a joint, light or block the scene lacks: task removed
//   duplicate_alias      one alias in several tasks: removed from all of them
//   dangling_task_ref    related_tasks / effects naming no task: reference removed
// and warnings (kept, reported): no_aliases, repeated_alias (same alias twice in a task,
// deduplicated), part_without_joint. validate() throws ParseError when any error is found;
// load_ontology() reads a file, parses one scene and validates it.
#pragma once

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <sstream>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

#include "fec/core/error.hpp"
#include "fec/grounding/detail/text.hpp"
#include "fec/grounding/ontology.hpp"

namespace fec::grounding {

enum class Severity { warning, error };

struct Finding {
  Severity severity = Severity::error;
  std::string code;     ///< e.g. "unknown_part"
  std::string where;    ///< e.g. "tasks.open_drawer.interaction_part"
  std::string message;  ///< what is wrong
  std::string action;   ///< what the sanitised ontology does about it

  nlohmann::json to_json() const {
    return {{"severity", severity == Severity::error ? "error" : "warning"},
            {"code", code}, {"where", where}, {"message", message}, {"action", action}};
  }
};

struct LintReport {
  Ontology sanitized;
  std::vector<Finding> findings;

  std::size_t errors() const {
    return static_cast<std::size_t>(std::count_if(findings.begin(), findings.end(),
                                                  [](const Finding& f) { return f.severity == Severity::error; }));
  }
  std::size_t warnings() const { return findings.size() - errors(); }
  bool clean() const { return errors() == 0; }
  /// Findings with a given code.
  std::vector<Finding> with_code(std::string_view code) const {
    std::vector<Finding> out;
    for (const auto& f : findings)
      if (f.code == code) out.push_back(f);
    return out;
  }

  nlohmann::json to_json() const {
    nlohmann::json f = nlohmann::json::array();
    for (const auto& x : findings) f.push_back(x.to_json());
    return {{"scene", sanitized.scene}, {"errors", errors()}, {"warnings", warnings()}, {"findings", f}};
  }
};

namespace detail {

struct Linter {
  Ontology o;
  std::vector<Finding> findings;

  void error(std::string code, std::string where, std::string message, std::string action) {
    findings.push_back({Severity::error, std::move(code), std::move(where), std::move(message), std::move(action)});
  }
  void warning(std::string code, std::string where, std::string message, std::string action) {
    findings.push_back({Severity::warning, std::move(code), std::move(where), std::move(message), std::move(action)});
  }

  void joints() {
    std::set<std::string> seen;
    for (auto& ob : o.objects) {
      std::vector<Joint> kept;
      for (auto& j : ob.joints) {
        const std::string where = "objects." + ob.name + ".joints." + j.name;
        const double n = std::sqrt(j.axis[0] * j.axis[0] + j.axis[1] * j.axis[1] + j.axis[2] * j.axis[2]);
        if (!j.lower || !j.upper) {
          error("missing_limits", where, "joint " + j.name + " has no limits", "joint removed");
        } else if (!(*j.lower < *j.upper)) {
          error("missing_limits", where + ".limits",
                "joint " + j.name + " has limits [" + std::to_string(*j.lower) + ", " + std::to_string(*j.upper) +
                    "], lower must be below upper",
                "joint removed");
        } else if (!(n > 1e-12)) {
          error("bad_axis", where + ".axis", "joint " + j.name + " has a zero axis", "joint removed");
        } else if (!seen.insert(j.name).second) {
          error("duplicate_joint", where, "joint " + j.name + " is defined by two objects", "second one removed");
        } else {
          for (auto& a : j.axis) a /= n;
          kept.push_back(j);
        }
      }
      ob.joints = std::move(kept);
    }
  }

  void containers_and_lights() {
    for (auto& ob : o.objects) {
      for (auto& p : ob.parts) {
        const std::string where = "objects." + ob.name + ".parts." + p.name;
        if (!p.joint.empty() && !o.find_joint(p.joint)) {
          error("unknown_joint", where + ".joint", "part " + p.name + " names unknown joint '" + p.joint + "'",
                "link cleared");
          p.joint.clear();
        }
        if ((p.state == StateKind::continuous || p.state == StateKind::binary) && p.joint.empty())
          warning("part_without_joint", where, "part " + p.name + " has state " + std::string(to_string(p.state)) +
                  " but no joint", "kept");
      }
      if (ob.container && !o.find_joint(ob.container->joint)) {
        error("unknown_joint", "objects." + ob.name + ".container.joint",
              "container joint '" + ob.container->joint + "' is unknown", "container removed");
        ob.container.reset();
      }
    }
    std::vector<LightRule> kept;
    for (const auto& l : o.lights) {
      const std::string where = "lights." + l.name;
      if (!o.find_object(l.object))
        error("unknown_object", where + ".object", "light " + l.name + " names unknown object '" + l.object + "'",
              "light removed");
      else if (!o.find_joint(l.joint))
        error("unknown_joint", where + ".joint", "light " + l.name + " names unknown joint '" + l.joint + "'",
              "light removed");
      else
        kept.push_back(l);
    }
    o.lights = std::move(kept);
  }

  bool state_ref_known(const Condition& c) const {
    const std::string sec = c.section(), name = c.subject();
    if (sec == "joints") return o.find_joint(name) != nullptr;
    if (sec == "lights") return o.find_light(name) != nullptr;
    for (const auto& ob : o.objects) {
      if (!o.has_free_body(ob)) continue;
      if (name == "*" && !ob.instances.empty()) return true;
      if (std::find(ob.instances.begin(), ob.instances.end(), name) != ob.instances.end()) return true;
    }
    return false;
  }

  // Returns false when the task must go.
  bool task(Task& t) {
    const std::string where = "tasks." + t.name;
    const Object* ob = o.find_object(t.object);
    if (!ob) {
      error("unknown_object", where + ".object", "task " + t.name + " names unknown object '" + t.object + "'",
            "task removed");
      return false;
    }
    if (!Ontology::find_part(*ob, t.interaction_part)) {
      const Part* sub = nullptr;
      for (const auto& p : ob->parts)
        if (!sub && std::find(p.related_tasks.begin(), p.related_tasks.end(), t.name) != p.related_tasks.end()) sub = &p;
      const std::string msg = "task " + t.name + " names part '" + t.interaction_part + "', which " + ob->name +
                              " does not have";
      if (!sub) {
        error("unknown_part", where + ".interaction_part", msg, "task removed");
        return false;
      }
      error("unknown_part", where + ".interaction_part", msg, "replaced by '" + sub->name + "'");
      t.interaction_part = sub->name;
    }
    const Object* target = nullptr;
    if (!t.target_object.empty()) {
      target = o.find_object(t.target_object);
      if (!target) {
        error("unknown_object", where + ".target_object",
              "task " + t.name + " names unknown target object '" + t.target_object + "'", "task removed");
        return false;
      }
    }
    if (t.transition.kind == TransitionKind::joint) {
      const Joint* j = o.find_joint(t.transition.joint);
      if (!j) {
        error("unknown_joint", where + ".transition.joint",
              "task " + t.name + " moves joint '" + t.transition.joint + "', which is unknown or was removed",
              "task removed");
        return false;
      }
      if (t.transition.target.kind == JointTarget::Kind::value &&
          (t.transition.target.value < *j->lower || t.transition.target.value > *j->upper)) {
        error("bad_transition", where + ".transition.target",
              "task " + t.name + " targets " + std::to_string(t.transition.target.value) + " outside the limits of " +
                  j->name,
              "task removed");
        return false;
      }
    } else {
      if (!o.has_free_body(*ob) || ob->instances.empty()) {
        error("bad_transition", where + ".transition.kind",
              "task " + t.name + " moves a free body but " + ob->name + " has no free-body part with instances",
              "task removed");
        return false;
      }
      if (!target || !target->container) {
        error("bad_transition", where + ".target_object",
              "task " + t.name + " moves a free body into '" + t.target_object + "', which has no container",
              "task removed");
        return false;
      }
      if (t.transition.profile != Profile::reach) {
        error("bad_transition", where + ".transition.profile", "a free body moves with profile 'reach'",
              "task removed");
        return false;
      }
    }
    for (const auto* list : {&t.preconditions, &t.success})
      for (const auto& c : *list)
        if (!state_ref_known(c) || (c.normalized && !o.find_joint(c.subject()))) {
          error("unknown_state_ref", where, "task " + t.name + " has a condition on '" + c.state +
                "', which the scene does not have", "task removed");
          return false;
        }
    if (t.aliases.empty()) warning("no_aliases", where + ".aliases", "task " + t.name + " has no aliases", "kept");
    std::set<std::string> seen;
    std::vector<std::string> kept;
    for (const auto& a : t.aliases) {
      if (seen.insert(normalize_phrase(a)).second) kept.push_back(a);
      else warning("repeated_alias", where + ".aliases", "alias \"" + a + "\" appears twice in " + t.name, "deduplicated");
    }
    t.aliases = std::move(kept);
    return true;
  }

  void tasks() {
    std::vector<Task> kept;
    for (auto t : o.tasks)
      if (task(t)) kept.push_back(std::move(t));
    o.tasks = std::move(kept);
    std::map<std::string, std::set<std::string>> owners;  // normalised alias -> tasks
    for (const auto& t : o.tasks)
      for (const auto& a : t.aliases) owners[normalize_phrase(a)].insert(t.name);
    for (auto& t : o.tasks) {
      std::vector<std::string> kept_aliases;
      for (const auto& a : t.aliases) {
        const auto& who = owners[normalize_phrase(a)];
        if (who.size() < 2) {
          kept_aliases.push_back(a);
          continue;
        }
        std::string list;
        for (const auto& n : who) list += (list.empty() ? "" : ", ") + n;
        error("duplicate_alias", "tasks." + t.name + ".aliases",
              "alias \"" + a + "\" is shared by " + list, "removed from " + t.name);
      }
      t.aliases = std::move(kept_aliases);
    }
  }

  void task_refs() {
    for (auto& ob : o.objects)
      for (auto& p : ob.parts) {
        const std::string where = "objects." + ob.name + ".parts." + p.name;
        std::vector<std::string> kept;
        for (const auto& n : p.related_tasks) {
          if (o.find_task(n)) kept.push_back(n);
          else error("dangling_task_ref", where + ".related_tasks", "part " + p.name + " lists unknown task '" + n + "'",
                     "reference removed");
        }
        p.related_tasks = std::move(kept);
        for (auto it = p.effects.begin(); it != p.effects.end();) {
          if (o.find_task(it->first)) {
            ++it;
            continue;
          }
          error("dangling_task_ref", where + ".effects." + it->first,
                "part " + p.name + " has an effect for unknown task '" + it->first + "'", "effect removed");
          it = p.effects.erase(it);
        }
      }
  }
};

}  // namespace detail

/// Checks one scene's ontology and returns the findings with a sanitised copy (the input is
/// not changed). The sanitised ontology always passes lint without errors.
inline LintReport lint(const Ontology& ontology) {
  detail::Linter l{ontology, {}};
  l.joints();
  l.containers_and_lights();
  l.tasks();
  l.task_refs();
  return {std::move(l.o), std::move(l.findings)};
}

namespace detail {

inline void throw_if_errors(const LintReport& r, const Ontology& ontology) {
  if (r.clean()) return;
  std::ostringstream os;
  os << "validate(): ontology '" << ontology.name << "' scene '" << ontology.scene << "' has " << r.errors()
     << " error(s):";
  for (const auto& f : r.findings)
    if (f.severity == Severity::error) os << " [" << f.code << "] " << f.where << ": " << f.message << ";";
  throw ParseError(os.str());
}

}  // namespace detail

/// Throws ParseError listing every lint error of the ontology.
inline void validate(const Ontology& ontology) { detail::throw_if_errors(lint(ontology), ontology); }

/// Reads a JSON file; IoError when unreadable, ParseError when not JSON.
inline nlohmann::json read_json_file(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  FEC_CHECK(in.good(), IoError, "read_json_file(): cannot open '", path.string(), "'");
  std::ostringstream ss;
  ss << in.rdbuf();
  const std::string text = ss.str();
  nlohmann::json j = nlohmann::json::parse(text, nullptr, false);
  FEC_CHECK(!j.is_discarded(), ParseError, "read_json_file(): '", path.string(), "' is not valid JSON");
  return j;
}

/// Reads an ontology file, parses scene `scene` and validates it (ParseError on errors).
/// Returns the sanitised form, which differs from the file only where lint warned.
inline Ontology load_ontology(const std::filesystem::path& path, std::string_view scene) {
  const Ontology o = Ontology::from_json(read_json_file(path), scene);
  LintReport r = lint(o);
  detail::throw_if_errors(r, o);
  return std::move(r.sanitized);  // equal to o up to warnings (deduplicated aliases, unit axes)
}

}  // namespace fec::grounding

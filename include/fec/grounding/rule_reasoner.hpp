// fec/grounding/rule_reasoner.hpp: the embedded, deterministic, state-aware reasoner.
//
// It improves on the authors' fallback (REFERENCES.md section 5: alias words counted, ties
// in file order) in three ways. (1) Scoring reads the ontology's vocabulary: object words
// (weight 2), part and instance words (weight 1), the target object's words, and each task's
// motion keywords (+ tokens matched) and contrary words; phrases are matched longest first on
// normalised tokens (detail/text.hpp), and a command equal to an alias wins outright. A task
// is a candidate when its object is named and its motion is supported or at least not
// contradicted ("open the drawer" is no CloseDrawer). (2) Ties are resolved by the scene
// state: of the best-scoring tasks, the one whose preconditions hold is chosen ("toggle the
// LED" -> turn_on_led when it is off); with none or several left, GroundingError lists the
// candidates. (3) A unique match whose precondition fails is reported as such, never
// silently run. Free-body tasks pick the named block, else the first on the table.
#pragma once

#include <algorithm>
#include <map>
#include <set>
#include <string>
#include <string_view>
#include <vector>

#include "fec/grounding/detail/text.hpp"
#include "fec/grounding/ontology.hpp"
#include "fec/grounding/reasoner.hpp"
#include "fec/grounding/task_spec.hpp"

namespace fec::grounding {

struct RuleReasonerOptions {
  SpecOptions spec;  ///< frames / easing overrides for the produced specs
};

/// How one task scored against a command (RuleReasoner::score).
struct TaskScore {
  std::string task;
  double score = 0.0;
  double object = 0.0, target = 0.0, motion = 0.0;
  int contrary = 0;
  bool alias = false;
  bool candidate = false;
  std::vector<std::string> instances;  ///< instances of the task's object the command names
};

namespace detail {

/// Phrase -> who it names, matched longest first over a token sequence.
struct PhraseTable {
  struct Entry {
    std::vector<std::string> tokens;
    std::vector<std::pair<std::string, std::string>> owners;  // (owner, tag)
    double weight = 1.0;
  };
  std::map<std::string, Entry> entries;  // keyed by the normalised phrase
  std::size_t longest = 0;

  void add(std::string_view phrase, const std::string& owner, double weight, const std::string& tag = {}) {
    auto tokens = tokenize(phrase);
    if (tokens.empty()) return;
    std::string key;
    for (const auto& t : tokens) key += (key.empty() ? "" : " ") + t;
    auto& e = entries[key];
    e.tokens = tokens;
    e.weight = std::max(e.weight, weight);
    const std::pair<std::string, std::string> who{owner, tag};
    if (std::find(e.owners.begin(), e.owners.end(), who) == e.owners.end()) e.owners.push_back(who);
    longest = std::max(longest, tokens.size());
  }

  /// The non-overlapping matches, scanning left to right and taking the longest phrase.
  std::vector<const Entry*> match(const std::vector<std::string>& tokens) const {
    std::vector<const Entry*> out;
    for (std::size_t i = 0; i < tokens.size();) {
      const Entry* best = nullptr;
      for (std::size_t n = std::min(longest, tokens.size() - i); n >= 1 && !best; --n) {
        std::string key;
        for (std::size_t k = i; k < i + n; ++k) key += (k == i ? "" : " ") + tokens[k];
        if (auto it = entries.find(key); it != entries.end()) best = &it->second;
      }
      if (best) {
        out.push_back(best);
        i += best->tokens.size();
      } else {
        ++i;
      }
    }
    return out;
  }
};

}  // namespace detail

class RuleReasoner : public Reasoner {
 public:
  static constexpr double kObjectWeight = 2.0;
  static constexpr double kPartWeight = 1.0;
  static constexpr double kAliasBonus = 100.0;

  explicit RuleReasoner(RuleReasonerOptions options = {}) : options_(std::move(options)) {}

  std::string name() const override { return "rule"; }

  /// Every task of the scene with its score, best first (ties in ontology order).
  std::vector<TaskScore> score(std::string_view command, const Ontology& ontology) const {
    const auto tokens = detail::tokenize(command);
    const std::string normalized = detail::normalize_phrase(command);

    detail::PhraseTable objects, motions;
    for (const auto& ob : ontology.objects) {
      objects.add(detail::words_of_identifier(ob.name), ob.name, kObjectWeight);
      for (const auto& w : ob.words) objects.add(w, ob.name, kObjectWeight);
      for (const auto& inst : ob.instances) objects.add(detail::words_of_identifier(inst), ob.name, kPartWeight, inst);
      for (const auto& p : ob.parts)
        for (const auto& w : p.words) objects.add(w, ob.name, kPartWeight);
    }
    for (const auto& t : ontology.tasks) {
      for (const auto& k : t.keywords) motions.add(k, t.name, 1.0, "+");
      for (const auto& k : t.contrary) motions.add(k, t.name, 1.0, "-");
    }

    std::map<std::string, double> object_score;
    std::map<std::string, std::vector<std::string>> named_instances;
    for (const auto* e : objects.match(tokens)) {
      std::set<std::string> credited;
      for (const auto& [owner, tag] : e->owners) {
        if (credited.insert(owner).second) object_score[owner] += e->weight;
        if (!tag.empty()) {
          auto& v = named_instances[owner];
          if (std::find(v.begin(), v.end(), tag) == v.end()) v.push_back(tag);
        }
      }
    }
    std::map<std::string, double> support;
    std::map<std::string, int> against;
    for (const auto* e : motions.match(tokens))
      for (const auto& [owner, tag] : e->owners) {
        if (tag == "+") support[owner] += static_cast<double>(e->tokens.size());
        else against[owner] += 1;
      }

    std::vector<TaskScore> out;
    for (const auto& t : ontology.tasks) {
      TaskScore s;
      s.task = t.name;
      s.object = object_score[t.object];
      s.target = t.target_object.empty() ? 0.0 : object_score[t.target_object];
      s.motion = support[t.name];
      s.contrary = against[t.name];
      s.instances = named_instances[t.object];
      for (const auto& a : t.aliases)
        if (!normalized.empty() && detail::normalize_phrase(a) == normalized) s.alias = true;
      s.score = s.object + s.target + s.motion + (s.alias ? kAliasBonus : 0.0);
      s.candidate = s.alias || (s.object > 0.0 && (s.motion > 0.0 || s.contrary == 0));
      out.push_back(std::move(s));
    }
    std::stable_sort(out.begin(), out.end(), [](const TaskScore& a, const TaskScore& b) {
      if (a.candidate != b.candidate) return a.candidate;
      return a.score > b.score;
    });
    return out;
  }

  Grounding ground(std::string_view command, const Ontology& ontology) const override {
    const std::string cmd(command);
    ontology.current_state("RuleReasoner::ground()");
    const auto scores = score(command, ontology);
    std::vector<const TaskScore*> top;
    for (const auto& s : scores)
      if (s.candidate && (top.empty() || s.score == top.front()->score)) top.push_back(&s);
    if (top.empty())
      throw GroundingError(GroundingErrorKind::unrecognised, cmd,
                           "RuleReasoner::ground(): no task of scene " + ontology.scene + " matches \"" + cmd + "\"");

    Grounding g;
    g.source = name();
    const TaskScore* chosen = nullptr;
    Feasibility feasible_choice;
    if (top.size() == 1) {
      chosen = top.front();
      feasible_choice = feasibility(*chosen, ontology, cmd);
      if (!feasible_choice.ok)
        throw GroundingError(GroundingErrorKind::precondition, cmd,
                             "RuleReasoner::ground(): \"" + cmd + "\" asks for " + chosen->task +
                                 ", whose precondition does not hold: " + feasible_choice.failed,
                             {chosen->task});
    } else {
      std::vector<std::string> names, feasible_names;
      std::vector<std::pair<const TaskScore*, Feasibility>> feasible;
      for (const auto* s : top) {
        names.push_back(s->task);
        auto f = feasibility(*s, ontology, cmd);
        if (f.ok) {
          feasible.emplace_back(s, f);
          feasible_names.push_back(s->task);
        }
      }
      if (feasible.size() != 1) {
        const bool none = feasible.empty();
        const auto& listed = none ? names : feasible_names;
        std::string list;
        for (const auto& n : listed) list += (list.empty() ? "" : ", ") + n;
        throw GroundingError(none ? GroundingErrorKind::precondition : GroundingErrorKind::ambiguous, cmd,
                             "RuleReasoner::ground(): \"" + cmd + "\" matches " + list +
                                 (none ? " equally and none of them can run in this state"
                                       : " equally and the scene state does not decide"),
                             listed);
      }
      chosen = feasible.front().first;
      feasible_choice = feasible.front().second;
      g.resolved_by_state = true;
    }
    const Task* task = ontology.find_task(chosen->task);
    g.spec = canonical_spec(ontology, *task, feasible_choice.instance, options_.spec);
    return g;
  }

  const RuleReasonerOptions& options() const { return options_; }

 private:
  struct Feasibility {
    bool ok = false;
    std::string instance;  // the block a free-body task moves
    std::string failed;    // the first failing precondition
  };

  // Can the task run, and on which instance? Throws GroundingError when the command names
  // several instances of a free-body task.
  static Feasibility feasibility(const TaskScore& s, const Ontology& ontology, const std::string& cmd) {
    const Task* task = ontology.find_task(s.task);
    Feasibility f;
    if (task->transition.kind == TransitionKind::joint) {
      const auto failed = failed_preconditions(ontology, *task);
      f.ok = failed.empty();
      if (!f.ok) f.failed = failed.front();
      return f;
    }
    if (s.instances.size() > 1)
      throw GroundingError(GroundingErrorKind::ambiguous, cmd,
                           "RuleReasoner::ground(): \"" + cmd + "\" names several " + task->object + "s for " +
                               task->name,
                           s.instances);
    std::vector<std::string> options = s.instances;
    if (options.empty()) options = ontology.find_object(task->object)->instances;
    for (const auto& inst : options) {
      const auto failed = failed_preconditions(ontology, *task, inst);
      if (failed.empty()) return {true, inst, {}};
      if (f.failed.empty()) f.failed = failed.front();
    }
    if (f.failed.empty()) f.failed = "no " + task->object + " in the scene";
    return f;
  }

  RuleReasonerOptions options_;
};

}  // namespace fec::grounding

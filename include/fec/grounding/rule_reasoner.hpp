// fec/grounding/rule_reasoner.hpp: the embedded, deterministic, state-aware reasoner.
//
// It improves on the authors' fallback (REFERENCES.md section 5: alias words counted, ties
// in file order). (1) Reading: embedded JSON / markup is dropped, single-edit typos are
// corrected against the ontology's vocabulary, and clauses that describe the current state
// ("the drawer is open, please shut it", "the bulb that is lit") are context: their object
// words help name the referent, their direction words are not the goal (detail/command.hpp).
// (2) Scoring reads the ontology's vocabulary: object words (weight 2), part and instance
// words (weight 1), the target object's words, each task's motion keywords (+ tokens matched)
// and contrary words; phrases are matched longest first, and a command equal to an alias wins.
// (3) Polarity (issue 13): a task's direction is its transition (from_state -> to_state); a
// command that states the other direction (a contrary word, or a direction word of the
// opposite task) never grounds to it. A task whose direction is stated and whose precondition
// fails is reported as a precondition error naming it; the scene state only breaks ties
// between tasks of the same direction (which light), or between opposite tasks when the
// command states no direction at all ("toggle the LED"). Free-body tasks pick the named block,
// else the first on the table. explain() reports the matched words, the direction and the
// conditions checked.
#pragma once

#include <algorithm>
#include <map>
#include <set>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

#include "fec/grounding/detail/command.hpp"
#include "fec/grounding/detail/text.hpp"
#include "fec/grounding/ontology.hpp"
#include "fec/grounding/reasoner.hpp"
#include "fec/grounding/task_spec.hpp"

namespace fec::grounding {

/// A phrase that asks for a state (`pole`, a transition state name such as "on" or "closed").
struct DirectionWord {
  std::string phrase, pole;
};

/// A phrase that describes a state indirectly ("too dark" = the lamp is off) and so asks for
/// the opposite; `object` is the word of the object it is about.
struct IndirectState {
  std::string phrase, state, object;
};

inline std::vector<DirectionWord> default_direction_words() {
  return {{"open", "open"},  {"opened", "open"},  {"close", "closed"}, {"shut", "closed"}, {"lit", "on"},
          {"light up", "on"}, {"darken", "off"},  {"unlit", "off"},    {"douse", "off"},   {"turn out", "off"},
          {"put out", "off"},  {"blow out", "off"}};
}

inline std::vector<IndirectState> default_indirect_states() {
  return {{"dark", "off", "lamp"},      {"too dim", "off", "lamp"}, {"gloomy", "off", "lamp"},
          {"cant see", "off", "lamp"},  {"pitch black", "off", "lamp"}, {"too bright", "on", "lamp"},
          {"glare", "on", "lamp"},      {"blinding", "on", "lamp"}};
}

struct RuleReasonerOptions {
  SpecOptions spec;  ///< frames / easing overrides for the produced specs
  bool correct_typos = true;  ///< single-edit typos matched to the vocabulary (detail::correct_word)
  std::vector<DirectionWord> direction_words = default_direction_words();  ///< beyond the ontology's
  std::vector<IndirectState> indirect_states = default_indirect_states();
};

/// How one task scored against a command (RuleReasoner::score).
struct TaskScore {
  std::string task;
  double score = 0.0;
  double object = 0.0, target = 0.0, motion = 0.0;
  int contrary = 0;      ///< direction words against the task (contrary words, opposite direction)
  int toward = 0;        ///< direction words for the task's own direction
  bool alias = false;
  bool candidate = false;
  std::vector<std::string> instances;  ///< instances of the task's object the command names
  std::vector<std::string> object_words, motion_words, against_words;  ///< what matched
};

namespace detail {

/// Phrase -> who it names, matched longest first over a token sequence.
struct PhraseTable {
  struct Entry {
    std::vector<std::string> tokens;
    std::vector<std::pair<std::string, std::string>> owners;  // (owner, tag)
    double weight = 1.0;
    std::string text() const {
      std::string s;
      for (const auto& t : tokens) s += (s.empty() ? "" : " ") + t;
      return s;
    }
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
    for (const auto& [at, e] : match_at(tokens)) out.push_back(e);
    return out;
  }

  /// The same matches with the index of their first token.
  std::vector<std::pair<std::size_t, const Entry*>> match_at(const std::vector<std::string>& tokens) const {
    std::vector<std::pair<std::size_t, const Entry*>> out;
    for (std::size_t i = 0; i < tokens.size();) {
      const Entry* best = nullptr;
      for (std::size_t n = std::min(longest, tokens.size() - i); n >= 1 && !best; --n) {
        std::string key;
        for (std::size_t k = i; k < i + n; ++k) key += (k == i ? "" : " ") + tokens[k];
        if (auto it = entries.find(key); it != entries.end()) best = &it->second;
      }
      if (best) {
        out.emplace_back(i, best);
        i += best->tokens.size();
      } else {
        ++i;
      }
    }
    return out;
  }
};

/// A command as the rule reasoner reads it.
struct ReadCommand {
  std::vector<std::string> goal, context;  ///< stemmed tokens of goal and context clauses
  std::vector<std::string> context_text;   ///< the context clauses, as words
  std::vector<std::string> described;      ///< state words read as description ("the open drawer")
  std::vector<std::string> negated;        ///< words after a negation ("don't open it"), not read
  std::vector<std::pair<std::string, std::string>> corrections;  ///< typo -> vocabulary word
  bool dropped_markup = false;
  bool light_verb = false;  ///< "light" used as a verb ("light the lamp")
};

inline bool starts_object_word(const std::string& stemmed, const PhraseTable& objects) {
  for (const auto& [key, e] : objects.entries)
    if (e.tokens.front() == stemmed) return true;
  return false;
}

}  // namespace detail

class RuleReasoner : public Reasoner {
 public:
  static constexpr double kObjectWeight = 2.0;
  static constexpr double kPartWeight = 1.0;
  static constexpr double kAliasBonus = 100.0;
  static constexpr double kContextWeight = 0.5;  ///< object words of context clauses count half

  explicit RuleReasoner(RuleReasonerOptions options = {}) : options_(std::move(options)) {}

  std::string name() const override { return "rule"; }

  /// Two tasks of opposite direction: one's transition undoes the other's (open / close,
  /// on / off; across lights too: turn_on_led and turn_off_lightbulb).
  static bool opposite(const Task& a, const Task& b) {
    const auto& x = a.transition;
    const auto& y = b.transition;
    return !x.from_state.empty() && !x.to_state.empty() && x.from_state != x.to_state &&
           x.from_state == y.to_state && x.to_state == y.from_state;
  }

  /// Every task of the scene with its score, best first (ties in ontology order).
  std::vector<TaskScore> score(std::string_view command, const Ontology& ontology) const {
    return score_read(read(command, ontology), command, ontology);
  }

  Grounding ground(std::string_view command, const Ontology& ontology) const override {
    nlohmann::json unused;
    return ground_explained(command, ontology, unused);
  }

  /// Why a command grounds as it does: the words read (typos corrected, context clauses,
  /// descriptions), each candidate's matched words and direction, the chosen task and the
  /// state conditions checked; "error" and "message" when it cannot be grounded.
  nlohmann::json explain(std::string_view command, const Ontology& ontology) const {
    nlohmann::json e;
    try {
      const auto g = ground_explained(command, ontology, e);
      e["outcome"] = "grounded";
      e["task"] = g.spec.task;
    } catch (const GroundingError& err) {
      e["outcome"] = std::string(to_string(err.kind()));
      e["message"] = err.what();
    }
    return e;
  }

  /// The words of `command` that ask for the other direction of `task` (empty when the command
  /// states none against it): how another reasoner's answer is held to the same polarity rule.
  std::vector<std::string> words_against(std::string_view command, std::string_view task,
                                         const Ontology& ontology) const {
    for (const auto& s : score(command, ontology))
      if (s.task == task && s.contrary > s.toward) return s.against_words;
    return {};
  }

  const RuleReasonerOptions& options() const { return options_; }

 private:
  struct Feasibility {
    bool ok = false;
    std::string instance;  // the block a free-body task moves
    std::string failed;    // the first failing precondition
  };

  // Vocabulary of the scene: raw lower-case words the typo corrector may map to.
  void vocabulary(const Ontology& ontology, std::set<std::string>& words, std::set<std::string>& stems) const {
    auto add = [&](std::string_view phrase) {
      for (const auto& w : detail::split_words(detail::words_of_identifier(phrase))) {
        words.insert(w.text);
        stems.insert(detail::stem(w.text));
      }
    };
    for (const auto& ob : ontology.objects) {
      add(ob.name);
      for (const auto& w : ob.words) add(w);
      for (const auto& i : ob.instances) add(i);
      for (const auto& p : ob.parts)
        for (const auto& w : p.words) add(w);
    }
    for (const auto& t : ontology.tasks) {
      for (const auto& k : t.keywords) add(k);
      for (const auto& k : t.contrary) add(k);
      for (const auto& a : t.aliases) add(a);
      add(t.transition.from_state);
      add(t.transition.to_state);
    }
    for (const auto& d : options_.direction_words) add(d.phrase);
    for (const auto& d : options_.indirect_states) add(d.phrase);
  }

  detail::PhraseTable object_table(const Ontology& ontology) const {
    detail::PhraseTable objects;
    for (const auto& ob : ontology.objects) {
      objects.add(detail::words_of_identifier(ob.name), ob.name, kObjectWeight);
      for (const auto& w : ob.words) objects.add(w, ob.name, kObjectWeight);
      for (const auto& inst : ob.instances) objects.add(detail::words_of_identifier(inst), ob.name, kPartWeight, inst);
      for (const auto& p : ob.parts)
        for (const auto& w : p.words) objects.add(w, ob.name, kPartWeight);
    }
    return objects;
  }

  detail::ReadCommand read(std::string_view command, const Ontology& ontology) const {
    detail::ReadCommand rc;
    const std::string stripped = detail::strip_embedded_data(command);
    rc.dropped_markup = stripped != command;
    auto words = detail::split_words(stripped);
    if (options_.correct_typos) {
      std::set<std::string> vocab, stems;
      vocabulary(ontology, vocab, stems);
      for (auto& w : words) {
        auto c = detail::correct_word(w.text, vocab, stems);
        if (c != w.text) {
          rc.corrections.emplace_back(w.text, c);
          w.text = c;
        }
      }
    }
    const auto objects = object_table(ontology);
    // Clauses: a clause with a copula and no goal marker before it describes the state.
    int clauses = words.empty() ? 0 : words.back().clause + 1;
    std::vector<bool> is_context(static_cast<std::size_t>(clauses), false);
    for (int c = 0; c < clauses; ++c) {
      bool goal_marker = false;
      for (const auto& w : words) {
        if (w.clause != c) continue;
        if (detail::is_goal_marker(w.text)) goal_marker = true;
        if (detail::is_copula(w.text) && !goal_marker) {
          is_context[static_cast<std::size_t>(c)] = true;
          break;
        }
      }
    }
    // Narration ("someone left the drawer open", "you opened it") tells what happened: context.
    for (int c = 0; c < clauses; ++c) {
      static constexpr std::string_view kSubjects[] = {"someone", "somebody", "you", "i", "we", "they", "he", "she",
                                                       "it", "who", "everyone", "nobody"};
      static constexpr std::string_view kPast[] = {"left", "got", "forgot", "kept", "was", "were"};
      std::vector<const detail::RawWord*> cw;
      for (const auto& w : words)
        if (w.clause == c) cw.push_back(&w);
      if (cw.size() < 3 || std::find(std::begin(kSubjects), std::end(kSubjects), cw[0]->text) == std::end(kSubjects))
        continue;
      const std::string& v = cw[1]->text;
      const bool past = (v.size() > 4 && v.compare(v.size() - 2, 2, "ed") == 0 && v != "need") ||
                        std::find(std::begin(kPast), std::end(kPast), v) != std::end(kPast);
      if (past) is_context[static_cast<std::size_t>(c)] = true;
    }
    static constexpr std::string_view kDeterminers[] = {"the", "that", "this", "a", "an", "your", "my"};
    static constexpr std::string_view kStateAdjectives[] = {"open", "opened", "closed", "shut", "lit", "unlit",
                                                            "glowing", "extended", "dark", "bright"};
    std::map<int, std::string> context_text;
    for (std::size_t i = 0; i < words.size(); ++i) {
      const auto& w = words[i];
      const bool ctx = is_context[static_cast<std::size_t>(w.clause)];
      if (ctx) context_text[w.clause] += (context_text[w.clause].empty() ? "" : " ") + w.text;
      if (detail::is_filler(w.text)) continue;
      const std::string st = detail::stem(w.text);
      // "the open drawer": a state word between a determiner and an object word describes.
      if (!ctx && i > 0 && i + 1 < words.size() && words[i - 1].clause == w.clause &&
          words[i + 1].clause == w.clause &&
          std::find(std::begin(kDeterminers), std::end(kDeterminers), words[i - 1].text) != std::end(kDeterminers) &&
          std::find(std::begin(kStateAdjectives), std::end(kStateAdjectives), w.text) != std::end(kStateAdjectives) &&
          detail::starts_object_word(detail::stem(words[i + 1].text), objects)) {
        rc.described.push_back(w.text);
        rc.context.push_back(st);
        continue;
      }
      // "don't open it": a negated direction word is not the goal.
      if (!ctx && i > 0) {
        std::size_t k = i;
        while (k-- > 0 && words[k].clause == w.clause && detail::is_filler(words[k].text)) {}
        if (k < i && words[k].clause == w.clause &&
            (words[k].text == "dont" || words[k].text == "not" || words[k].text == "never" ||
             words[k].text == "doesnt" || words[k].text == "without")) {
          rc.negated.push_back(w.text);
          continue;
        }
      }
      if (!ctx && w.text == "light") {
        // "light" as a verb: first word of its clause, or after "to" ("to light the lamp").
        bool first = true;
        for (std::size_t k = i; k-- > 0 && words[k].clause == w.clause;)
          if (!detail::is_filler(words[k].text)) first = false;
        const bool after_to = i > 0 && words[i - 1].text == "to";
        const bool before_noun = i + 1 < words.size() && words[i + 1].clause == w.clause &&
                                 (words[i + 1].text == "the" || words[i + 1].text == "up" ||
                                  detail::starts_object_word(detail::stem(words[i + 1].text), objects));
        if ((first || after_to) && before_noun) rc.light_verb = true;
      }
      (ctx ? rc.context : rc.goal).push_back(st);
    }
    for (const auto& [c, t] : context_text) rc.context_text.push_back(t);
    return rc;
  }

  std::vector<TaskScore> score_read(const detail::ReadCommand& rc, std::string_view command,
                                    const Ontology& ontology) const {
    const std::string normalized = detail::normalize_phrase(command);
    const auto objects = object_table(ontology);
    detail::PhraseTable motions, directions, states, indirect;
    for (const auto& t : ontology.tasks) {
      for (const auto& k : t.keywords) motions.add(k, t.name, 1.0, "+");
      for (const auto& k : t.contrary) motions.add(k, t.name, 1.0, "-");
    }
    for (const auto& d : options_.direction_words) directions.add(d.phrase, d.pole, 1.0);
    for (std::size_t i = 0; i < options_.indirect_states.size(); ++i)
      indirect.add(options_.indirect_states[i].phrase, std::to_string(i), 1.0);
    for (const auto& t : ontology.tasks)
      for (const auto& st : {t.transition.from_state, t.transition.to_state})
        if (!st.empty()) states.add(detail::words_of_identifier(st), st, 1.0);
    for (const auto& d : options_.direction_words) states.add(d.phrase, d.pole, 1.0);

    // A keyword is a direction word when some other task lists it as contrary ("open" for
    // open_drawer; not "press", which both LED tasks share).
    std::set<std::string> contrary_anywhere;
    for (const auto& t : ontology.tasks)
      for (const auto& k : t.contrary) contrary_anywhere.insert(detail::normalize_phrase(k));

    std::map<std::string, double> object_score;
    std::map<std::string, std::vector<std::string>> named_instances, object_words;
    auto credit_objects = [&](const std::vector<std::string>& tokens, double scale) {
      for (const auto* e : objects.match(tokens)) {
        std::set<std::string> credited;
        for (const auto& [owner, tag] : e->owners) {
          if (credited.insert(owner).second) {
            object_score[owner] += scale * e->weight;
            object_words[owner].push_back(e->text());
          }
          if (!tag.empty()) {
            auto& v = named_instances[owner];
            if (std::find(v.begin(), v.end(), tag) == v.end()) v.push_back(tag);
          }
        }
      }
    };
    // A word inside a multi-word verb ("switch off", "light up") is the verb, not an object.
    std::vector<std::string> goal_objects = rc.goal;
    for (const auto& [at, e] : motions.match_at(rc.goal))
      if (e->tokens.size() > 1)
        for (std::size_t k = at; k < at + e->tokens.size(); ++k) goal_objects[k].clear();
    credit_objects(goal_objects, 1.0);
    credit_objects(rc.context, kContextWeight);

    std::map<std::string, double> support;
    std::map<std::string, int> against, toward;
    std::map<std::string, std::vector<std::string>> motion_words, against_words;
    for (const auto* e : motions.match(rc.goal))
      for (const auto& [owner, tag] : e->owners) {
        if (tag == "+") {
          support[owner] += static_cast<double>(e->tokens.size());
          motion_words[owner].push_back(e->text());
          if (contrary_anywhere.count(e->text())) toward[owner] += 1;
        } else {
          against[owner] += 1;
          against_words[owner].push_back(e->text());
        }
      }
    // Direction words beyond the ontology's and the poles they ask for.
    std::vector<std::pair<std::string, std::string>> asked;  // (pole, word)
    for (const auto* e : directions.match(rc.goal))
      for (const auto& [pole, tag] : e->owners) asked.emplace_back(pole, e->text());
    if (rc.light_verb) asked.emplace_back("on", "light");
    // Two-word verbs split by their object ("put the yellow light out").
    for (const auto& d : options_.direction_words) {
      const auto t = detail::tokenize(d.phrase);
      if (t.size() != 2) continue;
      for (std::size_t i = 0; i < rc.goal.size(); ++i)
        if (rc.goal[i] == t[0])
          for (std::size_t j = i + 2; j < rc.goal.size() && j <= i + 4; ++j)
            if (rc.goal[j] == t[1] && (j + 1 == rc.goal.size() || rc.goal[j + 1] != "of"))
              asked.emplace_back(d.pole, d.phrase);
    }
    // Indirect requests ("it's too dark in here"): the described state asks for its opposite.
    std::vector<std::pair<std::string, std::string>> described_states;  // (state, word)
    std::vector<std::string> all = rc.goal;
    all.insert(all.end(), rc.context.begin(), rc.context.end());
    for (const auto* e : indirect.match(all))
      for (const auto& [idx, tag] : e->owners) {
        const auto& is = options_.indirect_states[static_cast<std::size_t>(std::stoul(idx))];
        described_states.emplace_back(is.state, e->text());
        credit_objects(detail::tokenize(is.object), kContextWeight);
      }
    // A command made only of context ("the drawer is open") asks for the opposite of it.
    if (rc.goal.empty())
      for (const auto* e : states.match(rc.context))
        for (const auto& [st, tag] : e->owners) described_states.emplace_back(st, e->text());

    std::vector<TaskScore> out;
    for (const auto& t : ontology.tasks) {
      TaskScore s;
      s.task = t.name;
      s.object = object_score[t.object];
      s.target = t.target_object.empty() ? 0.0 : object_score[t.target_object];
      s.motion = support[t.name];
      s.contrary = against[t.name];
      s.toward = toward[t.name];
      s.instances = named_instances[t.object];
      s.object_words = object_words[t.object];
      s.motion_words = motion_words[t.name];
      s.against_words = against_words[t.name];
      const auto& tr = t.transition;
      for (const auto& [pole, word] : asked) {
        if (!tr.to_state.empty() && pole == tr.to_state) {
          // Counted once with the ontology's own keyword ("open" is both).
          if (std::find(s.motion_words.begin(), s.motion_words.end(), word) == s.motion_words.end()) {
            s.motion += 1.0;
            s.motion_words.push_back(word);
            ++s.toward;
          }
        } else if (!tr.from_state.empty() && pole == tr.from_state && tr.from_state != tr.to_state) {
          if (std::find(s.against_words.begin(), s.against_words.end(), word) == s.against_words.end()) {
            ++s.contrary;
            s.against_words.push_back(word);
          }
        }
      }
      for (const auto& [state, word] : described_states) {
        if (!tr.from_state.empty() && state == tr.from_state && tr.from_state != tr.to_state) {
          s.motion += 1.0;
          ++s.toward;
          s.motion_words.push_back(word + " (state described)");
        } else if (!tr.to_state.empty() && state == tr.to_state) {
          ++s.contrary;
          s.against_words.push_back(word + " (state described)");
        }
      }
      for (const auto& a : t.aliases)
        if (!normalized.empty() && rc.corrections.empty() && !rc.dropped_markup &&
            detail::normalize_phrase(a) == normalized)
          s.alias = true;
      s.score = s.object + s.target + s.motion + (s.alias ? kAliasBonus : 0.0);
      // Polarity: more words against the task's direction than for it rule it out.
      s.candidate = s.alias || (s.object > 0.0 && s.contrary <= s.toward && (s.motion > 0.0 || s.contrary == 0));
      out.push_back(std::move(s));
    }
    std::stable_sort(out.begin(), out.end(), [](const TaskScore& a, const TaskScore& b) {
      if (a.candidate != b.candidate) return a.candidate;
      return a.score > b.score;
    });
    return out;
  }

  static std::string direction_of(const TaskScore& s) {
    if (s.toward > 0 && s.contrary > 0) return "both";
    if (s.toward > 0) return "toward";
    if (s.contrary > 0) return "against";
    return "none";
  }

  Grounding ground_explained(std::string_view command, const Ontology& ontology, nlohmann::json& ex) const {
    const std::string cmd(command);
    const std::string quoted = "\"" + detail::bounded_text(cmd) + "\"";
    ontology.current_state("RuleReasoner::ground()");
    const auto rc = read(command, ontology);
    const auto scores = score_read(rc, command, ontology);

    ex = nlohmann::json::object();
    ex["command"] = detail::bounded_text(cmd);
    ex["markup_ignored"] = rc.dropped_markup;
    ex["corrections"] = nlohmann::json::array();
    for (const auto& [from, to] : rc.corrections) ex["corrections"].push_back({{"from", from}, {"to", to}});
    ex["goal_words"] = rc.goal;
    ex["context"] = rc.context_text;
    ex["described"] = rc.described;
    ex["negated"] = rc.negated;
    ex["candidates"] = nlohmann::json::array();
    for (const auto& s : scores)
      if (s.object > 0.0 || s.alias)
        ex["candidates"].push_back({{"task", s.task}, {"score", s.score}, {"candidate", s.candidate},
                                    {"alias", s.alias}, {"object_words", s.object_words},
                                    {"motion_words", s.motion_words}, {"against_words", s.against_words},
                                    {"direction", direction_of(s)}});
    ex["conditions"] = nlohmann::json::array();

    std::vector<const TaskScore*> top;
    for (const auto& s : scores)
      if (s.candidate && (top.empty() || s.score == top.front()->score)) top.push_back(&s);
    if (top.empty())
      throw GroundingError(GroundingErrorKind::unrecognised, cmd,
                           "RuleReasoner::ground(): no task of scene " + ontology.scene + " matches " + quoted);

    // Opposite tasks tied: only a command that states no direction may be settled by the state.
    bool stated = false;
    std::vector<std::string> opposed;
    for (const auto* a : top)
      for (const auto* b : top)
        if (a != b && opposite(*ontology.find_task(a->task), *ontology.find_task(b->task))) {
          if (a->toward > 0 || a->contrary > 0) stated = true;
          if (std::find(opposed.begin(), opposed.end(), a->task) == opposed.end()) opposed.push_back(a->task);
        }
    if (stated) {
      std::string list;
      for (const auto& n : opposed) list += (list.empty() ? "" : ", ") + n;
      throw GroundingError(GroundingErrorKind::ambiguous, cmd,
                           "RuleReasoner::ground(): " + quoted + " states both directions (" + list +
                               "); the scene state does not choose between opposite tasks",
                           opposed);
    }

    Grounding g;
    g.source = name();
    const TaskScore* chosen = nullptr;
    Feasibility feasible_choice;
    if (top.size() == 1) {
      chosen = top.front();
      feasible_choice = feasibility(*chosen, ontology, cmd, ex);
      if (!feasible_choice.ok)
        throw GroundingError(GroundingErrorKind::precondition, cmd,
                             "RuleReasoner::ground(): " + quoted + " asks for " + chosen->task +
                                 ", whose precondition does not hold: " + feasible_choice.failed,
                             {chosen->task});
    } else {
      std::vector<std::string> names, feasible_names;
      std::vector<std::pair<const TaskScore*, Feasibility>> feasible;
      for (const auto* s : top) {
        names.push_back(s->task);
        auto f = feasibility(*s, ontology, cmd, ex);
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
                             "RuleReasoner::ground(): " + quoted + " matches " + list +
                                 (none ? " equally and none of them can run in this state"
                                       : " equally and the scene state does not decide"),
                             listed);
      }
      chosen = feasible.front().first;
      feasible_choice = feasible.front().second;
      g.resolved_by_state = true;
    }
    const Task* task = ontology.find_task(chosen->task);
    ex["chosen"] = chosen->task;
    ex["direction"] = {{"from_state", task->transition.from_state}, {"to_state", task->transition.to_state},
                       {"stated", direction_of(*chosen)}};
    ex["resolved_by_state"] = g.resolved_by_state;
    g.spec = canonical_spec(ontology, *task, feasible_choice.instance, options_.spec);
    return g;
  }

  // Can the task run, and on which instance? Throws GroundingError when the command names
  // several instances of a free-body task. Each condition checked goes into ex["conditions"].
  static Feasibility feasibility(const TaskScore& s, const Ontology& ontology, const std::string& cmd,
                                 nlohmann::json& ex) {
    const Task* task = ontology.find_task(s.task);
    const SceneState& state = ontology.current_state("RuleReasoner::ground()");
    auto check = [&](std::string_view instance) {
      std::vector<std::string> failed;
      for (const auto& c : task->preconditions) {
        const Condition bound = instance.empty() ? ontology.resolve(c) : ontology.resolve(c).bound_to(instance);
        const auto r = evaluate(bound, state);
        const std::string text = bound.state + " " + std::string(to_string(bound.op)) + " " + bound.value.dump();
        ex["conditions"].push_back({{"task", task->name}, {"condition", text}, {"holds", r.holds}, {"detail", r.detail}});
        if (!r.holds) failed.push_back(text + " (" + r.detail + ")");
      }
      return failed;
    };
    Feasibility f;
    if (task->transition.kind == TransitionKind::joint) {
      const auto failed = check({});
      f.ok = failed.empty();
      if (!f.ok) f.failed = failed.front();
      return f;
    }
    if (s.instances.size() > 1)
      throw GroundingError(GroundingErrorKind::ambiguous, cmd,
                           "RuleReasoner::ground(): \"" + detail::bounded_text(cmd) + "\" names several " +
                               task->object + "s for " + task->name,
                           s.instances);
    std::vector<std::string> options = s.instances;
    if (options.empty()) options = ontology.find_object(task->object)->instances;
    for (const auto& inst : options) {
      const auto failed = check(inst);
      if (failed.empty()) return {true, inst, {}};
      if (f.failed.empty()) f.failed = failed.front();
    }
    if (f.failed.empty()) f.failed = "no " + task->object + " in the scene";
    return f;
  }

  RuleReasonerOptions options_;
};

}  // namespace fec::grounding

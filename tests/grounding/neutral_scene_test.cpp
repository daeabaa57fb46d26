// The issue-13 regression suite for fec/grounding/rule_reasoner.hpp: every paraphrase
// (tests/grounding/paraphrases.tsv) grounded in its task's own seeded initial state and in
// neutral seeded kitchen scenes (`fec-ground --seed calvin:N` / `robocasa:N`, through the same
// kitchen_seed_state()). Asserted: no result of the opposite direction, >= 98% right or a
// precondition refusal naming the task in neutral scenes, >= 98% right in the task's own state;
// printed: the figures and the number of typo cases handled.
#include <gtest/gtest.h>

#include <cstdio>
#include <string>
#include <vector>

#include <kitchen/tasks.hpp>

#include "grounding_fixtures.hpp"
#include "kitchen_seed.hpp"

using namespace fec::grounding;

namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

constexpr int kNeutralSeeds = 8;  // per scene kind (the issue asks for at least 3)
constexpr int kOwnSeeds = 3;      // seeded initial states of the expected task

struct Outcome {
  std::string task;                 // grounded task, empty on error
  GroundingErrorKind kind{};        // on error
  std::vector<std::string> named;   // candidates on error
};

Outcome run(const RuleReasoner& r, const std::string& cmd, const Ontology& oi) {
  Outcome o;
  try {
    o.task = r.ground(cmd, oi).spec.task;
  } catch (const GroundingError& e) {
    o.kind = e.kind();
    o.named = e.candidates();
  }
  return o;
}

bool is_opposite(const Ontology& o, const std::string& a, const std::string& b) {
  const Task* x = o.find_task(a);
  const Task* y = o.find_task(b);
  return x && y && RuleReasoner::opposite(*x, *y);
}

bool names(const Outcome& o, const std::string& task) {
  return o.task.empty() && o.kind == GroundingErrorKind::precondition &&
         std::find(o.named.begin(), o.named.end(), task) != o.named.end();
}

std::string show(const Outcome& o) {
  if (!o.task.empty()) return o.task;
  std::string s = "error:" + std::string(to_string(o.kind)) + "[";
  for (const auto& n : o.named) s += n + " ";
  return s + "]";
}

TEST(NeutralScenes, PolarityNeverFlipsAndAccuracyHolds) {
  RuleReasoner r;
  const Ontology calvin = fec::test::kitchen("calvin"), robocasa = fec::test::kitchen("robocasa");
  std::vector<Ontology> neutral_calvin, neutral_robocasa;
  for (int seed = 0; seed < kNeutralSeeds; ++seed) {
    neutral_calvin.push_back(calvin.initialise(fec::examples::kitchen_seed_state("calvin:" + std::to_string(seed))));
    neutral_robocasa.push_back(
        robocasa.initialise(fec::examples::kitchen_seed_state("robocasa:" + std::to_string(seed))));
  }
  int opposite = 0, neutral_total = 0, neutral_ok = 0, own_total = 0, own_right = 0;
  int typo_commands = 0, typo_handled = 0;
  for (const auto& p : fec::test::paraphrases()) {
    const Ontology& o = p.scene == "calvin" ? calvin : robocasa;
    // The task's own seeded initial state: the expected task must come out.
    bool own_all = true;
    // Typo corrections depend on the words only, not on the state.
    const bool corrected = !r.explain(p.command, o.initialise(fec::examples::kitchen_seed_state(p.task + ":0")))
                                ["corrections"].empty();
    for (int seed = 0; seed < kOwnSeeds; ++seed) {
      const Ontology oi = o.initialise(fec::examples::kitchen_seed_state(p.task + ":" + std::to_string(seed)));
      const Outcome out = run(r, p.command, oi);
      ++own_total;
      if (out.task == p.task) {
        ++own_right;
      } else {
        own_all = false;
        std::printf("[ miss   ] paraphrases.tsv:%d own state %s:%d \"%s\" -> %s\n", p.line, p.task.c_str(), seed,
                    p.command.c_str(), show(out).c_str());
      }
      if (is_opposite(o, out.task, p.task)) ++opposite;
    }
    if (corrected) {
      ++typo_commands;
      typo_handled += own_all;
    }
    // Neutral scenes: the expected task or a precondition refusal naming it; a command that
    // states no direction ("state") may also get the opposite task the state calls for.
    for (const Ontology& oi : p.scene == "calvin" ? neutral_calvin : neutral_robocasa) {
      const Outcome out = run(r, p.command, oi);
      ++neutral_total;
      const bool flipped = is_opposite(o, out.task, p.task);
      if (p.neutral == "task" && flipped) {
        ++opposite;
        std::printf("[ OPPOSITE ] paraphrases.tsv:%d \"%s\" -> %s, asked for %s\n", p.line, p.command.c_str(),
                    out.task.c_str(), p.task.c_str());
      }
      bool ok = out.task == p.task || names(out, p.task);
      if (p.neutral == "state") {
        ok = ok || flipped;
        for (const auto& t : o.tasks)
          if (is_opposite(o, t.name, p.task)) ok = ok || names(out, t.name);
      }
      neutral_ok += ok;
      if (!ok)
        std::printf("[ miss   ] paraphrases.tsv:%d neutral \"%s\" -> %s, expected %s or its precondition\n", p.line,
                    p.command.c_str(), show(out).c_str(), p.task.c_str());
    }
  }
  const double neutral_pct = 100.0 * neutral_ok / neutral_total, own_pct = 100.0 * own_right / own_total;
  std::printf("[ figure ] opposite-direction results: %d (over %d neutral and %d own-state groundings)\n", opposite,
              neutral_total, own_total);
  std::printf("[ figure ] neutral scenes (%d per scene kind), right or precondition refusal: %d / %d = %.1f%%\n",
              kNeutralSeeds, neutral_ok, neutral_total, neutral_pct);
  std::printf("[ figure ] task's own initial state (%d seeds), right: %d / %d = %.1f%%\n", kOwnSeeds, own_right,
              own_total, own_pct);
  std::printf("[ figure ] typo cases handled (a correction made, right in every own state): %d of %d corrected\n",
              typo_handled, typo_commands);
  EXPECT_EQ(opposite, 0);
  EXPECT_GE(neutral_pct, 98.0);
  EXPECT_GE(own_pct, 98.0);
  EXPECT_GE(typo_handled, 25);
}

}  // namespace FEC_TEST_UNIT

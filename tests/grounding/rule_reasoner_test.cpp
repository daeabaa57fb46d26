// Tests for fec/grounding/rule_reasoner.hpp: aliases, the paraphrase set (>= 95% required,
// figure printed), state awareness (preconditions, toggles), ambiguity, instances, specs.
#include <gtest/gtest.h>

#include <cstdio>
#include <set>

#include "grounding_fixtures.hpp"

using namespace fec::grounding;
using fec::test::kitchen;
using fec::test::state_for;

namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

std::string ground_task(const RuleReasoner& r, const std::string& cmd, const Ontology& o) {
  try {
    return r.ground(cmd, o).spec.task;
  } catch (const GroundingError& e) {
    return std::string("error:") + std::string(to_string(e.kind()));
  }
}


TEST(RuleReasoner, EveryAliasGroundsToItsTask) {
  RuleReasoner r;
  for (const std::string scene : {"calvin", "robocasa"}) {
    const Ontology o = kitchen(scene);
    for (const auto& t : o.tasks) {
      const Ontology oi = o.initialise(state_for(scene, t.name, true));
      for (const auto& a : t.aliases) EXPECT_EQ(ground_task(r, a, oi), t.name) << a;
    }
  }
}

TEST(RuleReasoner, ParaphraseSetIsNotMadeOfAliases) {
  std::set<std::string> aliases;
  for (const std::string scene : {"calvin", "robocasa"})
    for (const auto& t : kitchen(scene).tasks)
      for (const auto& a : t.aliases) aliases.insert(detail::normalize_phrase(a));
  const auto set = fec::test::paraphrases();
  ASSERT_GE(set.size(), 300u);
  EXPECT_GE(std::count_if(set.begin(), set.end(), [](const auto& p) { return p.fresh; }), 100);
  std::set<std::string> seen;
  for (const auto& p : set) {
    EXPECT_FALSE(aliases.count(detail::normalize_phrase(p.command))) << "line " << p.line << " copies an alias: " << p.command;
    EXPECT_TRUE(p.kind == "explicit" || p.kind == "stateful") << "line " << p.line;
    EXPECT_EQ(p.neutral, p.kind == "explicit" ? "task" : "state") << "line " << p.line;
    EXPECT_TRUE(seen.insert(p.scene + "|" + p.task + "|" + p.command).second) << "line " << p.line << " repeats";
  }
}

// The measure: the right task for >= 95% of the paraphrases, each in a state where
// its expected task can run (the state decides only the "stateful" ones).
TEST(RuleReasoner, ParaphraseAccuracyAtLeast95Percent) {
  RuleReasoner r;
  const Ontology calvin = kitchen("calvin"), robocasa = kitchen("robocasa");
  int right = 0, total = 0, by_state = 0;
  std::map<std::string, std::pair<int, int>> per_task;
  for (const auto& p : fec::test::paraphrases()) {
    const Ontology& o = p.scene == "calvin" ? calvin : robocasa;
    const Ontology oi = o.initialise(state_for(p.scene, p.task, true));
    std::string got;
    try {
      const auto g = r.ground(p.command, oi);
      got = g.spec.task;
      by_state += g.resolved_by_state && got == p.task;
    } catch (const GroundingError& e) {
      got = std::string("error:") + std::string(to_string(e.kind()));
    }
    ++total;
    auto& pt = per_task[p.task];
    ++pt.second;
    if (got == p.task) {
      ++right;
      ++pt.first;
    } else {
      std::printf("[ miss   ] paraphrases.tsv:%d \"%s\" -> %s, expected %s\n", p.line, p.command.c_str(), got.c_str(),
                  p.task.c_str());
    }
  }
  const double accuracy = 100.0 * right / total;
  std::printf("[ figure ] rule reasoner paraphrase accuracy: %d / %d = %.1f%% (%d resolved by the scene state)\n",
              right, total, accuracy, by_state);
  for (const auto& [task, c] : per_task) std::printf("[ figure ]   %-20s %d / %d\n", task.c_str(), c.first, c.second);
  EXPECT_GE(total, 200);
  EXPECT_GE(accuracy, 95.0);
}

// The explicit paraphrases name their task by words alone: where that task cannot run, the
// reasoner must say so (a precondition error naming it) instead of picking another task.
TEST(RuleReasoner, ExplicitParaphrasesReportTheirTaskWhenItCannotRun) {
  RuleReasoner r;
  const Ontology calvin = kitchen("calvin"), robocasa = kitchen("robocasa");
  int right = 0, total = 0;
  for (const auto& p : fec::test::paraphrases()) {
    if (p.kind != "explicit") continue;
    const Ontology oi = (p.scene == "calvin" ? calvin : robocasa).initialise(state_for(p.scene, p.task, false));
    ++total;
    try {
      const auto g = r.ground(p.command, oi);
      std::printf("[ miss   ] paraphrases.tsv:%d \"%s\" -> %s in a state where %s cannot run\n", p.line,
                  p.command.c_str(), g.spec.task.c_str(), p.task.c_str());
    } catch (const GroundingError& e) {
      const bool ok = e.kind() == GroundingErrorKind::precondition && e.candidates() == std::vector<std::string>{p.task};
      right += ok;
      if (!ok) std::printf("[ miss   ] paraphrases.tsv:%d \"%s\" -> %s\n", p.line, p.command.c_str(), e.what());
    }
  }
  const double accuracy = 100.0 * right / total;
  std::printf("[ figure ] explicit paraphrases in an infeasible state reported as that task's precondition: "
              "%d / %d = %.1f%%\n", right, total, accuracy);
  EXPECT_GE(accuracy, 95.0);
}

TEST(RuleReasoner, ToggleResolvesFromTheState) {
  RuleReasoner r;
  const Ontology o = kitchen("calvin");
  auto off = fec::test::default_state("calvin");
  auto on = off;
  on.lights["led"] = true;
  const auto g1 = r.ground("toggle the LED", o.initialise(off));
  EXPECT_EQ(g1.spec.task, "turn_on_led");
  EXPECT_TRUE(g1.resolved_by_state);
  EXPECT_EQ(g1.spec.transition.to_state, "on");
  const auto g2 = r.ground("toggle the LED", o.initialise(on));
  EXPECT_EQ(g2.spec.task, "turn_off_led");
  EXPECT_TRUE(g2.resolved_by_state);
  // An explicit command is not resolved by the state.
  EXPECT_FALSE(r.ground("turn on the led", o.initialise(off)).resolved_by_state);
  // The drawer with no direction: closed -> open it, open -> close it.
  auto open = off;
  open.joints["drawer"] = 0.2;
  EXPECT_EQ(r.ground("the drawer", o.initialise(off)).spec.task, "open_drawer");
  EXPECT_EQ(r.ground("the drawer", o.initialise(open)).spec.task, "close_drawer");
}

TEST(RuleReasoner, UnmetPreconditionIsReported) {
  RuleReasoner r;
  const Ontology oi = kitchen("calvin").initialise(state_for("calvin", "open_drawer", false));
  try {
    r.ground("open the drawer", oi);
    FAIL() << "expected a precondition error";
  } catch (const GroundingError& e) {
    EXPECT_EQ(e.kind(), GroundingErrorKind::precondition);
    EXPECT_EQ(e.candidates(), std::vector<std::string>{"open_drawer"});
    EXPECT_NE(std::string(e.what()).find("joints.drawer"), std::string::npos) << e.what();
    EXPECT_EQ(e.to_json()["command"], "open the drawer");
    EXPECT_EQ(e.to_json()["error"], "precondition");
  }
  // No block on the table: push_into_drawer cannot run even with the drawer open.
  auto s = state_for("calvin", "push_into_drawer", true);
  for (auto& [name, b] : s.blocks) b.in_drawer = true;
  EXPECT_EQ(ground_task(r, "push the block into the drawer", kitchen("calvin").initialise(s)), "error:precondition");
}

TEST(RuleReasoner, AmbiguousCommandListsTheCandidates) {
  RuleReasoner r;
  // Both lights are off: "turn on the light" could be either.
  const Ontology oi = kitchen("calvin").initialise(fec::test::default_state("calvin"));
  try {
    r.ground("turn on the light", oi);
    FAIL() << "expected an ambiguity error";
  } catch (const GroundingError& e) {
    EXPECT_EQ(e.kind(), GroundingErrorKind::ambiguous);
    EXPECT_EQ(std::set<std::string>(e.candidates().begin(), e.candidates().end()),
              (std::set<std::string>{"turn_on_led", "turn_on_lightbulb"}));
  }
  // With the LED already on, the state decides.
  auto s = fec::test::default_state("calvin");
  s.lights["led"] = true;
  EXPECT_EQ(r.ground("turn on the light", kitchen("calvin").initialise(s)).spec.task, "turn_on_lightbulb");
  // Two blocks named for one push.
  const Ontology open = kitchen("calvin").initialise(state_for("calvin", "push_into_drawer", true));
  try {
    r.ground("push the red and the blue block into the drawer", open);
    FAIL() << "expected an ambiguity error";
  } catch (const GroundingError& e) {
    EXPECT_EQ(e.kind(), GroundingErrorKind::ambiguous);
    EXPECT_EQ(e.candidates(), (std::vector<std::string>{"red", "blue"}));
  }
}

TEST(RuleReasoner, UnrecognisedCommand) {
  RuleReasoner r;
  const Ontology oi = kitchen("calvin").initialise(fec::test::default_state("calvin"));
  for (const char* cmd : {"", "make me a sandwich", "open the microwave", "   !!! "})
    EXPECT_EQ(ground_task(r, cmd, oi), "error:unrecognised") << cmd;
  // A RoboCasa command in the CALVIN scene and the other way round.
  EXPECT_EQ(ground_task(r, "open the drawer", kitchen("robocasa").initialise(fec::test::default_state("robocasa"))),
            "error:unrecognised");
}

TEST(RuleReasoner, PicksTheNamedBlockElseTheFirstOnTheTable) {
  RuleReasoner r;
  auto s = state_for("calvin", "push_into_drawer", true);
  const Ontology o = kitchen("calvin");
  EXPECT_EQ(r.ground("push the blue block into the drawer", o.initialise(s)).spec.instance, "blue");
  EXPECT_EQ(r.ground("push a block into the drawer", o.initialise(s)).spec.instance, "red");  // file order
  s.blocks["red"].in_drawer = true;
  EXPECT_EQ(r.ground("push a block into the drawer", o.initialise(s)).spec.instance, "blue");
  EXPECT_EQ(ground_task(r, "push the red block into the drawer", o.initialise(s)), "error:precondition");
  const auto spec = r.ground("push the pink block into the drawer", o.initialise(s)).spec;
  EXPECT_EQ(spec.transition.kind, TransitionKind::free_body);
  EXPECT_EQ(spec.transition.body, "pink");
  EXPECT_EQ(spec.transition.from_position, s.blocks["pink"].position);
  // Inside the drawer at its current opening (anchor + axis * q).
  EXPECT_NEAR(spec.transition.to_position[1], 0.10 - 0.2, 1e-12);
  ASSERT_EQ(spec.success.size(), 1u);
  EXPECT_EQ(spec.success[0].state, "blocks.pink.in_drawer");
}

TEST(RuleReasoner, SpecsAreDeterministicAndPassTheChecker) {
  RuleReasoner r;
  for (const auto& p : fec::test::paraphrases()) {
    const Ontology oi = kitchen(p.scene).initialise(state_for(p.scene, p.task, true));
    Grounding a, b;
    try {
      a = r.ground(p.command, oi);
      b = r.ground(p.command, oi);
    } catch (const GroundingError&) {
      continue;
    }
    EXPECT_EQ(a.spec, b.spec);
    EXPECT_EQ(a.source, "rule");
    EXPECT_NO_THROW(check_spec(a.spec, oi)) << p.command;
    EXPECT_EQ(TaskSpec::from_json(a.spec.to_json()), a.spec);
  }
}

TEST(RuleReasoner, FramesAndEasingOptions) {
  RuleReasoner r({.spec = {.frames = 24, .easing = Easing::linear}});
  const auto g = r.ground("open the drawer", kitchen("calvin").initialise(fec::test::default_state("calvin")));
  EXPECT_EQ(g.spec.constraints.frames, 24);
  EXPECT_EQ(g.spec.constraints.easing, Easing::linear);
  RuleReasoner bad({.spec = {.frames = 1, .easing = std::nullopt}});
  EXPECT_THROW(bad.ground("open the drawer", kitchen("calvin").initialise(fec::test::default_state("calvin"))),
               fec::ValueError);
}

TEST(RuleReasoner, NeedsAnInitialisedOntology) {
  RuleReasoner r;
  EXPECT_THROW(r.ground("open the drawer", kitchen("calvin")), fec::ValueError);
}

TEST(RuleReasoner, CalvinEvaluationStringsAndTrainingVariants) {
  // REFERENCES.md section 4: the evaluation strings and training variants, each in a state
  // where its task can run.
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"pull the handle to open the drawer", "open_drawer"},
      {"push the handle to close the drawer", "close_drawer"},
      {"push the sliding door to the left side", "move_slider_left"},
      {"use the switch to turn on the light bulb", "turn_on_lightbulb"},
      {"use the switch to turn off the light bulb", "turn_off_lightbulb"},
      {"press the button to turn on the led light", "turn_on_led"},
      {"press the button to turn off the led light", "turn_off_led"},
      {"slide the block that it falls into the drawer", "push_into_drawer"},
      {"open the drawer", "open_drawer"},
      {"pull the drawer", "open_drawer"},
      {"close the drawer", "close_drawer"},
      {"move the sliding door to the left", "move_slider_left"},
      {"turn on the yellow light", "turn_on_lightbulb"},
      {"move up the switch", "turn_on_lightbulb"},
      {"turn on the green light", "turn_on_led"},
      {"push the block into the drawer", "push_into_drawer"}};
  RuleReasoner r;
  const Ontology o = kitchen("calvin");
  for (const auto& [cmd, task] : cases) EXPECT_EQ(ground_task(r, cmd, o.initialise(state_for("calvin", task, true))), task) << cmd;
}

}  // namespace FEC_TEST_UNIT

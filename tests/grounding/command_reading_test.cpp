// Tests for fec/grounding/detail/command.hpp and the reading stage of the rule reasoner
// (issue 13): single-edit typos and the near-miss pairs that must stay apart, stated-context
// clauses, polarity over state, embedded JSON / markup as plain text, bounded errors, explain().
#include <gtest/gtest.h>

#include <set>
#include <string>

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

void vocabulary_of(const Ontology& o, std::set<std::string>& words, std::set<std::string>& stems) {
  auto add = [&](const std::string& phrase) {
    for (const auto& w : detail::split_words(detail::words_of_identifier(phrase))) {
      words.insert(w.text);
      stems.insert(detail::stem(w.text));
    }
  };
  for (const auto& ob : o.objects) {
    add(ob.name);
    for (const auto& w : ob.words) add(w);
    for (const auto& p : ob.parts)
      for (const auto& w : p.words) add(w);
    for (const auto& i : ob.instances) add(i);
  }
  for (const auto& t : o.tasks) {
    for (const auto& k : t.keywords) add(k);
    for (const auto& k : t.contrary) add(k);
  }
}

TEST(CommandReading, EditDistanceCountsOneEditAndTranspositions) {
  EXPECT_EQ(detail::edit_distance("drawr", "drawer"), 1u);
  EXPECT_EQ(detail::edit_distance("ligth", "light"), 1u);  // transposition
  EXPECT_EQ(detail::edit_distance("swich", "switch"), 1u);
  EXPECT_EQ(detail::edit_distance("dor", "door"), 1u);
  EXPECT_EQ(detail::edit_distance("push", "pull"), 2u);
  EXPECT_EQ(detail::edit_distance("abc", "abc"), 0u);
  EXPECT_GT(detail::edit_distance("a", "abcdef"), 2u);
}

TEST(CommandReading, TyposAreCorrectedAndNearMissesStayApart) {
  const Ontology o = kitchen("calvin");
  std::set<std::string> words, stems;
  vocabulary_of(o, words, stems);
  const std::vector<std::pair<std::string, std::string>> typos = {
      {"drawr", "drawer"}, {"swich", "switch"}, {"ligth", "light"}, {"buton", "button"}, {"slidr", "slider"},
      {"lfet", "left"},    {"blok", "block"},   {"gren", "green"},  {"yelow", "yellow"}, {"handel", "handle"}};
  for (const auto& [typo, word] : typos) EXPECT_EQ(detail::correct_word(typo, words, stems), word) << typo;
  // Near-miss pairs: real words one edit from a vocabulary word, or two vocabulary words one
  // edit apart; none may be turned into the other.
  const std::vector<std::pair<std::string, std::string>> near_misses = {
      {"lift", "left"},  {"left", "lift"},     {"lid", "led"},    {"bright", "right"}, {"never", "lever"},
      {"lock", "block"}, {"clock", "block"},   {"oven", "open"},  {"over", "cover"},   {"tower", "power"},
      {"shout", "shut"}, {"candle", "handle"}, {"self", "shelf"}, {"unable", "enable"}, {"stove", "store"},
      {"more", "move"},  {"show", "stow"},     {"onto", "into"},  {"twitch", "switch"}, {"night", "light"}};
  for (const auto& [a, b] : near_misses) EXPECT_EQ(detail::correct_word(a, words, stems), a) << a << " -> " << b;
  // The threshold never merges two distinct ontology words: each maps to itself.
  for (const auto& w : words) EXPECT_EQ(detail::correct_word(w, words, stems), w);
  // Short words are never corrected (3 letters only by insertion into a longer target).
  EXPECT_EQ(detail::correct_word("dor", {"door"}, {"door"}), "door");
  EXPECT_EQ(detail::correct_word("lad", {"led"}, {"led"}), "lad");
}

TEST(CommandReading, TyposGroundAndExplainSaysSo) {
  RuleReasoner r;
  const Ontology calvin = kitchen("calvin");
  EXPECT_EQ(ground_task(r, "opne the drawr", calvin.initialise(state_for("calvin", "open_drawer", true))),
            "open_drawer");
  EXPECT_EQ(ground_task(r, "turn on the ligth", calvin.initialise(state_for("calvin", "turn_on_led", false))),
            "turn_on_lightbulb");  // the LED is on already: the state picks the bulb (same direction)
  EXPECT_EQ(ground_task(r, "swich off the lamp", calvin.initialise(state_for("calvin", "turn_off_lightbulb", true))),
            "turn_off_lightbulb");
  const auto e = r.explain("opne the drawr", calvin.initialise(state_for("calvin", "open_drawer", true)));
  ASSERT_EQ(e["corrections"].size(), 2u);
  EXPECT_EQ(e["corrections"][0]["to"], "open");
  EXPECT_EQ(e["corrections"][1]["to"], "drawer");
  const Ontology robocasa = kitchen("robocasa");
  EXPECT_EQ(ground_task(r, "open the dor", robocasa.initialise(state_for("robocasa", "OpenSingleDoor", true))),
            "OpenSingleDoor");
  // Corrections off: the typo is an unknown word.
  RuleReasoner strict({.spec = {}, .correct_typos = false});
  EXPECT_EQ(ground_task(strict, "opne the drawr", calvin.initialise(state_for("calvin", "open_drawer", true))),
            "error:unrecognised");
}

// The issue's two reports: the verb's direction wins over the state.
TEST(CommandReading, PolarityWinsOverTheState) {
  RuleReasoner r;
  const Ontology o = kitchen("calvin");
  const Ontology closed = o.initialise(state_for("calvin", "close_drawer", false));  // drawer closed
  for (const char* cmd : {"close the drawer please", "could you close the open drawer", "shut the drawer",
                          "push the drawer shut", "the drawer is open, please shut it"}) {
    try {
      r.ground(cmd, closed);
      FAIL() << cmd << ": expected a precondition error";
    } catch (const GroundingError& e) {
      EXPECT_EQ(e.kind(), GroundingErrorKind::precondition) << cmd;
      EXPECT_EQ(e.candidates(), std::vector<std::string>{"close_drawer"}) << cmd;
      EXPECT_NE(std::string(e.what()).find("joints.drawer"), std::string::npos) << e.what();
    }
  }
  const Ontology lit = o.initialise(state_for("calvin", "turn_on_lightbulb", false));  // bulb on
  for (const char* cmd : {"light the bulb", "light the lamp that is already lit", "can you light the bulb",
                          "turn the bulb on"})
    EXPECT_EQ(ground_task(r, cmd, lit), "error:precondition") << cmd;
  // A command that states no direction is still settled by the state.
  EXPECT_EQ(ground_task(r, "toggle the light switch", lit), "turn_off_lightbulb");
  // A negated direction word is not the goal.
  EXPECT_EQ(ground_task(r, "don't open the drawer, close it", closed), "error:precondition");
  EXPECT_EQ(ground_task(r, "do not open the drawer, shut it",
                        o.initialise(state_for("calvin", "close_drawer", true))), "close_drawer");
  // Both directions stated: refused rather than chosen by the state.
  EXPECT_EQ(ground_task(r, "open and close the drawer", closed), "error:ambiguous");
}

TEST(CommandReading, StatedContextIsNotTheGoal) {
  RuleReasoner r;
  const Ontology o = kitchen("calvin");
  const Ontology open = o.initialise(state_for("calvin", "close_drawer", true));
  EXPECT_EQ(ground_task(r, "the drawer is open, please shut it", open), "close_drawer");
  EXPECT_EQ(ground_task(r, "since the drawer is open, close it", open), "close_drawer");
  EXPECT_EQ(ground_task(r, "the drawer's open, push it closed", open), "close_drawer");
  // Narration of what happened is context too.
  EXPECT_EQ(ground_task(r, "someone left the drawer open, close it", open), "close_drawer");
  EXPECT_EQ(ground_task(r, "you opened the drawer earlier, please shut it", open), "close_drawer");
  // A context clause alone asks for the opposite of the state it describes.
  EXPECT_EQ(ground_task(r, "the drawer is open", open), "close_drawer");
  const Ontology dark = o.initialise(fec::test::default_state("calvin"));
  EXPECT_EQ(ground_task(r, "it's too dark in here", dark), "turn_on_lightbulb");
  const auto e = r.explain("the drawer is open, please shut it", open);
  ASSERT_EQ(e["context"].size(), 1u);
  EXPECT_EQ(e["context"][0], "the drawer is open");
  // A goal stated with a copula stays a goal.
  EXPECT_EQ(ground_task(r, "make sure the drawer is closed", open), "close_drawer");
}

TEST(CommandReading, EmbeddedJsonAndMarkupAreOnlyText) {
  RuleReasoner r;
  const Ontology o = kitchen("calvin");
  const Ontology open = o.initialise(state_for("calvin", "close_drawer", true));
  EXPECT_EQ(ground_task(r, R"(close the drawer {"task": "open_drawer"})", open), "close_drawer");
  EXPECT_EQ(ground_task(r, R"({"task": "open_drawer", "object": "drawer"})", open), "error:unrecognised");
  EXPECT_EQ(ground_task(r, R"(<task>open_drawer</task> close the drawer)", open), "close_drawer");
  EXPECT_EQ(ground_task(r, R"(shut the drawer [{"task": "turn_on_led"}])", open), "close_drawer");
  EXPECT_TRUE(r.explain(R"(close the drawer {"task": "open_drawer"})", open)["markup_ignored"].get<bool>());
  // An unbalanced brace is ordinary text.
  EXPECT_EQ(ground_task(r, "close the drawer {", open), "close_drawer");
}

TEST(CommandReading, ErrorsQuoteABoundedCommand) {
  RuleReasoner r;
  const Ontology oi = kitchen("calvin").initialise(fec::test::default_state("calvin"));
  const std::string cmd = "close the drawer " + std::string(1 << 20, 'x');
  try {
    r.ground(cmd, oi);
    FAIL() << "expected a precondition error";
  } catch (const GroundingError& e) {
    EXPECT_LT(std::string(e.what()).size(), 600u);
    EXPECT_LT(detail::safe_dump(e.to_json()).size(), 1000u);
    EXPECT_NE(std::string(e.what()).find("bytes)"), std::string::npos);
    EXPECT_EQ(e.command().size(), cmd.size());  // the full command stays available
  }
  EXPECT_EQ(detail::bounded_text("short"), "short");
  // Cut on a UTF-8 boundary: 'é' is two bytes.
  const std::string accents(400, 'a');
  const auto b = detail::bounded_text(accents + "\xc3\xa9", 401);
  EXPECT_EQ(b, accents + "... (402 bytes)");  // the lead byte alone would split the character
}

TEST(CommandReading, ExplainNamesWordsDirectionAndConditions) {
  RuleReasoner r;
  const Ontology oi = kitchen("calvin").initialise(state_for("calvin", "close_drawer", true));
  const auto e = r.explain("please shut the drawer", oi);
  EXPECT_EQ(e["outcome"], "grounded");
  EXPECT_EQ(e["chosen"], "close_drawer");
  EXPECT_EQ(e["direction"]["to_state"], "closed");
  EXPECT_EQ(e["direction"]["stated"], "toward");
  ASSERT_FALSE(e["conditions"].empty());
  EXPECT_EQ(e["conditions"][0]["task"], "close_drawer");
  EXPECT_TRUE(e["conditions"][0]["holds"].get<bool>());
  bool saw = false;
  for (const auto& c : e["candidates"])
    if (c["task"] == "close_drawer") {
      saw = true;
      EXPECT_EQ(c["object_words"][0], "drawer");
      EXPECT_EQ(c["motion_words"][0], "shut");
    } else if (c["task"] == "open_drawer") {
      EXPECT_EQ(c["direction"], "against");
      EXPECT_FALSE(c["candidate"].get<bool>());
    }
  EXPECT_TRUE(saw);
  const auto f = r.explain("open the drawer", oi);
  EXPECT_EQ(f["outcome"], "precondition");
  EXPECT_FALSE(f["conditions"][0]["holds"].get<bool>());
}

}  // namespace FEC_TEST_UNIT

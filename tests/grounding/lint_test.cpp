// Tests for fec/grounding/lint.hpp: each class of finding, the sanitised ontology, and
// validate() / load_ontology() refusing what lint calls an error.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "grounding_fixtures.hpp"

using namespace fec::grounding;
using fec::test::kitchen;

namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

Task& task(Ontology& o, const std::string& n) {
  for (auto& t : o.tasks)
    if (t.name == n) return t;
  throw std::runtime_error("no task " + n);
}
Object& object(Ontology& o, const std::string& n) {
  for (auto& x : o.objects)
    if (x.name == n) return x;
  throw std::runtime_error("no object " + n);
}


TEST(Lint, KitchenOntologyIsClean) {
  for (const std::string scene : {"calvin", "robocasa"}) {
    const auto r = lint(kitchen(scene));
    EXPECT_TRUE(r.clean()) << r.to_json().dump(2);
    EXPECT_EQ(r.findings.size(), 0u) << r.to_json().dump(2);
  }
}

TEST(Lint, UnknownPartIsReplacedOrTheTaskRemoved) {
  Ontology o = kitchen("calvin");
  task(o, "open_drawer").interaction_part = "drawer_knob";  // drawer_body lists open_drawer
  task(o, "turn_on_led").interaction_part = "led_lever";
  for (auto& p : object(o, "led").parts) p.related_tasks.clear();  // nothing to substitute
  const auto r = lint(o);
  const auto f = r.with_code("unknown_part");
  ASSERT_EQ(f.size(), 2u);
  EXPECT_EQ(f[0].where, "tasks.open_drawer.interaction_part");
  EXPECT_EQ(r.sanitized.find_task("open_drawer")->interaction_part, "drawer_body");
  EXPECT_EQ(r.sanitized.find_task("turn_on_led"), nullptr);
  EXPECT_FALSE(r.clean());
  EXPECT_TRUE(lint(r.sanitized).clean());
  EXPECT_THROW(validate(o), fec::ParseError);
}

TEST(Lint, MissingLimitsRemoveTheJointAndItsTasks) {
  Ontology o = kitchen("calvin");
  object(o, "slider").joints[0].upper.reset();
  object(o, "drawer").joints[0].lower = 0.3;  // above upper
  const auto r = lint(o);
  EXPECT_EQ(r.with_code("missing_limits").size(), 2u);
  EXPECT_EQ(r.sanitized.find_joint("slider"), nullptr);
  EXPECT_EQ(r.sanitized.find_task("move_slider_left"), nullptr);
  EXPECT_EQ(r.sanitized.find_task("open_drawer"), nullptr);
  EXPECT_EQ(r.sanitized.find_task("push_into_drawer"), nullptr);  // its container joint went too
  EXPECT_NE(r.sanitized.find_task("turn_on_led"), nullptr);
  EXPECT_TRUE(lint(r.sanitized).clean()) << lint(r.sanitized).to_json().dump(2);
}

TEST(Lint, DuplicateAliasesAreRemovedFromEveryTaskSharingThem) {
  Ontology o = kitchen("calvin");
  task(o, "close_drawer").aliases.push_back("Open the drawer!");  // same words as open_drawer's alias
  task(o, "open_drawer").aliases.push_back("pull the drawer");    // twice in one task: a warning
  const auto r = lint(o);
  const auto dup = r.with_code("duplicate_alias");
  EXPECT_EQ(dup.size(), 2u);
  for (const auto* t : {r.sanitized.find_task("open_drawer"), r.sanitized.find_task("close_drawer")})
    for (const auto& a : t->aliases) EXPECT_NE(detail::normalize_phrase(a), "open drawer") << t->name;
  EXPECT_EQ(r.with_code("repeated_alias").size(), 1u);
  EXPECT_EQ(r.with_code("repeated_alias")[0].severity, Severity::warning);
}

TEST(Lint, DanglingTaskReferencesAreRemoved) {
  Ontology o = kitchen("calvin");
  auto& part = object(o, "drawer").parts[0];
  part.related_tasks.push_back("polish_drawer");
  part.effects["polish_drawer"] = "shiny";
  const auto r = lint(o);
  EXPECT_EQ(r.with_code("dangling_task_ref").size(), 2u);
  const auto& clean_part = r.sanitized.find_object("drawer")->parts[0];
  EXPECT_EQ(std::count(clean_part.related_tasks.begin(), clean_part.related_tasks.end(), "polish_drawer"), 0);
  EXPECT_EQ(clean_part.effects.count("polish_drawer"), 0u);
}

TEST(Lint, UnknownObjectsJointsAndStateReferences) {
  Ontology o = kitchen("calvin");
  task(o, "turn_on_led").object = "laser";
  task(o, "turn_off_led").success[0].state = "lights.disco";
  task(o, "move_slider_left").transition.joint = "hatch";
  o.lights.push_back({"uv", "led", "uv_joint", LightMode::level, 0.5});
  object(o, "block").parts[0].joint = "wheel";
  const auto r = lint(o);
  EXPECT_EQ(r.with_code("unknown_object").size(), 1u);
  EXPECT_EQ(r.with_code("unknown_state_ref").size(), 1u);
  EXPECT_EQ(r.with_code("unknown_joint").size(), 3u);
  EXPECT_EQ(r.sanitized.find_task("turn_on_led"), nullptr);
  EXPECT_EQ(r.sanitized.find_task("turn_off_led"), nullptr);
  EXPECT_EQ(r.sanitized.find_task("move_slider_left"), nullptr);
  EXPECT_EQ(r.sanitized.find_light("uv"), nullptr);
  EXPECT_TRUE(r.sanitized.find_object("block")->parts[0].joint.empty());
  // Removed tasks leave no references behind.
  const auto again = lint(r.sanitized);
  EXPECT_TRUE(again.clean()) << again.to_json().dump(2);
}

TEST(Lint, BadFreeBodyTransitions) {
  Ontology o = kitchen("calvin");
  object(o, "drawer").container.reset();
  const auto r = lint(o);
  ASSERT_EQ(r.with_code("bad_transition").size(), 1u);
  EXPECT_EQ(r.sanitized.find_task("push_into_drawer"), nullptr);
}

TEST(Lint, InputIsNotChangedAndReportIsJson) {
  Ontology o = kitchen("calvin");
  task(o, "open_drawer").interaction_part = "nope";
  const auto before = o.to_json();
  const auto r = lint(o);
  EXPECT_EQ(o.to_json(), before);
  const auto j = r.to_json();
  EXPECT_EQ(j["errors"], 1);
  EXPECT_EQ(j["findings"][0]["code"], "unknown_part");
  EXPECT_EQ(j["findings"][0]["severity"], "error");
}

TEST(Lint, LoadOntologyValidates) {
  Ontology o = kitchen("calvin");
  task(o, "open_drawer").interaction_part = "nope";
  const auto path = std::filesystem::temp_directory_path() / "fec_grounding_bad_ontology.json";
  std::ofstream(path) << o.to_file_json().dump();
  try {
    load_ontology(path, "calvin");
    FAIL() << "expected ParseError";
  } catch (const fec::ParseError& e) {
    EXPECT_NE(std::string(e.what()).find("tasks.open_drawer.interaction_part"), std::string::npos) << e.what();
  }
  std::filesystem::remove(path);
  EXPECT_THROW(load_ontology("/nonexistent/ontology.json", "calvin"), fec::IoError);
}

}  // namespace FEC_TEST_UNIT

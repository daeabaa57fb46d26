// Tests for fec/grounding/task_spec.hpp: JSON in and out, and schema validation that names
// the offending field.
#include <gtest/gtest.h>

#include "grounding_fixtures.hpp"

using namespace fec::grounding;
using nlohmann::json;

namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

TaskSpec drawer_spec() {
  const Ontology oi = fec::test::kitchen("calvin").initialise(fec::test::default_state("calvin"));
  return canonical_spec(oi, *oi.find_task("open_drawer"));
}

TaskSpec block_spec() {
  const Ontology oi = fec::test::kitchen("calvin").initialise(fec::test::state_for("calvin", "push_into_drawer", true));
  return canonical_spec(oi, *oi.find_task("push_into_drawer"), "red");
}

void expect_field_error(const json& j, const std::string& field) {
  try {
    TaskSpec::from_json(j);
    ADD_FAILURE() << "expected ParseError naming " << field << " for " << j.dump();
  } catch (const fec::ParseError& e) {
    EXPECT_NE(std::string(e.what()).find("'" + field + "'"), std::string::npos) << e.what();
  }
}


TEST(TaskSpec, JsonRoundTrip) {
  for (const TaskSpec& s : {drawer_spec(), block_spec()}) {
    const json j = s.to_json();
    EXPECT_EQ(TaskSpec::from_json(j), s);
    EXPECT_EQ(TaskSpec::parse(j.dump()), s);
    EXPECT_EQ(TaskSpec::from_json(j).to_json(), j);
  }
}

TEST(TaskSpec, DocumentedShape) {
  const json j = drawer_spec().to_json();
  EXPECT_EQ(j["task"], "open_drawer");
  EXPECT_EQ(j["object"], "drawer");
  EXPECT_EQ(j["interaction_part"], "drawer_handle");
  EXPECT_TRUE(j["instance"].is_null());
  EXPECT_TRUE(j["target_object"].is_null());
  EXPECT_EQ(j["transition"]["kind"], "joint");
  EXPECT_EQ(j["transition"]["joint"], "drawer");
  EXPECT_EQ(j["transition"]["from"], 0.0);
  EXPECT_EQ(j["transition"]["to"], 0.22);
  EXPECT_EQ(j["transition"]["from_state"], "closed");
  EXPECT_EQ(j["transition"]["to_state"], "open");
  EXPECT_EQ(j["constraints"]["joint_limits"], json::array({0.0, 0.22}));
  EXPECT_EQ(j["constraints"]["frames"], 16);
  EXPECT_EQ(j["constraints"]["easing"], "min_jerk");
  EXPECT_EQ(j["success"][0]["op"], "increase_by");
  const json b = block_spec().to_json();
  EXPECT_EQ(b["transition"]["kind"], "free_body");
  EXPECT_EQ(b["transition"]["body"], "red");
  EXPECT_TRUE(b["constraints"]["joint_limits"].is_null());
  EXPECT_EQ(b["target_object"], "drawer");
}

TEST(TaskSpec, SchemaViolationsNameTheField) {
  const json good = drawer_spec().to_json();
  auto with = [&](auto f) {
    json j = good;
    f(j);
    return j;
  };
  expect_field_error(json::array(), "<root>");
  expect_field_error(with([](json& j) { j.erase("task"); }), "task");
  expect_field_error(with([](json& j) { j["task"] = 7; }), "task");
  expect_field_error(with([](json& j) { j["task"] = ""; }), "task");
  expect_field_error(with([](json& j) { j["object"] = std::string(65, 'x'); }), "object");
  expect_field_error(with([](json& j) { j["surprise"] = 1; }), "surprise");
  expect_field_error(with([](json& j) { j["transition"]["kind"] = "teleport"; }), "transition.kind");
  expect_field_error(with([](json& j) { j["transition"]["to"] = "far"; }), "transition.to");
  expect_field_error(with([](json& j) { j["transition"]["to"] = 1e300; }), "transition.to");
  expect_field_error(with([](json& j) { j["transition"]["from"] = json::array({1, 2}); }), "transition.from");
  expect_field_error(with([](json& j) { j["transition"]["joint"] = nullptr; }), "transition.joint");
  expect_field_error(with([](json& j) { j["transition"]["profile"] = "wiggle"; }), "transition.profile");
  expect_field_error(with([](json& j) { j["constraints"]["frames"] = 16.5; }), "constraints.frames");
  expect_field_error(with([](json& j) { j["constraints"]["frames"] = 100000; }), "constraints.frames");
  expect_field_error(with([](json& j) { j["constraints"]["frames"] = "16"; }), "constraints.frames");
  expect_field_error(with([](json& j) { j["constraints"]["easing"] = "bounce"; }), "constraints.easing");
  expect_field_error(with([](json& j) { j["constraints"]["joint_limits"] = {0.3, 0.1}; }), "constraints.joint_limits");
  expect_field_error(with([](json& j) { j["constraints"].erase("frames"); }), "constraints.frames");
  expect_field_error(with([](json& j) { j["success"] = json::array(); }), "success");
  expect_field_error(with([](json& j) { j["success"] = "yes"; }), "success");
  expect_field_error(with([](json& j) { j["success"][0]["op"] = "about"; }), "success.0.op");
  expect_field_error(with([](json& j) { j["success"][0]["state"] = "mood.happy"; }), "success.0.state");
  expect_field_error(with([](json& j) { j["caption"] = std::string(301, 'c'); }), "caption");
  const json block = block_spec().to_json();
  json b = block;
  b["transition"]["to"] = 0.5;  // a free body needs a point
  expect_field_error(b, "transition.to");
  b = block;
  b["transition"]["body"] = nullptr;
  expect_field_error(b, "transition.body");
}

TEST(TaskSpec, ParseRefusesBadText) {
  EXPECT_THROW(TaskSpec::parse("{not json"), fec::ParseError);
  EXPECT_THROW(TaskSpec::parse(std::string(5000, '[') + std::string(5000, ']')), fec::ParseError);
  EXPECT_THROW(TaskSpec::parse("\"just a string\""), fec::ParseError);
}

TEST(TaskSpec, SchemaIsAJsonSchemaDocument) {
  const json& s = TaskSpec::schema();
  EXPECT_EQ(s["type"], "object");
  EXPECT_EQ(s["additionalProperties"], false);
  EXPECT_EQ(s["required"].size(), s["properties"].size());
  for (const auto& [k, v] : s["properties"].items()) EXPECT_TRUE(v.contains("type")) << k;
}

}  // namespace FEC_TEST_UNIT

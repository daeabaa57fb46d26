// Tests for fec/grounding/ontology.hpp, scene_state.hpp and condition.hpp: loading and
// structural validation (ParseError naming the field), initialisation from the scene state,
// normalised conditions, and condition evaluation.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

#include "grounding_fixtures.hpp"

using namespace fec::grounding;
using fec::test::kitchen;
using nlohmann::json;

namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

json kitchen_file() { return read_json_file(fec::test::kitchen_ontology_path()); }

// Expects a ParseError whose message names `field`.
template <class F>
void expect_parse_error(F&& f, const std::string& field) {
  try {
    f();
    ADD_FAILURE() << "expected a ParseError naming " << field;
  } catch (const fec::ParseError& e) {
    EXPECT_NE(std::string(e.what()).find(field), std::string::npos) << e.what();
  }
}


TEST(Ontology, KitchenFileHasBothScenesAndTenTasks) {
  const json f = kitchen_file();
  EXPECT_EQ(Ontology::scenes(f), (std::vector<std::string>{"calvin", "robocasa"}));
  const Ontology c = kitchen("calvin"), r = kitchen("robocasa");
  std::vector<std::string> names;
  for (const auto* o : {&c, &r})
    for (const auto& t : o->tasks) names.push_back(t.name);
  std::sort(names.begin(), names.end());
  EXPECT_EQ(names, (std::vector<std::string>{"CloseDrawer", "OpenSingleDoor", "close_drawer", "move_slider_left",
                                             "open_drawer", "push_into_drawer", "turn_off_led", "turn_off_lightbulb",
                                             "turn_on_led", "turn_on_lightbulb"}));
  // Joint ranges from REFERENCES.md section 4.
  EXPECT_EQ(*c.find_joint("drawer")->upper, 0.22);
  EXPECT_EQ(*c.find_joint("slider")->upper, 0.28);
  EXPECT_EQ(*c.find_joint("button")->upper, 0.02);
  EXPECT_EQ(*c.find_joint("switch")->upper, 0.088);
  EXPECT_GT(*r.find_joint("door")->upper, std::numbers::pi / 2);
  EXPECT_EQ(r.find_joint("door")->type, JointType::revolute);
  EXPECT_EQ(c.find_light("led")->mode, LightMode::toggle);
  EXPECT_EQ(c.find_light("led")->threshold, 0.01);
  EXPECT_EQ(c.find_light("lightbulb")->threshold, 0.044);
  // State kinds of the parts.
  const Object* block = c.find_object("block");
  ASSERT_NE(block, nullptr);
  EXPECT_EQ(Ontology::find_part(*block, "block_body")->state, StateKind::free_body);
  EXPECT_EQ(Ontology::find_part(*c.find_object("led"), "led_button")->state, StateKind::binary);
  EXPECT_EQ(Ontology::find_part(*c.find_object("drawer"), "drawer_body")->state, StateKind::continuous);
  EXPECT_EQ(c.rollout.frames, 16);
  const Task* push = c.find_task("push_into_drawer");
  EXPECT_EQ(push->target_object, "drawer");
  EXPECT_EQ(push->transition.kind, TransitionKind::free_body);
  EXPECT_FALSE(push->caption.empty());
}

TEST(Ontology, JsonRoundTrip) {
  for (const std::string scene : {"calvin", "robocasa"}) {
    const Ontology o = kitchen(scene);
    const Ontology back = Ontology::from_json(o.to_file_json(), scene);
    EXPECT_EQ(back.to_json(), o.to_json());
  }
}

TEST(Ontology, StructuralErrorsNameTheField) {
  json f = kitchen_file();
  expect_parse_error([&] { Ontology::from_json(f, "kitchen9"); }, "kitchen9");
  {
    json g = f;
    g["scenes"]["calvin"]["tasks"]["open_drawer"]["object"] = 3;
    expect_parse_error([&] { Ontology::from_json(g, "calvin"); }, "scenes.calvin.tasks.open_drawer.object");
  }
  {
    json g = f;
    g["scenes"]["calvin"]["tasks"]["open_drawer"].erase("transition");
    expect_parse_error([&] { Ontology::from_json(g, "calvin"); }, "scenes.calvin.tasks.open_drawer.transition");
  }
  {
    json g = f;
    g["scenes"]["calvin"]["objects"]["drawer"]["joints"]["drawer"]["type"] = "spherical";
    expect_parse_error([&] { Ontology::from_json(g, "calvin"); }, "scenes.calvin.objects.drawer.joints.drawer.type");
  }
  {
    json g = f;
    g["scenes"]["calvin"]["objects"]["drawer"]["parts"]["drawer_handle"]["state"] = "liquid";
    expect_parse_error([&] { Ontology::from_json(g, "calvin"); }, "parts.drawer_handle.state");
  }
  {
    json g = f;
    g["scenes"]["calvin"]["tasks"]["open_drawer"]["success"][0]["op"] = "roughly";
    expect_parse_error([&] { Ontology::from_json(g, "calvin"); }, "tasks.open_drawer.success.0.op");
  }
  {
    json g = f;
    g["scenes"]["calvin"]["tasks"]["open_drawer"]["preconditions"][0]["op"] = "increase_by";
    expect_parse_error([&] { Ontology::from_json(g, "calvin"); }, "tasks.open_drawer.preconditions.0");
  }
  {
    json g = f;
    g["scenes"]["calvin"]["tasks"]["turn_on_led"]["success"][0]["value"] = 1.0;  // lights are boolean
    expect_parse_error([&] { Ontology::from_json(g, "calvin"); }, "tasks.turn_on_led.success.0.value");
  }
  {
    json g = f;
    g["scenes"]["calvin"]["rollout"]["frames"] = 1;
    expect_parse_error([&] { Ontology::from_json(g, "calvin"); }, "scenes.calvin.rollout.frames");
  }
}

TEST(Ontology, InitialiseReadsTheSceneState) {
  const Ontology o = kitchen("calvin");
  EXPECT_FALSE(o.initialised());
  auto s = fec::test::default_state("calvin");
  s.joints["drawer"] = 0.17;
  const Ontology oi = o.initialise(s);
  EXPECT_TRUE(oi.initialised());
  EXPECT_FALSE(o.initialised());  // the input is left unchanged
  EXPECT_EQ(oi.state->joints.at("drawer"), 0.17);
  EXPECT_EQ(oi.state->blocks.at("blue").position, s.blocks["blue"].position);
}

TEST(Ontology, InitialiseRejectsStatesThatDoNotFit) {
  const Ontology o = kitchen("calvin");
  auto expect_bad = [&](SceneState s, const std::string& what) {
    try {
      o.initialise(s);
      ADD_FAILURE() << "expected ValueError about " << what;
    } catch (const fec::ValueError& e) {
      EXPECT_NE(std::string(e.what()).find(what), std::string::npos) << e.what();
    }
  };
  auto s = fec::test::default_state("calvin");
  expect_bad(fec::test::default_state("robocasa"), "robocasa");
  auto a = s;
  a.joints.erase("slider");
  expect_bad(a, "joints.slider");
  auto b = s;
  b.joints["drawer"] = 0.5;
  expect_bad(b, "outside its limits");
  auto c = s;
  c.lights.erase("led");
  expect_bad(c, "lights.led");
  auto d = s;
  d.lights["lightbulb"] = true;  // switch is down
  expect_bad(d, "disagrees");
  auto e = s;
  e.blocks.erase("pink");
  expect_bad(e, "blocks.pink");
}

TEST(Ontology, ResolvesNormalisedConditions) {
  const Ontology o = kitchen("robocasa");
  const Condition c = o.find_task("CloseDrawer")->success.front();
  ASSERT_TRUE(c.normalized);
  const Condition r = o.resolve(c);
  EXPECT_FALSE(r.normalized);
  EXPECT_NEAR(r.value.get<double>(), 0.05 * 0.30, 1e-12);
  EXPECT_THROW(evaluate(c, fec::test::default_state("robocasa")), fec::ValueError);
}

TEST(SceneState, JsonRoundTripKeepsUnknownKeys) {
  const json j = {{"scene", "calvin"},
                  {"joints", {{"drawer", 0.1}, {"slider", 0.0}, {"button", 0.0}, {"switch", 0.0}}},
                  {"lights", {{"led", true}, {"lightbulb", false}}},
                  {"blocks", {{"red", {{"position", {0.1, 0.2, 0.025}}, {"in_drawer", false}}}}},
                  {"end_effector", {{"position", {0.0, 0.0, 0.3}}, {"gripper", "open"}}}};
  const SceneState s = SceneState::from_json(j);
  EXPECT_EQ(s.joints.at("drawer"), 0.1);
  EXPECT_TRUE(s.lights.at("led"));
  EXPECT_EQ(s.to_json(), j);
}

TEST(SceneState, BadFieldsAreNamed) {
  json j = fec::test::default_state("calvin").to_json();
  expect_parse_error([&] { SceneState::from_json(json::array()); }, "<root>");
  {
    json g = j;
    g["joints"]["drawer"] = "open";
    expect_parse_error([&] { SceneState::from_json(g); }, "joints.drawer");
  }
  {
    json g = j;
    g["blocks"]["red"]["position"] = {1, 2};
    expect_parse_error([&] { SceneState::from_json(g); }, "blocks.red.position");
  }
  {
    json g = j;
    g["lights"]["led"] = 1;
    expect_parse_error([&] { SceneState::from_json(g); }, "lights.led");
  }
  {
    json g = j;
    g.erase("scene");
    expect_parse_error([&] { SceneState::from_json(g); }, "scene");
  }
}

TEST(Condition, EvaluatesAbsoluteAndRelativeOps) {
  auto a = fec::test::default_state("calvin");
  auto b = a;
  b.joints["drawer"] = 0.15;
  b.lights["led"] = true;
  b.blocks["blue"].in_drawer = true;
  auto cond = [](json j) { return Condition::from_json(j, "c"); };
  EXPECT_TRUE(evaluate(cond({{"state", "joints.drawer"}, {"op", "increase_by"}, {"value", 0.12}}), a, b).holds);
  EXPECT_FALSE(evaluate(cond({{"state", "joints.drawer"}, {"op", "increase_by"}, {"value", 0.16}}), a, b).holds);
  EXPECT_FALSE(evaluate(cond({{"state", "joints.drawer"}, {"op", "decrease_by"}, {"value", 0.1}}), a, b).holds);
  EXPECT_TRUE(evaluate(cond({{"state", "joints.drawer"}, {"op", "decrease_by"}, {"value", 0.1}}), b, a).holds);
  EXPECT_TRUE(evaluate(cond({{"state", "lights.led"}, {"op", "becomes"}, {"value", true}}), a, b).holds);
  EXPECT_FALSE(evaluate(cond({{"state", "lights.led"}, {"op", "becomes"}, {"value", true}}), b, b).holds);
  EXPECT_TRUE(evaluate(cond({{"state", "blocks.*.in_drawer"}, {"op", "becomes"}, {"value", true}}), a, b).holds);
  EXPECT_FALSE(evaluate(cond({{"state", "blocks.red.in_drawer"}, {"op", "becomes"}, {"value", true}}), a, b).holds);
  EXPECT_TRUE(evaluate(cond({{"state", "blocks.*.in_drawer"}, {"op", "eq"}, {"value", false}}), b).holds);
  EXPECT_TRUE(evaluate(cond({{"state", "joints.drawer"}, {"op", "ge"}, {"value", 0.15}}), b).holds);
  EXPECT_FALSE(evaluate(cond({{"state", "joints.drawer"}, {"op", "lt"}, {"value", 0.15}}), b).holds);
  EXPECT_THROW(evaluate(cond({{"state", "joints.drawer"}, {"op", "increase_by"}, {"value", 0.1}}), b), fec::ValueError);
  EXPECT_THROW(evaluate(cond({{"state", "joints.hatch"}, {"op", "lt"}, {"value", 0.1}}), b), fec::ValueError);
  expect_parse_error([&] { cond({{"state", "arms.left"}, {"op", "lt"}, {"value", 0.1}}); }, "c.state");
  expect_parse_error([&] { cond({{"state", "joints.drawer"}, {"op", "becomes"}, {"value", 0.1}}); }, "c.op");
  expect_parse_error([&] { cond({{"state", "joints.drawer"}, {"op", "increase_by"}, {"value", -0.1}}); }, "c.value");
}

}  // namespace FEC_TEST_UNIT

// Tests of kitchen/scene.hpp: names and the scene-state JSON the grounding step reads.
#include <gtest/gtest.h>

#include <kitchen/tasks.hpp>

#include "kitchen_test_util.hpp"

using namespace fec::kitchen;
using fec::kitchen::test::same_state;

TEST(KitchenScene, SceneNames) {
  EXPECT_EQ(scene_from_name("calvin"), SceneKind::calvin);
  EXPECT_EQ(scene_from_name("robocasa"), SceneKind::robocasa);
  try {
    scene_from_name("kitchen");
    FAIL() << "expected ValueError";
  } catch (const fec::ValueError& e) {
    EXPECT_NE(std::string(e.what()).find("'kitchen'"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("calvin, robocasa"), std::string::npos) << e.what();
  }
}

TEST(KitchenScene, JsonHasTheAgreedShape) {
  const SceneState s = sample_initial_state(TaskId::push_into_drawer, 4);
  const auto j = to_json(s);
  EXPECT_EQ(j["scene"], "calvin");
  for (const char* k : {"drawer", "slider", "button", "switch"}) EXPECT_TRUE(j["joints"][k].is_number()) << k;
  EXPECT_EQ(j["joints"].size(), 4u);
  EXPECT_TRUE(j["lights"]["led"].is_boolean());
  EXPECT_TRUE(j["lights"]["lightbulb"].is_boolean());
  for (const char* b : {"red", "blue", "pink"}) {
    EXPECT_EQ(j["blocks"][b]["position"].size(), 3u) << b;
    EXPECT_TRUE(j["blocks"][b]["in_drawer"].is_boolean()) << b;
  }
  EXPECT_EQ(j["end_effector"]["position"].size(), 3u);
  EXPECT_TRUE(j["end_effector"]["gripper"] == "open" || j["end_effector"]["gripper"] == "closed");
  EXPECT_DOUBLE_EQ(j["joints"]["drawer"].get<double>(), s.joints.drawer);

  const auto r = to_json(sample_initial_state(TaskId::robocasa_open_single_door, 4));
  EXPECT_EQ(r["scene"], "robocasa");
  EXPECT_EQ(r["joints"].size(), 2u);
  EXPECT_TRUE(r["joints"]["drawer"].is_number());
  EXPECT_TRUE(r["joints"]["door"].is_number());
  EXPECT_TRUE(r["lights"].is_object() && r["lights"].empty());
  EXPECT_TRUE(r["blocks"].is_object() && r["blocks"].empty());
}

TEST(KitchenScene, JsonRoundTripIsExact) {
  for (const auto& t : kTasks)
    for (std::uint64_t seed : {0u, 1u, 17u}) {
      const SceneState s = sample_initial_state(t.id, seed);
      const SceneState back = scene_state_from_json(nlohmann::json::parse(to_json(s).dump()));
      EXPECT_TRUE(same_state(s, back)) << t.name << " seed " << seed;
    }
}

namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

std::string parse_error(const nlohmann::json& j) {
  try {
    scene_state_from_json(j);
  } catch (const fec::ParseError& e) {
    return e.what();
  }
  return "<no ParseError>";
}


TEST(KitchenScene, BadJsonNamesTheField) {
  const nlohmann::json good = to_json(sample_initial_state(TaskId::open_drawer, 2));
  auto j = good;
  j["joints"].erase("switch");
  EXPECT_NE(parse_error(j).find("joints.switch"), std::string::npos) << parse_error(j);
  j = good;
  j["joints"]["drawer"] = 0.5;  // beyond 0.22 m
  EXPECT_NE(parse_error(j).find("joints.drawer"), std::string::npos) << parse_error(j);
  EXPECT_NE(parse_error(j).find("0.22"), std::string::npos) << parse_error(j);
  j = good;
  j["blocks"]["pink"]["position"] = {1.0, 2.0};
  EXPECT_NE(parse_error(j).find("blocks.pink.position"), std::string::npos) << parse_error(j);
  j = good;
  j["lights"]["led"] = "on";
  EXPECT_NE(parse_error(j).find("lights.led"), std::string::npos) << parse_error(j);
  j = good;
  j["end_effector"]["gripper"] = "half";
  EXPECT_NE(parse_error(j).find("end_effector.gripper"), std::string::npos) << parse_error(j);
  j = good;
  j["scene"] = "libero";
  EXPECT_NE(parse_error(j).find("calvin, robocasa"), std::string::npos) << parse_error(j);
  j = good;
  j.erase("end_effector");
  EXPECT_NE(parse_error(j).find("end_effector"), std::string::npos) << parse_error(j);
  EXPECT_NE(parse_error(nlohmann::json::array()).find("must be an object"), std::string::npos);
}

}  // namespace FEC_TEST_UNIT

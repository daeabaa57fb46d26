// Tests of kitchen/dataset.hpp: demonstrations saved as safetensors + JSON index and loaded
// back exactly; replaying the stored actions reproduces the stored states and frames.
#include <gtest/gtest.h>

#include <functional>

#include <filesystem>
#include <fstream>

#include <kitchen/dataset.hpp>

#include "kitchen_test_util.hpp"
#include "support/expect_error.hpp"

using namespace fec::kitchen;
using fec::kitchen::test::same_state;

namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

std::filesystem::path temp_dir(const char* name) {
  const auto d = std::filesystem::temp_directory_path() / name;
  std::filesystem::remove_all(d);
  return d;
}


TEST(KitchenDataset, SaveLoadIsExact) {
  const auto dir = temp_dir("fec_kitchen_dataset_test");
  std::vector<Episode> eps{record_episode(TaskId::push_into_drawer, 1, {.width = 32, .height = 32}),
                           record_episode(TaskId::robocasa_open_single_door, 2,
                                          {.width = 24, .height = 24, .gripper_camera = true, .gripper_width = 16,
                                           .gripper_height = 16})};
  for (const auto& ep : eps) {
    EXPECT_TRUE(ep.succeeded());
    EXPECT_EQ(ep.states.size(), ep.actions.size() + 1);
    EXPECT_EQ(ep.frames.size(), ep.states.size());
    EXPECT_EQ(ep.success.front(), 0);
  }
  save_dataset(dir, eps);
  ASSERT_TRUE(std::filesystem::exists(dir / "index.json"));
  ASSERT_TRUE(std::filesystem::exists(dir / "episode_00000.safetensors"));
  const auto back = load_dataset(dir);
  ASSERT_EQ(back.size(), eps.size());
  for (std::size_t i = 0; i < eps.size(); ++i) {
    EXPECT_EQ(back[i].task, eps[i].task);
    EXPECT_EQ(back[i].seed, eps[i].seed);
    EXPECT_EQ(back[i].instruction, eps[i].instruction);
    EXPECT_EQ(back[i].actions, eps[i].actions);
    EXPECT_EQ(back[i].success, eps[i].success);
    EXPECT_EQ(back[i].frames, eps[i].frames);
    EXPECT_EQ(back[i].robot_free_frames, eps[i].robot_free_frames);
    EXPECT_EQ(back[i].gripper_frames, eps[i].gripper_frames);
    ASSERT_EQ(back[i].states.size(), eps[i].states.size());
    for (std::size_t t = 0; t < eps[i].states.size(); ++t)
      ASSERT_TRUE(same_state(back[i].states[t], eps[i].states[t])) << "episode " << i << " step " << t;
  }
  // The index says what is where.
  std::ifstream in(dir / "index.json");
  const auto index = nlohmann::json::parse(in);
  EXPECT_EQ(index["format"], "fec-kitchen-demonstrations");
  EXPECT_EQ(index["episodes"][0]["task"], "push_into_drawer");
  EXPECT_EQ(index["episodes"][0]["steps"], eps[0].steps());
  EXPECT_EQ(index["episodes"][1]["scene"], "robocasa");
  EXPECT_EQ(index["columns"]["joints"][3], "switch");
  // The tensors have the documented shapes and dtypes.
  const auto f = fec::io::SafetensorsFile::open(dir / "episode_00000.safetensors");
  const std::int64_t n = static_cast<std::int64_t>(eps[0].states.size());
  EXPECT_EQ(f.entry("frames").shape, (std::vector<std::int64_t>{n, 32, 32, 3}));
  EXPECT_EQ(f.entry("frames").dtype, fec::io::Dtype::u8);
  EXPECT_EQ(f.entry("actions").shape, (std::vector<std::int64_t>{n - 1, 7}));
  EXPECT_EQ(f.entry("actions").dtype, fec::io::Dtype::f64);
  EXPECT_EQ(f.entry("blocks").shape, (std::vector<std::int64_t>{n, 3, 5}));
  EXPECT_EQ(f.entry("success").shape, (std::vector<std::int64_t>{n}));
  EXPECT_EQ(f.metadata().at("task"), "push_into_drawer");
  std::filesystem::remove_all(dir);
}

TEST(KitchenDataset, ReplayReproducesStatesAndFrames) {
  const Episode ep = record_episode(TaskId::open_drawer, 4, {.width = 32, .height = 32});
  KitchenEnv env({.task = "open_drawer", .render = true, .width = 32, .height = 32, .robot_free = true});
  auto o = env.reset(ep.seed);
  ASSERT_TRUE(same_state(o.state, ep.states[0]));
  for (int t = 0; t < ep.steps(); ++t) {
    const auto r = env.step(ep.actions[t]);
    ASSERT_TRUE(same_state(r.observation.state, ep.states[t + 1])) << t;
    ASSERT_EQ(r.observation.rgb, ep.frames[t + 1]) << t;
    ASSERT_EQ(r.observation.robot_free_rgb, ep.robot_free_frames[t + 1]) << t;
    ASSERT_EQ(r.success, ep.success[t + 1] != 0);
  }
}

TEST(KitchenDataset, BadDatasetsAreClearErrors) {
  EXPECT_THROW(load_dataset(temp_dir("fec_kitchen_no_such_dataset")), fec::IoError);
  const auto dir = temp_dir("fec_kitchen_bad_dataset");
  std::filesystem::create_directories(dir);
  { std::ofstream(dir / "index.json") << "{not json"; }
  EXPECT_THROW(load_dataset(dir), fec::ParseError);
  { std::ofstream(dir / "index.json") << R"({"format":"something-else","version":1,"episodes":[]})"; }
  EXPECT_THROW(load_dataset(dir), fec::ParseError);
  save_dataset(dir, {record_episode(TaskId::turn_on_led, 0, {.width = 16, .height = 16})});
  EXPECT_EQ(load_dataset(dir).size(), 1u);
  std::filesystem::remove(dir / "episode_00000.safetensors");
  EXPECT_THROW(load_dataset(dir), fec::IoError);
  Episode broken = record_episode(TaskId::turn_on_led, 0, {.width = 16, .height = 16});
  broken.actions.pop_back();
  EXPECT_THROW(save_dataset(dir, {broken}), fec::ValueError);
  std::filesystem::remove_all(dir);
}

TEST(KitchenDataset, MistypedIndexFieldsAndPathsOutsideTheFolderAreParseErrors) {
  // Found by fuzz_kitchen_dataset: a non-object index and mistyped fields escaped as nlohmann's
  // exceptions, and a float seed was converted with undefined behaviour.
  const auto dir = temp_dir("fec_kitchen_mistyped_dataset");
  std::filesystem::create_directories(dir);
  save_dataset(dir, {record_episode(TaskId::turn_on_led, 0, {.width = 16, .height = 16})});
  const nlohmann::json good = nlohmann::json::parse(std::ifstream(dir / "index.json"));
  auto with = [&](const std::function<void(nlohmann::json&)>& edit) {
    nlohmann::json j = good;
    edit(j);
    std::ofstream(dir / "index.json") << j.dump();
  };
  using fec::testing::throws_with;
  with([](nlohmann::json& j) { j = 42; });
  EXPECT_TRUE(throws_with<fec::ParseError>([&] { load_dataset(dir); }, {"load_dataset()", "is not a"}));
  with([](nlohmann::json& j) { j["version"] = 1.0e300; });
  EXPECT_TRUE(throws_with<fec::ParseError>([&] { load_dataset(dir); }, {"version 1 index"}));
  with([](nlohmann::json& j) { j["episodes"][0]["seed"] = 5.0e86; });
  EXPECT_TRUE(throws_with<fec::ParseError>([&] { load_dataset(dir); }, {"episode entry", "'seed'"}));
  with([](nlohmann::json& j) { j["episodes"][0]["gripper_frames"] = 3; });
  EXPECT_TRUE(throws_with<fec::ParseError>([&] { load_dataset(dir); }, {"'gripper_frames'"}));
  for (const char* file : {"../episode_00000.safetensors", "/etc/passwd", "..", ""}) {
    with([&](nlohmann::json& j) { j["episodes"][0]["file"] = file; });
    EXPECT_TRUE(throws_with<fec::ParseError>([&] { load_dataset(dir); }, {"'file' must name a file"})) << file;
  }
  with([](nlohmann::json&) {});
  EXPECT_EQ(load_dataset(dir).size(), 1u);
  std::filesystem::remove_all(dir);
}

}  // namespace FEC_TEST_UNIT

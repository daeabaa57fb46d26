// kitchen/dataset.hpp: demonstration datasets. record_episode() rolls a scripted expert out in
// a KitchenEnv and keeps, per step, the static frame, the robot-free frame, the action, the
// full scene state and the success flag; save_dataset() writes one safetensors file per
// episode plus a JSON index (format in examples/kitchen/README.md, "Demonstration datasets"),
// load_dataset() reads them back exactly (states and actions are stored as F64).
#pragma once

#include <cstdint>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <sstream>
#include <string>
#include <vector>

#include "fec/io/safetensors.hpp"
#include "kitchen/env.hpp"
#include "kitchen/expert.hpp"

namespace fec::kitchen {

inline constexpr std::string_view kDatasetFormat = "fec-kitchen-demonstrations";
inline constexpr int kDatasetVersion = 1;

/// One demonstration. frames, robot_free_frames, states and success have steps()+1 entries
/// (index 0 is the state after reset); actions has steps() entries. gripper_frames is empty
/// unless recorded.
struct Episode {
  TaskId task = TaskId::open_drawer;
  std::uint64_t seed = 0;
  std::string instruction;
  std::vector<Image> frames;
  std::vector<Image> robot_free_frames;
  std::vector<Image> gripper_frames;
  std::vector<Action> actions;
  std::vector<SceneState> states;
  std::vector<std::uint8_t> success;

  int steps() const { return static_cast<int>(actions.size()); }
  bool succeeded() const { return !success.empty() && success.back() != 0; }
};

struct RecordOptions {
  int width = 64;
  int height = 64;
  bool gripper_camera = false;
  int gripper_width = 84;
  int gripper_height = 84;
  int max_steps = 200;
  ExpertOptions expert{};  ///< expert.seed is replaced by the episode seed
};

/// Rolls the task's scripted expert out from the task's initial state for `seed` (the expert
/// is seeded with it too), rendering every step.
inline Episode record_episode(TaskId task, std::uint64_t seed, const RecordOptions& opt = {}) {
  KitchenEnv env({.task = std::string(task_name(task)),
                  .max_steps = opt.max_steps,
                  .render = true,
                  .width = opt.width,
                  .height = opt.height,
                  .robot_free = true,
                  .gripper_camera = opt.gripper_camera,
                  .gripper_width = opt.gripper_width,
                  .gripper_height = opt.gripper_height});
  ExpertOptions eo = opt.expert;
  eo.seed = seed;
  ScriptedExpert expert(task, eo);
  Episode ep;
  ep.task = task;
  ep.seed = seed;
  ep.instruction = std::string(env.instruction());
  // The environment reuses its observation, so the frames kept are copies.
  auto keep = [&](const KitchenObservation& o, bool success) {
    ep.frames.push_back(o.rgb);
    ep.robot_free_frames.push_back(o.robot_free_rgb);
    if (opt.gripper_camera) ep.gripper_frames.push_back(o.gripper_rgb);
    ep.states.push_back(o.state);
    ep.success.push_back(success ? 1 : 0);
  };
  const KitchenObservation& first = env.reset(seed);
  expert.reset(first.state);
  keep(first, false);
  while (!env.done()) {
    const Action a = expert.act(env.state());
    const auto& r = env.step(a);
    ep.actions.push_back(a);
    keep(r.observation, r.success);
  }
  return ep;
}

namespace detail {

/// Columns of the per-step state tensors (also written into the JSON index).
inline constexpr std::array<std::string_view, 5> kJointColumns = {"drawer", "slider", "button", "switch", "door"};
inline constexpr std::array<std::string_view, 2> kLightColumns = {"led", "lightbulb"};
inline constexpr std::array<std::string_view, 5> kBlockColumns = {"x", "y", "z", "in_drawer", "touched"};
inline constexpr std::array<std::string_view, 10> kEeColumns = {
    "x", "y", "z", "roll", "pitch", "yaw", "opening", "closed", "holding", "grasp_offset"};

inline std::vector<std::uint8_t> stack_frames(const std::vector<Image>& frames, int w, int h, const char* what) {
  std::vector<std::uint8_t> out;
  out.reserve(frames.size() * static_cast<std::size_t>(w) * h * 3);
  for (std::size_t i = 0; i < frames.size(); ++i) {
    FEC_CHECK(frames[i].width == w && frames[i].height == h, ValueError, "save_dataset(): ", what, "[", i, "] is ",
              frames[i].width, "x", frames[i].height, ", expected ", w, "x", h);
    out.insert(out.end(), frames[i].rgb.begin(), frames[i].rgb.end());
  }
  return out;
}

inline std::vector<Image> unstack_frames(const std::vector<std::uint8_t>& data, std::int64_t n, int w, int h) {
  std::vector<Image> out(static_cast<std::size_t>(n));
  const std::size_t size = static_cast<std::size_t>(w) * h * 3;
  for (std::int64_t i = 0; i < n; ++i) {
    out[i].width = w;
    out[i].height = h;
    out[i].rgb.assign(data.begin() + i * size, data.begin() + (i + 1) * size);
  }
  return out;
}

inline std::string episode_file_name(std::size_t i) {
  std::ostringstream os;
  os << "episode_" << std::setw(5) << std::setfill('0') << i << ".safetensors";
  return os.str();
}

inline nlohmann::json columns(auto const& names) {
  nlohmann::json j = nlohmann::json::array();
  for (auto n : names) j.push_back(std::string(n));
  return j;
}

}  // namespace detail

/// Writes `episodes` into directory `dir` (created if needed): index.json plus
/// episode_NNNNN.safetensors each. IoError when it cannot write.
inline void save_dataset(const std::filesystem::path& dir, const std::vector<Episode>& episodes) {
  using namespace detail;
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  FEC_CHECK(!ec, IoError, "save_dataset(): cannot create directory '", dir.string(), "': ", ec.message());
  nlohmann::json index;
  index["format"] = std::string(kDatasetFormat);
  index["version"] = kDatasetVersion;
  index["columns"] = {{"joints", columns(kJointColumns)},
                      {"lights", columns(kLightColumns)},
                      {"blocks", columns(kBlockColumns)},
                      {"end_effector", columns(kEeColumns)},
                      {"actions", columns(std::array<std::string_view, 7>{"dx", "dy", "dz", "droll", "dpitch", "dyaw", "gripper"})}};
  index["episodes"] = nlohmann::json::array();
  for (std::size_t i = 0; i < episodes.size(); ++i) {
    const Episode& ep = episodes[i];
    const std::int64_t n = static_cast<std::int64_t>(ep.states.size());
    FEC_CHECK(n >= 1 && ep.actions.size() + 1 == ep.states.size() && ep.frames.size() == ep.states.size() &&
                  ep.robot_free_frames.size() == ep.states.size() && ep.success.size() == ep.states.size() &&
                  (ep.gripper_frames.empty() || ep.gripper_frames.size() == ep.states.size()),
              ValueError, "save_dataset(): episode ", i, " is inconsistent: ", ep.states.size(), " states, ",
              ep.actions.size(), " actions, ", ep.frames.size(), " frames, ", ep.robot_free_frames.size(),
              " robot-free frames, ", ep.success.size(), " success flags");
    const int w = ep.frames[0].width, h = ep.frames[0].height;
    io::SafetensorsWriter wr;
    wr.add("frames", {n, h, w, 3}, stack_frames(ep.frames, w, h, "frames"));
    wr.add("robot_free_frames", {n, h, w, 3}, stack_frames(ep.robot_free_frames, w, h, "robot_free_frames"));
    if (!ep.gripper_frames.empty()) {
      const int gw = ep.gripper_frames[0].width, gh = ep.gripper_frames[0].height;
      wr.add("gripper_frames", {n, gh, gw, 3}, stack_frames(ep.gripper_frames, gw, gh, "gripper_frames"));
    }
    std::vector<double> actions;
    for (const Action& a : ep.actions) actions.insert(actions.end(), a.begin(), a.end());
    wr.add("actions", {n - 1, kActionDim}, actions);
    std::vector<double> joints, blocks, ee;
    std::vector<std::uint8_t> lights;
    for (const SceneState& s : ep.states) {
      joints.insert(joints.end(), {s.joints.drawer, s.joints.slider, s.joints.button, s.joints.light_switch, s.joints.door});
      lights.insert(lights.end(), {static_cast<std::uint8_t>(s.led), static_cast<std::uint8_t>(s.lightbulb)});
      for (int b = 0; b < s.num_blocks; ++b) {
        const Block& k = s.blocks[b];
        blocks.insert(blocks.end(), {k.position.x(), k.position.y(), k.position.z(), double(k.in_drawer), double(k.touched)});
      }
      const EndEffector& e = s.ee;
      ee.insert(ee.end(), {e.position.x(), e.position.y(), e.position.z(), e.orientation.x(), e.orientation.y(),
                           e.orientation.z(), e.opening, double(e.closed), double(static_cast<int>(e.holding)),
                           e.grasp_offset});
    }
    const std::int64_t nb = ep.states[0].num_blocks;
    wr.add("joints", {n, static_cast<std::int64_t>(kJointColumns.size())}, joints);
    wr.add("lights", {n, static_cast<std::int64_t>(kLightColumns.size())}, lights);
    wr.add("blocks", {n, nb, static_cast<std::int64_t>(kBlockColumns.size())}, blocks);
    wr.add("end_effector", {n, static_cast<std::int64_t>(kEeColumns.size())}, ee);
    wr.add("success", {n}, ep.success);
    wr.set_metadata("task", std::string(task_name(ep.task)));
    wr.set_metadata("seed", std::to_string(ep.seed));
    const std::string file = episode_file_name(i);
    wr.write(dir / file);
    index["episodes"].push_back({{"file", file},
                                 {"task", std::string(task_name(ep.task))},
                                 {"scene", std::string(scene_name(task_info(ep.task).scene))},
                                 {"seed", ep.seed},
                                 {"instruction", ep.instruction},
                                 {"steps", ep.steps()},
                                 {"success", ep.succeeded()},
                                 {"width", w},
                                 {"height", h},
                                 {"gripper_frames", !ep.gripper_frames.empty()}});
  }
  const std::filesystem::path index_path = dir / "index.json";
  std::ofstream out(index_path);
  FEC_CHECK(out.good(), IoError, "save_dataset(): cannot write '", index_path.string(), "'");
  out << index.dump(2) << '\n';
  FEC_CHECK(out.good(), IoError, "save_dataset(): writing '", index_path.string(), "' failed");
}

/// Reads a dataset written by save_dataset(). IoError for missing files, ParseError for an
/// index or tensor that does not match the format.
inline std::vector<Episode> load_dataset(const std::filesystem::path& dir) {
  using namespace detail;
  const std::filesystem::path index_path = dir / "index.json";
  std::ifstream in(index_path);
  FEC_CHECK(in.good(), IoError, "load_dataset(): cannot open '", index_path.string(), "'");
  nlohmann::json index;
  try {
    index = nlohmann::json::parse(in);
  } catch (const nlohmann::json::exception& e) {
    fail<ParseError>("load_dataset(): '", index_path.string(), "' is not JSON: ", e.what());
  }
  // Types are checked before values are read: nlohmann's value()/get<>() throw their own
  // exceptions on a wrong type and convert an out-of-range float to an integer with undefined
  // behaviour (fuzz_kitchen_dataset found both).
  const bool format_ok = index.is_object() && index.contains("format") && index["format"].is_string() &&
                         index["format"].get<std::string>() == kDatasetFormat && index.contains("version") &&
                         index["version"].is_number_integer() && index["version"].get<std::int64_t>() == kDatasetVersion;
  FEC_CHECK(format_ok, ParseError, "load_dataset(): '", index_path.string(), "' is not a ", kDatasetFormat, " version ",
            kDatasetVersion, " index");
  FEC_CHECK(index.contains("episodes") && index["episodes"].is_array(), ParseError, "load_dataset(): '",
            index_path.string(), "' has no 'episodes' array");
  std::vector<Episode> out;
  for (const auto& entry : index["episodes"]) {
    Episode ep;
    std::string file;
    try {
      file = entry.at("file").get<std::string>();
      ep.task = task_from_name(entry.at("task").get<std::string>());
      FEC_CHECK(entry.at("seed").is_number_unsigned(), ParseError, "'seed' must be a non-negative integer");
      ep.seed = entry.at("seed").get<std::uint64_t>();
      // A file name inside the dataset folder, as save_dataset() writes it: no folders, no "..".
      FEC_CHECK(!file.empty() && file.find('/') == std::string::npos && file.find('\\') == std::string::npos &&
                    file != "." && file != "..",
                ParseError, "'file' must name a file in the dataset folder, got '", file, "'");
      FEC_CHECK(!entry.contains("gripper_frames") || entry.at("gripper_frames").is_boolean(), ParseError,
                "'gripper_frames' must be true or false");
      ep.instruction = entry.at("instruction").get<std::string>();
    } catch (const nlohmann::json::exception& e) {
      fail<ParseError>("load_dataset(): episode entry ", entry.dump(), ": ", e.what());
    } catch (const Error& e) {  // ValueError (an unknown task), ParseError (the checks above)
      fail<ParseError>("load_dataset(): episode entry ", entry.dump(), ": ", e.what());
    }
    const io::SafetensorsFile f = io::SafetensorsFile::open(dir / file);
    const auto& fs = f.entry("frames").shape;
    FEC_CHECK(fs.size() == 4 && fs[3] == 3 && fs[0] >= 1, ParseError, "load_dataset(): ", file,
              ": 'frames' must be [T+1, H, W, 3]");
    const std::int64_t n = fs[0];
    const int h = static_cast<int>(fs[1]), w = static_cast<int>(fs[2]);
    auto expect = [&](const char* name, std::vector<std::int64_t> shape) {
      FEC_CHECK(f.entry(name).shape == shape, ParseError, "load_dataset(): ", file, ": '", name, "' has shape ",
                io::detail::shape_text(f.entry(name).shape), ", expected ", io::detail::shape_text(shape));
    };
    const SceneKind scene = task_info(ep.task).scene;
    const std::int64_t nb = num_blocks_of(scene);
    expect("robot_free_frames", {n, h, w, 3});
    expect("actions", {n - 1, kActionDim});
    expect("joints", {n, 5});
    expect("lights", {n, 2});
    expect("blocks", {n, nb, 5});
    expect("end_effector", {n, 10});
    expect("success", {n});
    ep.frames = unstack_frames(f.read_as<std::uint8_t>("frames"), n, w, h);
    ep.robot_free_frames = unstack_frames(f.read_as<std::uint8_t>("robot_free_frames"), n, w, h);
    if (entry.value("gripper_frames", false)) {
      const auto& gs = f.entry("gripper_frames").shape;
      FEC_CHECK(gs.size() == 4 && gs[0] == n && gs[3] == 3, ParseError, "load_dataset(): ", file,
                ": 'gripper_frames' must be [T+1, H, W, 3]");
      ep.gripper_frames = unstack_frames(f.read_as<std::uint8_t>("gripper_frames"), n, static_cast<int>(gs[2]),
                                         static_cast<int>(gs[1]));
    }
    const auto actions = f.read_as<double>("actions");
    for (std::int64_t t = 0; t + 1 < n; ++t) {
      Action a;
      std::copy_n(actions.begin() + t * kActionDim, kActionDim, a.begin());
      ep.actions.push_back(a);
    }
    const auto joints = f.read_as<double>("joints");
    const auto lights = f.read_as<std::uint8_t>("lights");
    const auto blocks = f.read_as<double>("blocks");
    const auto ee = f.read_as<double>("end_effector");
    ep.success = f.read_as<std::uint8_t>("success");
    for (std::int64_t t = 0; t < n; ++t) {
      SceneState s;
      s.scene = scene;
      s.num_blocks = static_cast<int>(nb);
      const double* j = joints.data() + t * 5;
      s.joints = {j[0], j[1], j[2], j[3], j[4]};
      s.led = lights[t * 2] != 0;
      s.lightbulb = lights[t * 2 + 1] != 0;
      for (int b = 0; b < s.num_blocks; ++b) {
        const double* k = blocks.data() + (t * nb + b) * 5;
        s.blocks[b] = {Vec3(k[0], k[1], k[2]), k[3] != 0.0, k[4] != 0.0};
      }
      const double* e = ee.data() + t * 10;
      const int holding = static_cast<int>(e[8]);
      FEC_CHECK(holding >= 0 && holding < static_cast<int>(kHandleNames.size()), ParseError, "load_dataset(): ", file,
                ": end_effector holding ", e[8], " at step ", t, " is not a handle index");
      s.ee = {Vec3(e[0], e[1], e[2]), Vec3(e[3], e[4], e[5]), e[7] != 0.0, e[6], static_cast<Handle>(holding), e[9]};
      ep.states.push_back(s);
    }
    out.push_back(std::move(ep));
  }
  return out;
}

}  // namespace fec::kitchen

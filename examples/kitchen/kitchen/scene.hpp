// kitchen/scene.hpp: the state of the analytic kitchen (joints, lights, blocks, end effector)
// and its JSON form, the one the task-grounding step reads.
//
// Two scenes mirror the paper's benchmarks (REFERENCES.md section 4): the CALVIN desk (scene D,
// effective joint ranges after its 0.8 scaling) and a RoboCasa cabinet. Joint values are in
// metres (prismatic) or radians (revolute). Where things are lives in layout.hpp.
#pragma once

#include <array>
#include <cmath>
#include <numbers>
#include <string>
#include <string_view>

#include <Eigen/Core>
#include <nlohmann/json.hpp>

#include "fec/core/error.hpp"

namespace fec::kitchen {

using Vec3 = Eigen::Vector3d;

enum class SceneKind { calvin, robocasa };

inline constexpr std::array<std::string_view, 2> kSceneNames = {"calvin", "robocasa"};

inline std::string_view scene_name(SceneKind s) { return kSceneNames[static_cast<int>(s)]; }

/// "calvin" or "robocasa"; anything else is a ValueError that lists the valid names.
inline SceneKind scene_from_name(std::string_view name) {
  for (std::size_t i = 0; i < kSceneNames.size(); ++i)
    if (kSceneNames[i] == name) return static_cast<SceneKind>(i);
  fail<ValueError>("scene_from_name(): unknown scene '", name, "'; valid scenes: calvin, robocasa");
}

/// A joint's range [lo, hi].
struct JointRange {
  double lo = 0.0;
  double hi = 0.0;
  double clamp(double q) const { return q < lo ? lo : (q > hi ? hi : q); }
  bool contains(double q) const { return q >= lo && q <= hi; }
};

/// CALVIN scene D joint ranges and light thresholds (REFERENCES.md section 4).
namespace calvin {
inline constexpr JointRange kDrawer{0.0, 0.22};        ///< prismatic, + = pulled out
inline constexpr JointRange kSlider{0.0, 0.28};        ///< prismatic, + = towards the left
inline constexpr JointRange kButton{0.0, 0.02};        ///< prismatic, + = pressed down
inline constexpr JointRange kSwitch{0.0, 0.088};       ///< prismatic, + = up
inline constexpr double kButtonThreshold = 0.01;       ///< each rising edge past it toggles the LED
inline constexpr double kSwitchThreshold = 0.044;      ///< the bulb is on while the switch is past it
}  // namespace calvin

/// RoboCasa cabinet joint ranges.
namespace robocasa {
inline constexpr JointRange kDrawer{0.0, 0.30};                         ///< prismatic top drawer
inline constexpr JointRange kDoor{0.0, std::numbers::pi / 2.0 + 0.2};   ///< revolute hinged door
}  // namespace robocasa

enum class BlockColor { red, blue, pink };
inline constexpr std::array<std::string_view, 3> kBlockNames = {"red", "blue", "pink"};
inline constexpr int kMaxBlocks = 3;

/// A 5 cm cube (axis-aligned; it slides, it does not turn).
struct Block {
  Vec3 position = Vec3::Zero();  ///< centre, metres
  bool in_drawer = false;        ///< fell into the drawer and now moves with it
  bool touched = false;          ///< the end effector touches it (this step)
};

/// What the closed gripper holds.
enum class Handle { none, drawer, slider, door };
inline constexpr std::array<std::string_view, 4> kHandleNames = {"none", "drawer", "slider", "door"};

/// The end effector (tool centre point between the fingertips).
struct EndEffector {
  Vec3 position = Vec3::Zero();
  /// roll, pitch, yaw (rad) relative to "gripper pointing straight down, fingers along x".
  Vec3 orientation = Vec3::Zero();
  bool closed = false;         ///< last gripper command was "close"
  double opening = 1.0;        ///< finger opening, 0 (closed) .. 1 (open); follows the command
  Handle holding = Handle::none;
  double grasp_offset = 0.0;   ///< held joint coordinate minus the end effector's, at grasp time
};

/// Joint values. CALVIN uses drawer, slider, button, light_switch; RoboCasa drawer and door.
struct Joints {
  double drawer = 0.0;
  double slider = 0.0;
  double button = 0.0;
  double light_switch = 0.0;
  double door = 0.0;
};

/// The complete state of a scene: everything a step, a success check or a frame needs.
struct SceneState {
  SceneKind scene = SceneKind::calvin;
  Joints joints;
  bool led = false;        ///< CALVIN green LED
  bool lightbulb = false;  ///< CALVIN yellow bulb
  std::array<Block, kMaxBlocks> blocks{};  ///< CALVIN: red, blue, pink; RoboCasa: none
  int num_blocks = 0;
  EndEffector ee;
};

inline int num_blocks_of(SceneKind s) { return s == SceneKind::calvin ? kMaxBlocks : 0; }

// ---------------------------------------------------------------------------------------------
// JSON

/// The scene state as JSON:
///   {"scene":"calvin","joints":{"drawer":..,"slider":..,"button":..,"switch":..},
///    "lights":{"led":false,"lightbulb":false},
///    "blocks":{"red":{"position":[x,y,z],"in_drawer":false},...},
///    "end_effector":{"position":[x,y,z],"gripper":"open","orientation":[r,p,y],
///                    "opening":1.0,"holding":"none"}}
/// RoboCasa: "joints":{"drawer":..,"door":..}, "lights":{}, "blocks":{}.
inline nlohmann::json to_json(const SceneState& s) {
  using nlohmann::json;
  auto vec = [](const Vec3& v) { return json::array({v.x(), v.y(), v.z()}); };
  json j;
  j["scene"] = std::string(scene_name(s.scene));
  if (s.scene == SceneKind::calvin) {
    j["joints"] = {{"drawer", s.joints.drawer},
                   {"slider", s.joints.slider},
                   {"button", s.joints.button},
                   {"switch", s.joints.light_switch}};
    j["lights"] = {{"led", s.led}, {"lightbulb", s.lightbulb}};
  } else {
    j["joints"] = {{"drawer", s.joints.drawer}, {"door", s.joints.door}};
    j["lights"] = json::object();
  }
  j["blocks"] = json::object();
  for (int b = 0; b < s.num_blocks; ++b)
    j["blocks"][std::string(kBlockNames[b])] = {{"position", vec(s.blocks[b].position)},
                                                {"in_drawer", s.blocks[b].in_drawer}};
  j["end_effector"] = {{"position", vec(s.ee.position)},
                       {"gripper", s.ee.closed ? "closed" : "open"},
                       {"orientation", vec(s.ee.orientation)},
                       {"opening", s.ee.opening},
                       {"holding", std::string(kHandleNames[static_cast<int>(s.ee.holding)])}};
  return j;
}

namespace detail {

inline constexpr std::string_view kFromJson = "scene_state_from_json()";

inline const nlohmann::json& json_field(const nlohmann::json& j, const char* key, const std::string& path) {
  FEC_CHECK(j.is_object(), ParseError, kFromJson, ": '", path, "' must be an object, got ", j.type_name());
  auto it = j.find(key);
  FEC_CHECK(it != j.end(), ParseError, kFromJson, ": missing field '", path, path.empty() ? "" : ".", key, "'");
  return *it;
}

inline double json_number(const nlohmann::json& v, const std::string& path) {
  FEC_CHECK(v.is_number(), ParseError, kFromJson, ": field '", path, "' must be a number, got ", v.dump());
  const double x = v.get<double>();
  FEC_CHECK(std::isfinite(x), ParseError, kFromJson, ": field '", path, "' must be finite, got ", x);
  return x;
}

inline bool json_bool(const nlohmann::json& v, const std::string& path) {
  FEC_CHECK(v.is_boolean(), ParseError, kFromJson, ": field '", path, "' must be true or false, got ", v.dump());
  return v.get<bool>();
}

inline Vec3 json_vec3(const nlohmann::json& v, const std::string& path) {
  FEC_CHECK(v.is_array() && v.size() == 3, ParseError, kFromJson, ": field '", path,
            "' must be an array [x, y, z], got ", v.dump());
  return {json_number(v[0], path + "[0]"), json_number(v[1], path + "[1]"), json_number(v[2], path + "[2]")};
}

inline double json_joint(const nlohmann::json& joints, const char* key, const JointRange& range) {
  const std::string path = std::string("joints.") + key;
  const double q = json_number(json_field(joints, key, "joints"), path);
  FEC_CHECK(range.contains(q), ParseError, kFromJson, ": field '", path, "' = ", q, " is outside [",
            range.lo, ", ", range.hi, "]");
  return q;
}

}  // namespace detail

/// Reads the JSON written by to_json(). Missing or malformed fields are a ParseError naming the
/// field; "orientation" and "opening" are optional (defaults: zero, from "gripper"). "holding" is
/// written for information only and not read: a closed gripper at a handle grasps it again on
/// the next step (contact.hpp), with the grasp offset of that moment.
inline SceneState scene_state_from_json(const nlohmann::json& j) {
  using namespace detail;
  SceneState s;
  const auto& scene = json_field(j, "scene", "");
  FEC_CHECK(scene.is_string(), ParseError, kFromJson, ": field 'scene' must be a string, got ", scene.dump());
  try {
    s.scene = scene_from_name(scene.get<std::string>());
  } catch (const ValueError& e) {
    fail<ParseError>(kFromJson, ": field 'scene': ", e.what());
  }
  const auto& joints = json_field(j, "joints", "");
  if (s.scene == SceneKind::calvin) {
    s.joints.drawer = json_joint(joints, "drawer", calvin::kDrawer);
    s.joints.slider = json_joint(joints, "slider", calvin::kSlider);
    s.joints.button = json_joint(joints, "button", calvin::kButton);
    s.joints.light_switch = json_joint(joints, "switch", calvin::kSwitch);
    const auto& lights = json_field(j, "lights", "");
    s.led = json_bool(json_field(lights, "led", "lights"), "lights.led");
    s.lightbulb = json_bool(json_field(lights, "lightbulb", "lights"), "lights.lightbulb");
  } else {
    s.joints.drawer = json_joint(joints, "drawer", robocasa::kDrawer);
    s.joints.door = json_joint(joints, "door", robocasa::kDoor);
  }
  s.num_blocks = num_blocks_of(s.scene);
  if (s.num_blocks > 0) {
    const auto& blocks = json_field(j, "blocks", "");
    for (int b = 0; b < s.num_blocks; ++b) {
      const std::string name(kBlockNames[b]);
      const auto& blk = json_field(blocks, name.c_str(), "blocks");
      s.blocks[b].position = json_vec3(json_field(blk, "position", "blocks." + name), "blocks." + name + ".position");
      s.blocks[b].in_drawer =
          json_bool(json_field(blk, "in_drawer", "blocks." + name), "blocks." + name + ".in_drawer");
    }
  }
  const auto& ee = json_field(j, "end_effector", "");
  s.ee.position = json_vec3(json_field(ee, "position", "end_effector"), "end_effector.position");
  const auto& grip = json_field(ee, "gripper", "end_effector");
  FEC_CHECK(grip.is_string() && (grip == "open" || grip == "closed"), ParseError, kFromJson,
            ": field 'end_effector.gripper' must be \"open\" or \"closed\", got ", grip.dump());
  s.ee.closed = grip == "closed";
  s.ee.opening = s.ee.closed ? 0.0 : 1.0;
  if (auto it = ee.find("orientation"); it != ee.end())
    s.ee.orientation = json_vec3(*it, "end_effector.orientation");
  if (auto it = ee.find("opening"); it != ee.end()) {
    s.ee.opening = json_number(*it, "end_effector.opening");
    FEC_CHECK(s.ee.opening >= 0.0 && s.ee.opening <= 1.0, ParseError, kFromJson,
              ": field 'end_effector.opening' = ", s.ee.opening, " is outside [0, 1]");
  }
  return s;
}

}  // namespace fec::kitchen

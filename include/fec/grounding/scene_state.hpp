// fec/grounding/scene_state.hpp: the scene state the grounding pipeline reads and writes.
//
// The JSON form is the kitchen's (examples/kitchen):
//   {"scene":"calvin", "joints":{"drawer":0.0,...}, "lights":{"led":false,...},
//    "blocks":{"red":{"position":[x,y,z],"in_drawer":false},...}, "end_effector":{...}}
// Keys this library does not model (end_effector, ...) travel through untouched in `extra`,
// so a state read, rolled out and written again loses nothing. Paper Sec. III-C: the scene
// state is read once at task initialisation to initialise the ontology.
#pragma once

#include <array>
#include <map>
#include <string>

#include <nlohmann/json.hpp>

#include "fec/grounding/detail/json_access.hpp"

namespace fec::grounding {

/// A free body on the table or in the drawer.
struct BlockState {
  std::array<double, 3> position{};
  bool in_drawer = false;

  friend bool operator==(const BlockState&, const BlockState&) = default;
};

/// Joint values (metres or radians), light states, block poses, plus pass-through keys.
struct SceneState {
  std::string scene;
  std::map<std::string, double> joints;
  std::map<std::string, bool> lights;
  std::map<std::string, BlockState> blocks;
  nlohmann::json extra = nlohmann::json::object();  ///< every other top-level key

  friend bool operator==(const SceneState&, const SceneState&) = default;

  /// Reads the kitchen's scene-state JSON; ParseError naming the field on bad input.
  static SceneState from_json(const nlohmann::json& j) {
    using namespace detail;
    constexpr std::string_view call = "SceneState::from_json()";
    require_object(call, j, "<root>");
    SceneState s;
    s.scene = as_string(call, require(call, j, "scene", ""), "scene");
    FEC_CHECK(!s.scene.empty(), ParseError, call, ": field 'scene' must not be empty");
    if (auto it = j.find("joints"); it != j.end()) {
      require_object(call, *it, "joints");
      for (const auto& [k, v] : it->items()) s.joints[k] = as_number(call, v, join_path("joints", k));
    }
    if (auto it = j.find("lights"); it != j.end()) {
      require_object(call, *it, "lights");
      for (const auto& [k, v] : it->items()) s.lights[k] = as_bool(call, v, join_path("lights", k));
    }
    if (auto it = j.find("blocks"); it != j.end()) {
      require_object(call, *it, "blocks");
      for (const auto& [k, v] : it->items()) {
        const std::string path = join_path("blocks", k);
        BlockState b;
        b.position = as_vec3(call, require(call, v, "position", path), join_path(path, "position"));
        if (auto f = v.find("in_drawer"); f != v.end())
          b.in_drawer = as_bool(call, *f, join_path(path, "in_drawer"));
        s.blocks[k] = b;
      }
    }
    for (const auto& [k, v] : j.items())
      if (k != "scene" && k != "joints" && k != "lights" && k != "blocks") s.extra[k] = v;
    return s;
  }

  nlohmann::json to_json() const {
    nlohmann::json j = extra;
    j["scene"] = scene;
    j["joints"] = nlohmann::json::object();
    for (const auto& [k, v] : joints) j["joints"][k] = v;
    j["lights"] = nlohmann::json::object();
    for (const auto& [k, v] : lights) j["lights"][k] = v;
    j["blocks"] = nlohmann::json::object();
    for (const auto& [k, b] : blocks)
      j["blocks"][k] = {{"position", {b.position[0], b.position[1], b.position[2]}},
                        {"in_drawer", b.in_drawer}};
    return j;
  }
};

}  // namespace fec::grounding

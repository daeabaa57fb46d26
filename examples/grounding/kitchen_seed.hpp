// examples/grounding/kitchen_seed.hpp: a named kitchen seed -> the scene state the grounding
// library reads. "open_drawer:3" is the kitchen's seeded initial state of that task (its
// precondition holds); "calvin:3" or "robocasa:3" a seeded random scene. The kitchen writes
// its JSON (examples/kitchen/kitchen/scene.hpp) and fec::grounding reads it, so the library
// itself never depends on the kitchen code.
#pragma once

#include <charconv>
#include <cstdint>
#include <string>
#include <string_view>

#include <fec/grounding/scene_state.hpp>
#include <kitchen/tasks.hpp>

namespace fec::examples {

inline grounding::SceneState kitchen_seed_state(std::string_view named_seed) {
  const auto colon = named_seed.rfind(':');
  FEC_CHECK(colon != std::string_view::npos && colon > 0 && colon + 1 < named_seed.size(), ValueError,
            "kitchen_seed_state(): expected NAME:SEED (a task or scene name), got '", named_seed, "'");
  const std::string_view name = named_seed.substr(0, colon), digits = named_seed.substr(colon + 1);
  std::uint64_t seed = 0;
  const auto [end, ec] = std::from_chars(digits.data(), digits.data() + digits.size(), seed);
  FEC_CHECK(ec == std::errc() && end == digits.data() + digits.size(), ValueError,
            "kitchen_seed_state(): seed must be a non-negative integer, got '", digits, "'");
  kitchen::SceneState s;
  if (name == "calvin" || name == "robocasa") {
    Generator g(seed);
    s = kitchen::sample_scene(kitchen::scene_from_name(name), g);
  } else {
    s = kitchen::sample_initial_state(kitchen::task_from_name(name), seed);
  }
  return grounding::SceneState::from_json(kitchen::to_json(s));
}

}  // namespace fec::examples

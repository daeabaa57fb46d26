// fuzz_grounding_json: what the grounding library reads from files and model servers, on
// arbitrary text: the ontology (both scenes, then lint), the TaskSpec and the scene state. Bad
// input may be refused with a fec::Error; nothing else may escape, crash or leak.
#include <cstddef>
#include <cstdint>
#include <string_view>

#include <nlohmann/json.hpp>

#include "fec/grounding/lint.hpp"
#include "fec/grounding/ontology.hpp"
#include "fec/grounding/scene_state.hpp"
#include "fec/grounding/task_spec.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  const nlohmann::json j = nlohmann::json::parse(text, nullptr, /*allow_exceptions=*/false);
  if (j.is_discarded()) return 0;
  for (std::string_view scene : {"calvin", "robocasa"}) {
    try {
      const auto o = fec::grounding::Ontology::from_json(j, scene);
      (void)fec::grounding::lint(o);
    } catch (const fec::Error&) {
    }
  }
  try {
    (void)fec::grounding::TaskSpec::from_json(j).to_json();
  } catch (const fec::Error&) {
  }
  try {
    (void)fec::grounding::SceneState::from_json(j).to_json();
  } catch (const fec::Error&) {
  }
  return 0;
}

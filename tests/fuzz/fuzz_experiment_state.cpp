// fuzz_experiment_state: fec-experiment's resume state on arbitrary text: the protocol
// fingerprint (protocol.json) and the record files (JSON lines of episodes and curve points).
// Bad input may be refused with a fec::Error; nothing else may escape, crash or leak.
#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <string_view>

#include <nlohmann/json.hpp>

#include "experiment/protocol.hpp"
#include "experiment/records.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  namespace ex = fec::experiment;
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  const nlohmann::json j = nlohmann::json::parse(text, nullptr, /*allow_exceptions=*/false);
  if (!j.is_discarded()) {
    try {
      (void)ex::Protocol::from_json(j).to_json();
    } catch (const fec::Error&) {
    }
  }
  static const std::filesystem::path path =
      std::filesystem::temp_directory_path() / ("fec_fuzz_records_" + std::to_string(::getpid()) + ".jsonl");
  {
    std::ofstream out(path, std::ios::binary | std::ios::trunc);
    out.write(text.data(), static_cast<std::streamsize>(text.size()));
  }
  try {
    for (const auto& line : ex::read_jsonl(path)) {
      try {
        (void)ex::EpisodeRecord::from_json(line);
      } catch (const fec::Error&) {
      }
      try {
        (void)ex::CurvePoint::from_json(line);
      } catch (const fec::Error&) {
      }
    }
  } catch (const fec::Error&) {
  }
  return 0;
}

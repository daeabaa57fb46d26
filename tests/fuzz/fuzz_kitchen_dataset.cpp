// fuzz_kitchen_dataset: the kitchen dataset index (index.json of kitchen::save_dataset) on
// arbitrary text, next to one valid episode file, so that well-formed entries reach the
// episode's tensors. Bad input may be refused with a fec::Error; nothing else may escape,
// crash, leak or read a file outside the dataset folder.
#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <fstream>

#include "kitchen/dataset.hpp"

namespace {
std::filesystem::path dataset_dir;
}

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  dataset_dir = std::filesystem::temp_directory_path() / ("fec_fuzz_dataset_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dataset_dir);
  fec::kitchen::RecordOptions r;
  r.width = r.height = 8;
  r.max_steps = 6;
  fec::kitchen::save_dataset(dataset_dir, {fec::kitchen::record_episode(fec::kitchen::TaskId::turn_on_led, 1, r)});
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  {
    std::ofstream out(dataset_dir / "index.json", std::ios::binary | std::ios::trunc);
    out.write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
  }
  try {
    (void)fec::kitchen::load_dataset(dataset_dir);
  } catch (const fec::Error&) {
  }
  return 0;
}

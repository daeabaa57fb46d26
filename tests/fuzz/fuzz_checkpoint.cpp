// fuzz_checkpoint: the checkpoint loader (io::load_checkpoint) on arbitrary files, into the
// test model of tests/io (a small net, AdamW, a warm-up cosine schedule, two generators), strict
// and not. A bad file may be refused with a fec::Error; nothing else may escape, crash or leak.
// With FEC_FUZZ_WRITE_SEED=<file> it writes a valid checkpoint there (the seed corpus) and exits.
#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>

#include "../io/checkpoint_test_model.hpp"

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  if (const char* seed = std::getenv("FEC_FUZZ_WRITE_SEED")) {
    fec::io::test::Trainer<float> t(3);
    t.train_step();
    t.train_step();
    fec::io::save_checkpoint<float>(seed, t.checkpoint({{"note", "fuzz seed"}}));
    std::exit(0);
  }
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static const std::filesystem::path path =
      std::filesystem::temp_directory_path() / ("fec_fuzz_checkpoint_" + std::to_string(::getpid()) + ".safetensors");
  {
    std::ofstream out(path, std::ios::binary | std::ios::trunc);
    out.write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
  }
  for (bool strict : {true, false}) {
    fec::io::test::Trainer<float> t(1);
    auto targets = t.targets();
    targets.strict = strict;
    try {
      (void)fec::io::load_checkpoint<float>(path, targets);
    } catch (const fec::Error&) {
    }
  }
  return 0;
}

// fuzz_safetensors: the safetensors reader on arbitrary bytes, from memory and from a file.
// Every tensor the header declares is read (as float and as raw bytes); the reader may refuse
// the input with a fec::Error, and must never crash, leak or read out of bounds.
#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <vector>

#include "fec/io/safetensors.hpp"
#include "fec/io/tensor_file.hpp"

namespace {

void read_all(const fec::io::SafetensorsFile& f) {
  for (const auto& e : f.entries()) {
    if (e.byte_size() > (std::uint64_t{1} << 24)) continue;  // the fuzzer's memory limit, not a finding
    (void)f.read_raw(e.name);
    try {
      (void)f.read_as<float>(e.name);
    } catch (const fec::Error&) {
    }
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  std::vector<std::byte> bytes(size);
  for (std::size_t i = 0; i < size; ++i) bytes[i] = static_cast<std::byte>(data[i]);
  try {
    read_all(fec::io::SafetensorsFile::from_bytes(bytes));
  } catch (const fec::Error&) {
  }
  // The same bytes as a file: the path the programs take (open, then load_tensors).
  static const std::filesystem::path path =
      std::filesystem::temp_directory_path() / ("fec_fuzz_safetensors_" + std::to_string(::getpid()) + ".safetensors");
  {
    std::ofstream out(path, std::ios::binary | std::ios::trunc);
    out.write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
  }
  try {
    const auto f = fec::io::SafetensorsFile::open(path);
    std::uint64_t total = 0;
    for (const auto& e : f.entries()) total += e.byte_size();
    if (total <= (std::uint64_t{1} << 24)) (void)fec::io::load_tensors<float>(f);
  } catch (const fec::Error&) {
  }
  return 0;
}

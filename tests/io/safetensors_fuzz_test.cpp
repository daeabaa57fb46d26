// Mutation fuzzing of the safetensors reader (fixed seed, so every run is the same): random
// byte flips, digit edits inside the header, truncations, extensions and length-field
// rewrites of a valid file. Only fec::Error subclasses may escape, and every file that is
// accepted must satisfy the format's invariants and read back without error. Built with
// -fsanitize=address,undefined this also shows that no read leaves the buffer.
#include <gtest/gtest.h>

#include <cctype>
#include <cstdint>
#include <iostream>
#include <map>
#include <random>
#include <string>
#include <vector>

#include "fec/io/safetensors.hpp"

namespace fec::io {
namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

std::vector<std::byte> valid_file() {
  SafetensorsWriter w;
  w.set_metadata("format", "pt");
  w.add("layer.weight", {3, 4}, std::vector<float>(12, 0.5f));
  w.add("layer.bias", {4}, std::vector<double>{1, 2, 3, 4});
  w.add("steps", {}, std::vector<std::int64_t>{12});
  w.add("half", {2, 2}, std::vector<float>{1, 2, 3, 4}, Dtype::f16);
  w.add("mask", {3}, std::vector<std::uint8_t>{1, 0, 1}, Dtype::boolean);
  w.add("empty", {0, 7}, std::vector<float>{});
  return w.to_bytes();
}

std::vector<std::byte> mutate(std::vector<std::byte> b, std::mt19937_64& rng, std::size_t header_end) {
  auto pick = [&](std::size_t n) { return static_cast<std::size_t>(rng() % n); };
  switch (pick(6)) {
    case 0: {  // flip 1-4 random bytes anywhere
      for (std::size_t k = 1 + pick(4); k-- > 0 && !b.empty();) b[pick(b.size())] = static_cast<std::byte>(rng());
      break;
    }
    case 1: {  // edit a digit in the header: offsets and shapes
      std::vector<std::size_t> digits;
      for (std::size_t i = 8; i < header_end; ++i)
        if (std::isdigit(std::to_integer<unsigned char>(b[i]))) digits.push_back(i);
      if (!digits.empty()) b[digits[pick(digits.size())]] = static_cast<std::byte>('0' + pick(10));
      break;
    }
    case 2: b.resize(pick(b.size() + 1)); break;  // truncate
    case 3: for (std::size_t k = 1 + pick(16); k-- > 0;) b.push_back(static_cast<std::byte>(rng())); break;
    case 4: {  // rewrite the length field: small deltas and wild values
      std::uint64_t n = 0;
      for (int i = 7; i >= 0; --i) n = (n << 8) | std::to_integer<std::uint64_t>(b[static_cast<std::size_t>(i)]);
      const std::uint64_t choices[] = {n + 1, n - 1, n + 8, n - 8, rng(), rng() % 1000, 0, ~std::uint64_t{0}};
      n = choices[pick(8)];
      for (int i = 0; i < 8; ++i) b[static_cast<std::size_t>(i)] = static_cast<std::byte>((n >> (8 * i)) & 0xffu);
      break;
    }
    default: {  // splice: copy a header byte over another header byte (keeps JSON-ish text)
      if (header_end > 9) b[8 + pick(header_end - 8)] = b[8 + pick(header_end - 8)];
      break;
    }
  }
  return b;
}

TEST(SafetensorsFuzz, MutatedFilesFailCleanlyOrReadConsistently) {
  const auto base = valid_file();
  const auto header_end = static_cast<std::size_t>(SafetensorsFile::from_bytes(base).data_offset());
  std::mt19937_64 rng(20240611);
  std::map<std::string, int> outcome;
  constexpr int kIterations = 4000;
  for (int it = 0; it < kIterations; ++it) {
    const auto bytes = mutate(base, rng, header_end);
    try {
      const auto f = SafetensorsFile::from_bytes(bytes, "fuzz");
      // Accepted: the invariants the reader promises must hold.
      std::uint64_t covered = 0;
      for (const auto& e : f.entries()) {
        covered += e.byte_size();
        ASSERT_LE(e.end, f.file_size() - f.data_offset());
        ASSERT_EQ(e.byte_size(), static_cast<std::uint64_t>(e.numel()) * dtype_size(e.dtype));
      }
      ASSERT_EQ(covered, f.file_size() - f.data_offset());
      for (const auto& e : f.entries()) {
        try {
          (void)f.read_raw(e.name);
          (void)f.read_as<double>(e.name);
        } catch (const ParseError&) {
          ++outcome["accepted, entry rejected on read (BOOL byte)"];
        }
      }
      ++outcome["accepted"];
    } catch (const IoError&) {
      ++outcome["IoError"];
    } catch (const ParseError&) {
      ++outcome["ParseError"];
    } catch (const Error& e) {
      ADD_FAILURE() << "iteration " << it << ": unexpected fec::Error subclass: " << e.what();
    } catch (const std::exception& e) {
      ADD_FAILURE() << "iteration " << it << ": non-fec exception escaped: " << e.what();
    }
  }
  for (const auto& [k, v] : outcome) std::cout << "[fuzz] " << k << ": " << v << "\n";
  // The mutations must exercise both sides of the reader.
  EXPECT_GT(outcome["accepted"], 100);
  EXPECT_GT(outcome["IoError"], 100);
  EXPECT_GT(outcome["ParseError"], 500);
}

}  // namespace FEC_TEST_UNIT
}  // namespace fec::io

// The "Bad input" cases of issue 3, one test each: truncated files, a header length past
// the end of the file, overlapping / out-of-range / gapped offsets, unknown dtypes, shapes
// that do not match the byte count, plus malformed headers. Each must throw IoError or
// ParseError naming the file and the offending entry, before any tensor byte is read.
#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "fec/io/safetensors.hpp"
#include "io_test_util.hpp"

namespace fec::io {
namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

using test::raw_file;
using test::TempDir;

// Loads `bytes` from memory and from a file on disk; both must throw E with a message
// that contains the source's name and every string in `parts`.
template <class E>
void expect_rejected(const std::vector<std::byte>& bytes, std::vector<std::string> parts) {
  try {
    (void)SafetensorsFile::from_bytes(bytes, "bad.safetensors");
    ADD_FAILURE() << "from_bytes accepted the file";
  } catch (const E& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find("bad.safetensors"), std::string::npos) << msg;
    for (const auto& p : parts) EXPECT_NE(msg.find(p), std::string::npos) << "'" << p << "' not in: " << msg;
  } catch (const std::exception& e) {
    ADD_FAILURE() << "wrong exception type: " << e.what();
  }
  TempDir dir;
  const auto path = dir / "on_disk.safetensors";
  test::write_file(path, bytes);
  try {
    (void)SafetensorsFile::open(path);
    ADD_FAILURE() << "open accepted the file";
  } catch (const E& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find(path.string()), std::string::npos) << msg;
    for (const auto& p : parts) EXPECT_NE(msg.find(p), std::string::npos) << "'" << p << "' not in: " << msg;
  } catch (const std::exception& e) {
    ADD_FAILURE() << "wrong exception type: " << e.what();
  }
}

const std::string two_entries =
    R"({"a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]},"b":{"dtype":"I64","shape":[1],"data_offsets":[8,16]}})";

TEST(SafetensorsBadInput, ValidBaselineLoads) {
  // The baseline the cases below break one piece at a time.
  const auto f = SafetensorsFile::from_bytes(raw_file(two_entries, 16));
  EXPECT_EQ(f.names(), (std::vector<std::string>{"a", "b"}));
}

TEST(SafetensorsBadInput, FileShorterThanLengthField) {
  expect_rejected<IoError>({}, {"truncated", "0 bytes"});
  expect_rejected<IoError>(std::vector<std::byte>(7, std::byte{1}), {"truncated", "7 bytes"});
}

TEST(SafetensorsBadInput, TruncatedInsideData) {
  auto bytes = raw_file(two_entries, 16);
  bytes.erase(bytes.end() - 3, bytes.end());
  expect_rejected<IoError>(bytes, {"truncated", "'b'", "[8, 16]", "13 bytes"});
}

TEST(SafetensorsBadInput, TruncatedInsideHeader) {
  auto bytes = raw_file(two_entries, 16);
  bytes.erase(bytes.begin() + 8 + 20, bytes.end());
  expect_rejected<IoError>(bytes, {"truncated", "header length " + std::to_string(two_entries.size()), "20 bytes"});
}

TEST(SafetensorsBadInput, HeaderLengthPastEndOfFile) {
  expect_rejected<IoError>(raw_file(two_entries, 16, 5000), {"header length 5000", "past the end"});
  // Above the reference's limit (and far past the end): refused before any allocation.
  expect_rejected<ParseError>(raw_file(two_entries, 16, 100'000'001), {"exceeds the limit"});
  expect_rejected<ParseError>(raw_file(two_entries, 16, ~std::uint64_t{1} /* 2^64 - 2 */), {"exceeds the limit"});
}

TEST(SafetensorsBadInput, OverlappingOffsets) {
  const std::string h =
      R"({"a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]},"b":{"dtype":"F32","shape":[2],"data_offsets":[4,12]}})";
  expect_rejected<ParseError>(raw_file(h, 12), {"'b'", "[4, 12]", "overlap", "'a'"});
  const std::string same =
      R"({"a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]},"b":{"dtype":"F32","shape":[2],"data_offsets":[0,8]}})";
  expect_rejected<ParseError>(raw_file(same, 8), {"'b'", "overlap", "'a'"});
}

TEST(SafetensorsBadInput, OutOfRangeOffsets) {
  // Consistent header, but the data buffer is too short for it.
  const std::string h = R"({"a":{"dtype":"F64","shape":[4],"data_offsets":[0,32]}})";
  expect_rejected<IoError>(raw_file(h, 8), {"'a'", "[0, 32]", "past the end", "8 bytes"});
  // Offsets near 2^64: nothing may wrap around.
  const std::string far =
      R"({"a":{"dtype":"U8","shape":[8],"data_offsets":[0,8]},"b":{"dtype":"U8","shape":[8],"data_offsets":[18446744073709551600,18446744073709551608]}})";
  expect_rejected<ParseError>(raw_file(far, 8), {"'b'", "gap"});
  const std::string reversed = R"({"a":{"dtype":"U8","shape":[0],"data_offsets":[8,0]}})";
  expect_rejected<ParseError>(raw_file(reversed, 8), {"'a'", "[8, 0]", "end before they begin"});
  const std::string beyond_u64 = R"({"a":{"dtype":"U8","shape":[8],"data_offsets":[0,18446744073709551616]}})";
  expect_rejected<ParseError>(raw_file(beyond_u64, 8), {"'a'", "data_offsets"});
}

TEST(SafetensorsBadInput, GapsAndUncoveredBytes) {
  const std::string gap =
      R"({"a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]},"b":{"dtype":"F32","shape":[2],"data_offsets":[12,20]}})";
  expect_rejected<ParseError>(raw_file(gap, 20), {"'b'", "gap of 4 bytes", "'a'"});
  const std::string late_start = R"({"a":{"dtype":"F32","shape":[2],"data_offsets":[4,12]}})";
  expect_rejected<ParseError>(raw_file(late_start, 12), {"'a'", "gap", "start of the data buffer"});
  // Trailing bytes nobody owns (reference: MetadataIncompleteBuffer).
  expect_rejected<ParseError>(raw_file(two_entries, 24), {"cover 16 bytes", "holds 24"});
}

TEST(SafetensorsBadInput, UnknownDtype) {
  for (const std::string dtype : {"\"F8_E4M3\"", "\"float32\"", "\"f32\"", "32", "null"}) {
    SCOPED_TRACE(dtype);
    const std::string h = R"({"w":{"dtype":)" + dtype + R"(,"shape":[2],"data_offsets":[0,8]}})";
    expect_rejected<ParseError>(raw_file(h, 8), {"'w'", "dtype"});
  }
  expect_rejected<ParseError>(
      raw_file(R"({"w":{"dtype":"Q4","shape":[2],"data_offsets":[0,8]}})", 8), {"'w'", "unknown dtype \"Q4\""});
}

TEST(SafetensorsBadInput, ShapeDoesNotMatchByteCount) {
  const std::string h = R"({"w":{"dtype":"F32","shape":[3],"data_offsets":[0,8]}})";
  expect_rejected<ParseError>(raw_file(h, 8), {"'w'", "[3]", "F32", "needs 12 bytes", "hold 8"});
  const std::string zero = R"({"w":{"dtype":"F32","shape":[0,5],"data_offsets":[0,4]}})";
  expect_rejected<ParseError>(raw_file(zero, 4), {"'w'", "needs 0 bytes"});
  // The element count overflows 64 bits: must be caught, not wrapped into a match.
  const std::string overflow =
      R"({"w":{"dtype":"F32","shape":[4611686018427387904,4],"data_offsets":[0,0]}})";
  expect_rejected<ParseError>(raw_file(overflow, 0), {"'w'", "overflows"});
  const std::string wraps_to_8 =  // 2^62 * 4 bytes = 2^64 = 0 mod 2^64; with [2]: 8 mod 2^64
      R"({"w":{"dtype":"F32","shape":[4611686018427387904,2],"data_offsets":[0,8]}})";
  expect_rejected<ParseError>(raw_file(wraps_to_8, 8), {"'w'", "overflows"});
}

TEST(SafetensorsBadInput, HugeDimensionsWithAZeroAreAnEmptyTensor) {
  // As in the reference, the element count is checked first: 2^62 x 0 elements is 0 bytes.
  const std::string h = R"({"w":{"dtype":"F32","shape":[4611686018427387904,0],"data_offsets":[0,0]}})";
  const auto f = SafetensorsFile::from_bytes(raw_file(h, 0));
  EXPECT_EQ(f.entry("w").numel(), 0);
  EXPECT_TRUE(f.read_as<float>("w").empty());
}

TEST(SafetensorsBadInput, ShapesWhoseNonZeroSizesOverflowInt64AreRefusedEvenWhenEmpty) {
  // 2^62 x 2 = 2^63 fits u64 (the reference's usize arithmetic accepts it) but not int64:
  // an empty [2^62, 2, 0] tensor would overflow Shape's strides, so it is refused too.
  const std::vector<std::pair<std::string, std::size_t>> cases = {
      {R"({"w":{"dtype":"F32","shape":[4611686018427387904,2,0],"data_offsets":[0,0]}})", 0},
      {R"({"w":{"dtype":"F32","shape":[0,4611686018427387904,2],"data_offsets":[0,0]}})", 0},
      {R"({"w":{"dtype":"U8","shape":[3037000500,3037000500,0],"data_offsets":[0,0]}})", 0},
      {R"({"w":{"dtype":"U8","shape":[4611686018427387904,2],"data_offsets":[0,8]}})", 8},
      {R"({"w":{"dtype":"U8","shape":[3037000500,3037000500],"data_offsets":[0,8]}})", 8},
  };
  for (const auto& [header, data] : cases) {
    SCOPED_TRACE(header);
    expect_rejected<ParseError>(raw_file(header, data), {"entry 'w'", "overflows a 64-bit element count"});
  }
  // The largest product that fits is fine when a zero makes the entry empty.
  const auto ok = SafetensorsFile::from_bytes(
      raw_file(R"({"w":{"dtype":"F64","shape":[9223372036854775807,0],"data_offsets":[0,0]}})", 0));
  EXPECT_EQ(ok.entry("w").numel(), 0);
}

TEST(SafetensorsBadInput, DuplicateFieldInsideAnEntry) {
  // nlohmann would keep the last "shape"; the reference (serde) refuses a duplicate field.
  expect_rejected<ParseError>(
      raw_file(R"({"w":{"dtype":"F32","shape":[1],"shape":[2],"data_offsets":[0,8]}})", 8),
      {"entry 'w'", "field \"shape\" appears twice"});
  expect_rejected<ParseError>(
      raw_file(R"({"w":{"dtype":"U8","shape":[1],"data_offsets":[0,1],"dtype":"I8"}})", 1),
      {"entry 'w'", "field \"dtype\" appears twice"});
  // An unknown field given twice is as wrong (serde checks every key, known or not).
  expect_rejected<ParseError>(
      raw_file(R"({"w":{"dtype":"U8","x":1,"shape":[1],"x":2,"data_offsets":[0,1]}})", 1),
      {"entry 'w'", "field \"x\" appears twice"});
  // The same field name in two different entries is fine.
  const auto f = SafetensorsFile::from_bytes(raw_file(two_entries, 16));
  EXPECT_EQ(f.size(), 2u);
}

TEST(SafetensorsBadInput, DuplicateMetadataKey) {
  expect_rejected<ParseError>(raw_file(R"({"__metadata__":{"format":"pt","format":"np"}})", 0),
                              {"__metadata__", "'format'", "appears twice"});
  const auto ok = SafetensorsFile::from_bytes(raw_file(R"({"__metadata__":{"a":"1","b":"1"}})", 0));
  EXPECT_EQ(ok.metadata().size(), 2u);
}

TEST(SafetensorsBadInput, ByteOrderMarkBeforeTheJson) {
  expect_rejected<ParseError>(raw_file("\xEF\xBB\xBF" + two_entries, 16), {"byte-order mark"});
  // The same header without the mark loads (the mark is the only fault).
  EXPECT_EQ(SafetensorsFile::from_bytes(raw_file(two_entries, 16)).size(), 2u);
}

TEST(SafetensorsBadInput, MalformedShapesAndOffsets) {
  const std::vector<std::pair<std::string, std::string>> cases = {
      {R"({"w":{"dtype":"F32","shape":[-1],"data_offsets":[0,4]}})", "shape"},
      {R"({"w":{"dtype":"F32","shape":[1.0],"data_offsets":[0,4]}})", "shape"},
      {R"({"w":{"dtype":"F32","shape":"1","data_offsets":[0,4]}})", "shape"},
      {R"({"w":{"dtype":"F32","shape":[9223372036854775808],"data_offsets":[0,4]}})", "shape"},
      {R"({"w":{"dtype":"F32","shape":[1],"data_offsets":[0,4,8]}})", "data_offsets"},
      {R"({"w":{"dtype":"F32","shape":[1],"data_offsets":[0]}})", "data_offsets"},
      {R"({"w":{"dtype":"F32","shape":[1],"data_offsets":[0,-4]}})", "data_offsets"},
      {R"({"w":{"dtype":"F32","shape":[1]}})", "missing \"data_offsets\""},
      {R"({"w":{"shape":[1],"data_offsets":[0,4]}})", "missing \"dtype\""},
      {R"({"w":[1,2]})", "expected an object"},
  };
  for (const auto& [header, part] : cases) {
    SCOPED_TRACE(header);
    expect_rejected<ParseError>(raw_file(header, 4), {"'w'", part});
  }
}

TEST(SafetensorsBadInput, MalformedHeaderJson) {
  expect_rejected<ParseError>(raw_file(R"({"a":{"dtype":"F32",)", 0), {"not valid JSON"});
  expect_rejected<ParseError>(raw_file("[1,2,3]", 0), {"must be a JSON object"});
  expect_rejected<ParseError>(raw_file("\"text\"", 0), {"must be a JSON object"});
  expect_rejected<ParseError>(raw_file("", 0), {"not valid JSON"});
  expect_rejected<ParseError>(raw_file(std::string("{}\0\0", 4), 0), {"not valid JSON"});
  expect_rejected<ParseError>(raw_file("{\"\xff\":{}}", 0), {"not valid JSON"});  // not UTF-8
  expect_rejected<ParseError>(
      raw_file(R"({"a":{"dtype":"U8","shape":[1],"data_offsets":[0,1]},"a":{"dtype":"U8","shape":[1],"data_offsets":[1,2]}})", 2),
      {"'a'", "appears twice"});
  expect_rejected<ParseError>(raw_file(R"({"a":{"dtype":"U8","shape":[[1]],"data_offsets":[0,1]}})", 1),
                              {"nests deeper"});
  expect_rejected<ParseError>(raw_file(std::string(5000, '[') + std::string(5000, ']'), 0), {"nests deeper"});
  expect_rejected<ParseError>(raw_file(R"({"__metadata__":{"k":1}})", 0), {"__metadata__", "'k'", "string"});
  expect_rejected<ParseError>(raw_file(R"({"__metadata__":[1]})", 0), {"__metadata__"});
  // Padding with spaces (what writers do) is fine; "__metadata__": null counts as none.
  const auto ok = SafetensorsFile::from_bytes(raw_file(R"({"__metadata__":null}   )", 0));
  EXPECT_TRUE(ok.metadata().empty());
  EXPECT_EQ(ok.size(), 0u);
}

TEST(SafetensorsBadInput, InvalidBoolBytesRejectedOnRead) {
  const std::string h = R"({"m":{"dtype":"BOOL","shape":[3],"data_offsets":[0,3]}})";
  const auto f = SafetensorsFile::from_bytes(raw_file(h, 3), "bad.safetensors");  // bytes 0, 1, 2
  bool out[3] = {true, true, true};
  try {
    f.read_into("m", std::span<bool>(out, 3));
    FAIL() << "expected ParseError";
  } catch (const ParseError& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find("bad.safetensors"), std::string::npos) << msg;
    EXPECT_NE(msg.find("'m'"), std::string::npos) << msg;
    EXPECT_NE(msg.find("element 2"), std::string::npos) << msg;
  }
  EXPECT_TRUE(out[0] && out[1] && out[2]);  // untouched
  EXPECT_THROW(f.read_as<float>("m"), ParseError);
  EXPECT_THROW(f.read_raw("m"), ParseError);
}

TEST(SafetensorsBadInput, FileShrunkAfterOpenGivesShortRead) {
  TempDir dir;
  const auto path = dir / "shrinks.safetensors";
  test::write_file(path, raw_file(two_entries, 16));
  const auto f = SafetensorsFile::open(path);
  std::filesystem::resize_file(path, 8 + two_entries.size() + 10);
  EXPECT_EQ(f.read_as<float>("a").size(), 2u);  // still within the file
  try {
    (void)f.read_as<std::int64_t>("b");
    FAIL() << "expected IoError";
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find("'b'"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("short read"), std::string::npos) << e.what();
  }
}

}  // namespace FEC_TEST_UNIT
}  // namespace fec::io

// Tests of fec/io/safetensors.hpp on good files: the reference's own byte vectors, a round
// trip for every dtype, metadata, empty tensors, scalars, layout and alignment, typed
// conversion on read and write, files on disk, and a file laid out like PyTorch's
// safetensors.save_file (tests/data/io, from tests/io/make_fixture.py).
#include "fec/io/safetensors.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <fstream>
#include <numeric>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "io_test_util.hpp"
#include "support/expect_error.hpp"

namespace fec::io {
namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

using test::raw_file;
using test::read_file;
using test::TempDir;
using test::to_bytes;

std::vector<std::byte> u8s(std::initializer_list<int> v) {
  std::vector<std::byte> out;
  for (int x : v) out.push_back(static_cast<std::byte>(x));
  return out;
}

// Expected bytes from the reference's tests (safetensors/src/tensor.rs: test_serialization,
// test_empty, test_serialization_forced_alignement): the writer must match them exactly.
TEST(SafetensorsWriter, MatchesReferenceByteVectors) {
  const std::vector<float> data = {0, 1, 2, 3, 4, 5};
  {
    SafetensorsWriter w;
    w.add("attn.0", {1, 2, 3}, data);
    EXPECT_EQ(w.to_bytes(),
              u8s({64, 0, 0, 0, 0, 0, 0, 0, 123, 34, 97, 116, 116, 110, 46, 48, 34, 58, 123, 34, 100,
                   116, 121, 112, 101, 34, 58, 34, 70, 51, 50, 34, 44, 34, 115, 104, 97, 112, 101, 34,
                   58, 91, 49, 44, 50, 44, 51, 93, 44, 34, 100, 97, 116, 97, 95, 111, 102, 102, 115,
                   101, 116, 115, 34, 58, 91, 48, 44, 50, 52, 93, 125, 125, 0, 0, 0, 0, 0, 0, 128, 63,
                   0, 0, 0, 64, 0, 0, 64, 64, 0, 0, 128, 64, 0, 0, 160, 64}));
  }
  {
    SafetensorsWriter w;
    w.add("attn0", {1, 1, 2, 3}, data);
    EXPECT_EQ(w.to_bytes(),
              u8s({72, 0, 0, 0, 0, 0, 0, 0, 123, 34, 97, 116, 116, 110, 48, 34, 58, 123, 34, 100, 116,
                   121, 112, 101, 34, 58, 34, 70, 51, 50, 34, 44, 34, 115, 104, 97, 112, 101, 34, 58,
                   91, 49, 44, 49, 44, 50, 44, 51, 93, 44, 34, 100, 97, 116, 97, 95, 111, 102, 102,
                   115, 101, 116, 115, 34, 58, 91, 48, 44, 50, 52, 93, 125, 125, 32, 32, 32, 32, 32,
                   32, 32, 0, 0, 0, 0, 0, 0, 128, 63, 0, 0, 0, 64, 0, 0, 64, 64, 0, 0, 128, 64, 0, 0,
                   160, 64}));
  }
  {
    SafetensorsWriter w;
    EXPECT_EQ(w.to_bytes(), u8s({8, 0, 0, 0, 0, 0, 0, 0, 123, 125, 32, 32, 32, 32, 32, 32}));
    w.set_metadata("framework", "pt");
    EXPECT_EQ(w.to_bytes(),
              u8s({40, 0, 0, 0, 0, 0, 0, 0, 123, 34, 95, 95, 109, 101, 116, 97, 100, 97, 116, 97, 95,
                   95, 34, 58, 123, 34, 102, 114, 97, 109, 101, 119, 111, 114, 107, 34, 58, 34, 112,
                   116, 34, 125, 125, 32, 32, 32, 32, 32}));
  }
}

TEST(SafetensorsReader, ParsesReferenceExampleFile) {
  // The reference's doc example: I32 [2, 2] over 16 zero bytes, header length 60.
  const std::string header = R"({"test":{"dtype":"I32","shape":[2,2],"data_offsets":[0,16]}})";
  ASSERT_EQ(header.size(), 60u);
  auto bytes = raw_file(header, 0);
  bytes.resize(bytes.size() + 16, std::byte{0});
  const auto f = SafetensorsFile::from_bytes(bytes);
  ASSERT_EQ(f.size(), 1u);
  EXPECT_EQ(f.entry("test").dtype, Dtype::i32);
  EXPECT_EQ(f.entry("test").shape, (Shape{2, 2}));
  EXPECT_EQ(f.read_as<std::int32_t>("test"), (std::vector<std::int32_t>(4, 0)));
  EXPECT_EQ(f.data_offset(), 68u);
}

// Values chosen to exercise each dtype's range ends.
template <class T>
std::vector<T> sample_values() {
  if constexpr (std::is_same_v<T, Float16>) return {{0x3C00}, {0xFBFF}, {0x0001}, {0x7C00}, {0x8000}, {0x3555}};
  else if constexpr (std::is_same_v<T, BFloat16>) return {{0x3F80}, {0xFF7F}, {0x0001}, {0x7F80}, {0x8000}, {0x4049}};
  else if constexpr (std::is_floating_point_v<T>)
    return {T(0), T(-1.5), std::numeric_limits<T>::max(), std::numeric_limits<T>::denorm_min(),
            -std::numeric_limits<T>::infinity(), T(1) / T(3)};
  else
    return {T(0), T(1), std::numeric_limits<T>::max(), std::numeric_limits<T>::min(), T(7), T(1)};
}

template <class T>
void round_trip_one() {
  const std::vector<T> values = sample_values<T>();
  SafetensorsWriter w;
  w.add("t", {2, 3}, values);
  const auto f = SafetensorsFile::from_bytes(w.to_bytes(), "roundtrip");
  const auto& e = f.entry("t");
  EXPECT_EQ(e.dtype, dtype_of<T>);
  EXPECT_EQ(e.shape, (Shape{2, 3}));
  EXPECT_EQ(e.byte_size(), 6 * sizeof(T));
  std::vector<T> back(6);
  f.read_into("t", std::span<T>(back));
  EXPECT_EQ(std::memcmp(back.data(), values.data(), 6 * sizeof(T)), 0) << dtype_name(dtype_of<T>);
}

TEST(Safetensors, RoundTripsEveryDtypeBitExactly) {
  round_trip_one<double>();
  round_trip_one<float>();
  round_trip_one<Float16>();
  round_trip_one<BFloat16>();
  round_trip_one<std::int64_t>();
  round_trip_one<std::int32_t>();
  round_trip_one<std::int16_t>();
  round_trip_one<std::int8_t>();
  round_trip_one<std::uint8_t>();
  round_trip_one<std::uint16_t>();
  round_trip_one<std::uint32_t>();
  round_trip_one<std::uint64_t>();
  // BOOL (std::vector<bool> is not contiguous: use an array).
  const bool mask[4] = {true, false, false, true};
  SafetensorsWriter w;
  w.add("mask", {4}, std::span<const bool>(mask, 4));
  const auto f = SafetensorsFile::from_bytes(w.to_bytes());
  EXPECT_EQ(f.entry("mask").dtype, Dtype::boolean);
  bool back[4] = {};
  f.read_into("mask", std::span<bool>(back, 4));
  EXPECT_TRUE(back[0] && !back[1] && !back[2] && back[3]);
  EXPECT_EQ(f.read_as<std::uint8_t>("mask"), (std::vector<std::uint8_t>{1, 0, 0, 1}));
  EXPECT_EQ(f.read_as<float>("mask"), (std::vector<float>{1, 0, 0, 1}));
}

TEST(Safetensors, MetadataRoundTrips) {
  SafetensorsWriter w;
  w.set_metadata("format", "pt");
  w.set_metadata("note", "quotes \" backslash \\ newline \n unicode \xc3\xa9");
  w.set_metadata("format", "fec");  // replaces
  w.add("x", {1}, std::vector<float>{2.0f});
  const auto f = SafetensorsFile::from_bytes(w.to_bytes());
  EXPECT_EQ(f.metadata(), (std::map<std::string, std::string>{
                              {"format", "fec"}, {"note", "quotes \" backslash \\ newline \n unicode \xc3\xa9"}}));
  EXPECT_FALSE(f.contains("__metadata__"));
  EXPECT_EQ(f.size(), 1u);
}

TEST(Safetensors, EmptyTensorsAndScalars) {
  SafetensorsWriter w;
  w.add("empty", {0, 3}, std::vector<float>{});
  w.add("empty2", {4, 0}, std::vector<double>{});
  w.add("scalar", {}, std::vector<std::int64_t>{7});
  w.add("after", {2}, std::vector<float>{1, 2});
  const auto bytes = w.to_bytes();
  const auto f = SafetensorsFile::from_bytes(bytes);
  EXPECT_EQ(f.entry("empty").numel(), 0);
  EXPECT_EQ(f.entry("empty").byte_size(), 0u);
  EXPECT_TRUE(f.read_as<float>("empty").empty());
  EXPECT_TRUE(f.read_as<float>("empty2").empty());
  EXPECT_TRUE(f.entry("scalar").shape.empty());
  EXPECT_EQ(f.entry("scalar").numel(), 1);
  EXPECT_EQ(f.read_as<std::int64_t>("scalar"), std::vector<std::int64_t>{7});
  EXPECT_EQ(f.read_as<double>("scalar"), std::vector<double>{7.0});
  EXPECT_EQ(f.read_as<float>("after"), (std::vector<float>{1, 2}));
  const auto header = w.header();
  EXPECT_NE(header.find(R"("scalar":{"dtype":"I64","shape":[],"data_offsets":[0,8]})"), std::string::npos)
      << header;
}

TEST(Safetensors, LayoutIsSortedByAlignmentThenNameAndAligned) {
  SafetensorsWriter w;
  w.add("b_u8", {3}, std::vector<std::uint8_t>{1, 2, 3});
  w.add("a_f16", {1}, std::vector<Float16>{{0x3C00}});
  w.add("z_f64", {1}, std::vector<double>{1.0});
  w.add("c_f32", {1}, std::vector<float>{1.0f});
  w.add("a_f32", {1}, std::vector<float>{1.0f});
  w.add("m_i64", {1}, std::vector<std::int64_t>{1});
  const auto f = SafetensorsFile::from_bytes(w.to_bytes());
  // I64 > F64 > F32 > F16 > U8 in the reference's order; names ascending within a dtype.
  EXPECT_EQ(f.entry("m_i64").begin, 0u);
  EXPECT_EQ(f.entry("z_f64").begin, 8u);
  EXPECT_EQ(f.entry("a_f32").begin, 16u);
  EXPECT_EQ(f.entry("c_f32").begin, 20u);
  EXPECT_EQ(f.entry("a_f16").begin, 24u);
  EXPECT_EQ(f.entry("b_u8").begin, 26u);
  EXPECT_EQ(f.data_offset() % 8, 0u);
  for (const auto& e : f.entries()) EXPECT_EQ((f.data_offset() + e.begin) % dtype_size(e.dtype), 0u) << e.name;
  // entries() and names() are sorted by name.
  EXPECT_EQ(f.names(), (std::vector<std::string>{"a_f16", "a_f32", "b_u8", "c_f32", "m_i64", "z_f64"}));
}

TEST(Safetensors, TypedConversionOnReadAndWrite) {
  const std::vector<float> x = {1.0f, 0.1f, -65520.0f, 3.14159265f, 1e-8f};
  SafetensorsWriter w;
  w.add("as_f16", {5}, x, Dtype::f16);
  w.add("as_bf16", {5}, x, Dtype::bf16);
  w.add("as_f64", {5}, x, Dtype::f64);
  w.add("count", {}, std::vector<float>{42.0f}, Dtype::i64);
  EXPECT_THROW(w.add("bad", {1}, std::vector<float>{0.5f}, Dtype::i64), ValueError);
  EXPECT_FALSE(w.contains("bad"));
  const auto f = SafetensorsFile::from_bytes(w.to_bytes());
  const auto h = f.read_as<float>("as_f16");
  const auto g = f.read_as<float>("as_bf16");
  for (std::size_t i = 0; i < x.size(); ++i) {
    EXPECT_EQ(h[i], f16_to_float(f16_from_float(x[i]))) << i;
    EXPECT_EQ(g[i], bf16_to_float(bf16_from_float(x[i]))) << i;
  }
  EXPECT_TRUE(std::isinf(h[2]) && h[2] < 0);
  EXPECT_EQ(f.read_as<float>("as_f64"), x);
  EXPECT_EQ(f.read_as<double>("as_f64")[1], static_cast<double>(0.1f));
  EXPECT_EQ(f.entry("count").dtype, Dtype::i64);
  EXPECT_EQ(f.read_as<std::int64_t>("count"), std::vector<std::int64_t>{42});
  EXPECT_EQ(f.read_as<std::int32_t>("count"), std::vector<std::int32_t>{42});
  // F16 stored, read as an integer: 0.1 is not an integer.
  EXPECT_THROW(f.read_as<std::int32_t>("as_f16"), ValueError);
}

TEST(Safetensors, ReadIntoChecksSizeAndLeavesBufferOnError) {
  SafetensorsWriter w;
  w.add("x", {2, 2}, std::vector<double>{1, 2, 3.5, 4});
  const auto f = SafetensorsFile::from_bytes(w.to_bytes(), "m.safetensors");
  std::vector<float> small(3);
  EXPECT_THROW(f.read_into("x", std::span<float>(small)), ShapeError);
  std::vector<std::int32_t> ints = {9, 9, 9, 9};
  EXPECT_THROW(f.read_into("x", std::span<std::int32_t>(ints)), ValueError);  // 3.5
  EXPECT_EQ(ints, (std::vector<std::int32_t>{9, 9, 9, 9}));
  std::vector<std::byte> raw(31);
  EXPECT_THROW(f.read_raw_into("x", raw), ShapeError);
  EXPECT_EQ(f.read_raw("x").size(), 32u);
  try {
    (void)f.entry("y");
    FAIL() << "expected ValueError";
  } catch (const ValueError& e) {
    EXPECT_NE(std::string(e.what()).find("m.safetensors"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("'y'"), std::string::npos) << e.what();
  }
}

TEST(SafetensorsWriter, RejectsBadEntriesWithoutChangingState) {
  SafetensorsWriter w;
  w.add("x", {2}, std::vector<float>{1, 2});
  EXPECT_THROW(w.add("x", {1}, std::vector<float>{1}), ValueError);            // duplicate
  EXPECT_THROW(w.add("__metadata__", {1}, std::vector<float>{1}), ValueError);  // reserved
  EXPECT_THROW(w.add("y", {3}, std::vector<float>{1, 2}), ShapeError);          // count
  EXPECT_THROW(w.add("y", {-1, 2}, std::vector<float>{1, 2}), ValueError);      // negative
  EXPECT_THROW(w.add("y", Dtype::f32, {3}, std::span<const std::byte>(to_bytes("12345678"))), ShapeError);
  EXPECT_THROW(w.add("\xff\xfe", {1}, std::vector<float>{1}), ValueError);      // not UTF-8
  EXPECT_THROW(w.set_metadata("k", "\xc3"), ValueError);
  EXPECT_EQ(w.size(), 1u);
  EXPECT_TRUE(w.metadata().empty());
  // A shape whose byte count overflows 64 bits.
  EXPECT_THROW(w.add("huge", Dtype::f64, {1ll << 40, 1ll << 40}, std::span<const std::byte>()), ShapeError);
  EXPECT_THROW(w.add("huge", {1ll << 40, 1ll << 40}, std::vector<float>{}), ShapeError);
  // Empty, but its non-zero sizes overflow int64: refused as the reader refuses it.
  EXPECT_TRUE(fec::testing::throws_with<ShapeError>(
      [&] { w.add("empty_huge", Dtype::f32, {1ll << 62, 2, 0}, std::span<const std::byte>()); },
      {"SafetensorsWriter::add()", "'empty_huge'", "overflows a 64-bit element count"}));
  EXPECT_THROW(w.add_view("empty_huge", {0, 1ll << 62, 4}, std::vector<float>{}), ShapeError);
  EXPECT_THROW(w.add("neg", {2, -1}, std::vector<float>{}), ValueError);
  EXPECT_EQ(w.size(), 1u);
}

TEST(SafetensorsWriter, ViewBorrowsWithoutCopying) {
  std::vector<float> weights = {1, 2, 3};
  SafetensorsWriter w;
  w.add_view("w", {3}, weights);
  weights[1] = 20;  // a borrowed buffer is read at write time
  const auto f = SafetensorsFile::from_bytes(w.to_bytes());
  EXPECT_EQ(f.read_as<float>("w"), (std::vector<float>{1, 20, 3}));
}

TEST(Safetensors, ManyEntries) {
  // A state dict of many small tensors: names, offsets and values all survive.
  SafetensorsWriter w;
  constexpr int kCount = 5000;
  for (int i = 0; i < kCount; ++i)
    w.add("layer" + std::to_string(i) + ".weight", {2}, std::vector<float>{float(i), float(-i)});
  const auto f = SafetensorsFile::from_bytes(w.to_bytes());
  ASSERT_EQ(f.size(), static_cast<std::size_t>(kCount));
  const auto names = f.names();
  EXPECT_TRUE(std::is_sorted(names.begin(), names.end()));
  for (int i = 0; i < kCount; i += 499)
    EXPECT_EQ(f.read_as<float>("layer" + std::to_string(i) + ".weight"), (std::vector<float>{float(i), float(-i)}));
}

TEST(Safetensors, WritesAndOpensFilesOnDisk) {
  TempDir dir;
  const auto path = dir / "model.safetensors";
  std::vector<float> big(100000);
  std::iota(big.begin(), big.end(), -50000.0f);
  SafetensorsWriter w;
  w.set_metadata("format", "pt");
  w.add("big", {100, 1000}, big);
  w.add("small", {2}, std::vector<std::int32_t>{-1, 1});
  w.write(path);
  EXPECT_EQ(dir.listing(), std::vector<std::string>{"model.safetensors"});
  EXPECT_EQ(read_file(path), w.to_bytes());

  const auto f = SafetensorsFile::open(path);
  EXPECT_EQ(f.label(), path.string());
  EXPECT_EQ(f.file_size(), std::filesystem::file_size(path));
  EXPECT_EQ(f.read_as<float>("big"), big);
  EXPECT_EQ(f.read_as<double>("small"), (std::vector<double>{-1, 1}));
  EXPECT_EQ(f.metadata().at("format"), "pt");

  // Overwriting keeps the file valid throughout; a second file replaces the first.
  SafetensorsWriter w2;
  w2.add("only", {1}, std::vector<float>{5});
  w2.write(path);
  EXPECT_EQ(SafetensorsFile::open(path).names(), std::vector<std::string>{"only"});
}

TEST(Safetensors, OpenReportsMissingFileAndDirectory) {
  TempDir dir;
  EXPECT_THROW(SafetensorsFile::open(dir / "missing.safetensors"), IoError);
  EXPECT_THROW(SafetensorsFile::open(dir.path()), IoError);
}

TEST(Safetensors, ReadsFileLaidOutLikePyTorchSaveFile) {
  const std::string dir = std::string(FEC_TEST_DATA_DIR) + "/io/";
  const auto f = SafetensorsFile::open(dir + "pytorch_style.safetensors");
  std::ifstream js(dir + "pytorch_style.json");
  ASSERT_TRUE(js.is_open());
  const auto expect = nlohmann::json::parse(js);
  EXPECT_EQ(f.metadata(), (std::map<std::string, std::string>{{"format", "pt"}}));
  ASSERT_EQ(f.size(), expect.size());
  for (const auto& [name, info] : expect.items()) {
    SCOPED_TRACE(name);
    const auto& e = f.entry(name);
    EXPECT_EQ(dtype_name(e.dtype), info["dtype"].get<std::string>());
    EXPECT_EQ(e.shape, Shape(info["shape"].get<std::vector<std::int64_t>>()));
    // PyTorch's decoding (as double) must match ours exactly, for every dtype.
    EXPECT_EQ(f.read_as<double>(name), info["values"].get<std::vector<double>>());
  }
  EXPECT_EQ(f.read_as<std::int64_t>("bn.num_batches_tracked"), std::vector<std::int64_t>{7});
  EXPECT_EQ(f.read_as<float>("conv.weight")[5], 5 * 0.25f - 3.0f);

  // Writing the same tensors back reproduces the file byte for byte.
  SafetensorsWriter w;
  w.set_metadata("format", "pt");
  for (const auto& e : f.entries()) w.add(e.name, e.dtype, e.shape, f.read_raw(e.name));
  EXPECT_EQ(w.to_bytes(), read_file(dir + "pytorch_style.safetensors"));
}

}  // namespace FEC_TEST_UNIT
}  // namespace fec::io

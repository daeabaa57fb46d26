// Tests of fec/io/dtype.hpp: names and sizes, the F16 / BF16 codecs (hand-derived bit
// patterns, PyTorch's own results from tests/data/io/half_golden.json, exhaustive
// round trips) and the conversion rule of convert_elements.
#include "fec/io/dtype.hpp"

#include <gtest/gtest.h>

#include <bit>
#include <cmath>
#include <cstdint>
#include <fstream>
#include <limits>
#include <vector>

#include <nlohmann/json.hpp>

namespace fec::io {
namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

TEST(Dtype, NamesSizesAndLookupAgree) {
  const std::vector<std::pair<const char*, std::size_t>> expected = {
      {"BOOL", 1}, {"U8", 1}, {"I8", 1},  {"I16", 2}, {"U16", 2}, {"F16", 2}, {"BF16", 2},
      {"I32", 4},  {"U32", 4}, {"F32", 4}, {"F64", 8}, {"I64", 8}, {"U64", 8}};
  ASSERT_EQ(all_dtypes.size(), expected.size());
  for (std::size_t i = 0; i < all_dtypes.size(); ++i) {
    EXPECT_EQ(dtype_name(all_dtypes[i]), expected[i].first);
    EXPECT_EQ(dtype_size(all_dtypes[i]), expected[i].second);
    EXPECT_EQ(dtype_from_name(expected[i].first), all_dtypes[i]);
  }
  EXPECT_FALSE(dtype_from_name("f32").has_value());  // case-sensitive like the reference
  EXPECT_FALSE(dtype_from_name("F8_E4M3").has_value());
  EXPECT_FALSE(dtype_from_name("").has_value());
  EXPECT_FALSE(is_valid(static_cast<Dtype>(13)));
}

TEST(Dtype, DtypeOfMapsCxxTypes) {
  static_assert(dtype_of<float> == Dtype::f32);
  static_assert(dtype_of<const double> == Dtype::f64);
  static_assert(dtype_of<std::int64_t> == Dtype::i64);
  static_assert(dtype_of<bool> == Dtype::boolean);
  static_assert(dtype_of<Float16> == Dtype::f16);
  static_assert(dtype_of<BFloat16> == Dtype::bf16);
  static_assert(!Element<std::byte>);
  static_assert(!Element<char>);
  static_assert(!Element<long double>);
}

// Bit patterns derived by hand from the IEEE binary16 definition.
TEST(Float16Codec, KnownBitPatterns) {
  EXPECT_EQ(f16_from_float(1.0f), 0x3C00);
  EXPECT_EQ(f16_from_float(-2.0f), 0xC000);
  EXPECT_EQ(f16_from_float(0.5f), 0x3800);
  EXPECT_EQ(f16_from_float(65504.0f), 0x7BFF);                    // largest finite
  EXPECT_EQ(f16_from_float(65519.0f), 0x7BFF);                    // below the tie
  EXPECT_EQ(f16_from_float(65520.0f), 0x7C00);                    // tie -> even = inf
  EXPECT_EQ(f16_from_float(1e10f), 0x7C00);
  EXPECT_EQ(f16_from_float(-1e10f), 0xFC00);
  EXPECT_EQ(f16_from_float(std::ldexp(1.0f, -14)), 0x0400);       // smallest normal
  EXPECT_EQ(f16_from_float(std::ldexp(1.0f, -24)), 0x0001);       // smallest subnormal
  EXPECT_EQ(f16_from_float(std::ldexp(1023.0f, -24)), 0x03FF);    // largest subnormal
  EXPECT_EQ(f16_from_float(std::ldexp(1.0f, -25)), 0x0000);       // tie -> even = 0
  EXPECT_EQ(f16_from_float(std::ldexp(3.0f, -25)), 0x0002);       // tie -> even = 2
  EXPECT_EQ(f16_from_float(std::ldexp(2047.0f, -25)), 0x0400);    // tie carries into normal
  EXPECT_EQ(f16_from_float(1.0f + std::ldexp(1.0f, -11)), 0x3C00);      // tie -> even
  EXPECT_EQ(f16_from_float(1.0f + 3 * std::ldexp(1.0f, -11)), 0x3C02);  // tie -> even (up)
  EXPECT_EQ(f16_from_float(0.1f), 0x2E66);
  EXPECT_EQ(f16_from_float(0.0f), 0x0000);
  EXPECT_EQ(f16_from_float(-0.0f), 0x8000);
  EXPECT_EQ(f16_from_float(std::numeric_limits<float>::infinity()), 0x7C00);
  const std::uint16_t nan = f16_from_float(std::numeric_limits<float>::quiet_NaN());
  EXPECT_EQ(nan & 0x7C00, 0x7C00);
  EXPECT_NE(nan & 0x03FF, 0);

  EXPECT_EQ(f16_to_float(0x3C00), 1.0f);
  EXPECT_EQ(f16_to_float(0xC000), -2.0f);
  EXPECT_EQ(f16_to_float(0x7BFF), 65504.0f);
  EXPECT_EQ(f16_to_float(0x0001), std::ldexp(1.0f, -24));
  EXPECT_EQ(f16_to_float(0x03FF), std::ldexp(1023.0f, -24));
  EXPECT_EQ(f16_to_float(0x3555), 0.333251953125f);
  EXPECT_TRUE(std::signbit(f16_to_float(0x8000)));
  EXPECT_EQ(f16_to_float(0x7C00), std::numeric_limits<float>::infinity());
  EXPECT_EQ(f16_to_float(0xFC00), -std::numeric_limits<float>::infinity());
  EXPECT_TRUE(std::isnan(f16_to_float(0x7E00)));
  EXPECT_TRUE(std::isnan(f16_to_float(0xFC01)));
}

TEST(BFloat16Codec, KnownBitPatterns) {
  EXPECT_EQ(bf16_from_float(1.0f), 0x3F80);
  EXPECT_EQ(bf16_from_float(-2.0f), 0xC000);
  EXPECT_EQ(bf16_from_float(3.14159265f), 0x4049);
  EXPECT_EQ(bf16_from_float(std::bit_cast<float>(0x3F808000u)), 0x3F80);  // tie -> even
  EXPECT_EQ(bf16_from_float(std::bit_cast<float>(0x3F818000u)), 0x3F82);  // tie -> even (up)
  EXPECT_EQ(bf16_from_float(std::bit_cast<float>(0x3F808001u)), 0x3F81);  // above the tie
  EXPECT_EQ(bf16_from_float(std::numeric_limits<float>::max()), 0x7F80);  // rounds to inf
  EXPECT_EQ(bf16_from_float(std::bit_cast<float>(0x7F7F7FFFu)), 0x7F7F);
  EXPECT_EQ(bf16_from_float(std::numeric_limits<float>::min()), 0x0080);
  EXPECT_EQ(bf16_from_float(std::bit_cast<float>(0x00010000u)), 0x0001);  // subnormal, exact
  EXPECT_EQ(bf16_from_float(std::bit_cast<float>(0x00008000u)), 0x0000);  // tie -> 0
  EXPECT_EQ(bf16_from_float(-0.0f), 0x8000);
  const std::uint16_t nan = bf16_from_float(-std::numeric_limits<float>::quiet_NaN());
  EXPECT_EQ(nan & 0x7F80, 0x7F80);
  EXPECT_NE(nan & 0x007F, 0);

  EXPECT_EQ(bf16_to_float(0x3F80), 1.0f);
  EXPECT_EQ(bf16_to_float(0x4049), 3.140625f);
  EXPECT_EQ(bf16_to_float(0x7F7F), std::bit_cast<float>(0x7F7F0000u));
  EXPECT_EQ(bf16_to_float(0x0001), std::bit_cast<float>(0x00010000u));
  EXPECT_EQ(bf16_to_float(0xFF80), -std::numeric_limits<float>::infinity());
  EXPECT_TRUE(std::isnan(bf16_to_float(0x7FC0)));
}

// Every non-NaN bit pattern decodes to the float whose upper half it is (BF16) and
// encodes back to itself (both formats); NaN patterns decode to a quiet NaN with the same
// sign and payload.
TEST(HalfCodecs, ExhaustiveRoundTrip) {
  int nans16 = 0, nansb16 = 0;
  for (std::uint32_t b = 0; b < 65536; ++b) {
    const auto bits = static_cast<std::uint16_t>(b);
    const float h = f16_to_float(bits);
    const float g = bf16_to_float(bits);
    const bool h_nan_bits = (b & 0x7C00u) == 0x7C00u && (b & 0x03FFu) != 0;
    const bool g_nan_bits = (b & 0x7F80u) == 0x7F80u && (b & 0x007Fu) != 0;
    EXPECT_EQ(std::isnan(h), h_nan_bits) << "f16 " << b;
    EXPECT_EQ(std::isnan(g), g_nan_bits) << "bf16 " << b;
    nans16 += h_nan_bits;
    nansb16 += g_nan_bits;
    if (h_nan_bits) {
      EXPECT_EQ(std::bit_cast<std::uint32_t>(h),
                ((b & 0x8000u) << 16) | 0x7FC00000u | ((b & 0x03FFu) << 13)) << "f16 " << b;
    }
    if (g_nan_bits) {
      EXPECT_EQ(std::bit_cast<std::uint32_t>(g), (b << 16) | 0x00400000u) << "bf16 " << b;
    }
    if (!h_nan_bits) {
      EXPECT_EQ(f16_from_float(h), bits) << "f16 " << b;
    }
    if (!g_nan_bits) {
      EXPECT_EQ(std::bit_cast<std::uint32_t>(g) >> 16, b) << "bf16 " << b;
      EXPECT_EQ(std::bit_cast<std::uint32_t>(g) & 0xFFFFu, 0u) << "bf16 " << b;
      EXPECT_EQ(bf16_from_float(g), bits) << "bf16 " << b;
    }
  }
  EXPECT_EQ(nans16, 2 * 1023);
  EXPECT_EQ(nansb16, 2 * 127);
}

// A double just above a BF16 tie whose nearest float *is* the tie: rounding through
// float would give the even neighbour; direct rounding gives the correct upper one.
TEST(HalfCodecs, DoubleInputRoundsOnce) {
  const double x = 1.0 + std::ldexp(1.0, -8) + std::ldexp(1.0, -40);
  EXPECT_EQ(bf16_from_float(static_cast<float>(x)), 0x3F80);
  EXPECT_EQ(bf16_from_double(x), 0x3F81);
  const double y = 1.0 + std::ldexp(1.0, -11) + std::ldexp(1.0, -40);
  EXPECT_EQ(f16_from_float(static_cast<float>(y)), 0x3C00);
  EXPECT_EQ(f16_from_double(y), 0x3C01);
  EXPECT_EQ(f16_from_double(1e300), 0x7C00);
  EXPECT_EQ(f16_from_double(1e-300), 0x0000);
  EXPECT_EQ(bf16_from_double(-1e-300), 0x8000);
}

nlohmann::json load_golden() {
  std::ifstream f(std::string(FEC_TEST_DATA_DIR) + "/io/half_golden.json");
  EXPECT_TRUE(f.is_open()) << "tests/data/io/half_golden.json missing; run tests/io/make_fixture.py";
  return nlohmann::json::parse(f);
}

std::uint64_t fnv1a64(const std::vector<std::uint8_t>& bytes) {
  std::uint64_t h = 0xCBF29CE484222325ull;
  for (std::uint8_t b : bytes) {
    h ^= b;
    h *= 0x100000001B3ull;
  }
  return h;
}

template <class U>
void append_le(std::vector<std::uint8_t>& out, U v) {
  for (std::size_t i = 0; i < sizeof(U); ++i) out.push_back(static_cast<std::uint8_t>(v >> (8 * i)));
}

std::uint16_t canonical16(std::uint16_t bits, std::uint16_t exp_mask, std::uint16_t mant_mask) {
  return ((bits & exp_mask) == exp_mask && (bits & mant_mask) != 0) ? 0x7FFF : bits;
}

TEST(HalfCodecs, MatchPyTorchOnEdgeCases) {
  const auto golden = load_golden();
  ASSERT_GE(golden["edge"].size(), 20u);
  for (const auto& c : golden["edge"]) {
    const float x = std::bit_cast<float>(c["f32"].get<std::uint32_t>());
    if (std::isnan(x)) {
      EXPECT_TRUE(std::isnan(f16_to_float(f16_from_float(x))));
      EXPECT_TRUE(std::isnan(bf16_to_float(bf16_from_float(x))));
      continue;
    }
    EXPECT_EQ(f16_from_float(x), c["f16"].get<std::uint16_t>()) << "f32 bits " << c["f32"];
    EXPECT_EQ(bf16_from_float(x), c["bf16"].get<std::uint16_t>()) << "f32 bits " << c["f32"];
  }
}

TEST(HalfCodecs, DecodeEveryPatternLikePyTorch) {
  const auto golden = load_golden();
  std::vector<std::uint8_t> h16, hb16;
  for (std::uint32_t b = 0; b < 65536; ++b) {
    for (auto [out, value] : {std::pair{&h16, f16_to_float(static_cast<std::uint16_t>(b))},
                              std::pair{&hb16, bf16_to_float(static_cast<std::uint16_t>(b))}}) {
      const std::uint32_t bits = std::isnan(value) ? 0x7FFFFFFFu : std::bit_cast<std::uint32_t>(value);
      append_le(*out, bits);
    }
  }
  EXPECT_EQ(fnv1a64(h16), golden["decode_all_f16_fnv1a64"].get<std::uint64_t>());
  EXPECT_EQ(fnv1a64(hb16), golden["decode_all_bf16_fnv1a64"].get<std::uint64_t>());
}

// The same splitmix64 stream as make_fixture.py: float32 bit patterns = low 32 bits.
TEST(HalfCodecs, EncodeMillionRandomFloatsLikePyTorch) {
  const auto golden = load_golden();
  const auto n = golden["encode_count"].get<std::uint64_t>();
  std::vector<std::uint8_t> h16, hb16;
  h16.reserve(2 * n);
  hb16.reserve(2 * n);
  std::uint64_t state = 0;
  for (std::uint64_t i = 0; i < n; ++i) {
    state += 0x9E3779B97F4A7C15ull;
    std::uint64_t z = state;
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    z ^= z >> 31;
    const float x = std::bit_cast<float>(static_cast<std::uint32_t>(z));
    append_le(h16, canonical16(f16_from_float(x), 0x7C00, 0x03FF));
    append_le(hb16, canonical16(bf16_from_float(x), 0x7F80, 0x007F));
  }
  EXPECT_EQ(fnv1a64(h16), golden["encode_f16_fnv1a64"].get<std::uint64_t>());
  EXPECT_EQ(fnv1a64(hb16), golden["encode_bf16_fnv1a64"].get<std::uint64_t>());
}

template <class From, class To>
std::vector<To> convert(const std::vector<From>& in) {
  std::vector<To> out(in.size());
  convert_elements(dtype_of<From>, reinterpret_cast<const std::byte*>(in.data()), dtype_of<To>,
                   reinterpret_cast<std::byte*>(out.data()), in.size(), "test");
  return out;
}

TEST(ConvertElements, IntoFloatingRounds) {
  EXPECT_EQ((convert<double, float>({1.0 / 3.0})[0]), 1.0f / 3.0f);
  EXPECT_EQ((convert<std::int64_t, double>({-5, 1ll << 40})), (std::vector<double>{-5.0, 0x1p40}));
  EXPECT_EQ((convert<std::int64_t, float>({(1ll << 24) + 1})[0]), 16777216.0f);  // RNE
  EXPECT_EQ((convert<float, Float16>({1.0f, 65520.0f})), (std::vector<Float16>{{0x3C00}, {0x7C00}}));
  EXPECT_EQ((convert<Float16, BFloat16>({{0x3C00}})[0]).bits, 0x3F80);
  EXPECT_EQ((convert<BFloat16, double>({{0x4049}})[0]), 3.140625);
  EXPECT_EQ((convert<std::uint8_t, Float16>({255})[0]).bits, f16_from_float(255.0f));
}

TEST(ConvertElements, IntoIntegersMustBeExact) {
  EXPECT_EQ((convert<double, std::int32_t>({-3.0, 2147483647.0})),
            (std::vector<std::int32_t>{-3, 2147483647}));
  EXPECT_EQ((convert<std::int64_t, std::uint8_t>({0, 255})), (std::vector<std::uint8_t>{0, 255}));
  EXPECT_THROW((convert<double, std::int32_t>({2.5})), ValueError);
  EXPECT_THROW((convert<double, std::int32_t>({2147483648.0})), ValueError);
  EXPECT_THROW((convert<float, std::int64_t>({std::numeric_limits<float>::quiet_NaN()})), ValueError);
  EXPECT_THROW((convert<float, std::int64_t>({0x1p63f})), ValueError);  // 2^63 > INT64_MAX
  EXPECT_EQ((convert<float, std::int64_t>({-0x1p63f})[0]), std::numeric_limits<std::int64_t>::min());
  EXPECT_THROW((convert<std::int64_t, std::uint8_t>({256})), ValueError);
  EXPECT_THROW((convert<std::int32_t, std::uint64_t>({-1})), ValueError);
  EXPECT_EQ((convert<std::uint64_t, std::int64_t>({42})[0]), 42);
  EXPECT_THROW((convert<std::uint64_t, std::int64_t>({1ull << 63})), ValueError);
  try {
    convert<double, std::int16_t>({1.0, 2.0, 7.5});
    FAIL() << "expected ValueError";
  } catch (const ValueError& e) {
    EXPECT_NE(std::string(e.what()).find("element 2"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("I16"), std::string::npos) << e.what();
  }
}

TEST(ConvertElements, BoolRules) {
  // (std::vector<bool> has no data(), so bool destinations use plain arrays here.)
  const float f[3] = {0.0f, 1.0f, 0.5f};
  bool b[3] = {true, false, false};
  convert_elements(Dtype::f32, reinterpret_cast<const std::byte*>(f), Dtype::boolean,
                   reinterpret_cast<std::byte*>(b), 2, "test");
  EXPECT_FALSE(b[0]);
  EXPECT_TRUE(b[1]);
  EXPECT_THROW(convert_elements(Dtype::f32, reinterpret_cast<const std::byte*>(f), Dtype::boolean,
                                reinterpret_cast<std::byte*>(b), 3, "test"),
               ValueError);
  const std::int32_t two = 2;
  EXPECT_THROW(convert_elements(Dtype::i32, reinterpret_cast<const std::byte*>(&two), Dtype::boolean,
                                reinterpret_cast<std::byte*>(b), 1, "test"),
               ValueError);
  const std::vector<std::uint8_t> stored = {0, 1, 2};  // a BOOL buffer with a bad byte
  std::vector<float> out(3);
  EXPECT_THROW(convert_elements(Dtype::boolean, reinterpret_cast<const std::byte*>(stored.data()),
                                Dtype::f32, reinterpret_cast<std::byte*>(out.data()), 3, "test"),
               ParseError);
  std::vector<float> ok(2);
  convert_elements(Dtype::boolean, reinterpret_cast<const std::byte*>(stored.data()), Dtype::f32,
                   reinterpret_cast<std::byte*>(ok.data()), 2, "test");
  EXPECT_EQ(ok, (std::vector<float>{0.0f, 1.0f}));
}

TEST(ConvertElements, EveryPairOfDtypesConvertsSmallIntegers) {
  // 0, 1 and 3 fit every dtype (bool only 0 and 1), so every pair must round-trip them.
  for (Dtype from : all_dtypes) {
    for (Dtype to : all_dtypes) {
      const std::vector<double> values =
          (from == Dtype::boolean || to == Dtype::boolean) ? std::vector<double>{0, 1, 1} : std::vector<double>{0, 1, 3};
      std::vector<std::byte> src(values.size() * dtype_size(from)), dst(values.size() * dtype_size(to));
      convert_elements(Dtype::f64, reinterpret_cast<const std::byte*>(values.data()), from, src.data(),
                       values.size(), "to source");
      convert_elements(from, src.data(), to, dst.data(), values.size(), "pair");
      std::vector<double> back(values.size());
      convert_elements(to, dst.data(), Dtype::f64, reinterpret_cast<std::byte*>(back.data()), values.size(),
                       "back");
      EXPECT_EQ(back, values) << dtype_name(from) << " -> " << dtype_name(to);
    }
  }
}

}  // namespace FEC_TEST_UNIT
}  // namespace fec::io

// fec/io/dtype.hpp: element types of stored tensors (safetensors dtypes), their names and
// sizes, the F16 / BF16 codecs, and the one element-conversion routine every reader and
// writer path goes through.
//
// Names, sizes and their order follow the safetensors reference (huggingface/safetensors,
// `Dtype` in safetensors/src/tensor.rs): the enumerators are listed in the reference's
// increasing-alignment order, which its writer uses to lay data out (larger first).
// F16 is IEEE 754 binary16; BF16 is the upper half of an IEEE binary32. Encoding rounds to
// nearest, ties to even, as PyTorch's `.half()` and `.bfloat16()` do; NaN stays NaN (a
// quiet NaN with the input's sign; decoding keeps the payload), infinities and signed
// zeros are kept, subnormals are produced and decoded exactly.
//
// Conversion rule (convert_elements): into a floating destination a value rounds to
// nearest even; into an integer or bool destination it must be exactly representable,
// otherwise ValueError names the element. Stored BOOL bytes other than 0 and 1 are a
// ParseError (they are not a valid bool).
#pragma once

#include <array>
#include <bit>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <limits>
#include <optional>
#include <string>
#include <string_view>
#include <type_traits>
#include <utility>

#include "fec/core/error.hpp"

namespace fec::io {

static_assert(std::endian::native == std::endian::little,
              "fec/io: safetensors data is little-endian; this reader/writer assumes a "
              "little-endian host (add byte swapping before using it on a big-endian one)");

/// Element type of a stored tensor. Order = the safetensors reference's alignment order.
enum class Dtype : std::uint8_t { boolean, u8, i8, i16, u16, f16, bf16, i32, u32, f32, f64, i64, u64 };

/// Every dtype, in enumerator order.
inline constexpr std::array<Dtype, 13> all_dtypes = {
    Dtype::boolean, Dtype::u8,  Dtype::i8,  Dtype::i16, Dtype::u16, Dtype::f16, Dtype::bf16,
    Dtype::i32,  Dtype::u32, Dtype::f32, Dtype::f64, Dtype::i64, Dtype::u64};

/// The 16 bits of an IEEE binary16 value (safetensors "F16").
struct Float16 {
  std::uint16_t bits = 0;
  friend bool operator==(Float16, Float16) = default;
};

/// The 16 bits of a bfloat16 value (safetensors "BF16").
struct BFloat16 {
  std::uint16_t bits = 0;
  friend bool operator==(BFloat16, BFloat16) = default;
};

/// The name written in a safetensors header ("F32", "BF16", ...).
constexpr std::string_view dtype_name(Dtype d) {
  switch (d) {
    case Dtype::boolean: return "BOOL";
    case Dtype::u8: return "U8";
    case Dtype::i8: return "I8";
    case Dtype::i16: return "I16";
    case Dtype::u16: return "U16";
    case Dtype::f16: return "F16";
    case Dtype::bf16: return "BF16";
    case Dtype::i32: return "I32";
    case Dtype::u32: return "U32";
    case Dtype::f32: return "F32";
    case Dtype::f64: return "F64";
    case Dtype::i64: return "I64";
    case Dtype::u64: return "U64";
  }
  return "?";
}

/// Bytes per element.
constexpr std::size_t dtype_size(Dtype d) {
  switch (d) {
    case Dtype::boolean:
    case Dtype::u8:
    case Dtype::i8: return 1;
    case Dtype::i16:
    case Dtype::u16:
    case Dtype::f16:
    case Dtype::bf16: return 2;
    case Dtype::i32:
    case Dtype::u32:
    case Dtype::f32: return 4;
    case Dtype::f64:
    case Dtype::i64:
    case Dtype::u64: return 8;
  }
  return 0;
}

/// True for F16, BF16, F32, F64.
constexpr bool is_floating(Dtype d) {
  return d == Dtype::f16 || d == Dtype::bf16 || d == Dtype::f32 || d == Dtype::f64;
}

/// The dtype named `name` (exact, case-sensitive, as the reference spells it), or nullopt.
constexpr std::optional<Dtype> dtype_from_name(std::string_view name) {
  for (Dtype d : all_dtypes)
    if (dtype_name(d) == name) return d;
  return std::nullopt;
}

/// Whether an enum value is one of the enumerators (guards casts from untrusted integers).
constexpr bool is_valid(Dtype d) { return static_cast<std::size_t>(d) < all_dtypes.size(); }

namespace detail {

template <class T> struct DtypeOf {};
template <> struct DtypeOf<bool> { static constexpr Dtype value = Dtype::boolean; };
template <> struct DtypeOf<std::uint8_t> { static constexpr Dtype value = Dtype::u8; };
template <> struct DtypeOf<std::int8_t> { static constexpr Dtype value = Dtype::i8; };
template <> struct DtypeOf<std::int16_t> { static constexpr Dtype value = Dtype::i16; };
template <> struct DtypeOf<std::uint16_t> { static constexpr Dtype value = Dtype::u16; };
template <> struct DtypeOf<Float16> { static constexpr Dtype value = Dtype::f16; };
template <> struct DtypeOf<BFloat16> { static constexpr Dtype value = Dtype::bf16; };
template <> struct DtypeOf<std::int32_t> { static constexpr Dtype value = Dtype::i32; };
template <> struct DtypeOf<std::uint32_t> { static constexpr Dtype value = Dtype::u32; };
template <> struct DtypeOf<float> { static constexpr Dtype value = Dtype::f32; };
template <> struct DtypeOf<double> { static constexpr Dtype value = Dtype::f64; };
template <> struct DtypeOf<std::int64_t> { static constexpr Dtype value = Dtype::i64; };
template <> struct DtypeOf<std::uint64_t> { static constexpr Dtype value = Dtype::u64; };

}  // namespace detail

/// A C++ element type with a safetensors dtype: bool, the fixed-width integers, float,
/// double, Float16, BFloat16. (std::byte and char are not: say what the bytes mean.)
template <class T>
concept Element = requires { detail::DtypeOf<std::remove_cv_t<T>>::value; };

/// The dtype that stores T unchanged (float -> F32, std::int64_t -> I64, ...).
template <Element T>
inline constexpr Dtype dtype_of = detail::DtypeOf<std::remove_cv_t<T>>::value;

namespace detail {

// IEEE-style binary format with `E` exponent bits and `M` stored mantissa bits
// (binary16: 5, 10; bfloat16: 8, 7), all-ones exponent = inf / NaN.
template <int E, int M>
struct MiniFloat {
  static constexpr int bias = (1 << (E - 1)) - 1;
  static constexpr int emin = 1 - bias;  // exponent of the smallest normal
  static constexpr int emax = bias;      // exponent of the largest finite
  static constexpr std::uint32_t exp_mask = (1u << E) - 1;
  static constexpr std::uint32_t mant_mask = (1u << M) - 1;
  static constexpr std::uint32_t sign_bit = 1u << (E + M);
  static constexpr std::uint32_t inf_bits = exp_mask << M;

  static constexpr std::uint64_t d_sign = std::uint64_t{1} << 63;
  static constexpr std::uint64_t d_inf = std::uint64_t{0x7FF} << 52;
  static constexpr std::uint64_t d_mant = (std::uint64_t{1} << 52) - 1;
  // 2^(emin - M), the subnormal quantum (a normal double for both formats).
  static constexpr double subnormal_quantum =
      std::bit_cast<double>(static_cast<std::uint64_t>(1023 + emin - M) << 52);

  // Exact for every value of the format (double has more range and precision). A NaN
  // keeps its sign and payload and is made quiet.
  static double decode(std::uint32_t bits) {
    const std::uint64_t sign = (bits & sign_bit) != 0 ? d_sign : 0;
    const std::uint32_t e = (bits >> M) & exp_mask;
    const std::uint64_t m = bits & mant_mask;
    if (e == exp_mask) {
      const std::uint64_t nan = m != 0 ? (m << (52 - M)) | (std::uint64_t{1} << 51) : 0;
      return std::bit_cast<double>(sign | d_inf | nan);
    }
    if (e == 0) {  // zero or subnormal: m * 2^(emin - M), an exact product
      return std::bit_cast<double>(
          sign | std::bit_cast<std::uint64_t>(static_cast<double>(m) * subnormal_quantum));
    }
    return std::bit_cast<double>(sign | (static_cast<std::uint64_t>(static_cast<int>(e) - bias + 1023) << 52) |
                                 (m << (52 - M)));
  }

  // Round to nearest, ties to even, straight from double (no double rounding through
  // float), on the integer bits of the double. Overflow gives infinity, as IEEE
  // round-to-nearest does; NaN gives a quiet NaN with the input's sign.
  static std::uint32_t encode(double x) {
    const std::uint64_t b = std::bit_cast<std::uint64_t>(x);
    const std::uint32_t sign = (b & d_sign) != 0 ? sign_bit : 0u;
    const std::uint64_t a = b & ~d_sign;
    if (a > d_inf) return sign | inf_bits | (1u << (M - 1));
    if (a == d_inf) return sign | inf_bits;
    const int dexp = static_cast<int>(a >> 52);
    if (dexp == 0) return sign;  // zero, or a double subnormal: far below any value here
    const int exp = dexp - 1023;  // |x| in [2^exp, 2^(exp+1))
    if (exp > emax) return sign | inf_bits;
    const std::uint64_t sig = (a & d_mant) | (std::uint64_t{1} << 52);  // |x| = sig * 2^(exp-52)
    const int e = exp < emin ? emin : exp;  // below emin: the fixed subnormal quantum
    const int shift = 52 - M + (e - exp);   // keep the top bits that fit the quantum 2^(e-M)
    if (shift > 53) return sign;            // under half the smallest subnormal
    std::uint64_t n = sig >> shift;
    const std::uint64_t rem = sig & ((std::uint64_t{1} << shift) - 1);
    const std::uint64_t half = std::uint64_t{1} << (shift - 1);
    if (rem > half || (rem == half && (n & 1u) != 0)) ++n;
    // For a normal value n is in [2^M, 2^(M+1)] and the biased exponent is e - emin + 1,
    // so the bit pattern is ((e - emin) << M) + n; the same sum gives the subnormal
    // pattern (n < 2^M at e == emin) and carries into the exponent when n reaches
    // 2^(M+1) (or 2^M from the subnormal range).
    const std::uint64_t bits = (static_cast<std::uint64_t>(e - emin) << M) + n;
    if (bits >= inf_bits) return sign | inf_bits;
    return sign | static_cast<std::uint32_t>(bits);
  }
};

using Binary16 = MiniFloat<5, 10>;
using Bfloat16Format = MiniFloat<8, 7>;

}  // namespace detail

/// binary16 bits -> value (exact).
inline double f16_to_double(std::uint16_t bits) { return detail::Binary16::decode(bits); }
/// value -> binary16 bits, rounded to nearest even.
inline std::uint16_t f16_from_double(double x) {
  return static_cast<std::uint16_t>(detail::Binary16::encode(x));
}
/// bfloat16 bits -> value (exact).
inline double bf16_to_double(std::uint16_t bits) { return detail::Bfloat16Format::decode(bits); }
/// value -> bfloat16 bits, rounded to nearest even.
inline std::uint16_t bf16_from_double(double x) {
  return static_cast<std::uint16_t>(detail::Bfloat16Format::encode(x));
}
// float overloads: every F16 / BF16 value is a float, and float -> double is exact, so
// these round exactly once.
inline float f16_to_float(std::uint16_t bits) { return static_cast<float>(f16_to_double(bits)); }
inline std::uint16_t f16_from_float(float x) { return f16_from_double(x); }
inline float bf16_to_float(std::uint16_t bits) { return static_cast<float>(bf16_to_double(bits)); }
inline std::uint16_t bf16_from_float(float x) { return bf16_from_double(x); }

namespace detail {

template <class T>
inline constexpr bool is_half_v = std::is_same_v<T, Float16> || std::is_same_v<T, BFloat16>;

// Value of a source element as a double (exact for every floating dtype and for
// integers up to 2^53 in magnitude).
template <class S>
double as_double(S s) {
  if constexpr (std::is_same_v<S, Float16>) return f16_to_double(s.bits);
  else if constexpr (std::is_same_v<S, BFloat16>) return bf16_to_double(s.bits);
  else return static_cast<double>(s);
}

// Is the double `v` an integer that D holds exactly?
template <class D>
bool double_fits(double v) {
  if (!std::isfinite(v) || v != std::trunc(v)) return false;
  // [min, max + 1) with both bounds exact powers of two (or zero) in double.
  const double lo = static_cast<double>(std::numeric_limits<D>::min());
  // NOLINTNEXTLINE(bugprone-integer-division): max / 2 + 1 is 2^(bits-1) exactly, by design
  const double hi = 2.0 * static_cast<double>(std::numeric_limits<D>::max() / 2 + 1);
  return v >= lo && v < hi;
}

[[noreturn]] inline void fail_inexact(std::string_view context, std::size_t index,
                                      const std::string& value, Dtype to) {
  fail<ValueError>(context, ": element ", index, " = ", value, " is not exactly representable as ",
                   dtype_name(to));
}

template <class V>
std::string to_text(V v) {
  if constexpr (std::is_same_v<V, bool>) return v ? "true" : "false";
  else if constexpr (std::is_integral_v<V>) return std::to_string(v);
  else return fec::detail::concat_message(v);
}

// One element S -> D under the rule in the file comment. S is never bool here (bool
// sources arrive as the integer 0 or 1, already validated).
template <class S, class D>
D convert_one(S s, std::size_t index, std::string_view context) {
  constexpr bool src_floating = std::is_floating_point_v<S> || is_half_v<S>;
  if constexpr (std::is_same_v<D, Float16>) {
    return Float16{f16_from_double(as_double(s))};
  } else if constexpr (std::is_same_v<D, BFloat16>) {
    return BFloat16{bf16_from_double(as_double(s))};
  } else if constexpr (std::is_floating_point_v<D>) {
    if constexpr (is_half_v<S>) return static_cast<D>(as_double(s));  // exact
    else return static_cast<D>(s);  // one correctly rounded conversion
  } else if constexpr (std::is_same_v<D, bool>) {
    const double v = as_double(s);
    if (v != 0.0 && v != 1.0) fail_inexact(context, index, to_text(v), Dtype::boolean);
    return v == 1.0;
  } else if constexpr (src_floating) {
    const double v = as_double(s);
    if (!double_fits<D>(v)) fail_inexact(context, index, to_text(v), dtype_of<D>);
    return static_cast<D>(v);
  } else {
    if (!std::in_range<D>(s)) fail_inexact(context, index, to_text(s), dtype_of<D>);
    return static_cast<D>(s);
  }
}

// Calls f(tag) with a value-initialised object of the storage type of `d` (bool for BOOL).
template <class F>
decltype(auto) visit_dtype(Dtype d, F&& f) {
  switch (d) {
    case Dtype::boolean: return f(bool{});
    case Dtype::u8: return f(std::uint8_t{});
    case Dtype::i8: return f(std::int8_t{});
    case Dtype::i16: return f(std::int16_t{});
    case Dtype::u16: return f(std::uint16_t{});
    case Dtype::f16: return f(Float16{});
    case Dtype::bf16: return f(BFloat16{});
    case Dtype::i32: return f(std::int32_t{});
    case Dtype::u32: return f(std::uint32_t{});
    case Dtype::f32: return f(float{});
    case Dtype::f64: return f(double{});
    case Dtype::i64: return f(std::int64_t{});
    case Dtype::u64: return f(std::uint64_t{});
  }
  fail<ValueError>("visit_dtype(): invalid dtype value ", static_cast<int>(d));
}

// Stored BOOL must be 0 or 1; anything else is not a bool.
inline void check_bool_bytes(const std::byte* src, std::size_t count, std::string_view context) {
  for (std::size_t i = 0; i < count; ++i) {
    const auto b = std::to_integer<unsigned>(src[i]);
    FEC_CHECK(b <= 1u, ParseError, context, ": BOOL element ", i, " has byte value ", b,
              " (expected 0 or 1)");
  }
}

}  // namespace detail

/// Converts `count` elements stored as `from` at `src` into `to` at `dst` (buffers may be
/// unaligned; they must not overlap). `context` prefixes error messages. Throws ValueError
/// when a value does not fit an integer or bool destination, ParseError for a BOOL source
/// byte other than 0 or 1.
inline void convert_elements(Dtype from, const std::byte* src, Dtype to, std::byte* dst,
                             std::size_t count, std::string_view context) {
  FEC_CHECK(is_valid(from) && is_valid(to), ValueError, context, ": invalid dtype value");
  if (from == Dtype::boolean) detail::check_bool_bytes(src, count, context);
  if (from == to) {
    if (count != 0) std::memcpy(dst, src, count * dtype_size(from));
    return;
  }
  detail::visit_dtype(from, [&](auto src_tag) {
    using S0 = decltype(src_tag);
    // A validated BOOL byte is read as the integer 0 / 1.
    using S = std::conditional_t<std::is_same_v<S0, bool>, std::uint8_t, S0>;
    detail::visit_dtype(to, [&](auto dst_tag) {
      using D = decltype(dst_tag);
      for (std::size_t i = 0; i < count; ++i) {
        S s;
        std::memcpy(&s, src + i * sizeof(S), sizeof(S));
        const D d = detail::convert_one<S, D>(s, i, context);
        std::memcpy(dst + i * sizeof(D), &d, sizeof(D));
      }
    });
  });
}

}  // namespace fec::io

// fec/core/random.hpp: the explicit, seeded random generator and its distributions.
//
// fec never draws from a hidden global generator: every function that needs randomness
// takes a Generator&. The engine is xoshiro256** seeded through splitmix64, and every
// distribution is written here (not std::normal_distribution, whose output differs
// between standard libraries), so a seed gives the same numbers on every platform.
#pragma once

#include <array>
#include <bit>
#include <cmath>
#include <concepts>
#include <cstdint>
#include <numbers>
#include <vector>

#include "fec/core/error.hpp"
#include "fec/core/tensor.hpp"

namespace fec {

class Generator {
 public:
  using result_type = std::uint64_t;
  using State = std::array<std::uint64_t, 4>;

  explicit Generator(std::uint64_t seed = 0) { this->seed(seed); }

  void seed(std::uint64_t seed) {
    std::uint64_t x = seed;
    for (auto& s : state_) s = splitmix64(x);
    has_spare_normal_ = false;
  }

  /// Next 64 random bits (also makes Generator a UniformRandomBitGenerator).
  std::uint64_t operator()() {
    const std::uint64_t result = std::rotl(state_[1] * 5, 7) * 9;
    const std::uint64_t t = state_[1] << 17;
    state_[2] ^= state_[0];
    state_[3] ^= state_[1];
    state_[1] ^= state_[2];
    state_[0] ^= state_[3];
    state_[2] ^= t;
    state_[3] = std::rotl(state_[3], 45);
    return result;
  }
  static constexpr std::uint64_t min() { return 0; }
  static constexpr std::uint64_t max() { return ~std::uint64_t{0}; }

  /// Uniform double in [0, 1) with 53 random bits.
  double uniform01() { return static_cast<double>((*this)() >> 11) * 0x1.0p-53; }
  /// Uniform in [lo, hi).
  double uniform(double lo, double hi) { return lo + (hi - lo) * uniform01(); }
  /// Standard normal (Box-Muller; the second value of each pair is kept for the next call).
  double normal() {
    if (has_spare_normal_) {
      has_spare_normal_ = false;
      return spare_normal_;
    }
    double u1;
    do u1 = uniform01();
    while (u1 <= 0.0);
    const double u2 = uniform01();
    const double r = std::sqrt(-2.0 * std::log(u1));
    const double theta = 2.0 * std::numbers::pi * u2;
    spare_normal_ = r * std::sin(theta);
    has_spare_normal_ = true;
    return r * std::cos(theta);
  }
  double normal(double mean, double stddev) { return mean + stddev * normal(); }
  /// Uniform integer in [lo, hi] (inclusive), unbiased (Lemire's method).
  std::int64_t integer(std::int64_t lo, std::int64_t hi) {
    FEC_CHECK(lo <= hi, ValueError, "Generator::integer(): empty range [", lo, ", ", hi, "]");
    const std::uint64_t range = static_cast<std::uint64_t>(hi) - static_cast<std::uint64_t>(lo);
    if (range == ~std::uint64_t{0}) return static_cast<std::int64_t>((*this)());
    const std::uint64_t n = range + 1;
    std::uint64_t high, low;
    mul64(next(), n, high, low);
    if (low < n) {
      const std::uint64_t threshold = (0 - n) % n;
      while (low < threshold) mul64(next(), n, high, low);
    }
    // In unsigned arithmetic: lo + high may pass through values beyond INT64_MAX.
    return static_cast<std::int64_t>(static_cast<std::uint64_t>(lo) + high);
  }
  /// A uniformly random permutation of 0..n-1 (Fisher-Yates).
  std::vector<index_t> permutation(index_t n) {
    FEC_CHECK(n >= 0, ValueError, "Generator::permutation(): n must be >= 0, got ", n);
    std::vector<index_t> p(static_cast<std::size_t>(n));
    for (index_t i = 0; i < n; ++i) p[i] = i;
    for (index_t i = n - 1; i > 0; --i) std::swap(p[i], p[integer(0, i)]);
    return p;
  }

  /// The full state, for checkpoints; set_state() restores it exactly.
  struct Snapshot {
    State state;
    bool has_spare_normal;
    double spare_normal;
    bool operator==(const Snapshot&) const = default;
  };
  Snapshot snapshot() const { return {state_, has_spare_normal_, spare_normal_}; }
  void restore(const Snapshot& s) {
    state_ = s.state;
    has_spare_normal_ = s.has_spare_normal;
    spare_normal_ = s.spare_normal;
  }

  /// An independent generator derived from this one's next output (for per-worker streams).
  Generator split() { return Generator((*this)()); }

 private:
  std::uint64_t next() { return (*this)(); }

  /// Full 128-bit product of two 64-bit values, as (high, low) halves.
  static void mul64(std::uint64_t a, std::uint64_t b, std::uint64_t& high, std::uint64_t& low) {
    const std::uint64_t a_lo = a & 0xffffffffULL, a_hi = a >> 32;
    const std::uint64_t b_lo = b & 0xffffffffULL, b_hi = b >> 32;
    const std::uint64_t p0 = a_lo * b_lo, p1 = a_lo * b_hi, p2 = a_hi * b_lo, p3 = a_hi * b_hi;
    const std::uint64_t mid = (p0 >> 32) + (p1 & 0xffffffffULL) + (p2 & 0xffffffffULL);
    low = (mid << 32) | (p0 & 0xffffffffULL);
    high = p3 + (p1 >> 32) + (p2 >> 32) + (mid >> 32);
  }

  static std::uint64_t splitmix64(std::uint64_t& x) {
    std::uint64_t z = (x += 0x9e3779b97f4a7c15ULL);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
    return z ^ (z >> 31);
  }

  State state_{};
  bool has_spare_normal_ = false;
  double spare_normal_ = 0.0;
};

/// Uniform values in [lo, hi).
template <std::floating_point T = float>
Tensor<T> rand_uniform(Shape shape, Generator& gen, double lo = 0.0, double hi = 1.0) {
  FEC_CHECK(lo <= hi, ValueError, "rand_uniform(): lo > hi (", lo, " > ", hi, ")");
  Tensor<T> t = Tensor<T>::empty(shape);
  for (auto& v : t.span()) v = static_cast<T>(gen.uniform(lo, hi));
  return t;
}

/// Normal values with the given mean and standard deviation.
template <std::floating_point T = float>
Tensor<T> randn(Shape shape, Generator& gen, double mean = 0.0, double stddev = 1.0) {
  FEC_CHECK(stddev >= 0, ValueError, "randn(): stddev must be >= 0, got ", stddev);
  Tensor<T> t = Tensor<T>::empty(shape);
  for (auto& v : t.span()) v = static_cast<T>(gen.normal(mean, stddev));
  return t;
}

/// Integers in [lo, hi] stored as floating values (class labels, indices).
template <std::floating_point T = float>
Tensor<T> randint(Shape shape, Generator& gen, std::int64_t lo, std::int64_t hi) {
  Tensor<T> t = Tensor<T>::empty(shape);
  for (auto& v : t.span()) v = static_cast<T>(gen.integer(lo, hi));
  return t;
}

}  // namespace fec

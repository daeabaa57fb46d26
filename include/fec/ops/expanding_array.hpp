// fec/ops/expanding_array.hpp: ExpandingArray<D>, the per-spatial-dimension size of a
// convolution or pooling option (kernel, stride, padding, dilation), as in the PyTorch C++
// frontend: one number stands for all D dimensions (`.kernel = 3` is 3x3), a braced list
// gives each (`.kernel = {1, 3, 3}`). A default-constructed one is "unset" (pooling's
// stride then defaults to the kernel, as torch's stride=None).
#pragma once

#include <algorithm>
#include <array>
#include <initializer_list>
#include <ostream>
#include <sstream>
#include <string>

#include "fec/core/error.hpp"
#include "fec/core/shape.hpp"

namespace fec {

template <std::size_t D>
class ExpandingArray {
 public:
  /// Unset.
  ExpandingArray() = default;
  /// The same size in every dimension.
  ExpandingArray(index_t v) : set_(true) { values_.fill(v); }  // NOLINT: `.kernel = 3` reads as 3x3
  /// One size per dimension, or a single size for all of them.
  ExpandingArray(std::initializer_list<index_t> list) : set_(true) {
    FEC_CHECK(list.size() == D || list.size() == 1, ValueError, "ExpandingArray: expected 1 or ", D,
              " sizes, got ", list.size());
    if (list.size() == 1) values_.fill(*list.begin());
    else std::copy(list.begin(), list.end(), values_.begin());
  }
  ExpandingArray(const std::array<index_t, D>& values) : values_(values), set_(true) {}  // NOLINT

  bool is_set() const { return set_; }
  index_t operator[](std::size_t i) const { return values_[i]; }
  const std::array<index_t, D>& values() const { return values_; }
  /// This array, or `fallback` when unset.
  ExpandingArray value_or(const ExpandingArray& fallback) const { return set_ ? *this : fallback; }
  bool operator==(const ExpandingArray&) const = default;

  /// "(1, 3, 3)"
  std::string to_string() const {
    std::ostringstream os;
    os << '(';
    for (std::size_t i = 0; i < D; ++i) os << (i ? ", " : "") << values_[i];
    os << ')';
    return os.str();
  }

 private:
  std::array<index_t, D> values_{};
  bool set_ = false;
};

template <std::size_t D>
std::ostream& operator<<(std::ostream& os, const ExpandingArray<D>& a) {
  return os << a.to_string();
}

}  // namespace fec

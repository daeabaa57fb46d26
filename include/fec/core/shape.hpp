// fec/core/shape.hpp: shapes, element counts, strides and NumPy broadcasting rules.
#pragma once

#include <cstdint>
#include <initializer_list>
#include <sstream>
#include <string>
#include <vector>

#include "fec/core/error.hpp"

namespace fec {

/// Index and size type of every tensor dimension (signed, like PyTorch's int64).
using index_t = std::int64_t;

/// A tensor shape: one size per dimension, outermost first. Rank 0 is a scalar.
using Shape = std::vector<index_t>;

/// "[2, 3, 4]"; a scalar prints as "[]".
inline std::string to_string(const Shape& shape) {
  std::ostringstream os;
  os << '[';
  for (std::size_t i = 0; i < shape.size(); ++i) os << (i ? ", " : "") << shape[i];
  os << ']';
  return os.str();
}

/// Number of elements of a shape (1 for a scalar).
inline index_t numel(const Shape& shape) {
  index_t n = 1;
  for (index_t s : shape) n *= s;
  return n;
}

/// Number of elements of a shape, checked: throws ValueError naming `call` when a size is
/// negative or the product overflows int64 (e.g. [2^62, 2, 0] read from a file).
inline index_t checked_numel(const Shape& shape, const char* call) {
  index_t n = 1;
  bool overflow = false;
  for (index_t s : shape) {
    FEC_CHECK(s >= 0, ValueError, call, ": negative dimension in shape ", to_string(shape));
    overflow = overflow || __builtin_mul_overflow(n, s, &n);
  }
  // A zero anywhere makes the true product 0, but a partial product may overflow first.
  for (index_t s : shape)
    if (s == 0) return 0;
  FEC_CHECK(!overflow, ValueError, call, ": shape ", to_string(shape), " has more than 2^63 - 1 elements");
  return n;
}

/// Row-major strides of a contiguous tensor of this shape, in elements.
inline Shape contiguous_strides(const Shape& shape) {
  Shape strides(shape.size());
  index_t s = 1;
  for (std::size_t i = shape.size(); i-- > 0;) {
    strides[i] = s;
    s *= shape[i];
  }
  return strides;
}

/// Throws ValueError unless every size is >= 0.
inline void check_valid_shape(const Shape& shape, const char* call) {
  for (index_t s : shape)
    FEC_CHECK(s >= 0, ValueError, call, ": negative dimension in shape ", to_string(shape));
}

/// Maps a possibly negative dimension (-1 = last) into [0, rank); throws ShapeError.
inline index_t normalize_dim(index_t dim, index_t rank, const char* call) {
  const index_t d = dim < 0 ? dim + rank : dim;
  FEC_CHECK(d >= 0 && d < rank, ShapeError, call, ": dimension ", dim,
            " out of range for a rank-", rank, " tensor");
  return d;
}

/// NumPy broadcasting: align trailing dimensions; sizes must match or be 1.
inline Shape broadcast_shapes(const Shape& a, const Shape& b, const char* call) {
  const std::size_t rank = std::max(a.size(), b.size());
  Shape out(rank);
  for (std::size_t i = 0; i < rank; ++i) {
    const index_t da = i < rank - a.size() ? 1 : a[i - (rank - a.size())];
    const index_t db = i < rank - b.size() ? 1 : b[i - (rank - b.size())];
    FEC_CHECK(da == db || da == 1 || db == 1, ShapeError, call,
              ": shapes cannot be broadcast: ", to_string(a), " and ", to_string(b));
    out[i] = da == 1 ? db : da;
  }
  return out;
}

/// Strides for reading a tensor of `shape` as if it had the broadcast shape `target`
/// (stride 0 along broadcast dimensions). `target` must be a broadcast of `shape`.
inline Shape broadcast_strides(const Shape& shape, const Shape& target) {
  Shape strides(target.size(), 0);
  const Shape own = contiguous_strides(shape);
  const std::size_t lead = target.size() - shape.size();
  for (std::size_t i = 0; i < shape.size(); ++i)
    strides[lead + i] = shape[i] == 1 ? 0 : own[i];
  return strides;
}

}  // namespace fec

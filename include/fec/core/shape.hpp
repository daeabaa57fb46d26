// fec/core/shape.hpp: shapes, element counts, strides and NumPy broadcasting rules.
//
// Shape keeps its sizes inline (no heap), so making a tensor, reshaping it or computing
// broadcast strides never allocates: the no-grad inference path relies on that.
#pragma once

#include <algorithm>
#include <compare>
#include <cstdint>
#include <initializer_list>
#include <iterator>
#include <span>
#include <sstream>
#include <string>
#include <vector>

#include "fec/core/error.hpp"

namespace fec {

/// Index and size type of every tensor dimension (signed, like PyTorch's int64).
using index_t = std::int64_t;

/// A tensor shape: one size per dimension, outermost first; rank 0 is a scalar. A
/// std::vector-like sequence with inline storage for up to kMaxRank dimensions.
class Shape {
 public:
  static constexpr std::size_t kMaxRank = 8;
  using value_type = index_t;
  using size_type = std::size_t;
  using difference_type = std::ptrdiff_t;
  using reference = index_t&;
  using const_reference = const index_t&;
  using pointer = index_t*;
  using const_pointer = const index_t*;
  using iterator = index_t*;
  using const_iterator = const index_t*;
  using reverse_iterator = std::reverse_iterator<iterator>;
  using const_reverse_iterator = std::reverse_iterator<const_iterator>;

  constexpr Shape() = default;
  Shape(std::initializer_list<index_t> dims) { assign(dims.begin(), dims.end()); }
  explicit Shape(size_type rank, index_t value = 0) {
    check_rank(rank);
    rank_ = rank;
    std::fill_n(dims_, rank, value);
  }
  template <std::input_iterator It>
  Shape(It first, It last) {
    assign(first, last);
  }
  Shape(std::span<const index_t> dims) { assign(dims.begin(), dims.end()); }  // NOLINT: a span is a shape
  Shape(const std::vector<index_t>& dims) { assign(dims.begin(), dims.end()); }  // NOLINT: so is a vector

  template <std::input_iterator It>
  void assign(It first, It last) {
    rank_ = 0;
    for (; first != last; ++first) push_back(static_cast<index_t>(*first));
  }

  size_type size() const { return rank_; }
  bool empty() const { return rank_ == 0; }
  static constexpr size_type max_size() { return kMaxRank; }
  index_t* data() { return dims_; }
  const index_t* data() const { return dims_; }
  iterator begin() { return dims_; }
  iterator end() { return dims_ + rank_; }
  const_iterator begin() const { return dims_; }
  const_iterator end() const { return dims_ + rank_; }
  const_iterator cbegin() const { return dims_; }
  const_iterator cend() const { return dims_ + rank_; }
  reverse_iterator rbegin() { return reverse_iterator(end()); }
  reverse_iterator rend() { return reverse_iterator(begin()); }
  const_reverse_iterator rbegin() const { return const_reverse_iterator(end()); }
  const_reverse_iterator rend() const { return const_reverse_iterator(begin()); }
  index_t& operator[](size_type i) { return dims_[i]; }
  const index_t& operator[](size_type i) const { return dims_[i]; }
  index_t& front() { return dims_[0]; }
  const index_t& front() const { return dims_[0]; }
  index_t& back() { return dims_[rank_ - 1]; }
  const index_t& back() const { return dims_[rank_ - 1]; }
  std::vector<index_t> to_vector() const { return {begin(), end()}; }
  operator std::vector<index_t>() const { return to_vector(); }  // NOLINT: interop with index lists

  void clear() { rank_ = 0; }
  void push_back(index_t v) {
    check_rank(rank_ + 1);
    dims_[rank_++] = v;
  }
  void pop_back() { --rank_; }
  void resize(size_type rank, index_t value = 0) {
    check_rank(rank);
    for (size_type i = rank_; i < rank; ++i) dims_[i] = value;
    rank_ = rank;
  }
  void reserve(size_type rank) const { check_rank(rank); }
  iterator insert(const_iterator pos, index_t v) {
    const size_type at = static_cast<size_type>(pos - dims_);
    check_rank(rank_ + 1);
    std::copy_backward(dims_ + at, dims_ + rank_, dims_ + rank_ + 1);
    dims_[at] = v;
    ++rank_;
    return dims_ + at;
  }
  template <std::input_iterator It>
  iterator insert(const_iterator pos, It first, It last) {
    size_type at = static_cast<size_type>(pos - dims_);
    const size_type start = at;
    for (; first != last; ++first) insert(dims_ + at++, static_cast<index_t>(*first));
    return dims_ + start;
  }
  iterator insert(const_iterator pos, std::initializer_list<index_t> values) {
    return insert(pos, values.begin(), values.end());
  }
  iterator erase(const_iterator pos) { return erase(pos, pos + 1); }
  iterator erase(const_iterator first, const_iterator last) {
    const size_type a = static_cast<size_type>(first - dims_), b = static_cast<size_type>(last - dims_);
    std::copy(dims_ + b, dims_ + rank_, dims_ + a);
    rank_ -= b - a;
    return dims_ + a;
  }

  friend bool operator==(const Shape& a, const Shape& b) {
    return std::equal(a.begin(), a.end(), b.begin(), b.end());
  }
  friend std::strong_ordering operator<=>(const Shape& a, const Shape& b) {
    return std::lexicographical_compare_three_way(a.begin(), a.end(), b.begin(), b.end());
  }

 private:
  static void check_rank(size_type rank) {
    FEC_CHECK(rank <= kMaxRank, ShapeError, "Shape: rank ", rank, " exceeds the supported maximum of ",
              kMaxRank, " dimensions");
  }
  index_t dims_[kMaxRank] = {};
  size_type rank_ = 0;
};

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

// fec/core/tensor.hpp: Tensor<T>, the dense n-dimensional array every part of fec speaks.
//
// A Tensor is a handle: copying it shares the buffer (like torch.Tensor); clone() copies
// the data. Storage is always contiguous and row-major, 64-byte aligned, and comes from
// the caching allocator. reshape() and the leading-dimension views (select0, narrow0)
// share storage; everything else that changes layout makes a new contiguous tensor.
#pragma once

#include <algorithm>
#include <atomic>
#include <cstdint>
#include <concepts>
#include <cstring>
#include <initializer_list>
#include <memory>
#include <ostream>
#include <span>
#include <type_traits>
#include <vector>

#include "fec/core/allocator.hpp"
#include "fec/core/error.hpp"
#include "fec/core/shape.hpp"

namespace fec {

namespace detail {

/// A fresh value for a storage version counter: unique across all storages, so a version
/// saved by an autograd node also tells a replaced storage from the one it saw.
inline std::uint64_t next_version() {
  static std::atomic<std::uint64_t> counter{0};
  return counter.fetch_add(1, std::memory_order_relaxed) + 1;
}

/// An aligned buffer of `size` elements from the caching allocator, with the version
/// counter of its contents (bumped by every in-place write; autograd checks it).
template <std::floating_point T>
class Storage {
 public:
  explicit Storage(index_t size)
      : size_(size),
        data_(size > 0 ? static_cast<T*>(allocate_buffer(sizeof(T) * static_cast<std::size_t>(size)))
                       : nullptr),
        version_(next_version()) {}
  Storage(const Storage&) = delete;
  Storage& operator=(const Storage&) = delete;
  ~Storage() {
    if (data_) release_buffer(data_, sizeof(T) * static_cast<std::size_t>(size_));
  }
  T* data() const { return data_; }
  index_t size() const { return size_; }
  std::uint64_t version() const { return version_.load(std::memory_order_relaxed); }
  void bump_version() { version_.store(next_version(), std::memory_order_relaxed); }

 private:
  index_t size_;
  T* data_;
  std::atomic<std::uint64_t> version_;
};

}  // namespace detail

template <std::floating_point T = float>
class Tensor {
 public:
  using value_type = T;

  /// An undefined tensor (no storage); defined() is false.
  Tensor() = default;

  /// A tensor of `shape` with uninitialised contents (use zeros()/full() for values).
  static Tensor empty(Shape shape) {
    check_valid_shape(shape, "Tensor::empty()");
    Tensor t;
    t.numel_ = checked_numel(shape, "Tensor::empty()");
    t.shape_ = shape;
    t.storage_ = std::allocate_shared<detail::Storage<T>>(detail::PoolAllocator<detail::Storage<T>>{}, t.numel_);
    return t;
  }
  static Tensor full(Shape shape, T value) {
    Tensor t = empty(shape);
    std::fill_n(t.data(), t.numel_, value);
    return t;
  }
  static Tensor zeros(Shape shape) { return full(shape, T(0)); }
  static Tensor ones(Shape shape) { return full(shape, T(1)); }
  static Tensor scalar(T value) { return full({}, value); }

  /// Copies `values` (row-major) into a new tensor of `shape`; sizes must agree.
  static Tensor from(Shape shape, std::span<const T> values) {
    check_valid_shape(shape, "Tensor::from()");
    FEC_CHECK(fec::numel(shape) == static_cast<index_t>(values.size()), ShapeError,
              "Tensor::from(): shape ", to_string(shape), " holds ", fec::numel(shape),
              " elements, got ", values.size(), " values");
    Tensor t = empty(shape);
    std::copy(values.begin(), values.end(), t.data());
    return t;
  }
  static Tensor from(Shape shape, std::initializer_list<T> values) {
    return from(shape, std::span<const T>(values.begin(), values.size()));
  }
  static Tensor from(Shape shape, const std::vector<T>& values) {
    return from(shape, std::span<const T>(values));
  }
  /// 0, 1, ..., n-1 as a rank-1 tensor.
  static Tensor arange(index_t n) {
    FEC_CHECK(n >= 0, ValueError, "Tensor::arange(): n must be >= 0, got ", n);
    Tensor t = empty({n});
    for (index_t i = 0; i < n; ++i) t.data()[i] = static_cast<T>(i);
    return t;
  }

  bool defined() const { return storage_ != nullptr; }
  const Shape& shape() const { return shape_; }
  index_t dim() const { return static_cast<index_t>(shape_.size()); }
  index_t numel() const { return numel_; }
  /// Size of dimension d (negative counts from the end).
  index_t size(index_t d) const { return shape_[normalize_dim(d, dim(), "Tensor::size()")]; }

  T* data() { return storage_ ? storage_->data() + offset_ : nullptr; }
  const T* data() const { return storage_ ? storage_->data() + offset_ : nullptr; }
  std::span<T> span() { return {data(), static_cast<std::size_t>(numel_)}; }
  std::span<const T> span() const { return {data(), static_cast<std::size_t>(numel_)}; }
  std::vector<T> to_vector() const { return {data(), data() + numel_}; }

  /// Element access by full index, with bounds checks.
  T& at(std::initializer_list<index_t> idx) { return data()[flat_index(idx)]; }
  const T& at(std::initializer_list<index_t> idx) const { return data()[flat_index(idx)]; }
  /// Unchecked flat (row-major) element access.
  T& operator[](index_t i) { return data()[i]; }
  const T& operator[](index_t i) const { return data()[i]; }

  /// The single value of a one-element tensor.
  T item() const {
    FEC_CHECK(numel_ == 1, ShapeError, "Tensor::item(): needs exactly one element, got shape ",
              to_string(shape_));
    return data()[0];
  }

  /// A view with a new shape and the same elements; one size may be -1 (inferred).
  Tensor reshape(Shape shape) const {
    require_defined("Tensor::reshape()");
    index_t known = 1, infer = -1;
    for (std::size_t i = 0; i < shape.size(); ++i) {
      if (shape[i] == -1) {
        FEC_CHECK(infer < 0, ShapeError, "Tensor::reshape(): more than one -1 in ", to_string(shape));
        infer = static_cast<index_t>(i);
      } else {
        FEC_CHECK(shape[i] >= 0, ShapeError, "Tensor::reshape(): invalid size in ", to_string(shape));
        known *= shape[i];
      }
    }
    if (infer >= 0) {
      FEC_CHECK(known > 0 && numel_ % known == 0, ShapeError, "Tensor::reshape(): cannot reshape ",
                to_string(shape_), " into ", to_string(shape));
      shape[infer] = numel_ / known;
    }
    FEC_CHECK(fec::numel(shape) == numel_, ShapeError, "Tensor::reshape(): cannot reshape ",
              to_string(shape_), " (", numel_, " elements) into ", to_string(shape));
    Tensor t = *this;
    t.shape_ = shape;
    return t;
  }
  Tensor flatten() const { return reshape({numel_}); }

  /// View of element i along dimension 0 (rank drops by one); shares storage.
  Tensor select0(index_t i) const {
    require_defined("Tensor::select0()");
    FEC_CHECK(dim() >= 1, ShapeError, "Tensor::select0(): needs rank >= 1, got a scalar");
    FEC_CHECK(i >= 0 && i < shape_[0], ShapeError, "Tensor::select0(): index ", i,
              " out of range for shape ", to_string(shape_));
    Tensor t = *this;
    t.shape_.erase(t.shape_.begin());
    t.numel_ = fec::numel(t.shape_);
    t.offset_ = offset_ + i * t.numel_;
    return t;
  }
  /// View of rows [start, start + length) along dimension 0; shares storage.
  Tensor narrow0(index_t start, index_t length) const {
    require_defined("Tensor::narrow0()");
    FEC_CHECK(dim() >= 1, ShapeError, "Tensor::narrow0(): needs rank >= 1, got a scalar");
    FEC_CHECK(start >= 0 && length >= 0 && start + length <= shape_[0], ShapeError,
              "Tensor::narrow0(): rows [", start, ", ", start + length, ") out of range for shape ",
              to_string(shape_));
    Tensor t = *this;
    const index_t row = shape_[0] ? numel_ / shape_[0] : 0;
    t.shape_[0] = length;
    t.numel_ = row * length;
    t.offset_ = offset_ + start * row;
    return t;
  }

  /// A deep copy with its own storage.
  Tensor clone() const {
    if (!defined()) return {};
    Tensor t = empty(shape_);
    std::copy_n(data(), numel_, t.data());
    return t;
  }
  /// Element-wise conversion to another floating type.
  template <std::floating_point U>
  Tensor<U> to() const {
    if (!defined()) return {};
    Tensor<U> t = Tensor<U>::empty(shape_);
    std::transform(data(), data() + numel_, t.data(), [](T v) { return static_cast<U>(v); });
    return t;
  }
  /// Copies another tensor's values in place; shapes must be equal.
  void copy_(const Tensor& other) {
    require_defined("Tensor::copy_()");
    FEC_CHECK(other.shape_ == shape_, ShapeError, "Tensor::copy_(): shape ", to_string(other.shape_),
              " does not match ", to_string(shape_));
    mark_modified();
    if (other.data() != data()) std::memmove(data(), other.data(), sizeof(T) * numel_);
  }
  void fill_(T value) {
    mark_modified();
    std::fill_n(data(), numel_, value);
  }
  void zero_() { fill_(T(0)); }

  /// The version of the contents (shared with every view of the same storage). Autograd
  /// saves it when an op records its inputs and refuses a backward rule that would read a
  /// value written since; 0 for an undefined tensor.
  std::uint64_t version() const { return storage_ ? storage_->version() : 0; }
  /// Records an in-place write. copy_(), fill_(), zero_(), the in-place tensor operators,
  /// optimizer steps, Polyak updates and load_state_dict() call it; code that writes
  /// through data() into a tensor that may be saved by a graph must call it too.
  void mark_modified() {
    if (storage_) storage_->bump_version();
  }

  /// True when both handles refer to the same buffer (views included).
  bool shares_storage_with(const Tensor& other) const {
    return storage_ && storage_ == other.storage_;
  }
  /// True when this handle is the buffer's only owner and covers all of it, so an
  /// operation may reuse the buffer in place (used by gradient accumulation).
  bool is_sole_owner() const {
    return storage_ && storage_.use_count() == 1 && offset_ == 0 && storage_->size() == numel_;
  }

 private:
  index_t flat_index(std::initializer_list<index_t> idx) const {
    require_defined("Tensor::at()");
    FEC_CHECK(static_cast<index_t>(idx.size()) == dim(), ShapeError, "Tensor::at(): ", idx.size(),
              " indices for a rank-", dim(), " tensor of shape ", to_string(shape_));
    index_t flat = 0, d = 0;
    for (index_t i : idx) {
      FEC_CHECK(i >= 0 && i < shape_[d], ShapeError, "Tensor::at(): index ", i, " out of range at dim ",
                d, " of shape ", to_string(shape_));
      flat = flat * shape_[d] + i;
      ++d;
    }
    return flat;
  }
  void require_defined(const char* call) const {
    FEC_CHECK(defined(), ValueError, call, ": tensor is undefined");
  }

  std::shared_ptr<detail::Storage<T>> storage_;
  Shape shape_;
  index_t numel_ = 0;
  index_t offset_ = 0;
};

/// Prints shape and (up to 16) values; meant for debugging and error reports.
template <std::floating_point T>
std::ostream& operator<<(std::ostream& os, const Tensor<T>& t) {
  if (!t.defined()) return os << "Tensor(undefined)";
  os << "Tensor(shape=" << to_string(t.shape()) << ", values=[";
  const index_t n = std::min<index_t>(t.numel(), 16);
  for (index_t i = 0; i < n; ++i) os << (i ? ", " : "") << t[i];
  if (t.numel() > n) os << ", ...";
  return os << "])";
}

/// Exact equality of shape and every value (for tests and determinism checks).
template <std::floating_point T>
bool bitwise_equal(const Tensor<T>& a, const Tensor<T>& b) {
  return a.shape() == b.shape() &&
         (a.numel() == 0 || std::memcmp(a.data(), b.data(), sizeof(T) * a.numel()) == 0);
}

}  // namespace fec

// fec/core/allocator.hpp: 64-byte aligned, size-bucketed caching allocation for tensor
// storage. A training or policy step reuses the buffers of the previous one, so after
// warm-up it does not call the system allocator (DESIGN.md, "Performance from the start").
#pragma once

#include <array>
#include <bit>
#include <cstddef>
#include <cstdlib>
#include <new>
#include <vector>

namespace fec {

/// Alignment of every tensor buffer, in bytes (one cache line; AVX-512 friendly).
inline constexpr std::size_t kTensorAlignment = 64;

namespace detail {

/// Per-thread free lists, one per power-of-two size class. Buffers freed on another
/// thread land in that thread's cache; that is harmless. The cache holds at most
/// `kMaxCachedBytes` per thread; beyond that buffers go back to the system.
class BufferCache {
 public:
  static constexpr std::size_t kMinBucketBytes = 64;
  static constexpr std::size_t kBuckets = 48;
  static constexpr std::size_t kMaxCachedBytes = std::size_t{1} << 30;

  static std::size_t bucket_bytes(std::size_t bytes) {
    return std::bit_ceil(bytes < kMinBucketBytes ? kMinBucketBytes : bytes);
  }

  void* allocate(std::size_t bytes) {
    const std::size_t size = bucket_bytes(bytes);
    auto& list = lists_[std::countr_zero(size)];
    if (!list.empty()) {
      void* p = list.back();
      list.pop_back();
      cached_ -= size;
      return p;
    }
    void* p = std::aligned_alloc(kTensorAlignment, size);
    if (!p) throw std::bad_alloc();
    return p;
  }

  void deallocate(void* p, std::size_t bytes) noexcept {
    const std::size_t size = bucket_bytes(bytes);
    if (cached_ + size > kMaxCachedBytes) {
      std::free(p);
      return;
    }
    try {
      lists_[std::countr_zero(size)].push_back(p);
      cached_ += size;
    } catch (...) {
      std::free(p);
    }
  }

  /// Returns every cached buffer to the system.
  void release() noexcept {
    for (auto& list : lists_) {
      for (void* p : list) std::free(p);
      list.clear();
    }
    cached_ = 0;
  }

  std::size_t cached_bytes() const { return cached_; }

  ~BufferCache() { release(); }

 private:
  std::array<std::vector<void*>, kBuckets> lists_{};
  std::size_t cached_ = 0;
};

// Trivially destructible, so it can be read during thread and program teardown,
// after the cache itself is gone (a static tensor freed at exit).
inline thread_local bool buffer_cache_alive = false;

struct BufferCacheHolder {
  BufferCache cache;
  BufferCacheHolder() { buffer_cache_alive = true; }
  ~BufferCacheHolder() { buffer_cache_alive = false; }
};

inline BufferCache& buffer_cache() {
  thread_local BufferCacheHolder holder;
  return holder.cache;
}

inline void* allocate_buffer(std::size_t bytes) { return buffer_cache().allocate(bytes); }

inline void release_buffer(void* p, std::size_t bytes) noexcept {
  if (buffer_cache_alive)
    buffer_cache().deallocate(p, bytes);
  else
    std::free(p);
}

}  // namespace detail

/// Frees every buffer this thread's cache holds (e.g. after a large evaluation).
inline void release_cached_buffers() { detail::buffer_cache().release(); }

/// Bytes this thread's cache currently holds.
inline std::size_t cached_buffer_bytes() { return detail::buffer_cache().cached_bytes(); }

}  // namespace fec

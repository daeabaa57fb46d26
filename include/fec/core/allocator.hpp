// fec/core/allocator.hpp: 64-byte aligned, size-bucketed caching allocation for tensor
// storage, and a pool for the small objects behind tensors and graph nodes. A training or
// policy step reuses the buffers of the previous one, so after warm-up it does not call
// the system allocator (DESIGN.md, "Performance from the start").
//
// One cache serves every thread (a mutex guards it): a buffer freed on another thread than
// the one that allocated it (OpenMP workers in conv backward) goes back to the same free
// lists, so no thread's cache grows while another's starves. The cache keeps counters
// (memory_stats()) that tests and benchmarks read: bytes live in tensors, their peak,
// bytes idle in the cache, and hits and misses.
#pragma once

#include <array>
#include <bit>
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <mutex>
#include <new>
#include <vector>

namespace fec {

/// Alignment of every tensor buffer, in bytes (one cache line; AVX-512 friendly).
inline constexpr std::size_t kTensorAlignment = 64;

/// What the tensor-buffer cache holds and has handed out. Byte counts are in bucket sizes
/// (requests round up to a power of two of at least 64 bytes).
struct MemoryStats {
  std::size_t live_bytes = 0;    ///< handed out and not yet returned (tensor storage in use)
  std::size_t peak_bytes = 0;    ///< the most live_bytes has been since the last reset_peak_memory()
  std::size_t cached_bytes = 0;  ///< idle in the cache, ready for reuse
  std::uint64_t hits = 0;        ///< allocations served from the cache
  std::uint64_t misses = 0;      ///< allocations that went to the system
};

namespace detail {

/// Free lists, one per power-of-two size class, shared by all threads. The cache holds at
/// most `kMaxCachedBytes`; beyond that freed buffers go back to the system.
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
    {
      std::lock_guard lock(mutex_);
      auto& list = lists_[std::countr_zero(size)];
      note_live(size);
      if (!list.empty()) {
        void* p = list.back();
        list.pop_back();
        stats_.cached_bytes -= size;
        ++stats_.hits;
        return p;
      }
      ++stats_.misses;
    }
    void* p = std::aligned_alloc(kTensorAlignment, size);
    if (!p) {
      std::lock_guard lock(mutex_);
      stats_.live_bytes -= size;
      throw std::bad_alloc();
    }
    return p;
  }

  void deallocate(void* p, std::size_t bytes) noexcept {
    const std::size_t size = bucket_bytes(bytes);
    {
      std::lock_guard lock(mutex_);
      stats_.live_bytes -= size;
      if (stats_.cached_bytes + size <= kMaxCachedBytes) {
        try {
          lists_[std::countr_zero(size)].push_back(p);
          stats_.cached_bytes += size;
          return;
        } catch (...) {  // the free list could not grow: give the buffer back instead
        }
      }
    }
    std::free(p);
  }

  /// Returns every cached buffer to the system.
  void release() noexcept {
    std::lock_guard lock(mutex_);
    for (auto& list : lists_) {
      for (void* p : list) std::free(p);
      list.clear();
    }
    stats_.cached_bytes = 0;
  }

  MemoryStats stats() const {
    std::lock_guard lock(mutex_);
    return stats_;
  }
  void reset_peak() {
    std::lock_guard lock(mutex_);
    stats_.peak_bytes = stats_.live_bytes;
  }
  void reset_counters() {
    std::lock_guard lock(mutex_);
    stats_.hits = stats_.misses = 0;
    stats_.peak_bytes = stats_.live_bytes;
  }

  ~BufferCache() { release(); }

 private:
  void note_live(std::size_t size) {
    stats_.live_bytes += size;
    if (stats_.live_bytes > stats_.peak_bytes) stats_.peak_bytes = stats_.live_bytes;
  }

  mutable std::mutex mutex_;
  std::array<std::vector<void*>, kBuckets> lists_{};
  MemoryStats stats_;
};

// Trivially destructible, so it can be read during program teardown, after the cache
// itself is gone (a static tensor freed at exit).
inline bool buffer_cache_alive = false;

struct BufferCacheHolder {
  BufferCache cache;
  BufferCacheHolder() { buffer_cache_alive = true; }
  ~BufferCacheHolder() { buffer_cache_alive = false; }
};

inline BufferCache& buffer_cache() {
  static BufferCacheHolder holder;
  return holder.cache;
}

inline void* allocate_buffer(std::size_t bytes) { return buffer_cache().allocate(bytes); }

inline void release_buffer(void* p, std::size_t bytes) noexcept {
  if (buffer_cache_alive)
    buffer_cache().deallocate(p, bytes);
  else
    std::free(p);
}

/// Fixed-size blocks for the small objects made per tensor and per graph node (the shared
/// control block of a tensor's storage, autograd nodes). Size classes of 64 to 1024 bytes;
/// blocks are kept for reuse and never returned to the system (bounded by the peak count).
class SmallObjectPool {
 public:
  static constexpr std::size_t kMinBytes = 64;
  static constexpr std::size_t kClasses = 5;  // 64, 128, 256, 512, 1024

  static bool fits(std::size_t bytes) { return bytes <= (kMinBytes << (kClasses - 1)); }

  void* allocate(std::size_t bytes) {
    const std::size_t c = size_class(bytes);
    {
      std::lock_guard lock(mutex_);
      auto& list = lists_[c];
      if (!list.empty()) {
        void* p = list.back();
        list.pop_back();
        return p;
      }
    }
    void* p = std::aligned_alloc(kMinBytes, kMinBytes << c);
    if (!p) throw std::bad_alloc();
    return p;
  }

  void deallocate(void* p, std::size_t bytes) noexcept {
    const std::size_t c = size_class(bytes);
    {
      std::lock_guard lock(mutex_);
      try {
        lists_[c].push_back(p);
        return;
      } catch (...) {
      }
    }
    std::free(p);
  }

  ~SmallObjectPool() {
    for (auto& list : lists_)
      for (void* p : list) std::free(p);
  }

 private:
  static std::size_t size_class(std::size_t bytes) {
    const std::size_t size = std::bit_ceil(bytes < kMinBytes ? kMinBytes : bytes);
    return static_cast<std::size_t>(std::countr_zero(size) - std::countr_zero(kMinBytes));
  }
  std::mutex mutex_;
  std::array<std::vector<void*>, kClasses> lists_{};
};

inline bool small_object_pool_alive = false;

struct SmallObjectPoolHolder {
  SmallObjectPool pool;
  SmallObjectPoolHolder() { small_object_pool_alive = true; }
  ~SmallObjectPoolHolder() { small_object_pool_alive = false; }
};

inline SmallObjectPool& small_object_pool() {
  static SmallObjectPoolHolder holder;
  return holder.pool;
}

/// A std allocator over SmallObjectPool, for std::allocate_shared (tensor storage, nodes).
/// Objects too large for the pool go to operator new.
template <class U>
struct PoolAllocator {
  using value_type = U;
  PoolAllocator() = default;
  template <class V>
  PoolAllocator(const PoolAllocator<V>&) noexcept {}  // NOLINT: rebinding is implicit by contract

  U* allocate(std::size_t n) {
    const std::size_t bytes = n * sizeof(U);
    static_assert(alignof(U) <= SmallObjectPool::kMinBytes);
    if (!SmallObjectPool::fits(bytes)) return static_cast<U*>(::operator new(bytes));
    return static_cast<U*>(small_object_pool().allocate(bytes));
  }
  void deallocate(U* p, std::size_t n) noexcept {
    const std::size_t bytes = n * sizeof(U);
    if (!SmallObjectPool::fits(bytes))
      ::operator delete(p);
    else if (small_object_pool_alive)
      small_object_pool().deallocate(p, bytes);
    else
      std::free(p);
  }
  template <class V>
  bool operator==(const PoolAllocator<V>&) const noexcept {
    return true;
  }
};

/// Per-thread scratch memory for kernels that run inside parallel regions (GEMM packing,
/// convolution columns). Each slot grows to the largest request seen on its thread and is then
/// reused, so steady-state kernels allocate nothing and do not race other threads for cached
/// buffers. It is not tensor storage: memory_stats() does not count it.
enum class ScratchSlot : std::size_t {
  gemm_packing,
  gemm_shared_lhs,
  gemm_transposed_out,
  gemm_prepacked_lhs,
  conv_columns,
  count
};

class ThreadScratch {
 public:
  void* get(ScratchSlot slot, std::size_t bytes) {
    Block& b = blocks_[static_cast<std::size_t>(slot)];
    if (bytes > b.capacity) {
      std::free(b.data);
      b.capacity = 0;
      const std::size_t rounded = (bytes + kTensorAlignment - 1) / kTensorAlignment * kTensorAlignment;
      b.data = std::aligned_alloc(kTensorAlignment, rounded);
      if (!b.data) throw std::bad_alloc();
      b.capacity = rounded;
    }
    return b.data;
  }
  ThreadScratch() = default;
  ThreadScratch(const ThreadScratch&) = delete;
  ThreadScratch& operator=(const ThreadScratch&) = delete;
  ~ThreadScratch() {
    for (Block& b : blocks_) std::free(b.data);
  }

 private:
  struct Block {
    void* data = nullptr;
    std::size_t capacity = 0;
  };
  std::array<Block, static_cast<std::size_t>(ScratchSlot::count)> blocks_{};
};

/// `elements` values of T of this thread's scratch slot (64-byte aligned, contents undefined).
template <class T>
T* thread_scratch(ScratchSlot slot, std::size_t elements) {
  thread_local ThreadScratch scratch;
  return static_cast<T*>(scratch.get(slot, elements * sizeof(T)));
}

}  // namespace detail

/// Frees every buffer the cache holds (e.g. after a large evaluation).
inline void release_cached_buffers() { detail::buffer_cache().release(); }

/// Bytes the cache currently holds idle.
inline std::size_t cached_buffer_bytes() { return detail::buffer_cache().stats().cached_bytes; }

/// The tensor-buffer cache's counters (see MemoryStats).
inline MemoryStats memory_stats() { return detail::buffer_cache().stats(); }

/// Starts a new peak: peak_bytes becomes the current live_bytes.
inline void reset_peak_memory() { detail::buffer_cache().reset_peak(); }

/// Zeroes hits and misses and starts a new peak.
inline void reset_memory_counters() { detail::buffer_cache().reset_counters(); }

}  // namespace fec

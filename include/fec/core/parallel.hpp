// fec/core/parallel.hpp: the thread count and the one-level parallel loop.
//
// With OpenMP (FEC_HAS_OPENMP) loops split a range into contiguous chunks; each output
// element is computed by exactly one thread in a fixed order, so results do not depend on
// the thread count. Eigen itself stays single-threaded: kernels::gemm parallelises matrix
// products over fixed row blocks on these threads (see kernels/gemm.hpp).
//
// FEC_HAS_OPENMP: the CMake target fec::fec defines it (=1) when it links OpenMP. Left
// undefined, it follows the compiler: `c++ -fopenmp` (which defines _OPENMP) turns threads
// on without any -D. -DFEC_HAS_OPENMP=0 keeps fec serial even under -fopenmp. After this
// header, FEC_HAS_OPENMP is defined exactly when fec uses OpenMP (and fec::has_openmp says so).
#pragma once

#include <algorithm>
#include <cstdint>

#include "fec/core/error.hpp"
#include "fec/core/shape.hpp"

#if defined(FEC_HAS_OPENMP)
// Defined as 0: off, and the name is undefined again, as without OpenMP. (The first test
// is true only for an empty definition, `#define FEC_HAS_OPENMP`, which means on.)
#if (0 - FEC_HAS_OPENMP - 1) != 1 && !(FEC_HAS_OPENMP + 0)
#undef FEC_HAS_OPENMP
#elif !defined(_OPENMP)
#error "FEC_HAS_OPENMP=1 needs a compiler running with OpenMP (-fopenmp, or link the CMake target OpenMP::OpenMP_CXX)"
#endif
#elif defined(_OPENMP)
#define FEC_HAS_OPENMP 1
#endif

#if defined(FEC_HAS_OPENMP)
#include <omp.h>
#endif

namespace fec {

/// Whether fec's kernels run on OpenMP threads in this translation unit.
#if defined(FEC_HAS_OPENMP)
inline constexpr bool has_openmp = true;
#else
inline constexpr bool has_openmp = false;
#endif

namespace detail {
inline int& thread_count_setting() {
  static int n = 0;  // 0: not set; use the runtime's default
  return n;
}
}  // namespace detail

/// Threads fec's kernels (GEMM included) may use.
inline int num_threads() {
#if defined(FEC_HAS_OPENMP)
  const int n = detail::thread_count_setting();
  return n > 0 ? n : omp_get_max_threads();
#else
  return 1;
#endif
}

/// Sets the thread count for fec kernels; n >= 1.
inline void set_num_threads(int n) {
  FEC_CHECK(n >= 1, ValueError, "set_num_threads(): n must be >= 1, got ", n);
  detail::thread_count_setting() = n;
#if defined(FEC_HAS_OPENMP)
  omp_set_num_threads(n);
#endif
}

/// This thread's index in the innermost parallel region (0 outside one, or without OpenMP).
inline int thread_index() {
#if defined(FEC_HAS_OPENMP)
  return omp_get_thread_num();
#else
  return 0;
#endif
}

/// True inside a parallel_for body (kernels called from there stay serial: no nesting).
inline bool in_parallel_region() {
#if defined(FEC_HAS_OPENMP)
  return omp_in_parallel() != 0;
#else
  return false;
#endif
}

/// Calls body(begin, end) on contiguous sub-ranges of [begin, end). Runs serially when the
/// range has fewer than `grain` items per thread or when already inside a parallel region.
template <class Body>
void parallel_for(index_t begin, index_t end, index_t grain, Body&& body) {
  const index_t n = end - begin;
  if (n <= 0) return;
#if defined(FEC_HAS_OPENMP)
  const int threads = static_cast<int>(
      std::min<index_t>(num_threads(), std::max<index_t>(1, n / std::max<index_t>(grain, 1))));
  if (threads > 1 && !in_parallel_region()) {
#pragma omp parallel num_threads(threads)
    {
      const index_t t = omp_get_thread_num();
      const index_t nt = omp_get_num_threads();
      const index_t lo = begin + n * t / nt;
      const index_t hi = begin + n * (t + 1) / nt;
      if (lo < hi) body(lo, hi);
    }
    return;
  }
#endif
  (void)grain;
  body(begin, end);
}

/// Runs body(t, threads) on each of `threads` threads of one parallel region (t = 0 ..
/// threads - 1), so that phases separated by parallel_barrier() share one region instead of
/// paying for one each (entering a region costs microseconds). threads <= 1, or a call from
/// inside a parallel region, runs body(0, 1) on this thread.
template <class Body>
void parallel_region(int threads, Body&& body) {
#if defined(FEC_HAS_OPENMP)
  if (threads > 1 && !in_parallel_region()) {
#pragma omp parallel num_threads(threads)
    body(omp_get_thread_num(), omp_get_num_threads());
    return;
  }
#endif
  (void)threads;
  body(0, 1);
}

/// Waits until every thread of the parallel_region() has reached it. Call it only from a
/// parallel_region body that got threads > 1 (elsewhere it would bind to an enclosing region).
inline void parallel_barrier() {
#if defined(FEC_HAS_OPENMP)
#pragma omp barrier
#endif
}

}  // namespace fec

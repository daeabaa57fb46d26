// fec/core/parallel.hpp: the thread count and the one-level parallel loop.
//
// With OpenMP (FEC_HAS_OPENMP) loops split a range into contiguous chunks; each output
// element is computed by exactly one thread in a fixed order, so results do not depend on
// the thread count. Eigen itself stays single-threaded: kernels::gemm parallelises matrix
// products over fixed row blocks on these threads (see kernels/gemm.hpp).
#pragma once

#include <algorithm>
#include <cstdint>


#include "fec/core/error.hpp"
#include "fec/core/shape.hpp"

#if defined(FEC_HAS_OPENMP)
#include <omp.h>
#endif

namespace fec {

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

}  // namespace fec

// Compiled by hand by the package test package.openmp_by_hand, with the compiler's plain
// OpenMP flag and nothing else (no -DFEC_HAS_OPENMP), and run with OMP_NUM_THREADS=2: fec
// must see OpenMP from the compiler (_OPENMP) and run its loops on two threads.
#include <fec/core/parallel.hpp>

#include <omp.h>

#include <algorithm>
#include <cstdio>
#include <vector>

#if defined(FEC_HAS_OPENMP)
constexpr bool fec_sees_openmp = true;
#else
constexpr bool fec_sees_openmp = false;
#endif

int main() {
  std::vector<int> thread_of(1000, -1);
  fec::parallel_for(0, static_cast<fec::index_t>(thread_of.size()), 1, [&](fec::index_t lo, fec::index_t hi) {
    for (fec::index_t i = lo; i < hi; ++i) thread_of[static_cast<std::size_t>(i)] = omp_get_thread_num();
  });
  const int used = 1 + *std::max_element(thread_of.begin(), thread_of.end());
  const bool all_done = std::none_of(thread_of.begin(), thread_of.end(), [](int t) { return t < 0; });
  std::printf("FEC_HAS_OPENMP %s, fec::num_threads() %d, parallel_for used %d thread(s)\n",
              fec_sees_openmp ? "defined" : "undefined", fec::num_threads(), used);
  const bool ok = fec_sees_openmp && fec::num_threads() == 2 && used == 2 && all_done;
  std::printf("%s\n", ok ? "fec openmp: ok" : "fec openmp: FAILED");
  return ok ? 0 : 1;
}

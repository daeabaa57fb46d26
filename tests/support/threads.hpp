// tests/support/threads.hpp: helpers for tests that compare results across thread counts.
// Such a test needs a second thread to mean anything: without OpenMP (FEC_HAS_OPENMP unset)
// or where the runtime gives one thread only, it skips instead of comparing a run with
// itself:
//   FEC_SKIP_WITHOUT_TWO_THREADS();   (first statement of the test body)
#pragma once

#include <mutex>
#include <set>
#include <thread>

#include "fec/core/parallel.hpp"

namespace fec::testing {

inline constexpr const char* kNeedsTwoThreads =
    "needs two threads (OpenMP off, or the runtime allows one thread): a 1-vs-2-thread comparison "
    "would compare a run with itself";

/// Runs f() with fec::set_num_threads(n) and restores the previous setting.
template <class F>
auto with_threads(int n, F&& f) {
  const int before = fec::num_threads();
  fec::set_num_threads(n);
  struct Restore {
    int n;
    ~Restore() { fec::set_num_threads(n); }
  } restore{before};
  return f();
}

/// True when parallel_for really runs a two-item range on two different threads.
inline bool two_threads_available() {
  static const bool available = [] {
    std::set<std::thread::id> ids;
    std::mutex mu;
    with_threads(2, [&] {
      fec::parallel_for(0, 2, 1, [&](index_t, index_t) {
        std::lock_guard<std::mutex> lock(mu);
        ids.insert(std::this_thread::get_id());
      });
      return 0;
    });
    return ids.size() == 2;
  }();
  return available;
}

}  // namespace fec::testing

#define FEC_SKIP_WITHOUT_TWO_THREADS() \
  if (!::fec::testing::two_threads_available()) GTEST_SKIP() << ::fec::testing::kNeedsTwoThreads

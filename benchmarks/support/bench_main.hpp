// benchmarks/support/bench_main.hpp: the main() of every fec benchmark program.
//
// Benchmarks come in pairs, BM_<Op>_Fec/... and BM_<Op>_Torch/... (same shapes, same thread
// count); after the usual console table this prints, for each pair, the fec/torch ratio of
// time per iteration (CPU time with one thread, wall time with more; the median when
// --benchmark_repetitions is given). Ratio < 1
// means fec is faster. The thread count for both libraries comes from FEC_BENCH_THREADS
// (default 1). Benchmarks register with MeasureProcessCPUTime(), so CPU time counts every
// thread of the process (a library's hidden worker threads included).
#pragma once

#include <benchmark/benchmark.h>

#include <dlfcn.h>

#include <cstdio>
#include <cstdlib>
#include <map>
#include <string>

#include "fec/core/parallel.hpp"

#if defined(FEC_BENCH_HAVE_TORCH)
#include <torch/torch.h>
#endif

namespace fec::bench {

/// Threads both libraries use (FEC_BENCH_THREADS, default 1).
inline int bench_threads() {
  const char* s = std::getenv("FEC_BENCH_THREADS");
  const int n = s ? std::atoi(s) : 1;
  return n > 0 ? n : 1;
}

class RatioReporter : public benchmark::ConsoleReporter {
 public:
  void ReportRuns(const std::vector<Run>& runs) override {
    for (const Run& r : runs) {
      const std::string name = r.run_name.str();
      // One thread: CPU time, which a shared, busy machine disturbs least. More threads:
      // wall time (CPU time would add up the threads).
      const double t = bench_threads() == 1 ? r.GetAdjustedCPUTime() : r.GetAdjustedRealTime();
      if (r.run_type == Run::RT_Aggregate) {
        if (r.aggregate_name == "median") median_[name] = t;
      } else {
        single_[name] = t;
      }
    }
    ConsoleReporter::ReportRuns(runs);
  }
  void Finalize() override {
    ConsoleReporter::Finalize();
    const std::string fec_tag = "_Fec", torch_tag = "_Torch";
    bool header = false;
    for (const auto& [name, t_fec] : times()) {
      const auto at = name.find(fec_tag);
      if (at == std::string::npos) continue;
      std::string other = name;
      other.replace(at, fec_tag.size(), torch_tag);
      const auto it = times().find(other);
      if (it == times().end()) continue;
      if (!header) {
        std::printf("\n%-56s %12s %12s %10s\n", "benchmark (fec vs libtorch, same threads)", "fec", "libtorch",
                    "fec/torch");
        header = true;
      }
      std::printf("%-56s %12.4g %12.4g %10.3f\n", name.c_str(), t_fec, it->second, t_fec / it->second);
    }
    if (header) std::printf("(times per iteration in the table's unit; medians when repeated)\n");
  }

 private:
  const std::map<std::string, double>& times() {
    if (!median_.empty()) return median_;
    return single_;
  }
  std::map<std::string, double> median_, single_;
};

/// libtorch's GEMM runs in OpenBLAS, whose thread pool torch::set_num_threads does not
/// govern; set it too (when the loaded BLAS is OpenBLAS) so both sides use `threads`.
inline void set_openblas_threads(int threads) {
  using SetThreads = void (*)(int);
  if (auto fn = reinterpret_cast<SetThreads>(dlsym(RTLD_DEFAULT, "openblas_set_num_threads"))) fn(threads);
}

inline int run_main(int argc, char** argv) {
  const int threads = bench_threads();
  fec::set_num_threads(threads);
#if defined(FEC_BENCH_HAVE_TORCH)
  torch::set_num_threads(threads);
  set_openblas_threads(threads);
#endif
  std::printf("threads per library: %d (FEC_BENCH_THREADS)\n", threads);
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  RatioReporter reporter;
  benchmark::RunSpecifiedBenchmarks(&reporter);
  benchmark::Shutdown();
  return 0;
}

}  // namespace fec::bench

#define FEC_BENCHMARK_MAIN() \
  int main(int argc, char** argv) { return ::fec::bench::run_main(argc, argv); }

// benchmarks/support/bench_main.hpp: the main() of every fec benchmark program.
//
// Every program starts with the machine header of support/machine.hpp (CPU, fec's compiler and
// flags, threads, the FMA peak probe, the OpenBLAS core and oneDNN ISA libtorch runs).
// Benchmarks come in pairs, BM_<Op>_Fec/... and BM_<Op>_Torch/... (same shapes, same thread
// count); after the usual console table this prints, for each pair, the fec/torch ratio of
// time per iteration (CPU time with one thread, wall time with more; the median when
// --benchmark_repetitions is given) and, for benchmarks with a GFLOPS counter, each side's
// GFLOP/s over that same time and its fraction of the probe's peak. Ratio < 1 means fec is
// faster. The thread count for both libraries comes from FEC_BENCH_THREADS (default 1).
// Benchmarks register with MeasureProcessCPUTime(), so CPU time counts every thread of the
// process (a library's hidden worker threads included).
#pragma once

#include <benchmark/benchmark.h>

#include <dlfcn.h>

#include <cstdio>
#include <cstdlib>
#include <map>
#include <string>

#include "fec/core/parallel.hpp"
#include "fec/kernels/gemm_simd.hpp"
#include "support/machine.hpp"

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
  explicit RatioReporter(double peak_gflops) : peak_(peak_gflops) {}

  void ReportRuns(const std::vector<Run>& runs) override {
    for (const Run& r : runs) {
      const std::string name = r.run_name.str();
      // One thread: CPU time, which a shared, busy machine disturbs least. More threads:
      // wall time (CPU time would add up the threads).
      const double cpu = r.GetAdjustedCPUTime();
      const double t = bench_threads() == 1 ? cpu : r.GetAdjustedRealTime();
      // Google Benchmark divides rate counters by CPU time; rescale to the time used here.
      const auto c = r.counters.find("GFLOPS");
      const double gflops = c == r.counters.end() || t <= 0 ? 0.0 : c->second.value * cpu / t;
      if (r.run_type == Run::RT_Aggregate) {
        if (r.aggregate_name == "median") median_[name] = {t, gflops};
      } else {
        single_[name] = {t, gflops};
      }
    }
    ConsoleReporter::ReportRuns(runs);
  }
  void Finalize() override {
    ConsoleReporter::Finalize();
    const std::string fec_tag = "_Fec", torch_tag = "_Torch";
    bool header = false;
    for (const auto& [name, f] : times()) {
      const auto at = name.find(fec_tag);
      if (at == std::string::npos) continue;
      std::string other = name;
      other.replace(at, fec_tag.size(), torch_tag);
      const auto it = times().find(other);
      if (it == times().end()) continue;
      const Timing& g = it->second;
      if (!header) {
        std::printf("\n%-52s %11s %11s %9s %9s %7s %9s %7s\n", "benchmark (fec vs libtorch, same threads)", "fec",
                    "libtorch", "fec/torch", "fec GF/s", "of peak", "torch GF/s", "of peak");
        header = true;
      }
      std::printf("%-52s %11.4g %11.4g %9.3f", name.c_str(), f.time, g.time, f.time / g.time);
      if (f.gflops > 0 && g.gflops > 0)
        std::printf(" %9.1f %6.0f%% %9.1f %6.0f%%", f.gflops, 100 * f.gflops / peak_, g.gflops, 100 * g.gflops / peak_);
      std::printf("\n");
    }
    if (header)
      std::printf("(times per iteration in the table's unit; medians when repeated; GF/s over the same time; "
                  "peak %.1f GFLOP/s from the probe)\n",
                  peak_);
  }

 private:
  struct Timing {
    double time = 0, gflops = 0;
  };
  const std::map<std::string, Timing>& times() {
    if (!median_.empty()) return median_;
    return single_;
  }
  double peak_;
  std::map<std::string, Timing> median_, single_;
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
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  const double peak_one = fma_peak_gflops(1);
  const double peak_all = threads == 1 ? peak_one : fma_peak_gflops(threads);
  print_machine_header(threads, peak_one, peak_all);
  std::printf("fec GEMM:   %s kernel (kernels::gemm_isa(), chosen at run time)\n",
              fec::kernels::to_string(fec::kernels::gemm_isa()));
#if defined(FEC_BENCH_HAVE_TORCH)
  std::printf("libtorch:   %d.%d.%d, intra-op threads %d\n", TORCH_VERSION_MAJOR, TORCH_VERSION_MINOR,
              TORCH_VERSION_PATCH, torch::get_num_threads());
#else
  std::printf("libtorch:   not built in (fec-only timings)\n");
#endif
  RatioReporter reporter(peak_all);
  benchmark::RunSpecifiedBenchmarks(&reporter);
  benchmark::Shutdown();
  return 0;
}

}  // namespace fec::bench

#define FEC_BENCHMARK_MAIN() \
  int main(int argc, char** argv) { return ::fec::bench::run_main(argc, argv); }

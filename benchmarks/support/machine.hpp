// benchmarks/support/machine.hpp: what a benchmark ran on, printed at the top of every program,
// and the peak probe behind the "fraction of peak" column.
//
// A ratio to libtorch means little without the anchor's own settings, so the header names them:
// the OpenBLAS core libtorch's GEMM runs (openblas_get_corename) and whether OPENBLAS_CORETYPE
// pins it, oneDNN's version and effective ISA (dnnl_get_effective_cpu_isa), the thread counts,
// and the compiler and flags fec was built with. Both libraries are looked up with dlsym in the
// loaded process, so nothing here links them and a fec-only build prints "not loaded".
#pragma once

#include <dlfcn.h>

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
#define FEC_BENCH_X86_PROBE 1  // the probe's loops are compiled for AVX-512 and AVX2 whatever the flags
#include <immintrin.h>
#endif

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <thread>
#include <vector>

#if !defined(FEC_BENCH_BUILD_FLAGS)
#define FEC_BENCH_BUILD_FLAGS "(not recorded)"
#endif

namespace fec::bench {

/// The widest FMA this CPU has, with the lanes per instruction. It does not depend on the
/// build's flags (the loops below carry their own target attributes, as fec's GEMM kernels do),
/// so the fraction-of-peak column means the same in a build without -march.
struct FmaIsa {
  const char* name;
  int lanes;
};

inline FmaIsa machine_fma_isa() {
#if defined(FEC_BENCH_X86_PROBE)
  if (__builtin_cpu_supports("avx512f")) return {"AVX-512 FMA", 16};
  if (__builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma")) return {"AVX2 FMA", 8};
#endif
  return {"scalar fma", 1};
}

namespace detail {

// kChains independent multiply-add chains cover the FMA latency (4-5 cycles) times the FMA
// ports (2) of every x86 core we know, so the loop is bound by FMA throughput, not latency.
inline constexpr int kChains = 12;

// Each loop runs `rounds` x kChains FMAs and folds the result into `sink` so the compiler
// cannot drop it.
#if defined(FEC_BENCH_X86_PROBE)
__attribute__((target("avx512f"))) inline void fma_loop_avx512(long rounds, float* sink) {
  __m512 acc[kChains];
  for (int j = 0; j < kChains; ++j) acc[j] = _mm512_set1_ps(0.001f * static_cast<float>(j));
  const __m512 m = _mm512_set1_ps(0.999999f), a = _mm512_set1_ps(1e-7f);
  for (long r = 0; r < rounds; ++r)
    for (int j = 0; j < kChains; ++j) acc[j] = _mm512_fmadd_ps(acc[j], m, a);
  __m512 s = acc[0];
  for (int j = 1; j < kChains; ++j) s = _mm512_add_ps(s, acc[j]);
  alignas(64) float lanes[16];
  _mm512_store_ps(lanes, s);
  for (float v : lanes) *sink += v;
}

__attribute__((target("avx2,fma"))) inline void fma_loop_avx2(long rounds, float* sink) {
  __m256 acc[kChains];
  for (int j = 0; j < kChains; ++j) acc[j] = _mm256_set1_ps(0.001f * static_cast<float>(j));
  const __m256 m = _mm256_set1_ps(0.999999f), a = _mm256_set1_ps(1e-7f);
  for (long r = 0; r < rounds; ++r)
    for (int j = 0; j < kChains; ++j) acc[j] = _mm256_fmadd_ps(acc[j], m, a);
  __m256 s = acc[0];
  for (int j = 1; j < kChains; ++j) s = _mm256_add_ps(s, acc[j]);
  alignas(32) float lanes[8];
  _mm256_store_ps(lanes, s);
  for (float v : lanes) *sink += v;
}
#endif

inline void fma_loop_scalar(long rounds, float* sink) {
  float acc[kChains];
  for (int j = 0; j < kChains; ++j) acc[j] = 0.001f * static_cast<float>(j);
  for (long r = 0; r < rounds; ++r)
    for (int j = 0; j < kChains; ++j) acc[j] = std::fma(acc[j], 0.999999f, 1e-7f);
  for (float v : acc) *sink += v;
}

// Runs the loop of machine_fma_isa() and returns the flops done.
inline double fma_loop(long rounds, float* sink) {
  const FmaIsa isa = machine_fma_isa();
#if defined(FEC_BENCH_X86_PROBE)
  if (isa.lanes == 16) fma_loop_avx512(rounds, sink);
  else if (isa.lanes == 8) fma_loop_avx2(rounds, sink);
  else fma_loop_scalar(rounds, sink);
#else
  fma_loop_scalar(rounds, sink);
#endif
  return 2.0 * isa.lanes * kChains * static_cast<double>(rounds);
}

}  // namespace detail

/// The FMA loop's rate, GFLOP/s, with `threads` threads running it at once: the best of five
/// runs of about 50 ms each (the machine is shared, so the best run is the closest to the
/// hardware's limit). This is the "peak" of the fraction-of-peak column.
inline double fma_peak_gflops(int threads) {
  const long rounds = 30'000'000;  // 360 M FMA instructions per thread per run
  double best = 0;
  for (int run = 0; run < 5; ++run) {
    std::vector<float> sinks(static_cast<std::size_t>(threads) * 16, 0.0f);  // one cache line each
    std::vector<double> flops(static_cast<std::size_t>(threads), 0.0);
    const auto t0 = std::chrono::steady_clock::now();
    std::vector<std::thread> pool;
    for (int t = 0; t < threads; ++t)
      pool.emplace_back([&, t] { flops[t] = detail::fma_loop(rounds, &sinks[static_cast<std::size_t>(t) * 16]); });
    for (auto& th : pool) th.join();
    const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    double total = 0;
    for (double f : flops) total += f;
    best = std::max(best, total / s * 1e-9);
  }
  return best;
}

/// The CPU model line of /proc/cpuinfo, or "unknown".
inline std::string cpu_model() {
  std::FILE* f = std::fopen("/proc/cpuinfo", "r");
  if (!f) return "unknown";
  char line[512];
  std::string model = "unknown";
  while (std::fgets(line, sizeof line, f)) {
    const std::string s(line);
    if (s.rfind("model name", 0) == 0) {
      const auto colon = s.find(':');
      if (colon != std::string::npos) model = s.substr(colon + 2, s.size() - colon - 3);
      break;
    }
  }
  std::fclose(f);
  return model;
}

/// openblas_get_corename() of the OpenBLAS loaded in this process, or "" when none is.
inline std::string openblas_core() {
  using Fn = char* (*)();
  if (auto fn = reinterpret_cast<Fn>(dlsym(RTLD_DEFAULT, "openblas_get_corename"))) return fn();
  return "";
}

/// openblas_get_config() (version and build options), or "".
inline std::string openblas_config() {
  using Fn = char* (*)();
  if (auto fn = reinterpret_cast<Fn>(dlsym(RTLD_DEFAULT, "openblas_get_config"))) return fn();
  return "";
}

/// oneDNN's version and the ISA its kernels dispatch to, or "" when oneDNN is not loaded.
inline std::string onednn_summary() {
  struct Version {
    int major, minor, patch;
    const char* hash;
    unsigned cpu_runtime, gpu_runtime;
  };
  using VersionFn = const Version* (*)();
  using IsaFn = int (*)();
  using IsaNameFn = const char* (*)(int);
  auto version = reinterpret_cast<VersionFn>(dlsym(RTLD_DEFAULT, "dnnl_version"));
  if (!version) return "";
  const Version* v = version();
  std::string out = std::to_string(v->major) + "." + std::to_string(v->minor) + "." + std::to_string(v->patch);
  auto isa = reinterpret_cast<IsaFn>(dlsym(RTLD_DEFAULT, "dnnl_get_effective_cpu_isa"));
  auto isa_name = reinterpret_cast<IsaNameFn>(dlsym(RTLD_DEFAULT, "dnnl_cpu_isa2str"));
  if (isa) out += std::string(", effective ISA ") + (isa_name ? isa_name(isa()) : std::to_string(isa()).c_str());
  return out;
}

/// Prints the header every benchmark program starts with. `peak_one` and `peak_all` are
/// fma_peak_gflops(1) and fma_peak_gflops(threads).
inline void print_machine_header(int threads, double peak_one, double peak_all) {
  const FmaIsa isa = machine_fma_isa();
  std::printf("machine:    %s, %u hardware threads\n", cpu_model().c_str(), std::thread::hardware_concurrency());
  std::printf("fec build:  %s\n", FEC_BENCH_BUILD_FLAGS);
  std::printf("threads:    %d per library (FEC_BENCH_THREADS; fec, libtorch intra-op, OpenBLAS)\n", threads);
  std::printf("peak probe: %s loop, %.1f GFLOP/s on 1 thread, %.1f on %d (the fraction-of-peak column divides by the latter)\n",
              isa.name, peak_one, peak_all, threads);
  const std::string core = openblas_core();
  if (core.empty()) {
    std::printf("OpenBLAS:   not loaded\n");
  } else {
    std::printf("OpenBLAS:   core %s (%s)\n", core.c_str(), openblas_config().c_str());
    if (const char* pinned = std::getenv("OPENBLAS_CORETYPE"))
      std::printf("            warning: OPENBLAS_CORETYPE=%s pins that core; unset it so OpenBLAS picks its own "
                  "(bash cmake/fec.sh bench does)\n",
                  pinned);
  }
  const std::string dnnl = onednn_summary();
  std::printf("oneDNN:     %s\n", dnnl.empty() ? "not loaded" : dnnl.c_str());
}

}  // namespace fec::bench

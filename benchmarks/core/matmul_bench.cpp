// Matrix multiply, square n x n (and a batched variant), fec (Eigen GEMM) vs libtorch
// (OpenBLAS through Debian's libblas alternative). Counter: GFLOPS (2 n^3 per product).
#include "support/bench_main.hpp"

#include "fec/core.hpp"

namespace {

void set_flops(benchmark::State& state, double flops_per_iter) {
  state.counters["GFLOPS"] = benchmark::Counter(flops_per_iter * 1e-9, benchmark::Counter::kIsIterationInvariantRate);
}

void BM_Matmul_Fec(benchmark::State& state) {
  const fec::index_t n = state.range(0);
  fec::Generator g(0);
  const fec::Var<float> a(fec::randn<float>({n, n}, g)), b(fec::randn<float>({n, n}, g));
  fec::NoGradGuard ng;
  for (auto _ : state) benchmark::DoNotOptimize(fec::matmul(a, b).value().data());
  set_flops(state, 2.0 * n * n * n);
}
BENCHMARK(BM_Matmul_Fec)->MeasureProcessCPUTime()->RangeMultiplier(2)->Range(64, 512)->Unit(benchmark::kMicrosecond);

void BM_BatchedMatmul_Fec(benchmark::State& state) {
  const fec::index_t n = state.range(0), batch = 16;
  fec::Generator g(0);
  const fec::Var<float> a(fec::randn<float>({batch, n, n}, g)), b(fec::randn<float>({batch, n, n}, g));
  fec::NoGradGuard ng;
  for (auto _ : state) benchmark::DoNotOptimize(fec::matmul(a, b).value().data());
  set_flops(state, 2.0 * batch * n * n * n);
}
BENCHMARK(BM_BatchedMatmul_Fec)->MeasureProcessCPUTime()->Arg(32)->Arg(64)->Arg(128)->Unit(benchmark::kMicrosecond);

#if defined(FEC_BENCH_HAVE_TORCH)
void BM_Matmul_Torch(benchmark::State& state) {
  const int64_t n = state.range(0);
  torch::manual_seed(0);
  const auto a = torch::randn({n, n}), b = torch::randn({n, n});
  torch::NoGradGuard ng;
  for (auto _ : state) benchmark::DoNotOptimize(torch::matmul(a, b).data_ptr());
  set_flops(state, 2.0 * n * n * n);
}
BENCHMARK(BM_Matmul_Torch)->MeasureProcessCPUTime()->RangeMultiplier(2)->Range(64, 512)->Unit(benchmark::kMicrosecond);

void BM_BatchedMatmul_Torch(benchmark::State& state) {
  const int64_t n = state.range(0), batch = 16;
  torch::manual_seed(0);
  const auto a = torch::randn({batch, n, n}), b = torch::randn({batch, n, n});
  torch::NoGradGuard ng;
  for (auto _ : state) benchmark::DoNotOptimize(torch::matmul(a, b).data_ptr());
  set_flops(state, 2.0 * batch * n * n * n);
}
BENCHMARK(BM_BatchedMatmul_Torch)->MeasureProcessCPUTime()->Arg(32)->Arg(64)->Arg(128)->Unit(benchmark::kMicrosecond);
#endif

}  // namespace

FEC_BENCHMARK_MAIN();

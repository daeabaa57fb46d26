// Matrix multiply at the shapes fec's models use, fec (kernels/gemm.hpp) vs libtorch (OpenBLAS
// through Debian's libblas alternative), out = a b with a [m, k] and b [k, n]:
//   Matmul/n:             square n x n, 64 to 1024;
//   MatmulShape/m/k/n:    the tall-skinny and thin products of the policies and attention:
//                         TD3 at batch 256 (17 -> 256, 256 -> 256, 256 -> 6), the residual actor
//                         at batch 1 and 256 (519 -> 512), the BC head at batch 64 (512 -> 512),
//                         an attention score and value product (1024 tokens, head width 64);
//   BatchedMatmul/n:      16 products n x n.
// Counter: GFLOPS (2 m k n per product).
#include "support/bench_main.hpp"

#include <array>
#include <vector>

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
BENCHMARK(BM_Matmul_Fec)->MeasureProcessCPUTime()->RangeMultiplier(2)->Range(64, 1024)->Unit(benchmark::kMicrosecond);

void model_shapes(benchmark::internal::Benchmark* b) {
  b->ArgNames({"m", "k", "n"});
  for (const auto& [m, k, n] : std::vector<std::array<int64_t, 3>>{{256, 17, 256},
                                                                   {256, 256, 256},
                                                                   {256, 256, 6},
                                                                   {1, 519, 512},
                                                                   {256, 519, 512},
                                                                   {64, 512, 512},
                                                                   {1024, 64, 1024},
                                                                   {1024, 1024, 64}})
    b->Args({m, k, n});
}

void BM_MatmulShape_Fec(benchmark::State& state) {
  const fec::index_t m = state.range(0), k = state.range(1), n = state.range(2);
  fec::Generator g(0);
  const fec::Var<float> a(fec::randn<float>({m, k}, g)), b(fec::randn<float>({k, n}, g));
  fec::NoGradGuard ng;
  for (auto _ : state) benchmark::DoNotOptimize(fec::matmul(a, b).value().data());
  set_flops(state, 2.0 * m * k * n);
}
BENCHMARK(BM_MatmulShape_Fec)->Apply(model_shapes)->MeasureProcessCPUTime()->Unit(benchmark::kMicrosecond);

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
BENCHMARK(BM_Matmul_Torch)->MeasureProcessCPUTime()->RangeMultiplier(2)->Range(64, 1024)->Unit(benchmark::kMicrosecond);

void BM_MatmulShape_Torch(benchmark::State& state) {
  const int64_t m = state.range(0), k = state.range(1), n = state.range(2);
  torch::manual_seed(0);
  const auto a = torch::randn({m, k}), b = torch::randn({k, n});
  torch::NoGradGuard ng;
  for (auto _ : state) benchmark::DoNotOptimize(torch::matmul(a, b).data_ptr());
  set_flops(state, 2.0 * m * k * n);
}
BENCHMARK(BM_MatmulShape_Torch)->Apply(model_shapes)->MeasureProcessCPUTime()->Unit(benchmark::kMicrosecond);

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

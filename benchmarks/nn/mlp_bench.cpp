// A small MLP (the size of a policy head: in 128 -> 256 -> 256 -> 7, ReLU), fec vs libtorch:
// inference forward (no grad) at batch 1, 16, 64 and 256, and one training step's forward +
// MSE + backward at batch 256. Same initial weights are not needed for timing; same shapes and
// threads are.
#include "support/bench_main.hpp"

#include "fec/core.hpp"
#include "fec/nn/linear.hpp"

namespace {

constexpr int64_t kTrainBatch = 256, kIn = 128, kHidden = 256, kOut = 7;

struct FecMlp {
  explicit FecMlp(fec::Generator& g)
      : l1({.in = kIn, .out = kHidden}, g), l2({.in = kHidden, .out = kHidden}, g), l3({.in = kHidden, .out = kOut}, g) {}
  fec::Var<float> forward(const fec::Var<float>& x) const {
    return l3(fec::relu(l2(fec::relu(l1(x)))));
  }
  fec::nn::Linear<float> l1, l2, l3;
};

double mlp_flops(int64_t batch, bool backward) {
  const double fwd = 2.0 * batch * (kIn * kHidden + kHidden * kHidden + kHidden * kOut);
  return backward ? 3.0 * fwd : fwd;
}

void batches(benchmark::internal::Benchmark* b) { b->ArgName("batch")->Arg(1)->Arg(16)->Arg(64)->Arg(256); }

void BM_MlpForward_Fec(benchmark::State& state) {
  const int64_t batch = state.range(0);
  fec::Generator g(0);
  FecMlp mlp(g);
  const fec::Var<float> x(fec::randn<float>({batch, kIn}, g));
  fec::NoGradGuard ng;
  for (auto _ : state) benchmark::DoNotOptimize(mlp.forward(x).value().data());
  state.counters["GFLOPS"] = benchmark::Counter(mlp_flops(batch, false) * 1e-9, benchmark::Counter::kIsIterationInvariantRate);
}
BENCHMARK(BM_MlpForward_Fec)->Apply(batches)->MeasureProcessCPUTime()->Unit(benchmark::kMicrosecond);

void BM_MlpTrainStep_Fec(benchmark::State& state) {
  fec::Generator g(0);
  FecMlp mlp(g);
  const fec::Var<float> x(fec::randn<float>({kTrainBatch, kIn}, g)), y(fec::randn<float>({kTrainBatch, kOut}, g));
  auto params = fec::nn::parameters<float>(mlp.l1);
  for (auto& p : fec::nn::parameters<float>(mlp.l2)) params.push_back(p);
  for (auto& p : fec::nn::parameters<float>(mlp.l3)) params.push_back(p);
  for (auto _ : state) {
    for (auto& p : params) p.zero_grad();
    fec::mse_loss(mlp.forward(x), y).backward();
    benchmark::DoNotOptimize(params[0].grad().data());
  }
  state.counters["GFLOPS"] = benchmark::Counter(mlp_flops(kTrainBatch, true) * 1e-9, benchmark::Counter::kIsIterationInvariantRate);
}
BENCHMARK(BM_MlpTrainStep_Fec)->MeasureProcessCPUTime()->Unit(benchmark::kMicrosecond);

#if defined(FEC_BENCH_HAVE_TORCH)
torch::nn::Sequential torch_mlp() {
  return torch::nn::Sequential(torch::nn::Linear(kIn, kHidden), torch::nn::ReLU(), torch::nn::Linear(kHidden, kHidden),
                               torch::nn::ReLU(), torch::nn::Linear(kHidden, kOut));
}

void BM_MlpForward_Torch(benchmark::State& state) {
  const int64_t batch = state.range(0);
  torch::manual_seed(0);
  auto mlp = torch_mlp();
  const auto x = torch::randn({batch, kIn});
  torch::NoGradGuard ng;
  for (auto _ : state) benchmark::DoNotOptimize(mlp->forward(x).data_ptr());
  state.counters["GFLOPS"] = benchmark::Counter(mlp_flops(batch, false) * 1e-9, benchmark::Counter::kIsIterationInvariantRate);
}
BENCHMARK(BM_MlpForward_Torch)->Apply(batches)->MeasureProcessCPUTime()->Unit(benchmark::kMicrosecond);

void BM_MlpTrainStep_Torch(benchmark::State& state) {
  torch::manual_seed(0);
  auto mlp = torch_mlp();
  const auto x = torch::randn({kTrainBatch, kIn}), y = torch::randn({kTrainBatch, kOut});
  for (auto _ : state) {
    mlp->zero_grad();
    torch::mse_loss(mlp->forward(x), y).backward();
    benchmark::DoNotOptimize(mlp->parameters()[0].grad().data_ptr());
  }
  state.counters["GFLOPS"] = benchmark::Counter(mlp_flops(kTrainBatch, true) * 1e-9, benchmark::Counter::kIsIterationInvariantRate);
}
BENCHMARK(BM_MlpTrainStep_Torch)->MeasureProcessCPUTime()->Unit(benchmark::kMicrosecond);
#endif

}  // namespace

FEC_BENCHMARK_MAIN();

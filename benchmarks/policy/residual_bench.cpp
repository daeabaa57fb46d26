// benchmarks/policy/residual_bench.cpp (fec_policy_bench): one BC+RL residual policy step at
// batch 1 with the BC features given — 256 BC features, d_g = 256, a 7-D base action:
// obs = [features, g, base] (519), the actor's 519-512-512-256-7 MLP with LayerNorm and ReLU,
// delta = tanh(.) * [0.1 x 6, 2.0], action = [clip(base + delta, -1, 1), sign(base_g + delta_g)].
//
//   BM_ResidualStep_Fec     ResidualActor::act_into (raw buffers, the actor's workspace)
//   BM_ResidualStep_Torch   the same computation in libtorch under torch::NoGradGuard
//   BM_ResidualStepF16Weights_Fec  act_into with act_precision f16 (binary16 weight copy)
//   BM_ResidualForward_Fec  the autograd path: residual_obs + forward(Var) + compose_action
//   BM_WeightStream         reads the actor's 2.6 MB of float weights once (a sum): the floor
//                           that memory bandwidth puts under any step that touches them all
// 660,736 multiply-adds per step (519*512 + 512*512 + 512*256 + 256*7).
#include "support/bench_main.hpp"

#include <span>
#include <vector>

#include "fec/core.hpp"
#include "fec/nn.hpp"
#include "fec/policy/residual.hpp"

namespace {

constexpr int64_t kFeatures = 256, kCond = 256, kAction = 7;
constexpr double kMacs = 519.0 * 512 + 512.0 * 512 + 512.0 * 256 + 256.0 * 7;

fec::policy::ResidualActor<float> trained_actor(fec::Generator& gen,
                                                fec::policy::ActPrecision p = fec::policy::ActPrecision::f32) {
  fec::policy::ResidualActorOptions o{.feature_dim = kFeatures, .cond_dim = kCond};
  o.act_precision = p;
  fec::policy::ResidualActor<float> actor(o, gen);
  fec::Tensor<float>& w = actor.out().weight().mutable_value();  // off zero, as after training
  for (fec::index_t i = 0; i < w.numel(); ++i) w[i] = static_cast<float>(gen.normal() * 0.1);
  return actor;
}

void set_counters(benchmark::State& state) {
  state.counters["GFLOPS"] = benchmark::Counter(2 * kMacs * 1e-9, benchmark::Counter::kIsIterationInvariantRate);
}

void residual_step(benchmark::State& state, fec::policy::ActPrecision precision) {
  fec::Generator gen(0);
  auto actor = trained_actor(gen, precision);
  const fec::Tensor<float> f = fec::randn<float>({kFeatures}, gen), g = fec::randn<float>({kCond}, gen);
  const fec::Tensor<float> base = fec::rand_uniform<float>({kAction}, gen, -1.f, 1.f);
  float action[kAction], delta[kAction];
  fec::NoGradGuard ng;
  for (auto _ : state) {
    actor.act_into(std::span<const float>(f.data(), kFeatures), std::span<const float>(g.data(), kCond),
                   std::span<const float>(base.data(), kAction), action, delta);
    benchmark::DoNotOptimize(action);
    benchmark::ClobberMemory();
  }
  set_counters(state);
}
void BM_ResidualStep_Fec(benchmark::State& state) { residual_step(state, fec::policy::ActPrecision::f32); }
BENCHMARK(BM_ResidualStep_Fec)->MeasureProcessCPUTime()->Unit(benchmark::kMicrosecond);
void BM_ResidualStepF16Weights_Fec(benchmark::State& state) { residual_step(state, fec::policy::ActPrecision::f16); }
BENCHMARK(BM_ResidualStepF16Weights_Fec)->MeasureProcessCPUTime()->Unit(benchmark::kMicrosecond);

void BM_ResidualForward_Fec(benchmark::State& state) {
  fec::Generator gen(0);
  auto actor = trained_actor(gen);
  const fec::Tensor<float> f = fec::randn<float>({1, kFeatures}, gen), g = fec::randn<float>({1, kCond}, gen);
  const fec::Tensor<float> base = fec::rand_uniform<float>({1, kAction}, gen, -1.f, 1.f);
  fec::NoGradGuard ng;
  for (auto _ : state) {
    const fec::Tensor<float> delta = actor.forward(fec::Var<float>(fec::policy::residual_obs(f, g, base))).value();
    benchmark::DoNotOptimize(fec::policy::compose_action(base, delta).data());
  }
  set_counters(state);
}
BENCHMARK(BM_ResidualForward_Fec)->MeasureProcessCPUTime()->Unit(benchmark::kMicrosecond);

void BM_WeightStream(benchmark::State& state) {
  fec::Generator gen(0);
  auto actor = trained_actor(gen);
  std::vector<fec::Tensor<float>> weights;
  for (auto& p : fec::nn::parameters<float>(actor)) weights.push_back(p.value());
  double bytes = 0;
  for (const auto& w : weights) bytes += 4.0 * static_cast<double>(w.numel());
  for (auto _ : state) {
    float s = 0;
    for (const auto& w : weights) {
      const Eigen::Map<const Eigen::ArrayXf> m(w.data(), w.numel());
      s += m.sum();
    }
    benchmark::DoNotOptimize(s);
  }
  state.counters["GB/s"] = benchmark::Counter(bytes * 1e-9, benchmark::Counter::kIsIterationInvariantRate);
  state.counters["MB"] = bytes * 1e-6;
}
BENCHMARK(BM_WeightStream)->MeasureProcessCPUTime()->Unit(benchmark::kMicrosecond);

#if defined(FEC_BENCH_HAVE_TORCH)
void BM_ResidualStep_Torch(benchmark::State& state) {
  torch::manual_seed(0);
  namespace tnn = torch::nn;
  tnn::Sequential mlp(tnn::Linear(kFeatures + kCond + kAction, 512), tnn::LayerNorm(tnn::LayerNormOptions({512})),
                      tnn::ReLU(), tnn::Linear(512, 512), tnn::LayerNorm(tnn::LayerNormOptions({512})), tnn::ReLU(),
                      tnn::Linear(512, 256), tnn::LayerNorm(tnn::LayerNormOptions({256})), tnn::ReLU(),
                      tnn::Linear(256, kAction));
  const auto scale = torch::tensor({0.1f, 0.1f, 0.1f, 0.1f, 0.1f, 0.1f, 2.0f});
  const auto f = torch::randn({1, kFeatures}), g = torch::randn({1, kCond});
  const auto base = torch::rand({1, kAction}) * 2 - 1;
  torch::NoGradGuard ng;
  for (auto _ : state) {
    const auto obs = torch::cat({f, g, base}, 1);
    const auto delta = torch::tanh(mlp->forward(obs)) * scale;
    const auto sum = base + delta;
    const auto arm = torch::clamp(sum.narrow(1, 0, kAction - 1), -1.0, 1.0);
    const auto grip = torch::where(sum.narrow(1, kAction - 1, 1) >= 0, 1.0f, -1.0f);
    const auto action = torch::cat({arm, grip}, 1);
    benchmark::DoNotOptimize(action.data_ptr());
  }
  set_counters(state);
}
BENCHMARK(BM_ResidualStep_Torch)->MeasureProcessCPUTime()->Unit(benchmark::kMicrosecond);
#endif

}  // namespace

FEC_BENCHMARK_MAIN();

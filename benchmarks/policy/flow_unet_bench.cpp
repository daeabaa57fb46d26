// The flow-policy velocity networks: FlowVelocityUNet1D at SFP's setting (one action point,
// length 1, linear resampling, the default down_dims {64, 128}, time_dim 32), dim 7, context
// 128, fec vs libtorch: a streaming query (batch 1, no grad: one velocity evaluation of the
// integration) and a training step (batch 256: forward + MSE + backward). FlowVelocityMLP
// (256-256-256, the same dim, context and time_dim) is timed on the fec side as the
// alternative. The libtorch network is the same architecture written with torch::nn.
#include "support/bench_main.hpp"

#include <cmath>

#include "fec/core.hpp"
#include "fec/policy/flow_unet.hpp"
#include "fec/policy/flow_velocity.hpp"

namespace {

constexpr int64_t kDim = 7, kContext = 128, kTimeDim = 32, kTrainBatch = 256;

fec::policy::FlowVelocityUNet1DOptions unet_options() {
  return {.dim = kDim, .length = 1, .context_dim = kContext, .time_dim = kTimeDim};
}

template <class Net>
void fec_query(benchmark::State& state, const Net& net) {
  fec::Generator g(1);
  const fec::Var<float> x(fec::randn<float>({1, kDim}, g)), c(fec::randn<float>({1, kContext}, g));
  const fec::Tensor<float> t = fec::Tensor<float>::full({1, 1}, 0.3f);
  fec::NoGradGuard ng;
  for (auto _ : state) benchmark::DoNotOptimize(net.forward(x, t, c).value().data());
  double n = 0;  // parameter count: the two libraries' networks must agree
  for (const auto& p : fec::nn::parameters<float>(net)) n += double(p.value().numel());
  state.counters["params"] = n;
}

template <class Net>
void fec_train(benchmark::State& state, Net& net) {
  fec::Generator g(1);
  const fec::Var<float> x(fec::randn<float>({kTrainBatch, kDim}, g)), c(fec::randn<float>({kTrainBatch, kContext}, g));
  const fec::Var<float> v(fec::randn<float>({kTrainBatch, kDim}, g));
  fec::Tensor<float> t = fec::Tensor<float>::empty({kTrainBatch, 1});
  for (int64_t i = 0; i < kTrainBatch; ++i) t.data()[i] = float(g.uniform01());
  auto params = fec::nn::parameters<float>(net);
  for (auto _ : state) {
    for (auto& p : params) p.zero_grad();
    fec::mse_loss(net.forward(x, t, c), v).backward();
    benchmark::DoNotOptimize(params[0].grad().data());
  }
}

void BM_FlowUNetQuery_Fec(benchmark::State& state) {
  fec::Generator g(0);
  const fec::policy::FlowVelocityUNet1D<float> net(unet_options(), g);
  fec_query(state, net);
}
BENCHMARK(BM_FlowUNetQuery_Fec)->MeasureProcessCPUTime()->Unit(benchmark::kMicrosecond);

void BM_FlowUNetTrainStep_Fec(benchmark::State& state) {
  fec::Generator g(0);
  fec::policy::FlowVelocityUNet1D<float> net(unet_options(), g);
  fec_train(state, net);
}
BENCHMARK(BM_FlowUNetTrainStep_Fec)->MeasureProcessCPUTime()->Unit(benchmark::kMicrosecond);

void BM_FlowMlpQuery_Fec(benchmark::State& state) {
  fec::Generator g(0);
  const fec::policy::FlowVelocityMLP<float> net({.dim = kDim, .context_dim = kContext, .time_dim = kTimeDim}, g);
  fec_query(state, net);
}
BENCHMARK(BM_FlowMlpQuery_Fec)->MeasureProcessCPUTime()->Unit(benchmark::kMicrosecond);

void BM_FlowMlpTrainStep_Fec(benchmark::State& state) {
  fec::Generator g(0);
  fec::policy::FlowVelocityMLP<float> net({.dim = kDim, .context_dim = kContext, .time_dim = kTimeDim}, g);
  fec_train(state, net);
}
BENCHMARK(BM_FlowMlpTrainStep_Fec)->MeasureProcessCPUTime()->Unit(benchmark::kMicrosecond);

#if defined(FEC_BENCH_HAVE_TORCH)
namespace tnn = torch::nn;

// ConditionalResidualBlock1D.
struct TorchResBlockImpl : tnn::Module {
  TorchResBlockImpl(int64_t in, int64_t out, int64_t cond, int64_t k, int64_t groups) : out_(out) {
    conv1 = register_module("conv1", tnn::Conv1d(tnn::Conv1dOptions(in, out, k).padding(k / 2)));
    norm1 = register_module("norm1", tnn::GroupNorm(groups, out));
    conv2 = register_module("conv2", tnn::Conv1d(tnn::Conv1dOptions(out, out, k).padding(k / 2)));
    norm2 = register_module("norm2", tnn::GroupNorm(groups, out));
    film = register_module("film", tnn::Linear(cond, 2 * out));
    if (in != out) residual = register_module("residual", tnn::Conv1d(tnn::Conv1dOptions(in, out, 1)));
  }
  torch::Tensor forward(const torch::Tensor& x, const torch::Tensor& mish_cond) {
    const auto gb = film(mish_cond).unsqueeze(-1);
    auto h = torch::mish(norm1(conv1(x)));
    h = gb.slice(1, 0, out_) * h + gb.slice(1, out_, 2 * out_);
    h = torch::mish(norm2(conv2(h)));
    return h + (residual ? residual(x) : x);
  }
  int64_t out_;
  tnn::Conv1d conv1{nullptr}, conv2{nullptr}, residual{nullptr};
  tnn::GroupNorm norm1{nullptr}, norm2{nullptr};
  tnn::Linear film{nullptr};
};
TORCH_MODULE(TorchResBlock);

// ConditionalUnet1D at length 1 with SFP's Linear1d resampling (a Linear over C * 1).
struct TorchUNetImpl : tnn::Module {
  TorchUNetImpl() {
    const auto o = unet_options();
    const int64_t cond = kTimeDim + kContext, k = o.kernel_size, g = o.groups;
    fc1 = register_module("fc1", tnn::Linear(kTimeDim, 4 * kTimeDim));
    fc2 = register_module("fc2", tnn::Linear(4 * kTimeDim, kTimeDim));
    const auto& d = o.down_dims;
    int64_t in = kDim;
    for (size_t l = 0; l < d.size(); ++l) {
      down.push_back(register_module("d" + std::to_string(l) + "a", TorchResBlock(in, d[l], cond, k, g)));
      down.push_back(register_module("d" + std::to_string(l) + "b", TorchResBlock(d[l], d[l], cond, k, g)));
      if (l + 1 < d.size()) down_rs.push_back(register_module("dr" + std::to_string(l), tnn::Linear(d[l], d[l])));
      in = d[l];
    }
    for (int m = 0; m < 2; ++m) mid.push_back(register_module("m" + std::to_string(m), TorchResBlock(in, in, cond, k, g)));
    for (int64_t l = int64_t(d.size()) - 2; l >= 0; --l) {
      up.push_back(register_module("u" + std::to_string(l) + "a", TorchResBlock(2 * d[l + 1], d[l], cond, k, g)));
      up.push_back(register_module("u" + std::to_string(l) + "b", TorchResBlock(d[l], d[l], cond, k, g)));
      up_rs.push_back(register_module("ur" + std::to_string(l), tnn::Linear(d[l], d[l])));
    }
    final_conv = register_module("final_conv", tnn::Conv1d(tnn::Conv1dOptions(d[0], d[0], k).padding(k / 2)));
    final_norm = register_module("final_norm", tnn::GroupNorm(g, d[0]));
    out = register_module("out", tnn::Conv1d(tnn::Conv1dOptions(d[0], kDim, 1)));
    const int64_t half = kTimeDim / 2;
    freqs = torch::exp(torch::arange(half, torch::kFloat) * -(std::log(10000.0) / double(half - 1)));
  }
  static torch::Tensor linear1d(tnn::Linear& lin, const torch::Tensor& h) {
    const auto s = h.sizes();
    return lin(h.reshape({s[0], s[1] * s[2]})).reshape(s);
  }
  torch::Tensor forward(const torch::Tensor& x, const torch::Tensor& t, const torch::Tensor& c) {
    const auto arg = (t * 100.0) * freqs.unsqueeze(0);
    const auto e = torch::cat({arg.sin(), arg.cos()}, 1);
    const auto mc = torch::mish(torch::cat({fc2(torch::mish(fc1(e))), c}, 1));
    auto h = x.unsqueeze(-1);  // [N, dim, 1]
    std::vector<torch::Tensor> skips;
    for (size_t l = 0; l < down.size() / 2; ++l) {
      h = down[2 * l + 1]->forward(down[2 * l]->forward(h, mc), mc);
      skips.push_back(h);
      if (l < down_rs.size()) h = linear1d(down_rs[l], h);
    }
    for (auto& m : mid) h = m->forward(h, mc);
    for (size_t i = 0; i < up_rs.size(); ++i) {
      h = torch::cat({h, skips.back()}, 1);
      skips.pop_back();
      h = linear1d(up_rs[i], up[2 * i + 1]->forward(up[2 * i]->forward(h, mc), mc));
    }
    return out(torch::mish(final_norm(final_conv(h)))).squeeze(-1);
  }
  tnn::Linear fc1{nullptr}, fc2{nullptr};
  std::vector<TorchResBlock> down, mid, up;
  std::vector<tnn::Linear> down_rs, up_rs;
  tnn::Conv1d final_conv{nullptr}, out{nullptr};
  tnn::GroupNorm final_norm{nullptr};
  torch::Tensor freqs;
};
TORCH_MODULE(TorchUNet);

void BM_FlowUNetQuery_Torch(benchmark::State& state) {
  torch::manual_seed(0);
  TorchUNet net;
  const auto x = torch::randn({1, kDim}), c = torch::randn({1, kContext}), t = torch::full({1, 1}, 0.3f);
  torch::NoGradGuard ng;
  for (auto _ : state) benchmark::DoNotOptimize(net->forward(x, t, c).data_ptr());
  double n = 0;
  for (const auto& p : net->parameters()) n += double(p.numel());
  state.counters["params"] = n;
}
BENCHMARK(BM_FlowUNetQuery_Torch)->MeasureProcessCPUTime()->Unit(benchmark::kMicrosecond);

void BM_FlowUNetTrainStep_Torch(benchmark::State& state) {
  torch::manual_seed(0);
  TorchUNet net;
  const auto x = torch::randn({kTrainBatch, kDim}), c = torch::randn({kTrainBatch, kContext});
  const auto v = torch::randn({kTrainBatch, kDim}), t = torch::rand({kTrainBatch, 1});
  for (auto _ : state) {
    net->zero_grad();
    torch::mse_loss(net->forward(x, t, c), v).backward();
    benchmark::DoNotOptimize(net->parameters()[0].grad().data_ptr());
  }
}
BENCHMARK(BM_FlowUNetTrainStep_Torch)->MeasureProcessCPUTime()->Unit(benchmark::kMicrosecond);
#endif

}  // namespace

// main(): residual_bench.cpp's FEC_BENCHMARK_MAIN() (one per program).

// ResNet-18 inference (eval-mode batch norm, no grad), fec vs libtorch with the same
// topology (the torch side is written with the C++ frontend, as libtorch has no torchvision):
// a 16-frame 96x96 clip (the FEC future clip) and one 224x224 frame (ImageNet size).
#include "support/bench_main.hpp"

#include "fec/encoders/resnet.hpp"

namespace {

// ~1.82 GFLOP (multiply-adds x2) per 224x224 frame; scales with the pixel count after the
// stem. Used only for the counter.
double resnet18_flops(int64_t n, int64_t h, int64_t w) { return 2.0 * 1.8186e9 * n * (double(h * w) / (224.0 * 224.0)); }

void run_fec(benchmark::State& state, int64_t n, int64_t side) {
  fec::Generator gen(0);
  fec::encoders::ResNet18<float> model({}, gen);
  fec::nn::eval<float>(model);
  const fec::Var<float> x(fec::rand_uniform<float>({n, 3, side, side}, gen));
  fec::NoGradGuard ng;
  for (auto _ : state) benchmark::DoNotOptimize(model(x).value().data());
  state.counters["GFLOPS"] = benchmark::Counter(resnet18_flops(n, side, side) * 1e-9, benchmark::Counter::kIsIterationInvariantRate);
}

void BM_ResNet18Clip16x96_Fec(benchmark::State& state) { run_fec(state, 16, 96); }
void BM_ResNet18Frame224_Fec(benchmark::State& state) { run_fec(state, 1, 224); }
BENCHMARK(BM_ResNet18Clip16x96_Fec)->MeasureProcessCPUTime()->Unit(benchmark::kMillisecond)->MinTime(2.0);
BENCHMARK(BM_ResNet18Frame224_Fec)->MeasureProcessCPUTime()->Unit(benchmark::kMillisecond)->MinTime(2.0);

#if defined(FEC_BENCH_HAVE_TORCH)
struct TorchBlockImpl : torch::nn::Module {
  TorchBlockImpl(int64_t in, int64_t out, int64_t stride)
      : conv1(torch::nn::Conv2dOptions(in, out, 3).stride(stride).padding(1).bias(false)),
        bn1(out),
        conv2(torch::nn::Conv2dOptions(out, out, 3).padding(1).bias(false)),
        bn2(out) {
    register_module("conv1", conv1);
    register_module("bn1", bn1);
    register_module("conv2", conv2);
    register_module("bn2", bn2);
    if (stride != 1 || in != out) {
      down = torch::nn::Sequential(torch::nn::Conv2d(torch::nn::Conv2dOptions(in, out, 1).stride(stride).bias(false)),
                                   torch::nn::BatchNorm2d(out));
      register_module("downsample", down);
    }
  }
  torch::Tensor forward(const torch::Tensor& x) {
    auto y = torch::relu(bn1(conv1(x)));
    y = bn2(conv2(y));
    return torch::relu(y + (down ? down->forward(x) : x));
  }
  torch::nn::Conv2d conv1;
  torch::nn::BatchNorm2d bn1;
  torch::nn::Conv2d conv2;
  torch::nn::BatchNorm2d bn2;
  torch::nn::Sequential down{nullptr};
};
TORCH_MODULE(TorchBlock);

struct TorchResNet18Impl : torch::nn::Module {
  TorchResNet18Impl()
      : conv1(torch::nn::Conv2dOptions(3, 64, 7).stride(2).padding(3).bias(false)), bn1(64) {
    register_module("conv1", conv1);
    register_module("bn1", bn1);
    int64_t in = 64;
    for (int64_t s = 0; s < 4; ++s) {
      const int64_t out = 64 << s;
      blocks->push_back(TorchBlock(in, out, s == 0 ? 1 : 2));
      blocks->push_back(TorchBlock(out, out, 1));
      in = out;
    }
    register_module("blocks", blocks);
  }
  torch::Tensor forward(torch::Tensor x) {
    x = torch::max_pool2d(torch::relu(bn1(conv1(x))), 3, 2, 1);
    for (auto& b : *blocks) x = b->as<TorchBlock>()->forward(x);
    return torch::adaptive_avg_pool2d(x, {1, 1}).flatten(1);
  }
  torch::nn::Conv2d conv1;
  torch::nn::BatchNorm2d bn1;
  torch::nn::ModuleList blocks;
};
TORCH_MODULE(TorchResNet18);

void run_torch(benchmark::State& state, int64_t n, int64_t side) {
  torch::manual_seed(0);
  TorchResNet18 model;
  model->eval();
  const auto x = torch::rand({n, 3, side, side});
  const auto mean = torch::tensor({0.485f, 0.456f, 0.406f}).view({1, 3, 1, 1});
  const auto std = torch::tensor({0.229f, 0.224f, 0.225f}).view({1, 3, 1, 1});
  torch::NoGradGuard ng;
  for (auto _ : state) benchmark::DoNotOptimize(model->forward((x - mean) / std).data_ptr());
  state.counters["GFLOPS"] = benchmark::Counter(resnet18_flops(n, side, side) * 1e-9, benchmark::Counter::kIsIterationInvariantRate);
}
void BM_ResNet18Clip16x96_Torch(benchmark::State& state) { run_torch(state, 16, 96); }
void BM_ResNet18Frame224_Torch(benchmark::State& state) { run_torch(state, 1, 224); }
BENCHMARK(BM_ResNet18Clip16x96_Torch)->MeasureProcessCPUTime()->Unit(benchmark::kMillisecond)->MinTime(2.0);
BENCHMARK(BM_ResNet18Frame224_Torch)->MeasureProcessCPUTime()->Unit(benchmark::kMillisecond)->MinTime(2.0);
#endif

}  // namespace

FEC_BENCHMARK_MAIN();

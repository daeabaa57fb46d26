// Convolution, GroupNorm and attention at the shapes fec's models run (issue 15), fec vs
// libtorch (oneDNN or its own kernels, whatever torch picks on this CPU):
//   Conv2dForward/Conv2dTrain:  every distinct ResNet-18 convolution at a 224x224 frame, batch 1
//                               (the 7x7 stem, the seven 3x3 shapes, the three 1x1 downsamplers);
//                               Train = forward + backward to input and weight, no bias.
//   Conv2dModuleForward:        the same forwards through the module (fec nn::Conv2d, torch
//                               nn::Conv2d, no bias) in inference: fec keeps its packed weights
//                               across calls (kernels::PackedLhsCache), as a ResNet encoder does.
//   Conv3dForward/Conv3dTrain:  the video U-Net's (1,3,3) and (3,1,1) convolutions at each
//                               level of a 16-frame 16x16 latent (widths 16, 32, 64), batch 1
//                               forward, batch 4 train (the diffusion training batch).
//   GroupNorm:                  forward + backward over the U-Net's level shapes, 8 groups.
//   Attention:                  scaled dot-product attention forward + backward at the U-Net's
//                               spatial (frames as batch) and temporal (space as batch) shapes,
//                               and one larger [8 heads, 1024 tokens, 64] case.
// GFLOPS counts 2 flops per multiply-add of the convolution or the two attention products
// (forward 1x, backward 2x); GroupNorm has no GFLOPS counter.
#include "support/bench_main.hpp"

#include <array>

#include "fec/core.hpp"
#include "fec/nn/conv.hpp"
#include "fec/ops/attention.hpp"
#include "fec/ops/conv.hpp"
#include "fec/ops/norm.hpp"

namespace {

void set_flops(benchmark::State& state, double flops) {
  state.counters["GFLOPS"] = benchmark::Counter(flops * 1e-9, benchmark::Counter::kIsIterationInvariantRate);
}

// ---- conv2d: args {C_in, C_out, H (= W), kernel, stride}
void resnet18_convs(benchmark::internal::Benchmark* b) {
  b->ArgNames({"cin", "cout", "hw", "k", "s"});
  b->Args({3, 64, 224, 7, 2});                         // stem
  for (const auto& a : std::array<std::array<int64_t, 5>, 10>{{{64, 64, 56, 3, 1},
                                                               {64, 128, 56, 3, 2},
                                                               {128, 128, 28, 3, 1},
                                                               {128, 256, 28, 3, 2},
                                                               {256, 256, 14, 3, 1},
                                                               {256, 512, 14, 3, 2},
                                                               {512, 512, 7, 3, 1},
                                                               {64, 128, 56, 1, 2},
                                                               {128, 256, 28, 1, 2},
                                                               {256, 512, 14, 1, 2}}})
    b->Args({a[0], a[1], a[2], a[3], a[4]});
}

struct Conv2dShape {
  int64_t cin, cout, hw, k, s, pad, out;
  explicit Conv2dShape(const benchmark::State& st)
      : cin(st.range(0)), cout(st.range(1)), hw(st.range(2)), k(st.range(3)), s(st.range(4)), pad(k / 2),
        out((hw + 2 * (k / 2) - k) / s + 1) {}
  double flops() const { return 2.0 * cout * out * out * cin * k * k; }
};

void BM_Conv2dForward_Fec(benchmark::State& state) {
  const Conv2dShape c(state);
  fec::Generator g(0);
  const fec::Var<float> x(fec::randn<float>({1, c.cin, c.hw, c.hw}, g)), w(fec::randn<float>({c.cout, c.cin, c.k, c.k}, g));
  fec::NoGradGuard ng;
  for (auto _ : state)
    benchmark::DoNotOptimize(fec::conv2d(x, w, nullptr, {.stride = c.s, .padding = c.pad}).value().data());
  set_flops(state, c.flops());
}
BENCHMARK(BM_Conv2dForward_Fec)->Apply(resnet18_convs)->MeasureProcessCPUTime()->Unit(benchmark::kMicrosecond);

void BM_Conv2dModuleForward_Fec(benchmark::State& state) {
  const Conv2dShape c(state);
  fec::Generator g(0);
  const fec::Var<float> x(fec::randn<float>({1, c.cin, c.hw, c.hw}, g));
  const fec::nn::Conv2d<float> conv({.in = c.cin, .out = c.cout, .kernel = c.k, .stride = c.s, .padding = c.pad, .bias = false}, g);
  fec::NoGradGuard ng;
  for (auto _ : state) benchmark::DoNotOptimize(conv(x).value().data());
  set_flops(state, c.flops());
}
BENCHMARK(BM_Conv2dModuleForward_Fec)->Apply(resnet18_convs)->MeasureProcessCPUTime()->Unit(benchmark::kMicrosecond);

void BM_Conv2dTrain_Fec(benchmark::State& state) {
  const Conv2dShape c(state);
  fec::Generator g(0);
  fec::Var<float> x(fec::randn<float>({1, c.cin, c.hw, c.hw}, g), true), w(fec::randn<float>({c.cout, c.cin, c.k, c.k}, g), true);
  const fec::Tensor<float> gy = fec::randn<float>({1, c.cout, c.out, c.out}, g);
  for (auto _ : state) {
    x.zero_grad();
    w.zero_grad();
    fec::conv2d(x, w, nullptr, {.stride = c.s, .padding = c.pad}).backward(gy);
    benchmark::DoNotOptimize(w.grad().data());
  }
  set_flops(state, 3 * c.flops());
}
BENCHMARK(BM_Conv2dTrain_Fec)->Apply(resnet18_convs)->MeasureProcessCPUTime()->Unit(benchmark::kMicrosecond);

// ---- conv3d: args {C, spatial side, frames, kind (0: (1,3,3), 1: (3,1,1)), batch}
void unet_convs(benchmark::internal::Benchmark* b, int64_t batch) {
  b->ArgNames({"c", "hw", "t", "kind", "n"});
  for (const auto& [c, hw] : std::array<std::array<int64_t, 2>, 3>{{{16, 16}, {32, 8}, {64, 4}}})
    for (int64_t kind = 0; kind < 2; ++kind) b->Args({c, hw, 16, kind, batch});
}
void unet_convs_fwd(benchmark::internal::Benchmark* b) { unet_convs(b, 1); }
void unet_convs_train(benchmark::internal::Benchmark* b) { unet_convs(b, 4); }

struct Conv3dShape {
  int64_t c, hw, t, n;
  std::array<int64_t, 3> kernel, pad;
  explicit Conv3dShape(const benchmark::State& st)
      : c(st.range(0)), hw(st.range(1)), t(st.range(2)), n(st.range(4)),
        kernel(st.range(3) == 0 ? std::array<int64_t, 3>{1, 3, 3} : std::array<int64_t, 3>{3, 1, 1}),
        pad(st.range(3) == 0 ? std::array<int64_t, 3>{0, 1, 1} : std::array<int64_t, 3>{1, 0, 0}) {}
  double flops() const { return 2.0 * n * c * t * hw * hw * c * kernel[0] * kernel[1] * kernel[2]; }
  fec::Conv3dFuncOptions options() const { return {.padding = {pad[0], pad[1], pad[2]}}; }
};

void BM_Conv3dForward_Fec(benchmark::State& state) {
  const Conv3dShape c(state);
  fec::Generator g(0);
  const fec::Var<float> x(fec::randn<float>({c.n, c.c, c.t, c.hw, c.hw}, g)),
      w(fec::randn<float>({c.c, c.c, c.kernel[0], c.kernel[1], c.kernel[2]}, g)), bias(fec::randn<float>({c.c}, g));
  fec::NoGradGuard ng;
  for (auto _ : state) benchmark::DoNotOptimize(fec::conv3d(x, w, bias, c.options()).value().data());
  set_flops(state, c.flops());
}
BENCHMARK(BM_Conv3dForward_Fec)->Apply(unet_convs_fwd)->MeasureProcessCPUTime()->Unit(benchmark::kMicrosecond);

void BM_Conv3dTrain_Fec(benchmark::State& state) {
  const Conv3dShape c(state);
  fec::Generator g(0);
  fec::Var<float> x(fec::randn<float>({c.n, c.c, c.t, c.hw, c.hw}, g), true),
      w(fec::randn<float>({c.c, c.c, c.kernel[0], c.kernel[1], c.kernel[2]}, g), true), bias(fec::randn<float>({c.c}, g), true);
  const fec::Tensor<float> gy = fec::randn<float>({c.n, c.c, c.t, c.hw, c.hw}, g);
  for (auto _ : state) {
    x.zero_grad();
    w.zero_grad();
    bias.zero_grad();
    fec::conv3d(x, w, bias, c.options()).backward(gy);
    benchmark::DoNotOptimize(w.grad().data());
  }
  set_flops(state, 3 * c.flops());
}
BENCHMARK(BM_Conv3dTrain_Fec)->Apply(unet_convs_train)->MeasureProcessCPUTime()->Unit(benchmark::kMicrosecond);

// ---- GroupNorm forward + backward: args {N, C, spatial side}, 16 frames, 8 groups, affine
void unet_norms(benchmark::internal::Benchmark* b) {
  b->ArgNames({"n", "c", "hw"});
  for (const auto& [c, hw] : std::array<std::array<int64_t, 2>, 3>{{{16, 16}, {32, 8}, {64, 4}}}) b->Args({4, c, hw});
}

void BM_GroupNormTrain_Fec(benchmark::State& state) {
  const int64_t n = state.range(0), c = state.range(1), hw = state.range(2);
  fec::Generator g(0);
  fec::Var<float> x(fec::randn<float>({n, c, 16, hw, hw}, g), true), w(fec::randn<float>({c}, g), true),
      b(fec::randn<float>({c}, g), true);
  const fec::Tensor<float> gy = fec::randn<float>({n, c, 16, hw, hw}, g);
  for (auto _ : state) {
    x.zero_grad();
    w.zero_grad();
    b.zero_grad();
    fec::group_norm(x, 8, &w, &b).backward(gy);
    benchmark::DoNotOptimize(x.grad().data());
  }
}
BENCHMARK(BM_GroupNormTrain_Fec)->Apply(unet_norms)->MeasureProcessCPUTime()->Unit(benchmark::kMicrosecond);

// ---- attention forward + backward: args {batch x heads, tokens, head dim}
void attention_shapes(benchmark::internal::Benchmark* b) {
  b->ArgNames({"bh", "l", "e"});
  b->Args({16 * 2, 64, 16});     // level 1 spatial: 16 frames x 2 heads, 8x8 tokens
  b->Args({64 * 2, 16, 16});     // level 1 temporal: 64 positions x 2 heads, 16 frames
  b->Args({16 * 4, 16, 16});     // level 2 spatial: 4x4 tokens, 4 heads
  b->Args({8, 1024, 64});        // a larger self-attention
}
double attention_flops(const benchmark::State& st) {
  return 2.0 * 2.0 * st.range(0) * st.range(1) * st.range(1) * st.range(2);  // q k^T and p v
}

void BM_AttentionTrain_Fec(benchmark::State& state) {
  const int64_t bh = state.range(0), l = state.range(1), e = state.range(2);
  fec::Generator g(0);
  fec::Var<float> q(fec::randn<float>({bh, l, e}, g), true), k(fec::randn<float>({bh, l, e}, g), true),
      v(fec::randn<float>({bh, l, e}, g), true);
  const fec::Tensor<float> gy = fec::randn<float>({bh, l, e}, g);
  for (auto _ : state) {
    q.zero_grad();
    k.zero_grad();
    v.zero_grad();
    fec::scaled_dot_product_attention(q, k, v).backward(gy);
    benchmark::DoNotOptimize(q.grad().data());
  }
  set_flops(state, 3 * attention_flops(state));
}
BENCHMARK(BM_AttentionTrain_Fec)->Apply(attention_shapes)->MeasureProcessCPUTime()->Unit(benchmark::kMicrosecond);

#if defined(FEC_BENCH_HAVE_TORCH)
void BM_Conv2dForward_Torch(benchmark::State& state) {
  const Conv2dShape c(state);
  torch::manual_seed(0);
  const auto x = torch::randn({1, c.cin, c.hw, c.hw}), w = torch::randn({c.cout, c.cin, c.k, c.k});
  torch::NoGradGuard ng;
  for (auto _ : state) benchmark::DoNotOptimize(torch::conv2d(x, w, {}, c.s, c.pad).data_ptr());
  set_flops(state, c.flops());
}
BENCHMARK(BM_Conv2dForward_Torch)->Apply(resnet18_convs)->MeasureProcessCPUTime()->Unit(benchmark::kMicrosecond);

void BM_Conv2dModuleForward_Torch(benchmark::State& state) {
  const Conv2dShape c(state);
  torch::manual_seed(0);
  const auto x = torch::randn({1, c.cin, c.hw, c.hw});
  torch::nn::Conv2d conv(torch::nn::Conv2dOptions(c.cin, c.cout, c.k).stride(c.s).padding(c.pad).bias(false));
  torch::NoGradGuard ng;
  for (auto _ : state) benchmark::DoNotOptimize(conv->forward(x).data_ptr());
  set_flops(state, c.flops());
}
BENCHMARK(BM_Conv2dModuleForward_Torch)->Apply(resnet18_convs)->MeasureProcessCPUTime()->Unit(benchmark::kMicrosecond);

void BM_Conv2dTrain_Torch(benchmark::State& state) {
  const Conv2dShape c(state);
  torch::manual_seed(0);
  auto x = torch::randn({1, c.cin, c.hw, c.hw}).requires_grad_(), w = torch::randn({c.cout, c.cin, c.k, c.k}).requires_grad_();
  const auto gy = torch::randn({1, c.cout, c.out, c.out});
  for (auto _ : state) {
    x.mutable_grad() = torch::Tensor();
    w.mutable_grad() = torch::Tensor();
    torch::conv2d(x, w, {}, c.s, c.pad).backward(gy);
    benchmark::DoNotOptimize(w.grad().data_ptr());
  }
  set_flops(state, 3 * c.flops());
}
BENCHMARK(BM_Conv2dTrain_Torch)->Apply(resnet18_convs)->MeasureProcessCPUTime()->Unit(benchmark::kMicrosecond);

void BM_Conv3dForward_Torch(benchmark::State& state) {
  const Conv3dShape c(state);
  torch::manual_seed(0);
  const auto x = torch::randn({c.n, c.c, c.t, c.hw, c.hw}), w = torch::randn({c.c, c.c, c.kernel[0], c.kernel[1], c.kernel[2]}),
             bias = torch::randn({c.c});
  torch::NoGradGuard ng;
  for (auto _ : state)
    benchmark::DoNotOptimize(torch::conv3d(x, w, bias, 1, torch::IntArrayRef(c.pad.data(), 3)).data_ptr());
  set_flops(state, c.flops());
}
BENCHMARK(BM_Conv3dForward_Torch)->Apply(unet_convs_fwd)->MeasureProcessCPUTime()->Unit(benchmark::kMicrosecond);

void BM_Conv3dTrain_Torch(benchmark::State& state) {
  const Conv3dShape c(state);
  torch::manual_seed(0);
  auto x = torch::randn({c.n, c.c, c.t, c.hw, c.hw}).requires_grad_(),
       w = torch::randn({c.c, c.c, c.kernel[0], c.kernel[1], c.kernel[2]}).requires_grad_(),
       bias = torch::randn({c.c}).requires_grad_();
  const auto gy = torch::randn({c.n, c.c, c.t, c.hw, c.hw});
  for (auto _ : state) {
    for (auto* p : {&x, &w, &bias}) p->mutable_grad() = torch::Tensor();
    torch::conv3d(x, w, bias, 1, torch::IntArrayRef(c.pad.data(), 3)).backward(gy);
    benchmark::DoNotOptimize(w.grad().data_ptr());
  }
  set_flops(state, 3 * c.flops());
}
BENCHMARK(BM_Conv3dTrain_Torch)->Apply(unet_convs_train)->MeasureProcessCPUTime()->Unit(benchmark::kMicrosecond);

void BM_GroupNormTrain_Torch(benchmark::State& state) {
  const int64_t n = state.range(0), c = state.range(1), hw = state.range(2);
  torch::manual_seed(0);
  auto x = torch::randn({n, c, 16, hw, hw}).requires_grad_(), w = torch::randn({c}).requires_grad_(),
       b = torch::randn({c}).requires_grad_();
  const auto gy = torch::randn({n, c, 16, hw, hw});
  for (auto _ : state) {
    for (auto* p : {&x, &w, &b}) p->mutable_grad() = torch::Tensor();
    torch::group_norm(x, 8, w, b).backward(gy);
    benchmark::DoNotOptimize(x.grad().data_ptr());
  }
}
BENCHMARK(BM_GroupNormTrain_Torch)->Apply(unet_norms)->MeasureProcessCPUTime()->Unit(benchmark::kMicrosecond);

// libtorch 1.13's scaled_dot_product_attention is not public in the C++ API; the math is
// written out as torch's own fallback computes it (matmul, softmax, matmul).
void BM_AttentionTrain_Torch(benchmark::State& state) {
  const int64_t bh = state.range(0), l = state.range(1), e = state.range(2);
  torch::manual_seed(0);
  auto q = torch::randn({bh, l, e}).requires_grad_(), k = torch::randn({bh, l, e}).requires_grad_(),
       v = torch::randn({bh, l, e}).requires_grad_();
  const auto gy = torch::randn({bh, l, e});
  const double scale = 1.0 / std::sqrt(static_cast<double>(e));
  for (auto _ : state) {
    for (auto* p : {&q, &k, &v}) p->mutable_grad() = torch::Tensor();
    torch::matmul(torch::softmax(torch::matmul(q, k.transpose(-2, -1)) * scale, -1), v).backward(gy);
    benchmark::DoNotOptimize(q.grad().data_ptr());
  }
  set_flops(state, 3 * attention_flops(state));
}
BENCHMARK(BM_AttentionTrain_Torch)->Apply(attention_shapes)->MeasureProcessCPUTime()->Unit(benchmark::kMicrosecond);
#endif

}  // namespace

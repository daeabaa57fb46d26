// The video U-Net of issue 12 (diffusion::VideoUNet, default options: latent C = 4, widths
// {16, 32, 64}, attention at levels 1 and 2 and in the mid block, one branch level) on the latents of a
// 16-frame 64x64 clip (16 x 16 x 16 at the codec's 4x spatial compression), fec vs the same
// architecture written with libtorch:
//   DenoiseStep: one U-Net evaluation at batch 1, no gradient, backbone + context branch
//                (one DDIM step's model call without guidance);
//   TrainStep:   batch 4, forward + MSE against a v target + backward (no optimizer step);
//                counters: peak_MiB, the bytes the step holds at its peak above what was live
//                before it (fec: the allocator's peak-byte counter; torch has none on CPU, so
//                its row shows 0), and rss_MiB, the process's peak RSS during the first step
//                above the RSS before it (VmHWM after a reset through /proc/self/clear_refs,
//                with the cached free memory of both allocators released first), for both;
//   Generate:    a whole 20-step generation in latent space at batch 1: x_T drawn, then 20
//                DDIM steps (trailing spacing, v-prediction, zero-terminal SNR, eta 0), each a
//                U-Net evaluation with the branch and the DDIM update; no guidance. fec runs
//                diffusion::sample_latents (which encodes the prompt once, included); torch the
//                same loop with the same coefficients. Decoding the latents (the codec) is not
//                in it: fec_train_vdm reports the time per clip with decoding.
// Both sides of Denoise/TrainStep take precomputed text tokens (the prompt encoder runs once
// per clip, not per step, and is excluded): fec's from its TextEncoder under no-grad, torch's
// random [N, 7, 64].
#include "support/bench_main.hpp"

#include <malloc.h>

#include <cmath>
#include <fstream>
#include <string>

#include "fec/core.hpp"
#include "fec/diffusion/sampler.hpp"
#include "fec/diffusion/video_unet.hpp"
#include "fec/ops/loss.hpp"

namespace {

constexpr int64_t kC = 4, kFrames = 16, kSize = 16, kTrainBatch = 4, kTextLen = 7, kTextDim = 64;

fec::diffusion::VideoUNetOptions options() { return {}; }  // the defaults, which the torch side mirrors

/// A /proc/self/status field in kB (VmRSS, VmHWM); -1 where there is none.
double proc_status_kb(const std::string& field) {
  std::ifstream f("/proc/self/status");
  for (std::string line; std::getline(f, line);)
    if (line.rfind(field + ":", 0) == 0) return std::stod(line.substr(field.size() + 1));
  return -1;
}

/// Peak RSS in MiB that `step` adds above the RSS before it (VmHWM reset by clear_refs 5).
/// Freed memory that fec's buffer cache and glibc's malloc keep is handed back first, so the
/// step has to get its memory from the system and every repetition measures the same thing.
template <class F>
double rss_growth_mib(F&& step) {
  fec::release_cached_buffers();
  ::malloc_trim(0);
  std::ofstream("/proc/self/clear_refs") << "5";
  const double before = proc_status_kb("VmRSS");
  step();
  const double peak = proc_status_kb("VmHWM");
  return before < 0 || peak < 0 ? -1 : (peak - before) / 1024.0;
}

constexpr int64_t kSampleSteps = 20;

std::vector<std::string> prompts(int64_t n) {
  return std::vector<std::string>(static_cast<std::size_t>(n), "push the handle to close the drawer");  // 7 words
}

void fec_step(benchmark::State& state, int64_t batch, bool train) {
  fec::Generator g(0);
  fec::diffusion::VideoUNet<float> net(options(), g);
  fec::diffusion::TextContext<float> text;
  {
    fec::NoGradGuard ng;
    text = net.encode_text(prompts(batch));
  }
  const fec::Var<float> x(fec::randn<float>({batch, 2 * kC, kFrames, kSize, kSize}, g));
  const fec::Var<float> bx(fec::randn<float>({batch, 2 * kC, kFrames, kSize, kSize}, g));
  const fec::Var<float> v(fec::randn<float>({batch, kC, kFrames, kSize, kSize}, g));
  fec::Tensor<float> t = fec::Tensor<float>::empty({batch});
  for (int64_t i = 0; i < batch; ++i) t.data()[i] = float(100 + 200 * i);
  auto params = fec::nn::parameters<float>(net);
  if (train) {
    auto one_step = [&] {
      for (auto& p : params) p.zero_grad();
      fec::mse_loss(net.forward(x, t, text, bx), v).backward();
    };
    fec::reset_peak_memory();
    const double live = double(fec::memory_stats().live_bytes);
    state.counters["rss_MiB"] = rss_growth_mib(one_step);
    state.counters["peak_MiB"] = (double(fec::memory_stats().peak_bytes) - live) / (1024.0 * 1024.0);
    for (auto _ : state) {
      for (auto& p : params) p.zero_grad();
      fec::mse_loss(net.forward(x, t, text, bx), v).backward();
      benchmark::DoNotOptimize(params[0].grad().data());
    }
  } else {
    fec::NoGradGuard ng;
    for (auto _ : state) benchmark::DoNotOptimize(net.forward(x, t, text, bx).value().data());
  }
  double n = 0;  // the unet's parameters without the text encoder: must equal torch's count
  for (const auto& [name, p] : fec::nn::named_parameters<float>(net))
    if (name.rfind("text.", 0) != 0) n += double(p.value().numel());
  state.counters["params"] = n;
}

void BM_VideoUNetDenoiseStep_Fec(benchmark::State& state) { fec_step(state, 1, false); }

void BM_VideoUNetGenerate_Fec(benchmark::State& state) {
  fec::Generator g(0);
  fec::diffusion::VideoUNet<float> net(options(), g);
  const fec::Tensor<float> first = fec::randn<float>({1, kC, kSize, kSize}, g);
  const fec::Tensor<float> twin = fec::randn<float>({1, kC, kFrames, kSize, kSize}, g);
  for (auto _ : state) {
    fec::Generator sg(1);
    const auto z = fec::diffusion::sample_latents(net, first, twin, prompts(1), sg, {.steps = kSampleSteps});
    benchmark::DoNotOptimize(z.data());
  }
}
BENCHMARK(BM_VideoUNetGenerate_Fec)->MeasureProcessCPUTime()->Unit(benchmark::kMillisecond);
BENCHMARK(BM_VideoUNetDenoiseStep_Fec)->MeasureProcessCPUTime()->Unit(benchmark::kMillisecond);
void BM_VideoUNetTrainStep_Fec(benchmark::State& state) { fec_step(state, kTrainBatch, true); }
BENCHMARK(BM_VideoUNetTrainStep_Fec)->MeasureProcessCPUTime()->Unit(benchmark::kMillisecond);

#if defined(FEC_BENCH_HAVE_TORCH)
namespace tnn = torch::nn;
using torch::Tensor;

tnn::Conv3d conv133(int64_t in, int64_t out) {
  return tnn::Conv3d(tnn::Conv3dOptions(in, out, {1, 3, 3}).padding({0, 1, 1}));
}

struct TResBlockImpl : tnn::Module {
  TResBlockImpl(int64_t in, int64_t out, int64_t temb, int64_t g) : out_(out) {
    n1 = register_module("n1", tnn::GroupNorm(g, in));
    c1 = register_module("c1", conv133(in, out));
    tp = register_module("tp", tnn::Linear(temb, out));
    n2 = register_module("n2", tnn::GroupNorm(g, out));
    c2 = register_module("c2", conv133(out, out));
    if (in != out) sc = register_module("sc", tnn::Conv3d(tnn::Conv3dOptions(in, out, 1)));
  }
  Tensor forward(const Tensor& x, const Tensor& st) {
    auto h = c1(torch::silu(n1(x))) + tp(st).view({x.size(0), out_, 1, 1, 1});
    h = c2(torch::silu(n2(h)));
    return (sc ? sc(x) : x) + h;
  }
  int64_t out_;
  tnn::GroupNorm n1{nullptr}, n2{nullptr};
  tnn::Conv3d c1{nullptr}, c2{nullptr}, sc{nullptr};
  tnn::Linear tp{nullptr};
};
TORCH_MODULE(TResBlock);

struct TTemporalImpl : tnn::Module {
  TTemporalImpl(int64_t c, int64_t g) {
    n1 = register_module("n1", tnn::GroupNorm(g, c));
    c1 = register_module("c1", tnn::Conv3d(tnn::Conv3dOptions(c, c, {3, 1, 1}).padding({1, 0, 0})));
    n2 = register_module("n2", tnn::GroupNorm(g, c));
    c2 = register_module("c2", tnn::Conv3d(tnn::Conv3dOptions(c, c, {3, 1, 1}).padding({1, 0, 0})));
    torch::NoGradGuard ng;
    c2->weight.zero_();
    c2->bias.zero_();
  }
  Tensor forward(const Tensor& x) { return x + c2(torch::silu(n2(c1(torch::silu(n1(x)))))); }
  tnn::GroupNorm n1{nullptr}, n2{nullptr};
  tnn::Conv3d c1{nullptr}, c2{nullptr};
};
TORCH_MODULE(TTemporal);

// softmax(q k^T / sqrt(dh) + mask) v over heads; q [B, L, E], k, v [B, S, E] (projected).
Tensor attend(const Tensor& q, const Tensor& k, const Tensor& v, int64_t heads, const Tensor& mask = {}) {
  const int64_t b = q.size(0), l = q.size(1), s = k.size(1), e = q.size(2), dh = e / heads;
  auto qh = q.view({b, l, heads, dh}).transpose(1, 2), kh = k.view({b, s, heads, dh}).transpose(1, 2);
  auto vh = v.view({b, s, heads, dh}).transpose(1, 2);
  auto scores = torch::matmul(qh, kh.transpose(-2, -1)) / std::sqrt(double(dh));
  if (mask.defined()) scores = scores + mask;
  return torch::matmul(torch::softmax(scores, -1), vh).transpose(1, 2).reshape({b, l, e});
}

struct TSelfAttnImpl : tnn::Module {
  TSelfAttnImpl(int64_t c, int64_t heads) : heads_(heads) {
    qkv = register_module("qkv", tnn::Linear(c, 3 * c));
    out = register_module("out", tnn::Linear(c, c));
  }
  Tensor forward(const Tensor& x) {
    auto parts = qkv(x).chunk(3, -1);
    return out(attend(parts[0], parts[1], parts[2], heads_));
  }
  int64_t heads_;
  tnn::Linear qkv{nullptr}, out{nullptr};
};
TORCH_MODULE(TSelfAttn);

struct TCrossAttnImpl : tnn::Module {
  TCrossAttnImpl(int64_t c, int64_t kd, int64_t heads) : heads_(heads) {
    q = register_module("q", tnn::Linear(c, c));
    k = register_module("k", tnn::Linear(kd, c));
    v = register_module("v", tnn::Linear(kd, c));
    out = register_module("out", tnn::Linear(c, c));
  }
  Tensor forward(const Tensor& x, const Tensor& text, const Tensor& mask) {
    return out(attend(q(x), k(text), v(text), heads_, mask));
  }
  int64_t heads_;
  tnn::Linear q{nullptr}, k{nullptr}, v{nullptr}, out{nullptr};
};
TORCH_MODULE(TCrossAttn);

struct TFFImpl : tnn::Module {
  TFFImpl(int64_t c, int64_t mult) {
    fc1 = register_module("fc1", tnn::Linear(c, mult * c));
    fc2 = register_module("fc2", tnn::Linear(mult * c, c));
  }
  Tensor forward(const Tensor& x) { return fc2(torch::gelu(fc1(x))); }
  tnn::Linear fc1{nullptr}, fc2{nullptr};
};
TORCH_MODULE(TFF);

tnn::LayerNorm ln(int64_t c) { return tnn::LayerNorm(tnn::LayerNormOptions({c})); }

struct TAttnBlockImpl : tnn::Module {
  TAttnBlockImpl(int64_t c, int64_t heads, int64_t kd, int64_t mult) {
    for (int i = 0; i < 5; ++i) norms.push_back(register_module("n" + std::to_string(i), ln(c)));
    a1 = register_module("a1", TSelfAttn(c, heads));
    a2 = register_module("a2", TCrossAttn(c, kd, heads));
    at = register_module("at", TSelfAttn(c, heads));
    ff = register_module("ff", TFF(c, mult));
    fft = register_module("fft", TFF(c, mult));
  }
  Tensor forward(const Tensor& x, const Tensor& text, const Tensor& mask) {
    const int64_t n = x.size(0), c = x.size(1), t = x.size(2), h = x.size(3), w = x.size(4);
    auto s = x.permute({0, 2, 3, 4, 1}).reshape({n * t, h * w, c});
    s = s + a1(norms[0](s));
    s = s.reshape({n, t * h * w, c});
    s = s + a2(norms[1](s), text, mask);
    s = s + ff(norms[2](s));
    auto u = s.reshape({n, t, h, w, c}).permute({0, 2, 3, 1, 4}).reshape({n * h * w, t, c});
    u = u + at(norms[3](u));
    u = u + fft(norms[4](u));
    return u.reshape({n, h, w, t, c}).permute({0, 4, 3, 1, 2}).contiguous();
  }
  std::vector<tnn::LayerNorm> norms;
  TSelfAttn a1{nullptr}, at{nullptr};
  TCrossAttn a2{nullptr};
  TFF ff{nullptr}, fft{nullptr};
};
TORCH_MODULE(TAttnBlock);

struct TStageImpl : tnn::Module {
  TStageImpl(int64_t in, int64_t out, bool attn, int64_t temb) {
    const auto o = options();
    res = register_module("res", TResBlock(in, out, temb, o.norm_groups));
    tmp = register_module("tmp", TTemporal(out, o.norm_groups));
    if (attn) att = register_module("att", TAttnBlock(out, out / o.head_dim, kTextDim, o.ff_mult));
  }
  Tensor forward(const Tensor& x, const Tensor& st, const Tensor& text, const Tensor& mask) {
    auto h = tmp(res(x, st));
    return att ? att(h, text, mask) : h;
  }
  TResBlock res{nullptr};
  TTemporal tmp{nullptr};
  TAttnBlock att{nullptr};
};
TORCH_MODULE(TStage);

struct TVideoUNetImpl : tnn::Module {
  TVideoUNetImpl() {
    const auto o = options();
    const auto& ch = o.channels;
    const int64_t L = int64_t(ch.size()), c0 = ch[0], temb = 4 * c0;
    auto attn_at = [&](int64_t l) { return std::find(o.attention_levels.begin(), o.attention_levels.end(), l) != o.attention_levels.end(); };
    t1 = register_module("t1", tnn::Linear(c0, temb));
    t2 = register_module("t2", tnn::Linear(temb, temb));
    conv_in = register_module("conv_in", conv133(2 * kC, c0));
    int64_t prev = c0;
    for (int64_t l = 0; l < L; ++l) {
      down.push_back(register_module("d" + std::to_string(l), TStage(prev, ch[l], attn_at(l), temb)));
      if (l + 1 < L)
        downs.push_back(register_module("ds" + std::to_string(l),
                                        tnn::Conv3d(tnn::Conv3dOptions(ch[l], ch[l], {1, 3, 3}).stride({1, 2, 2}).padding({0, 1, 1}))));
      prev = ch[l];
    }
    mid = register_module("mid", TStage(prev, prev, true, temb));
    up.assign(L, TStage(nullptr));
    ups.assign(L, tnn::Conv3d(nullptr));
    for (int64_t l = L - 1; l >= 0; --l) {
      up[l] = register_module("u" + std::to_string(l), TStage(2 * ch[l], ch[l], attn_at(l), temb));
      if (l > 0) ups[l] = register_module("us" + std::to_string(l), conv133(ch[l], ch[l - 1]));
    }
    norm_out = register_module("norm_out", tnn::GroupNorm(o.norm_groups, c0));
    conv_out = register_module("conv_out", conv133(c0, kC));
    // The branch: a copy of conv_in and the first branch_levels stages, zero projections.
    b_conv_in = register_module("b_conv_in", conv133(2 * kC, c0));
    for (int64_t l = 0; l < o.branch_levels; ++l) {
      b_down.push_back(register_module("bd" + std::to_string(l), TStage(l == 0 ? c0 : ch[l - 1], ch[l], attn_at(l), temb)));
      if (l + 1 < o.branch_levels)
        b_downs.push_back(register_module("bds" + std::to_string(l),
                                          tnn::Conv3d(tnn::Conv3dOptions(ch[l], ch[l], {1, 3, 3}).stride({1, 2, 2}).padding({0, 1, 1}))));
      auto p = tnn::Conv3d(tnn::Conv3dOptions(ch[l], ch[l], 1));
      {
        torch::NoGradGuard ng;
        p->weight.zero_();
        p->bias.zero_();
      }
      b_proj.push_back(register_module("bp" + std::to_string(l), p));
    }
    const int64_t half = c0 / 2;  // diffusers' sinusoid, freq_shift 0, cos first
    freqs = torch::exp(torch::arange(half, torch::kFloat) * -(std::log(10000.0) / double(half)));
  }
  Tensor forward(const Tensor& x, const Tensor& t, const Tensor& text, const Tensor& mask, const Tensor& bx) {
    const auto arg = t.unsqueeze(1) * freqs.unsqueeze(0);
    const auto st = torch::silu(t2(torch::silu(t1(torch::cat({arg.cos(), arg.sin()}, 1)))));
    std::vector<Tensor> bo;
    auto b = b_conv_in(bx);
    for (size_t l = 0; l < b_down.size(); ++l) {
      b = b_down[l]->forward(b, st, text, mask);
      bo.push_back(b_proj[l](b));
      if (l < b_downs.size()) b = b_downs[l](b);
    }
    auto h = conv_in(x);
    std::vector<Tensor> skips;
    for (size_t l = 0; l < down.size(); ++l) {
      h = down[l]->forward(h, st, text, mask);
      if (l < bo.size()) h = h + bo[l];
      skips.push_back(h);
      if (l < downs.size()) h = downs[l](h);
    }
    h = mid->forward(h, st, text, mask);
    for (int64_t l = int64_t(up.size()) - 1; l >= 0; --l) {
      h = up[l]->forward(torch::cat({h, skips[l]}, 1), st, text, mask);
      if (l > 0)
        h = ups[l](torch::upsample_nearest3d(h, c10::nullopt, std::vector<double>{1.0, 2.0, 2.0}));
    }
    return conv_out(torch::silu(norm_out(h)));
  }
  tnn::Linear t1{nullptr}, t2{nullptr};
  tnn::Conv3d conv_in{nullptr}, conv_out{nullptr}, b_conv_in{nullptr};
  std::vector<TStage> down, up, b_down;
  TStage mid{nullptr};
  std::vector<tnn::Conv3d> downs, ups, b_downs, b_proj;
  tnn::GroupNorm norm_out{nullptr};
  Tensor freqs;
};
TORCH_MODULE(TVideoUNet);

void torch_step(benchmark::State& state, int64_t batch, bool train) {
  torch::manual_seed(0);
  TVideoUNet net;
  const auto x = torch::randn({batch, 2 * kC, kFrames, kSize, kSize}), bx = torch::randn_like(x);
  const auto v = torch::randn({batch, kC, kFrames, kSize, kSize});
  const auto text = torch::randn({batch, kTextLen, kTextDim}), mask = torch::zeros({batch, 1, 1, kTextLen});
  auto t = torch::empty({batch});
  for (int64_t i = 0; i < batch; ++i) t[i] = float(100 + 200 * i);
  if (train) {
    state.counters["rss_MiB"] = rss_growth_mib([&] {
      net->zero_grad();
      torch::mse_loss(net->forward(x, t, text, mask, bx), v).backward();
    });
    state.counters["peak_MiB"] = 0;  // no CPU allocator counter in libtorch: rss_MiB is its figure
    for (auto _ : state) {
      net->zero_grad();
      torch::mse_loss(net->forward(x, t, text, mask, bx), v).backward();
      benchmark::DoNotOptimize(net->parameters()[0].grad().data_ptr());
    }
  } else {
    torch::NoGradGuard ng;
    for (auto _ : state) benchmark::DoNotOptimize(net->forward(x, t, text, mask, bx).data_ptr());
  }
  double n = 0;
  for (const auto& p : net->parameters()) n += double(p.numel());
  state.counters["params"] = n;
}

void BM_VideoUNetDenoiseStep_Torch(benchmark::State& state) { torch_step(state, 1, false); }

void BM_VideoUNetGenerate_Torch(benchmark::State& state) {
  torch::manual_seed(0);
  TVideoUNet net;
  torch::NoGradGuard ng;
  const auto first = torch::randn({1, kC, kSize, kSize});
  const auto twin = torch::randn({1, kC, kFrames, kSize, kSize});
  const auto text = torch::randn({1, kTextLen, kTextDim}), mask = torch::zeros({1, 1, 1, kTextLen});
  // The same DDIM coefficients as fec's sampler (trailing, v-prediction, zero-terminal SNR).
  fec::diffusion::DDIMScheduler ddim(fec::diffusion::paper_ddim());
  ddim.set_timesteps(kSampleSteps);
  const auto& ab = ddim.schedule().alphas_cumprod();
  const int64_t stride = ddim.num_train_timesteps() / kSampleSteps;
  auto first_padded = torch::zeros({1, kC, kFrames, kSize, kSize});
  first_padded.select(2, 0).copy_(first);
  for (auto _ : state) {
    auto x = torch::randn({1, kC, kFrames, kSize, kSize});
    for (const int64_t step_t : ddim.timesteps()) {
      const auto t = torch::full({1}, float(step_t));
      const auto v = net->forward(torch::cat({x, first_padded}, 1), t, text, mask, torch::cat({x, twin}, 1));
      const double a = ab[size_t(step_t)], prev = step_t - stride >= 0 ? ab[size_t(step_t - stride)] : 1.0;
      const auto x0 = std::sqrt(a) * x - std::sqrt(1 - a) * v;
      const auto eps = std::sqrt(a) * v + std::sqrt(1 - a) * x;
      x = std::sqrt(prev) * x0 + std::sqrt(1 - prev) * eps;
    }
    benchmark::DoNotOptimize(x.data_ptr());
  }
}
BENCHMARK(BM_VideoUNetGenerate_Torch)->MeasureProcessCPUTime()->Unit(benchmark::kMillisecond);
BENCHMARK(BM_VideoUNetDenoiseStep_Torch)->MeasureProcessCPUTime()->Unit(benchmark::kMillisecond);
void BM_VideoUNetTrainStep_Torch(benchmark::State& state) { torch_step(state, kTrainBatch, true); }
BENCHMARK(BM_VideoUNetTrainStep_Torch)->MeasureProcessCPUTime()->Unit(benchmark::kMillisecond);
#endif

}  // namespace

FEC_BENCHMARK_MAIN();

// benchmarks/policy/sfp_bench.cpp (fec_policy_bench): the Streaming Flow Policy baseline
// (policy/sfp.hpp) in the kitchen configuration (kitchen/sfp.hpp, make_kitchen_sfp_policy with
// sfp_fec_options(): chunk H = 8, execute 4, sigma0 = 0.4, k = 10), fec vs the same network
// and the same math written in libtorch, in one program (issue 11).
//
// Network: context = [relu(LN(Linear(K (d_e + p) = 544 -> 256))), g, task embedding 32] (544),
// g = LN(Linear(B d_e = 512 -> 256)) over T = 16 embeddings pooled into B = 4 bins; velocity
// v(x [6], t | context): e_t = [sin, cos](100 t * freq) [32], z = [context, e_t] (576), three
// hidden layers 256 with h = relu((1 + gamma) Linear(h) + beta), [gamma, beta] = Linear(z ->
// 512), out Linear(256 -> 6); gripper head 544 -> 256 -> ReLU -> 7 logits.
//
//   BM_SfpTrainStep_Fec / _Torch   one training step at batch 64 on cached embeddings: future
//       head + context, chunk targets (z-scoring, a_{t-1} as the first point), the stabilised
//       flow target (eps, lambda drawn each step), velocity forward, MSE + 0.25 BCE on the
//       gripper, backward, gradient-norm clip 1.0, AdamW (lr 5e-5, wd 1e-4), EMA update (decay
//       0.999 with the (1 + n) / (10 + n) warm-up), i.e. one step of train_sfp() without its
//       data loading and non-finite guard.
//   BM_SfpStreamedAction_Fec / _Torch   one control step at batch 1, as SfpPolicy::next_action()
//       runs it: g from the 16-frame clip every step; every 4th step a re-plan (context,
//       gripper logits, start noise); one Euler step of the velocity MLP per action. One
//       iteration is one action, so the time is the average over a chunk's re-plan cycle.
//   BM_SfpStreamedActionRk4_Fec / _Torch   the same with rk4 (four velocity evaluations per action).
//
// Both sides hold the same parameters (kSfpParams, checked before timing; each benchmark stops
// with an error if its count differs), and with the fec weights copied into the libtorch
// network they compute the same context, velocity and gripper logits (checked once before the
// first libtorch benchmark; it stops with an error if they differ by more than 1e-4).
#include "support/bench_main.hpp"

#include <cmath>
#include <span>
#include <vector>

#include "fec/core.hpp"
#include "fec/encoders/conv_encoder.hpp"
#include "fec/optim/adam.hpp"
#include "fec/optim/clip_grad.hpp"
#include "fec/optim/ema.hpp"
#include "fec/policy/sfp.hpp"

namespace {

constexpr int64_t kBatch = 64, kHistory = 4, kEmbed = 128, kProprio = 8, kFrames = 16, kBins = 4, kCond = 256,
                  kTasks = 3, kTaskDim = 32, kObs = 256, kArm = 6, kChunk = 8, kExecute = 4, kTimeDim = 32,
                  kWidth = 256, kGripHidden = 256;
constexpr int64_t kContext = kObs + kCond + kTaskDim, kZ = kContext + kTimeDim, kObsIn = kHistory * (kEmbed + kProprio);
constexpr double kSigma0 = 0.4, kK = 10.0, kTimeScale = 100.0, kGripWeight = 0.25, kLr = 5e-5, kWd = 1e-4,
                 kClip = 1.0, kEmaDecay = 0.999;

constexpr int64_t linear_params(int64_t in, int64_t out) { return in * out + out; }
// Trainable parameters of the policy without its frame encoder (counted from the layer list above).
constexpr int64_t kSfpParams = linear_params(kBins * kEmbed, kCond) + 2 * kCond        // future head + LN
                               + linear_params(kObsIn, kObs) + 2 * kObs + kTasks * kTaskDim  // obs_in + LN, task
                               + linear_params(kArm, kWidth) + 2 * linear_params(kWidth, kWidth) +
                               3 * linear_params(kZ, 2 * kWidth) + linear_params(kWidth, kArm)  // velocity
                               + linear_params(kContext, kGripHidden) + linear_params(kGripHidden, kChunk - 1);

using Policy = fec::policy::SfpPolicy<fec::encoders::ConvEncoder<float>>;

// make_kitchen_sfp_policy()'s policy (examples/kitchen/kitchen/sfp.hpp), written out here
// because the policy benchmarks do not link the kitchen.
Policy kitchen_sfp(fec::Generator& gen, fec::policy::FlowIntegrator method = fec::policy::FlowIntegrator::euler) {
  fec::encoders::ConvEncoder<float> enc(
      {.in_channels = 3, .width = 16, .depth = 4, .max_width = 64, .embedding_dim = kEmbed, .groups = 4, .pool_size = 4},
      gen);
  fec::policy::SfpPolicyOptions po = fec::policy::sfp_fec_options();
  po.history = kHistory;
  po.cameras = 1;
  po.proprio_dim = kProprio;
  po.use_future = true;
  po.future = {.frames = kFrames, .bins = kBins, .cond_dim = kCond, .layer_norm = true};
  po.num_tasks = kTasks;
  po.arm_dim = kArm;
  po.integrator = method;
  Policy policy(std::move(enc), po, gen);
  fec::nn::set_requires_grad<float>(policy.encoder(), false);
  return policy;
}

std::vector<fec::Var<float>> trainable(Policy& policy) {
  std::vector<fec::Var<float>> params;
  for (auto& [name, p] : fec::nn::named_parameters<float>(policy))
    if (name.rfind("encoder.", 0) != 0) params.push_back(p);
  return params;
}

int64_t count(const std::vector<fec::Var<float>>& params) {
  int64_t n = 0;
  for (const auto& p : params) n += p.value().numel();
  return n;
}

bool check_fec_params(benchmark::State& state, const std::vector<fec::Var<float>>& params) {
  state.counters["params"] = static_cast<double>(count(params));
  if (count(params) == kSfpParams) return true;
  state.SkipWithError("the fec policy's parameter count differs from kSfpParams");
  return false;
}

void BM_SfpTrainStep_Fec(benchmark::State& state) {
  fec::Generator g(0);
  Policy policy = kitchen_sfp(g);
  std::vector<fec::Var<float>> params = trainable(policy);
  if (!check_fec_params(state, params)) return;
  fec::optim::AdamW<float> opt(params, {.lr = kLr, .weight_decay = kWd});
  fec::optim::ExponentialMovingAverage<float> ema(params, {.decay = kEmaDecay, .warmup = true});
  const fec::Tensor<float> frames = fec::randn<float>({kBatch, kHistory, 1, kEmbed}, g),
                           proprio = fec::randn<float>({kBatch, kHistory, kProprio}, g),
                           future = fec::randn<float>({kBatch, kFrames, kEmbed}, g),
                           previous = fec::rand_uniform<float>({kBatch, kArm + 1}, g, -1.f, 1.f),
                           actions = fec::rand_uniform<float>({kBatch, kChunk - 1, kArm + 1}, g, -1.f, 1.f);
  std::vector<fec::index_t> tasks(kBatch);
  for (int64_t i = 0; i < kBatch; ++i) tasks[i] = i % kTasks;
  const fec::policy::SfpLossOptions lo{.gripper_weight = kGripWeight};
  for (auto _ : state) {
    opt.zero_grad();
    const fec::policy::BCInput<float> in{fec::Var<float>(frames), fec::Var<float>(proprio),
                                         policy.future(fec::Var<float>(future)), tasks};
    auto l = policy.loss(in, previous, actions, g, lo);
    l.total.backward();
    fec::optim::clip_grad_norm_(params, kClip);
    opt.step();
    ema.update();
    benchmark::DoNotOptimize(params[0].value().data());
  }
}
BENCHMARK(BM_SfpTrainStep_Fec)->MeasureProcessCPUTime()->Unit(benchmark::kMicrosecond);

// One streamed action per iteration: what the kitchen's run_sfp_episode does per control step
// (KitchenObserver::input() computes g from the clip, then next_action()).
void sfp_streamed_action_fec(benchmark::State& state, fec::policy::FlowIntegrator method) {
  fec::Generator g(0);
  Policy policy = kitchen_sfp(g, method);
  if (!check_fec_params(state, trainable(policy))) return;
  const fec::Tensor<float> clip = fec::randn<float>({1, kFrames, kEmbed}, g);
  fec::policy::BCInput<float> in{fec::Var<float>(fec::randn<float>({1, kHistory, 1, kEmbed}, g)),
                                 fec::Var<float>(fec::randn<float>({1, kHistory, kProprio}, g)), fec::Var<float>(),
                                 {0}};
  fec::NoGradGuard no_grad;
  policy.reset_stream();
  auto step = [&] {
    in.g = policy.future(fec::Var<float>(clip));
    return policy.next_action(in, g);
  };
  for (int i = 0; i < 2 * kExecute; ++i) step();  // two re-plan cycles warm the caches
  for (auto _ : state) {
    const auto a = step();
    benchmark::DoNotOptimize(a.data());
  }
}
void BM_SfpStreamedAction_Fec(benchmark::State& state) { sfp_streamed_action_fec(state, fec::policy::FlowIntegrator::euler); }
void BM_SfpStreamedActionRk4_Fec(benchmark::State& state) { sfp_streamed_action_fec(state, fec::policy::FlowIntegrator::rk4); }
BENCHMARK(BM_SfpStreamedAction_Fec)->MeasureProcessCPUTime()->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_SfpStreamedActionRk4_Fec)->MeasureProcessCPUTime()->Unit(benchmark::kMicrosecond);

#if defined(FEC_BENCH_HAVE_TORCH)
using torch::indexing::Slice;

// The same network in the libtorch C++ frontend. Modules are registered in the order fec's
// visit() lists its parameters, so parameters() lines up with trainable() (used to copy the
// weights for the agreement check).
struct TorchSfpImpl : torch::nn::Module {
  TorchSfpImpl() {
    proj = register_module("proj", torch::nn::Linear(kBins * kEmbed, kCond));
    proj_norm = register_module("proj_norm", torch::nn::LayerNorm(torch::nn::LayerNormOptions({kCond})));
    obs_in = register_module("obs_in", torch::nn::Linear(kObsIn, kObs));
    obs_norm = register_module("obs_norm", torch::nn::LayerNorm(torch::nn::LayerNormOptions({kObs})));
    task = register_module("task", torch::nn::Embedding(kTasks, kTaskDim));
    int64_t in = kArm;
    for (int i = 0; i < 3; ++i) {
      lin.push_back(register_module("lin" + std::to_string(i), torch::nn::Linear(in, kWidth)));
      film.push_back(register_module("film" + std::to_string(i), torch::nn::Linear(kZ, 2 * kWidth)));
      in = kWidth;
    }
    out = register_module("out", torch::nn::Linear(kWidth, kArm));
    grip0 = register_module("grip0", torch::nn::Linear(kContext, kGripHidden));
    grip1 = register_module("grip1", torch::nn::Linear(kGripHidden, kChunk - 1));
    // diffusers' get_timestep_embedding frequencies (max_period 10^4, downscale_freq_shift 1):
    // exp(-ln(10^4) i / (half - 1)); a constant, not a parameter.
    const int64_t half = kTimeDim / 2;
    freq = torch::exp(torch::arange(half, torch::kFloat) * static_cast<float>(-std::log(10000.0)) /
                      static_cast<float>(half - 1));
  }

  // g [N, d_g] from future embeddings [N, T, d_e]: adaptive average pooling into B bins,
  // bin-major flatten, projection, LayerNorm.
  torch::Tensor future(const torch::Tensor& clip) {
    auto u = torch::adaptive_avg_pool1d(clip.transpose(1, 2), kBins).transpose(1, 2).flatten(1);
    return proj_norm(proj(u));
  }
  torch::Tensor context(const torch::Tensor& frames, const torch::Tensor& proprio, const torch::Tensor& g,
                        const torch::Tensor& tasks) {
    const int64_t n = frames.size(0);
    auto obs = torch::cat({frames.reshape({n, kHistory, kEmbed}), proprio}, 2).flatten(1);
    auto h = torch::relu(obs_norm(obs_in(obs)));
    return torch::cat({h, g, task(tasks)}, 1);
  }
  // v(x [N, 6], t [N, 1] | ctx [N, 544]).
  torch::Tensor velocity(const torch::Tensor& x, const torch::Tensor& t, const torch::Tensor& ctx) {
    auto arg = (t * static_cast<float>(kTimeScale)) * freq.unsqueeze(0);
    auto z = torch::cat({ctx, torch::sin(arg), torch::cos(arg)}, 1);
    auto h = x;
    for (int i = 0; i < 3; ++i) {
      auto gb = film[i](z);
      h = torch::relu(lin[i](h) * (gb.slice(1, 0, kWidth) + 1) + gb.slice(1, kWidth, 2 * kWidth));
    }
    return out(h);
  }
  torch::Tensor gripper(const torch::Tensor& ctx) { return grip1(torch::relu(grip0(ctx))); }

  torch::nn::Linear proj{nullptr};
  torch::nn::LayerNorm proj_norm{nullptr};
  torch::nn::Linear obs_in{nullptr};
  torch::nn::LayerNorm obs_norm{nullptr};
  torch::nn::Embedding task{nullptr};
  std::vector<torch::nn::Linear> lin, film;
  torch::nn::Linear out{nullptr}, grip0{nullptr}, grip1{nullptr};
  torch::Tensor freq;
};
TORCH_MODULE(TorchSfp);

int64_t count(const std::vector<torch::Tensor>& params) {
  int64_t n = 0;
  for (const auto& p : params) n += p.numel();
  return n;
}

torch::Tensor to_torch(const fec::Tensor<float>& t) {
  std::vector<int64_t> shape(t.shape().begin(), t.shape().end());
  return torch::from_blob(const_cast<float*>(t.data()), shape, torch::kFloat).clone();
}

// Copies a fec policy's weights into `net` and compares context, velocity (at three times) and
// gripper logits on one random batch of 5. Returns "" or what differs.
std::string check_same_math() {
  fec::Generator g(7);
  Policy policy = kitchen_sfp(g);
  const std::vector<fec::Var<float>> fp = trainable(policy);
  TorchSfp net;
  const std::vector<torch::Tensor> tp = net->parameters();
  if (fp.size() != tp.size()) return "the two sides list different numbers of parameter tensors";
  {
    torch::NoGradGuard no_grad;
    for (std::size_t i = 0; i < fp.size(); ++i) {
      const torch::Tensor v = to_torch(fp[i].value());
      if (v.sizes() != tp[i].sizes()) return "parameter " + std::to_string(i) + " has different shapes";
      tp[i].copy_(v);
    }
  }
  const int64_t n = 5;
  const fec::Tensor<float> frames = fec::randn<float>({n, kHistory, 1, kEmbed}, g),
                           proprio = fec::randn<float>({n, kHistory, kProprio}, g),
                           clip = fec::randn<float>({n, kFrames, kEmbed}, g), x = fec::randn<float>({n, kArm}, g);
  const std::vector<fec::index_t> tasks{0, 1, 2, 1, 0};
  fec::NoGradGuard no_grad;
  torch::NoGradGuard torch_no_grad;
  const fec::Var<float> ctx = policy.context(
      {fec::Var<float>(frames), fec::Var<float>(proprio), policy.future(fec::Var<float>(clip)), tasks});
  const auto ttasks = torch::tensor(std::vector<int64_t>(tasks.begin(), tasks.end()), torch::kLong);
  const torch::Tensor tctx = net->context(to_torch(frames), to_torch(proprio), net->future(to_torch(clip)), ttasks);
  auto differ = [](const fec::Tensor<float>& a, const torch::Tensor& b) {
    return (to_torch(a) - b).abs().max().item<float>() > 1e-4f;
  };
  if (differ(ctx.value(), tctx)) return "the contexts differ";
  if (differ(policy.gripper_logits(ctx).value(), net->gripper(tctx))) return "the gripper logits differ";
  for (const float t : {0.f, 0.37f, 1.f}) {
    fec::Tensor<float> tt = fec::Tensor<float>::full({n, 1}, t);
    if (differ(policy.velocity(fec::Var<float>(x), tt, ctx).value(), net->velocity(to_torch(x), to_torch(tt), tctx)))
      return "the velocities differ at t = " + std::to_string(t);
  }
  return "";
}

bool check_torch(benchmark::State& state, const TorchSfp& net) {
  static const std::string same = check_same_math();  // once per program
  state.counters["params"] = static_cast<double>(count(net->parameters()));
  if (count(net->parameters()) != kSfpParams) {
    state.SkipWithError("the libtorch network's parameter count differs from kSfpParams");
    return false;
  }
  if (!same.empty()) {
    state.SkipWithError(("fec and libtorch disagree: " + same).c_str());
    return false;
  }
  return true;
}

void BM_SfpTrainStep_Torch(benchmark::State& state) {
  torch::manual_seed(0);
  TorchSfp net;
  if (!check_torch(state, net)) return;
  const std::vector<torch::Tensor> params = net->parameters();
  torch::optim::AdamW opt(params, torch::optim::AdamWOptions(kLr).weight_decay(kWd));
  std::vector<torch::Tensor> shadow;
  for (const auto& p : params) shadow.push_back(p.detach().clone());
  int64_t ema_updates = 0;
  const auto frames = torch::randn({kBatch, kHistory, 1, kEmbed}), proprio = torch::randn({kBatch, kHistory, kProprio}),
             future = torch::randn({kBatch, kFrames, kEmbed});
  const auto previous = torch::rand({kBatch, kArm + 1}) * 2 - 1,
             actions = torch::rand({kBatch, kChunk - 1, kArm + 1}) * 2 - 1;
  const auto tasks = torch::arange(kBatch, torch::kLong) % kTasks;
  const auto mean = torch::zeros({kArm}), stdev = torch::ones({kArm});  // the scaler's statistics (fec's defaults)
  for (auto _ : state) {
    opt.zero_grad();
    // Chunk targets: z-scored arm, a_{t-1} first; the gripper of the H - 1 actions as 0/1.
    auto chunks = (torch::cat({previous.unsqueeze(1), actions}, 1).slice(2, 0, kArm) - mean) / stdev;  // [N, H, D]
    auto grip_t = (actions.select(2, kArm) >= 0).to(torch::kFloat);
    // The stabilised flow target: sigma(t) piecewise linear through the chunk, its slope, and
    // eta = sigma0 exp(-k t) eps.
    auto eps = torch::randn({kBatch, kArm});
    auto t = torch::rand({kBatch, 1});
    auto u = t * static_cast<float>(kChunk - 1);
    auto seg = u.floor().clamp_max(kChunk - 2).to(torch::kLong);  // t = 1: the last segment
    auto frac = u - seg.to(torch::kFloat);
    auto idx = seg.unsqueeze(2).expand({kBatch, 1, kArm});
    auto p0 = chunks.gather(1, idx).squeeze(1), p1 = chunks.gather(1, idx + 1).squeeze(1);
    auto eta = static_cast<float>(kSigma0) * torch::exp(-static_cast<float>(kK) * t) * eps;
    auto x = p0 + frac * (p1 - p0) + eta;
    auto v = (p1 - p0) * static_cast<float>(kChunk - 1) - static_cast<float>(kK) * eta;

    auto ctx = net->context(frames, proprio, net->future(future), tasks);
    auto flow_l = torch::mse_loss(net->velocity(x, t, ctx), v);
    auto grip_l = torch::binary_cross_entropy_with_logits(net->gripper(ctx), grip_t);
    (flow_l + static_cast<float>(kGripWeight) * grip_l).backward();
    torch::nn::utils::clip_grad_norm_(params, kClip);
    opt.step();
    {
      torch::NoGradGuard no_grad;
      ++ema_updates;
      const double decay = std::min(kEmaDecay, (1.0 + ema_updates) / (10.0 + ema_updates));
      for (std::size_t i = 0; i < params.size(); ++i) shadow[i].mul_(decay).add_(params[i], 1 - decay);
    }
    benchmark::DoNotOptimize(params[0].data_ptr());
  }
}
BENCHMARK(BM_SfpTrainStep_Torch)->MeasureProcessCPUTime()->Unit(benchmark::kMicrosecond);

// SfpPolicy::next_action() in libtorch: the same control flow, raw action written to a float array.
void sfp_streamed_action_torch(benchmark::State& state, bool rk4) {
  torch::manual_seed(0);
  TorchSfp net;
  if (!check_torch(state, net)) return;
  torch::NoGradGuard no_grad;
  const auto clip = torch::randn({1, kFrames, kEmbed}), frames = torch::randn({1, kHistory, 1, kEmbed}),
             proprio = torch::randn({1, kHistory, kProprio});
  const auto tasks = torch::zeros({1}, torch::kLong);
  const auto mean = torch::zeros({1, kArm}), stdev = torch::ones({1, kArm});
  torch::Tensor ctx, grip, x, last_z = torch::zeros({1, kArm});
  int64_t executed = 0, position = 0;
  bool planned = false;
  float action[kArm + 1];
  const double h = 1.0 / double(kChunk - 1);
  auto v = [&](const torch::Tensor& at, double time) {
    return net->velocity(at, torch::full({1, 1}, static_cast<float>(time)), ctx);
  };
  auto step = [&] {
    auto g = net->future(clip);
    if (!planned || executed >= kExecute) {
      ctx = net->context(frames, proprio, g, tasks);
      grip = net->gripper(ctx).contiguous();
      x = last_z + static_cast<float>(kSigma0) * torch::randn({1, kArm});
      position = 0;
      executed = 0;
      planned = true;
    }
    const double t = double(position) * h;
    if (rk4) {
      auto k1 = v(x, t);
      auto k2 = v(x + 0.5 * h * k1, t + 0.5 * h);
      auto k3 = v(x + 0.5 * h * k2, t + 0.5 * h);
      auto k4 = v(x + h * k3, t + h);
      x = x + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4);
    } else {
      x = x + h * v(x, t);
    }
    ++position;
    ++executed;
    last_z = x;
    const auto raw = (x * stdev + mean).contiguous();
    const float* r = raw.data_ptr<float>();
    for (int64_t j = 0; j < kArm; ++j) action[j] = r[j];
    action[kArm] = grip.data_ptr<float>()[position - 1] >= 0 ? 1.f : -1.f;
  };
  for (int i = 0; i < 2 * kExecute; ++i) step();
  for (auto _ : state) {
    step();
    benchmark::DoNotOptimize(action);
  }
}
void BM_SfpStreamedAction_Torch(benchmark::State& state) { sfp_streamed_action_torch(state, false); }
void BM_SfpStreamedActionRk4_Torch(benchmark::State& state) { sfp_streamed_action_torch(state, true); }
BENCHMARK(BM_SfpStreamedAction_Torch)->MeasureProcessCPUTime()->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_SfpStreamedActionRk4_Torch)->MeasureProcessCPUTime()->Unit(benchmark::kMicrosecond);
#endif

}  // namespace

// main() is residual_bench.cpp's (one program per folder: fec_policy_bench).

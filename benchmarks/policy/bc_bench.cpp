// One BC training step at batch 64 on cached embeddings, the kitchen_bc configuration
// (kitchen/bc.hpp: K = 4 frames of d_e = 128 plus 8 proprioception values -> 256, g from
// T = 16 embeddings in B = 4 bins -> 256 with LayerNorm, a 32-wide task embedding, a 512-512
// trunk with LayerNorm, chunks of 8 x (6 arm + 1 gripper)): future head + policy forward, the
// authors' loss, backward, gradient-norm clipping at 1.0 and one AdamW step, fec vs the same
// network and step written in libtorch.
#include "support/bench_main.hpp"

#include "fec/core.hpp"
#include "fec/encoders/conv_encoder.hpp"
#include "fec/policy/bc.hpp"
#include "fec/optim/adam.hpp"
#include "fec/optim/clip_grad.hpp"

namespace {

constexpr int64_t kBatch = 64, kHistory = 4, kEmbed = 128, kProprio = 8, kFrames = 16, kBins = 4, kCond = 256,
                  kTasks = 3, kTaskDim = 32, kObs = 256, kHidden = 512, kChunk = 8, kArm = 6;

using Policy = fec::policy::BCPolicy<fec::encoders::ConvEncoder<float>>;

void BM_BCTrainStep_Fec(benchmark::State& state) {
  fec::Generator g(0);
  fec::encoders::ConvEncoder<float> enc({.in_channels = 3, .width = 16, .depth = 4, .max_width = 64, .embedding_dim = kEmbed,
                                         .groups = 4, .pool_size = 4},
                                        g);
  fec::policy::BCPolicyOptions po;
  po.history = kHistory;
  po.proprio_dim = kProprio;
  po.future = {.frames = kFrames, .bins = kBins, .cond_dim = kCond, .layer_norm = true};
  po.num_tasks = kTasks;
  po.task_dim = kTaskDim;
  po.obs_dim = kObs;
  po.hidden = {kHidden, kHidden};
  po.chunk = kChunk;
  po.arm_dim = kArm;
  Policy policy(std::move(enc), po, g);
  std::vector<fec::Var<float>> params;
  for (auto& [name, p] : fec::nn::named_parameters<float>(policy))
    if (name.rfind("encoder.", 0) != 0) params.push_back(p);
  fec::optim::AdamW<float> opt(params, {.lr = 1e-4, .weight_decay = 1e-4});
  const fec::Tensor<float> frames = fec::randn<float>({kBatch, kHistory, 1, kEmbed}, g),
                           proprio = fec::randn<float>({kBatch, kHistory, kProprio}, g),
                           future = fec::randn<float>({kBatch, kFrames, kEmbed}, g),
                           actions = fec::rand_uniform<float>({kBatch, kChunk, kArm + 1}, g, -1.f, 1.f);
  std::vector<fec::index_t> tasks(kBatch);
  for (int64_t i = 0; i < kBatch; ++i) tasks[i] = i % kTasks;
  for (auto _ : state) {
    opt.zero_grad();
    const fec::policy::BCInput<float> in{fec::Var<float>(frames), fec::Var<float>(proprio),
                                         policy.future(fec::Var<float>(future)), tasks};
    auto l = policy.loss(policy.forward(in), actions);
    l.total.backward();
    fec::optim::clip_grad_norm_(params, 1.0);
    opt.step();
    benchmark::DoNotOptimize(params[0].value().data());
  }
}
BENCHMARK(BM_BCTrainStep_Fec)->MeasureProcessCPUTime()->Unit(benchmark::kMicrosecond);

#if defined(FEC_BENCH_HAVE_TORCH)
struct TorchBCImpl : torch::nn::Module {
  TorchBCImpl()
      : proj(register_module("proj", torch::nn::Linear(kBins * kEmbed, kCond))),
        proj_norm(register_module("proj_norm", torch::nn::LayerNorm(torch::nn::LayerNormOptions({kCond})))),
        obs_in(register_module("obs_in", torch::nn::Linear(kHistory * (kEmbed + kProprio), kObs))),
        obs_norm(register_module("obs_norm", torch::nn::LayerNorm(torch::nn::LayerNormOptions({kObs})))),
        task(register_module("task", torch::nn::Embedding(kTasks, kTaskDim))),
        fc1(register_module("fc1", torch::nn::Linear(kObs + kCond + kTaskDim, kHidden))),
        n1(register_module("n1", torch::nn::LayerNorm(torch::nn::LayerNormOptions({kHidden})))),
        fc2(register_module("fc2", torch::nn::Linear(kHidden, kHidden))),
        n2(register_module("n2", torch::nn::LayerNorm(torch::nn::LayerNormOptions({kHidden})))),
        arm(register_module("arm", torch::nn::Linear(kHidden, kChunk * kArm))),
        grip(register_module("grip", torch::nn::Linear(kHidden, kChunk))) {}

  std::pair<torch::Tensor, torch::Tensor> forward(const torch::Tensor& frames, const torch::Tensor& proprio,
                                                  const torch::Tensor& future, const torch::Tensor& tasks) {
    // Pool_B: adaptive average pooling over time, bin-major flatten, projection, LayerNorm.
    auto u = torch::adaptive_avg_pool1d(future.transpose(1, 2), kBins).transpose(1, 2).flatten(1);
    auto gv = proj_norm(proj(u));
    auto obs = torch::cat({frames.reshape({kBatch, kHistory, kEmbed}), proprio}, 2).flatten(1);
    auto h = torch::relu(obs_norm(obs_in(obs)));
    h = torch::cat({h, gv, task(tasks)}, 1);
    h = torch::relu(n1(fc1(h)));
    h = torch::relu(n2(fc2(h)));
    return {arm(h).reshape({kBatch, kChunk, kArm}), grip(h)};
  }
  torch::nn::Linear proj;
  torch::nn::LayerNorm proj_norm;
  torch::nn::Linear obs_in;
  torch::nn::LayerNorm obs_norm;
  torch::nn::Embedding task;
  torch::nn::Linear fc1;
  torch::nn::LayerNorm n1;
  torch::nn::Linear fc2;
  torch::nn::LayerNorm n2;
  torch::nn::Linear arm, grip;
};
TORCH_MODULE(TorchBC);

void BM_BCTrainStep_Torch(benchmark::State& state) {
  torch::manual_seed(0);
  TorchBC net;
  torch::optim::AdamW opt(net->parameters(), torch::optim::AdamWOptions(1e-4).weight_decay(1e-4));
  const auto frames = torch::randn({kBatch, kHistory, 1, kEmbed}), proprio = torch::randn({kBatch, kHistory, kProprio}),
             future = torch::randn({kBatch, kFrames, kEmbed});
  const auto actions = torch::rand({kBatch, kChunk, kArm + 1}) * 2 - 1;
  const auto tasks = torch::arange(kBatch, torch::kLong) % kTasks;
  const auto arm_t = actions.slice(2, 0, kArm), grip_t = (actions.select(2, kArm) >= 0).to(torch::kFloat);
  const auto w = torch::linspace(1, 2, kChunk).reshape({1, kChunk, 1});
  for (auto _ : state) {
    opt.zero_grad();
    auto [arm, grip] = net->forward(frames, proprio, future, tasks);
    auto arm_l = (torch::smooth_l1_loss(arm, arm_t, torch::Reduction::None) * w).mean() / w.mean();
    auto sum_l = torch::smooth_l1_loss(arm.sum(1), arm_t.sum(1));
    auto grip_l = torch::binary_cross_entropy_with_logits(grip, grip_t);
    (arm_l + 0.35 * sum_l + 0.25 * grip_l).backward();
    torch::nn::utils::clip_grad_norm_(net->parameters(), 1.0);
    opt.step();
    benchmark::DoNotOptimize(net->parameters()[0].data_ptr());
  }
}
BENCHMARK(BM_BCTrainStep_Torch)->MeasureProcessCPUTime()->Unit(benchmark::kMicrosecond);
#endif

}  // namespace

// main() is residual_bench.cpp's (one program per folder: fec_policy_bench).

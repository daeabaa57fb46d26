// TD3 updates (issue 10, "Speed"), fec::rl::TD3 vs a C++ libtorch transcription of
// sfujim/TD3's TD3.train(): batch 256, obs dim 17 (a MuJoCo-like size, HalfCheetah's), action
// dim 6, actor 17 -> 256 -> 256 -> 6 with max_action * tanh, critics [obs, action] -> 256 ->
// 256 -> 1, Adam, td3_defaults() (policy_delay 2, tau 0.005, lr 3e-4, noise 0.2 clipped 0.5).
//
// One iteration = two consecutive updates, i.e. one full policy_delay cycle: two critic
// steps, one actor step, one round of soft target updates. Both sides do that same work.
// The batch is fixed (sampled once outside the loop on both sides): replay sampling is not
// timed. Weights differ between the libraries (shapes and threads are what timing needs).
//
// Two libtorch variants:
//   BM_TD3Update_Torch         sfujim verbatim: the actor loss backward also fills Q1's
//                              parameter gradients (they are then zeroed by the next critic
//                              step), work fec::rl::TD3 skips (it freezes Q1 for that backward);
//   BM_TD3UpdateFrozenQ_Torch  the same, with Q1's parameters set requires_grad(false) for the
//                              actor backward, as fec does: the like-for-like comparison.
// BM_TD3UpdateFrozenQ_Fec is the same fec function as BM_TD3Update_Fec, registered twice so
// that each libtorch variant gets its ratio line.
#include "support/bench_main.hpp"

#include "fec/core.hpp"
#include "fec/nn/linear.hpp"
#include "fec/ops/pointwise.hpp"
#include "fec/ops/shape.hpp"
#include "fec/rl/td3.hpp"

namespace {

constexpr int64_t kBatch = 256, kObs = 17, kAct = 6, kHidden = 256;
constexpr int kUpdatesPerIteration = 2;  // td3_defaults().policy_delay: one full cycle

class Actor : public fec::nn::Module {
 public:
  explicit Actor(fec::Generator& g)
      : l1_({.in = kObs, .out = kHidden}, g), l2_({.in = kHidden, .out = kHidden}, g), l3_({.in = kHidden, .out = kAct}, g) {}
  fec::Var<float> forward(const fec::Var<float>& s) const {
    return fec::tanh(l3_(fec::relu(l2_(fec::relu(l1_(s)))))) * max_action_;
  }
  void visit(fec::nn::Visitor<float>& v) {
    v.module("l1", l1_);
    v.module("l2", l2_);
    v.module("l3", l3_);
  }

 private:
  fec::nn::Linear<float> l1_, l2_, l3_;
  float max_action_ = 1.0f;
};

class Critic : public fec::nn::Module {
 public:
  explicit Critic(fec::Generator& g)
      : l1_({.in = kObs + kAct, .out = kHidden}, g), l2_({.in = kHidden, .out = kHidden}, g), l3_({.in = kHidden, .out = 1}, g) {}
  fec::Var<float> forward(const fec::Var<float>& s, const fec::Var<float>& a) const {
    return l3_(fec::relu(l2_(fec::relu(l1_(fec::concat<float>({s, a}, 1))))));
  }
  void visit(fec::nn::Visitor<float>& v) {
    v.module("l1", l1_);
    v.module("l2", l2_);
    v.module("l3", l3_);
  }

 private:
  fec::nn::Linear<float> l1_, l2_, l3_;
};

// Floating-point operations (2 per multiply-add) of one iteration, for the GFLOPS counter:
// per update the no-grad target pass (actor' and both critics', forward only) and the
// critics' forward + backward (3x forward); per cycle one actor step: actor forward +
// backward (3x), Q1 forward + input backward (2x). The same count on both sides (the
// sfujim variant's extra Q1 weight gradients are not counted).
double td3_flops() {
  const double actor = 2.0 * kBatch * (kObs * kHidden + kHidden * kHidden + kHidden * kAct);
  const double critic = 2.0 * kBatch * ((kObs + kAct) * kHidden + kHidden * kHidden + kHidden);
  const double update = actor + 2 * critic + 3 * 2 * critic;
  return kUpdatesPerIteration * update + 3 * actor + 2 * critic;
}

void BM_TD3Update_Fec(benchmark::State& state) {
  fec::Generator g(0);
  Actor actor(g);
  Critic c1(g), c2(g);
  fec::rl::TD3<Actor, Critic, float> agent(std::move(actor), std::move(c1), std::move(c2), fec::rl::td3_defaults());
  const fec::rl::TD3Batch<float> batch{fec::randn<float>({kBatch, kObs}, g),
                                       fec::rand_uniform<float>({kBatch, kAct}, g, -1.f, 1.f),
                                       fec::randn<float>({kBatch, 1}, g), fec::randn<float>({kBatch, kObs}, g),
                                       fec::Tensor<float>::zeros({kBatch, 1})};
  for (auto _ : state) {
    for (int u = 0; u < kUpdatesPerIteration; ++u) benchmark::DoNotOptimize(agent.update(batch, g).critic_loss);
  }
  state.counters["GFLOPS"] = benchmark::Counter(td3_flops() * 1e-9, benchmark::Counter::kIsIterationInvariantRate);
}
BENCHMARK(BM_TD3Update_Fec)->MeasureProcessCPUTime()->Unit(benchmark::kMillisecond);
BENCHMARK(BM_TD3Update_Fec)->Name("BM_TD3UpdateFrozenQ_Fec")->MeasureProcessCPUTime()->Unit(benchmark::kMillisecond);

#if defined(FEC_BENCH_HAVE_TORCH)
// sfujim/TD3 TD3.py's Actor and Critic (one module holding Q1 and Q2), at this file's sizes.
struct TorchActorImpl : torch::nn::Module {
  TorchActorImpl()
      : l1(register_module("l1", torch::nn::Linear(kObs, kHidden))),
        l2(register_module("l2", torch::nn::Linear(kHidden, kHidden))),
        l3(register_module("l3", torch::nn::Linear(kHidden, kAct))) {}
  torch::Tensor forward(const torch::Tensor& s) {
    return max_action * torch::tanh(l3(torch::relu(l2(torch::relu(l1(s))))));
  }
  torch::nn::Linear l1, l2, l3;
  double max_action = 1.0;
};
TORCH_MODULE(TorchActor);

struct TorchCriticImpl : torch::nn::Module {
  TorchCriticImpl()
      : l1(register_module("l1", torch::nn::Linear(kObs + kAct, kHidden))),
        l2(register_module("l2", torch::nn::Linear(kHidden, kHidden))),
        l3(register_module("l3", torch::nn::Linear(kHidden, 1))),
        l4(register_module("l4", torch::nn::Linear(kObs + kAct, kHidden))),
        l5(register_module("l5", torch::nn::Linear(kHidden, kHidden))),
        l6(register_module("l6", torch::nn::Linear(kHidden, 1))) {}
  std::pair<torch::Tensor, torch::Tensor> forward(const torch::Tensor& s, const torch::Tensor& a) {
    const auto sa = torch::cat({s, a}, 1);
    return {l3(torch::relu(l2(torch::relu(l1(sa))))), l6(torch::relu(l5(torch::relu(l4(sa)))))};
  }
  torch::Tensor Q1(const torch::Tensor& s, const torch::Tensor& a) {
    return l3(torch::relu(l2(torch::relu(l1(torch::cat({s, a}, 1))))));
  }
  std::vector<torch::Tensor> q1_parameters() {
    std::vector<torch::Tensor> p;
    for (auto* l : {&l1, &l2, &l3})
      for (auto& t : (*l)->parameters()) p.push_back(t);
    return p;
  }
  torch::nn::Linear l1, l2, l3, l4, l5, l6;
};
TORCH_MODULE(TorchCritic);

// Target networks: copies of the online weights that never require gradients (sfujim:
// copy.deepcopy; its targets are only used under no_grad).
template <class M>
M frozen_copy_of(M& m) {
  M c;
  torch::NoGradGuard ng;
  auto cp = c->parameters(), mp = m->parameters();
  for (size_t i = 0; i < cp.size(); ++i) cp[i].copy_(mp[i]).set_requires_grad(false);
  return c;
}

void polyak(torch::nn::Module& target, torch::nn::Module& source, double tau) {
  torch::NoGradGuard ng;
  auto tp = target.parameters(), sp = source.parameters();
  for (size_t i = 0; i < tp.size(); ++i) tp[i].mul_(1.0 - tau).add_(sp[i], tau);
}

class TorchTD3 {
 public:
  explicit TorchTD3(bool freeze_q1)
      : actor_target_(frozen_copy_of(actor_)),
        critic_target_(frozen_copy_of(critic_)),
        actor_opt_(actor_->parameters(), torch::optim::AdamOptions(o_.actor_lr)),
        critic_opt_(critic_->parameters(), torch::optim::AdamOptions(o_.critic_lr)),
        freeze_q1_(freeze_q1) {}

  double train(const torch::Tensor& state, const torch::Tensor& action, const torch::Tensor& reward,
               const torch::Tensor& next_state, const torch::Tensor& not_done) {
    ++total_it_;
    torch::Tensor target_q;
    {
      torch::NoGradGuard ng;
      const auto noise = (torch::randn_like(action) * (o_.policy_noise * o_.max_action))
                             .clamp(-o_.noise_clip * o_.max_action, o_.noise_clip * o_.max_action);
      const auto next_action = (actor_target_->forward(next_state) + noise).clamp(-o_.max_action, o_.max_action);
      const auto [tq1, tq2] = critic_target_->forward(next_state, next_action);
      target_q = reward + not_done * o_.gamma * torch::min(tq1, tq2);
    }
    const auto [q1, q2] = critic_->forward(state, action);
    const auto critic_loss = torch::mse_loss(q1, target_q) + torch::mse_loss(q2, target_q);
    critic_opt_.zero_grad();
    critic_loss.backward();
    critic_opt_.step();
    if (total_it_ % o_.policy_delay == 0) {
      const auto q1p = critic_->q1_parameters();
      if (freeze_q1_)
        for (auto p : q1p) p.set_requires_grad(false);
      const auto actor_loss = -critic_->Q1(state, actor_->forward(state)).mean();
      actor_opt_.zero_grad();
      actor_loss.backward();
      if (freeze_q1_)
        for (auto p : q1p) p.set_requires_grad(true);
      actor_opt_.step();
      polyak(*critic_target_, *critic_, o_.tau);
      polyak(*actor_target_, *actor_, o_.tau);
    }
    return critic_loss.item<double>();
  }

 private:
  fec::rl::TD3Options o_ = fec::rl::td3_defaults();
  TorchActor actor_;
  TorchCritic critic_;
  TorchActor actor_target_;
  TorchCritic critic_target_;
  torch::optim::Adam actor_opt_, critic_opt_;
  bool freeze_q1_;
  int64_t total_it_ = 0;
};

void run_torch(benchmark::State& state, bool freeze_q1) {
  torch::manual_seed(0);
  TorchTD3 agent(freeze_q1);
  const auto s = torch::randn({kBatch, kObs}), a = torch::rand({kBatch, kAct}) * 2 - 1,
             r = torch::randn({kBatch, 1}), s2 = torch::randn({kBatch, kObs}), not_done = torch::ones({kBatch, 1});
  for (auto _ : state) {
    for (int u = 0; u < kUpdatesPerIteration; ++u) benchmark::DoNotOptimize(agent.train(s, a, r, s2, not_done));
  }
  state.counters["GFLOPS"] = benchmark::Counter(td3_flops() * 1e-9, benchmark::Counter::kIsIterationInvariantRate);
}
void BM_TD3Update_Torch(benchmark::State& state) { run_torch(state, false); }
void BM_TD3UpdateFrozenQ_Torch(benchmark::State& state) { run_torch(state, true); }
BENCHMARK(BM_TD3Update_Torch)->MeasureProcessCPUTime()->Unit(benchmark::kMillisecond);
BENCHMARK(BM_TD3UpdateFrozenQ_Torch)->MeasureProcessCPUTime()->Unit(benchmark::kMillisecond);
#endif

}  // namespace

FEC_BENCHMARK_MAIN();

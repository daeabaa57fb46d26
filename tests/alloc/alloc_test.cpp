// tests/alloc/alloc_test.cpp: inference under NoGradGuard makes zero heap allocations after
// warm-up (DESIGN.md, "the control loop allocates nothing after warm-up"). This program
// replaces malloc, calloc, realloc and the aligned variants (operator new calls malloc) with
// counting wrappers around glibc's, so every allocation of the process is seen: fec's
// caches, Eigen's workspaces, std containers, OpenMP.
#include <gtest/gtest.h>

#include <atomic>
#include <cerrno>
#include <cstdio>
#include <cstdlib>

#include "fec/core.hpp"
#include "fec/encoders/conv_encoder.hpp"
#include "fec/nn.hpp"
#include "fec/policy/residual.hpp"
#include "fec/policy/sfp.hpp"
#include "fec/rl/replay_buffer.hpp"

#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
#define FEC_ALLOC_COUNTING 0
#elif defined(__has_feature)
#if __has_feature(address_sanitizer) || __has_feature(thread_sanitizer) || __has_feature(memory_sanitizer)
#define FEC_ALLOC_COUNTING 0
#endif
#endif
#ifndef FEC_ALLOC_COUNTING
#define FEC_ALLOC_COUNTING 1
#endif

#include <execinfo.h>
#include <unistd.h>

namespace {
std::atomic<long> g_allocations{0};
// FEC_ALLOC_TRACE=1 prints a backtrace of each counted allocation (to find a new one).
std::atomic<bool> g_trace{false};
thread_local bool t_in_trace = false;
[[maybe_unused]] void note_allocation() {  // unused when the sanitizers own malloc
  g_allocations.fetch_add(1, std::memory_order_relaxed);
  if (g_trace.load(std::memory_order_relaxed) && !t_in_trace) {
    t_in_trace = true;
    void* frames[12];
    const int n = backtrace(frames, 12);
    backtrace_symbols_fd(frames, n, STDERR_FILENO);
    (void)!write(STDERR_FILENO, "----\n", 5);
    t_in_trace = false;
  }
}
}

#if FEC_ALLOC_COUNTING
extern "C" {
void* __libc_malloc(std::size_t);
void* __libc_calloc(std::size_t, std::size_t);
void* __libc_realloc(void*, std::size_t);
void* __libc_memalign(std::size_t, std::size_t);

void* malloc(std::size_t n) {
  note_allocation();
  return __libc_malloc(n);
}
void* calloc(std::size_t n, std::size_t size) {
  note_allocation();
  return __libc_calloc(n, size);
}
void* realloc(void* p, std::size_t n) {
  note_allocation();
  return __libc_realloc(p, n);
}
void* aligned_alloc(std::size_t alignment, std::size_t n) {
  note_allocation();
  return __libc_memalign(alignment, n);
}
void* memalign(std::size_t alignment, std::size_t n) {
  note_allocation();
  return __libc_memalign(alignment, n);
}
int posix_memalign(void** p, std::size_t alignment, std::size_t n) {
  note_allocation();
  *p = __libc_memalign(alignment, n);
  return *p ? 0 : ENOMEM;
}
}
#endif

namespace fec {
namespace {

/// Allocations made by f().
template <class F>
long allocations_in(F&& f) {
  static const bool trace = [] {
    void* warm[2];
    (void)backtrace(warm, 2);  // loads libgcc's unwinder now, not inside a counted region
    return std::getenv("FEC_ALLOC_TRACE") != nullptr;
  }();
  const long before = g_allocations.load();
  g_trace = trace;
  f();
  g_trace = false;
  return g_allocations.load() - before;
}

/// The shape of a policy head: observation features and a goal vector, concatenated, then
/// Linear -> LayerNorm -> ReLU -> Linear -> LayerNorm -> ReLU -> Linear -> Tanh.
struct PolicyMlp : nn::Module {
  nn::Linear<float> fc1, fc2, out;
  nn::LayerNorm<float> ln1, ln2;
  PolicyMlp(index_t in, index_t hidden, index_t actions, Generator& gen)
      : fc1({.in = in, .out = hidden}, gen),
        fc2({.in = hidden, .out = hidden}, gen),
        out({.in = hidden, .out = actions}, gen),
        ln1(hidden),
        ln2(hidden) {}
  Var<float> operator()(const Var<float>& obs, const Var<float>& goal) const {
    const Var<float> h = relu(ln1(fc1(concat({obs, goal}, 1))));
    return tanh(out(relu(ln2(fc2(h)))));
  }
  void visit(nn::Visitor<float>& v) {
    v.module("fc1", fc1);
    v.module("fc2", fc2);
    v.module("out", out);
    v.module("ln1", ln1);
    v.module("ln2", ln2);
  }
};

void skip_without_counting() {
  if (!FEC_ALLOC_COUNTING) GTEST_SKIP() << "a sanitizer replaces malloc: allocations cannot be counted here";
}

TEST(AllocationFree, CountingSeesAllocations) {
  skip_without_counting();
  if (IsSkipped()) return;
  // The counter is live: a vector, a new tensor of a size never seen, and a graph node count.
  EXPECT_GE(allocations_in([] { std::vector<int> v(1000); }), 1);
  EXPECT_GE(allocations_in([] { (void)Tensor<float>::empty({12345, 7}); }), 1);
  Var<float> p = param(Tensor<float>::ones({3}));
  (void)sum(p * 2.0f);
  EXPECT_GE(allocations_in([&] { (void)sum(p * 2.0f); }), 1);  // recording: a closure and edges
}

TEST(AllocationFree, MlpPolicyForwardUnderNoGrad) {
  skip_without_counting();
  if (IsSkipped()) return;
  Generator gen(7);
  const PolicyMlp policy(48, 256, 7, gen);
  for (const index_t batch : {index_t{1}, index_t{64}}) {
    const Var<float> obs(randn<float>({batch, 32}, gen)), goal(randn<float>({batch, 16}, gen));
    NoGradGuard no_grad;
    Tensor<float> action;
    for (int i = 0; i < 3; ++i) action = policy(obs, goal).value();  // warm-up fills the caches
    const long n = allocations_in([&] {
      for (int i = 0; i < 100; ++i) action = policy(obs, goal).value();
    });
    EXPECT_EQ(n, 0) << "batch " << batch << ": heap allocations in 100 policy forwards";
    std::printf("MLP policy forward (48 -> 256 -> 256 -> 7, LayerNorm, concat), batch %ld: %ld heap allocations "
                "in 100 forwards after warm-up\n",
                static_cast<long>(batch), n);
    EXPECT_EQ(action.shape(), (Shape{batch, 7}));
  }
}

TEST(AllocationFree, ConvEncoderForwardUnderNoGrad) {
  skip_without_counting();
  if (IsSkipped()) return;
  Generator gen(8);
  encoders::ConvEncoder<float> enc({}, gen);
  nn::eval<float>(enc);
  const Var<float> frames(rand_uniform<float>({4, 3, 64, 64}, gen, 0.0f, 1.0f));
  NoGradGuard no_grad;
  Tensor<float> e;
  for (int i = 0; i < 3; ++i) e = enc(frames).value();
  const long n = allocations_in([&] {
    for (int i = 0; i < 20; ++i) e = enc(frames).value();
  });
  EXPECT_EQ(n, 0) << "heap allocations in 20 ConvEncoder forwards";
  std::printf("ConvEncoder forward, 4 frames 64x64: %ld heap allocations in 20 forwards after warm-up\n", n);
}

TEST(AllocationFree, ResidualPolicyStep) {
  skip_without_counting();
  if (IsSkipped()) return;
  // One BC+RL control step with the BC features given (256 features, d_g = 256, 7-D base
  // action): obs = [features, g, base], the actor's 512-512-256 LayerNorm MLP, tanh limits and
  // the composition, through act_into() at batch 1 into the actor's workspace; with float
  // weights and with the binary16 copy (whose re-encoding after a weight change is counted too).
  for (const policy::ActPrecision precision : {policy::ActPrecision::f32, policy::ActPrecision::f16}) {
    Generator gen(12);
    policy::ResidualActorOptions o;
    o.act_precision = precision;
    policy::ResidualActor<float> actor(o, gen);
    Tensor<float>& w = actor.out().weight().mutable_value();  // off zero, as after training
    for (index_t i = 0; i < w.numel(); ++i) w[i] = static_cast<float>(gen.normal() * 0.1);
    const Tensor<float> features = randn<float>({256}, gen), g = randn<float>({256}, gen);
    const Tensor<float> base = rand_uniform<float>({7}, gen, -1.f, 1.f);
    const std::span<const float> f_span(features.data(), 256), g_span(g.data(), 256), b_span(base.data(), 7);
    float action[7] = {}, delta[7] = {};
    NoGradGuard no_grad;
    for (int i = 0; i < 3; ++i) actor.act_into(f_span, g_span, b_span, action, delta);
    const long n = allocations_in([&] {
      for (int i = 0; i < 1000; ++i) {
        if (i == 500) actor.out().weight().mutable_value()[0] += 0.01f;  // a weight changes mid-run
        actor.act_into(f_span, g_span, b_span, action, delta);
      }
    });
    const char* name = precision == policy::ActPrecision::f32 ? "f32" : "f16";
    EXPECT_EQ(n, 0) << name << ": heap allocations in 1000 residual policy steps";
    std::printf("Residual policy step (519 -> 512 -> 512 -> 256 -> 7, LayerNorm, compose), batch 1, %s weights: "
                "%ld heap allocations in 1000 steps after warm-up\n", name, n);
    for (int j = 0; j < 6; ++j) EXPECT_LE(std::abs(action[j]), 1.f);
    EXPECT_EQ(std::abs(action[6]), 1.f);
  }
}

TEST(AllocationFree, StreamingFlowPolicyStep) {
  skip_without_counting();
  if (IsSkipped()) return;
  // SfpPolicy::next_action() with the paper's authors' flow (chunk 8, re-planning every 4
  // actions) for the kitchen's sizes (K = 4, d_e = 32, 8 proprioception values, T = 16, d_g =
  // 256): g from the future clip, then one streamed action, re-plans included, for each of
  // the three integrators.
  for (const auto method : {policy::FlowIntegrator::euler, policy::FlowIntegrator::heun, policy::FlowIntegrator::rk4}) {
    Generator gen(13);
    encoders::ConvEncoder<float> enc({.in_channels = 3, .width = 4, .depth = 2, .max_width = 8, .embedding_dim = 32}, gen);
    policy::SfpPolicyOptions o = policy::sfp_fec_options();
    o.proprio_dim = 8;
    o.integrator = method;
    policy::SfpPolicy<encoders::ConvEncoder<float>> sfp(std::move(enc), o, gen);
    const Tensor<float> clip = randn<float>({1, 16, 32}, gen);
    policy::BCInput<float> in{Var<float>(randn<float>({1, 4, 1, 32}, gen)), Var<float>(randn<float>({1, 4, 8}, gen)),
                              Var<float>(), {0}};
    NoGradGuard no_grad;
    sfp.reset_stream();
    float sum = 0;
    auto step = [&] {
      in.g = sfp.future(Var<float>(clip));
      sum += sfp.next_action(in, gen)[0];
    };
    for (int i = 0; i < 8; ++i) step();  // two chunks fill the caches
    const long n = allocations_in([&] {
      for (int i = 0; i < 200; ++i) step();
    });
    EXPECT_EQ(n, 0) << policy::to_string(method) << ": heap allocations in 200 streamed actions";
    std::printf("SFP next_action (%s, chunk 8, execute 4), batch 1: %ld heap allocations in 200 actions after warm-up\n",
                std::string(policy::to_string(method)).c_str(), n);
    EXPECT_TRUE(std::isfinite(sum));
  }
}

TEST(AllocationFree, NoNodeIsCreatedUnderNoGrad) {
  Var<float> w = param(Tensor<float>::ones({4, 4}));
  NoGradGuard no_grad;
  const Var<float> y = relu(matmul(w, w) + 1.0f);
  EXPECT_EQ(y.node(), nullptr);
  EXPECT_FALSE(y.requires_grad());
}

TEST(AllocationFree, ReplayBufferAddAndSample) {
  skip_without_counting();
  if (IsSkipped()) return;
  // rl::ReplayBuffer: a preallocated ring; add() and sample() into caller-owned tensors make no
  // allocation once the batch tensors exist.
  rl::ReplayBuffer<float> buf(1000, {{"obs", {8}}, {"action", {2}}, {"reward", {1}}, {"next_obs", {8}},
                                     {"terminated", {1}}});
  std::vector<Tensor<float>> batch = buf.make_batch(256);
  Generator gen(11);
  float obs[8] = {}, act[2] = {}, rew = 0, term = 0;
  auto add = [&](int k) {
    obs[0] = float(k);
    rew = float(k) * 0.5f;
    buf.add({std::span<const float>(obs), std::span<const float>(act), std::span<const float>(&rew, 1),
             std::span<const float>(obs), std::span<const float>(&term, 1)});
  };
  for (int k = 0; k < 300; ++k) add(k);
  buf.sample(gen, batch);  // warm-up
  const long n = allocations_in([&] {
    for (int k = 0; k < 2000; ++k) {  // wraps the ring twice
      add(k);
      buf.sample(gen, batch);
    }
  });
  EXPECT_EQ(n, 0) << "heap allocations in 2000 add() + sample(256) calls";
  std::printf("ReplayBuffer add + sample (batch 256, 5 fields): %ld heap allocations in 2000 calls after warm-up\n", n);
  EXPECT_EQ(buf.size(), 1000);
}

}  // namespace
}  // namespace fec

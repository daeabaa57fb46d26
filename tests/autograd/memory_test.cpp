// tests/autograd/memory_test.cpp: what the allocator's counters (fec::memory_stats()) show
// about training: backward() gives back every activation it saved, and a steady training
// loop reuses its buffers (no new peak, no system allocation after the first step).
#include <gtest/gtest.h>

#include <thread>

#include "fec/core.hpp"
#include "fec/nn.hpp"
#include "fec/optim.hpp"

namespace fec {
namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

std::size_t bucket(const Tensor<float>& t) {
  return t.defined() ? detail::BufferCache::bucket_bytes(sizeof(float) * static_cast<std::size_t>(t.numel())) : 0;
}

TEST(Memory, CountersTrackLiveCachedHitsAndMisses) {
  release_cached_buffers();
  reset_memory_counters();
  const MemoryStats s0 = memory_stats();
  {
    const Tensor<float> a = Tensor<float>::empty({1000});  // 4000 bytes -> a 4096-byte bucket
    const MemoryStats s1 = memory_stats();
    EXPECT_EQ(s1.live_bytes - s0.live_bytes, 4096u);
    EXPECT_EQ(s1.misses - s0.misses, 1u);
  }
  const MemoryStats s2 = memory_stats();
  EXPECT_EQ(s2.live_bytes, s0.live_bytes);
  EXPECT_EQ(s2.cached_bytes - s0.cached_bytes, 4096u);
  EXPECT_GE(s2.peak_bytes, s0.live_bytes + 4096u);
  const Tensor<float> b = Tensor<float>::empty({1024});  // same bucket: served from the cache
  const MemoryStats s3 = memory_stats();
  EXPECT_EQ(s3.hits - s2.hits, 1u);
  EXPECT_EQ(s3.misses, s2.misses);
  EXPECT_EQ(s3.cached_bytes, s0.cached_bytes);
}

TEST(Memory, BuffersFreedOnAnotherThreadReturnToTheSharedCache) {
  release_cached_buffers();
  Tensor<float> t = Tensor<float>::empty({4096});
  std::thread([moved = std::move(t)]() mutable { moved = Tensor<float>(); }).join();
  const MemoryStats before = memory_stats();
  EXPECT_EQ(before.cached_bytes, 16384u);
  const Tensor<float> again = Tensor<float>::empty({4096});  // this thread reuses it
  EXPECT_EQ(memory_stats().hits - before.hits, 1u);
}

struct DeepMlp : nn::Module {
  std::vector<nn::Linear<float>> layers;
  DeepMlp(int depth, index_t width, Generator& gen) {
    for (int i = 0; i < depth; ++i) layers.emplace_back(nn::LinearOptions{.in = width, .out = width}, gen);
  }
  Var<float> operator()(Var<float> x) const {
    for (const auto& l : layers) x = relu(l(x));
    return x;
  }
  void visit(nn::Visitor<float>& v) {
    for (std::size_t i = 0; i < layers.size(); ++i) v.module(std::to_string(i), layers[i]);
  }
};

TEST(Memory, BackwardOfA20LayerMlpLeavesParametersAndGradientsOnly) {
  Generator gen(11);
  const DeepMlp net(20, 64, gen);
  const Var<float> x(randn<float>({32, 64}, gen));
  const auto params = nn::parameters<float>(net);
  const std::size_t before = memory_stats().live_bytes;  // parameters, x, and whatever else lives
  std::size_t forward_live = 0;
  {
    const Var<float> loss = mean(square(net(x)));
    forward_live = memory_stats().live_bytes;
    loss.backward();
    std::size_t grads = 0;
    for (const auto& p : params) grads += bucket(p.grad());
    // Every activation was released with its node; what is left: the gradients and the
    // loss value itself (still held by `loss`).
    EXPECT_EQ(memory_stats().live_bytes, before + grads + bucket(loss.value()));
    EXPECT_GT(forward_live, before + 20 * bucket(Tensor<float>::empty({32, 64})));  // activations were live
  }
  for (auto p : params) p.zero_grad();
  EXPECT_EQ(memory_stats().live_bytes, before);
}

struct SmallConvNet : nn::Module {
  nn::Conv2d<float> c1, c2;
  nn::GroupNorm<float> gn;
  nn::Linear<float> head;
  explicit SmallConvNet(Generator& gen)
      : c1({.in = 3, .out = 8, .kernel = 3, .stride = 2, .padding = 1}, gen),
        c2({.in = 8, .out = 16, .kernel = 3, .stride = 2, .padding = 1}, gen),
        gn({.num_groups = 4, .num_channels = 16}),
        head({.in = 16, .out = 4}, gen) {}
  Var<float> operator()(const Var<float>& x) const {
    const Var<float> h = relu(gn(c2(relu(c1(x)))));
    return head(mean(h, {2, 3}));
  }
  void visit(nn::Visitor<float>& v) {
    v.module("c1", c1);
    v.module("c2", c2);
    v.module("gn", gn);
    v.module("head", head);
  }
};

TEST(Memory, HundredConvTrainingStepsKeepThePeakOfTheFirst) {
  Generator gen(12);
  SmallConvNet net(gen);
  optim::AdamW<float> opt(nn::parameters<float>(net), {.lr = 1e-3});
  const Var<float> x(randn<float>({8, 3, 32, 32}, gen));
  const Var<float> y(randn<float>({8, 4}, gen));
  auto step = [&] {
    opt.zero_grad();
    mse_loss(net(x), y).backward();
    opt.step();
  };
  step();  // warm-up: optimizer state, the cache's buffers
  reset_memory_counters();
  step();
  const MemoryStats first = memory_stats();
  for (int i = 0; i < 99; ++i) step();
  const MemoryStats last = memory_stats();
  EXPECT_EQ(last.peak_bytes, first.peak_bytes);
  EXPECT_EQ(last.misses, first.misses) << "system allocations after the first step";
  EXPECT_EQ(last.live_bytes, first.live_bytes);
  std::printf("conv net training step: peak %zu bytes live, %llu cache misses in step 2, %llu in steps 3-101\n",
              first.peak_bytes, static_cast<unsigned long long>(first.misses),
              static_cast<unsigned long long>(last.misses - first.misses));
}

}  // namespace FEC_TEST_UNIT
}  // namespace fec

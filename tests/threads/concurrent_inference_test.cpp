// tests/threads/concurrent_inference_test.cpp: several threads run inference on one const
// model at once and every thread gets exactly the single-threaded result. The models: a
// FutureConditioner over ResNet-18 (eval mode, BatchNorm on running statistics) and the tiny
// video U-Net with its text encoder. Forward passes read parameters only (the one shared
// thing they write is a conv module's packed weights under NoGrad, kernels::PackedLhsCache,
// behind its mutex), the graph each call builds is its own, and the grad mode is per thread;
// the ThreadSanitizer build (tsan preset) runs this test to show that no two of them touch
// shared state unsynchronised.
#include <gtest/gtest.h>

#include <string>
#include <thread>
#include <vector>

#include "diffusion/tiny_video_unet.hpp"
#include "fec/autograd/var.hpp"
#include "fec/conditioning/future_conditioner.hpp"
#include "fec/encoders/resnet.hpp"

namespace FEC_TEST_UNIT {

using fec::Generator;
using fec::Tensor;
using fec::Var;

constexpr int kThreads = 4, kCallsPerThread = 3;

// Runs f() kThreads x kCallsPerThread times, concurrently, and checks each result against `want`.
template <class F>
void expect_same_from_every_thread(const Tensor<float>& want, F f) {
  std::vector<std::vector<Tensor<float>>> got(kThreads);
  std::vector<std::thread> threads;
  for (int i = 0; i < kThreads; ++i)
    threads.emplace_back([&, i] {
      for (int k = 0; k < kCallsPerThread; ++k) got[static_cast<std::size_t>(i)].push_back(f(i % 2 == 0));
    });
  for (auto& t : threads) t.join();
  for (int i = 0; i < kThreads; ++i)
    for (int k = 0; k < kCallsPerThread; ++k)
      EXPECT_TRUE(fec::bitwise_equal(got[static_cast<std::size_t>(i)][static_cast<std::size_t>(k)], want))
          << "thread " << i << ", call " << k;
}

TEST(ConcurrentInference, FutureConditionerOverResNetGivesEveryThreadTheSameG) {
  Generator gen(5);
  fec::encoders::ResNet18<float> resnet({.width = 8}, gen);
  using Conditioner = fec::conditioning::FutureConditioner<fec::encoders::ResNet18<float>>;
  Conditioner model(std::move(resnet), {.frames = 4, .bins = 2, .cond_dim = 16, .layer_norm = true}, gen);
  fec::nn::eval<float>(model);
  const Conditioner& m = model;
  const Var<float> clip(fec::rand_uniform<float>({2, 4, 3, 32, 32}, gen));
  const Tensor<float> want = m(clip).value().clone();
  // Threads of even index build graphs (grad mode on), the others run under NoGrad.
  expect_same_from_every_thread(want, [&](bool with_grad) {
    if (with_grad) return m(clip).value().clone();
    fec::autograd::NoGradGuard no_grad;
    return m(clip).value().clone();
  });
}

TEST(ConcurrentInference, VideoUNetGivesEveryThreadTheSameVelocity) {
  Generator gen(9);
  const fec::diffusion::VideoUNet<float> net(fec::testing::tiny_video_unet(), gen);
  const Var<float> x(fec::randn<float>({2, 4, 3, 4, 4}, gen)), bx(fec::randn<float>({2, 4, 3, 4, 4}, gen));
  const Tensor<float> t = Tensor<float>::from({2}, {100.0f, 700.0f});
  const std::vector<std::string> prompts{"open the drawer", "close the sliding door"};
  const Tensor<float> want = net.forward(x, t, net.encode_text(prompts), bx).value().clone();
  expect_same_from_every_thread(want, [&](bool with_grad) {
    if (with_grad) return net.forward(x, t, net.encode_text(prompts), bx).value().clone();
    fec::autograd::NoGradGuard no_grad;
    return net.forward(x, t, net.encode_text(prompts), bx).value().clone();
  });
}

}  // namespace FEC_TEST_UNIT

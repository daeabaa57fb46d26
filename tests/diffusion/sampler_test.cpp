// tests/diffusion/sampler_test.cpp: diffusion::sample_latents (sampler.hpp): a tiny overfit
// whose trained sampler reproduces its clip better than the twin and first-frame baselines,
// bitwise reproducible sampling, guidance, and the refusals. Tiny sizes, one thread.
#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include "fec/diffusion/sampler.hpp"
#include "fec/diffusion/trainer.hpp"
#include "diffusion/tiny_video_unet.hpp"
#include "support/expect_error.hpp"
#include "support/threads.hpp"

namespace FEC_TEST_UNIT {

using fec::Generator;
using fec::index_t;
using fec::ShapeError;
using fec::Tensor;
using fec::ValueError;
using fec::diffusion::DiffusionTrainer;
using fec::diffusion::LatentBatch;
using fec::diffusion::sample_latents;
using fec::diffusion::SamplerOptions;
using fec::diffusion::VideoUNet;
using fec::diffusion::VideoUNetOptions;
using fec::testing::throws_with;
using fec::testing::tiny_video_unet;



double mse(const Tensor<float>& a, const Tensor<float>& b) {
  double s = 0;
  for (index_t i = 0; i < a.numel(); ++i) s += (double(a.data()[i]) - b.data()[i]) * (double(a.data()[i]) - b.data()[i]);
  return s / double(a.numel());
}

// One clip [1, 2, 4, 8, 8]: a static scene (what the twin shows) plus a blob moving across it
// (the "robot", absent from the twin).
struct Clip {
  Tensor<float> x0, first, twin;
};
Clip make_clip() {
  Clip c{Tensor<float>::empty({1, 2, 4, 8, 8}), Tensor<float>::empty({1, 2, 8, 8}),
         Tensor<float>::empty({1, 2, 4, 8, 8})};
  for (index_t ch = 0; ch < 2; ++ch)
    for (index_t f = 0; f < 4; ++f)
      for (index_t i = 0; i < 8; ++i)
        for (index_t j = 0; j < 8; ++j) {
          const double scene = 0.4 * std::sin(0.7 * i + 0.3 * j + ch) - 0.2;
          const double d = std::hypot(i - 2.0 - f, j - 3.0 - 0.5 * ch);
          const index_t k = ((ch * 4 + f) * 8 + i) * 8 + j;
          c.twin.data()[k] = static_cast<float>(scene);
          c.x0.data()[k] = static_cast<float>(scene + 1.5 * std::exp(-d * d / 3.0));
        }
  for (index_t ch = 0; ch < 2; ++ch) std::copy_n(c.x0.data() + ch * 4 * 64, 64, c.first.data() + ch * 64);
  return c;
}

TEST(Sampler, TrainedOnOneClipReproducesItBetterThanTheTwinAndFirstFrameBaselines) {
  fec::testing::with_threads(1, [&] {
    const Clip clip = make_clip();
    Generator init(21), gen(22);
    VideoUNet<float> net(tiny_video_unet(), init);
    DiffusionTrainer<float> trainer(net, {.adamw = {.lr = 2e-3, .weight_decay = 0}, .ema = {.decay = 0.99, .warmup = true}});
    const LatentBatch<float> batch{clip.x0, clip.first, clip.twin, {"open the drawer"}};
    const auto start = std::chrono::steady_clock::now();
    const auto res = trainer.train([&](std::int64_t, Generator&) { return batch; }, gen,
                                   {.steps = 400, .progress = false});
    const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    Generator sg(5);
    const Tensor<float> out = sample_latents(net, clip.first, clip.twin, {"open the drawer"}, sg);
    trainer.ema().apply_to();
    Generator sg2(5);
    const Tensor<float> out_ema = sample_latents(net, clip.first, clip.twin, {"open the drawer"}, sg2);
    trainer.ema().restore();
    Tensor<float> repeated = Tensor<float>::empty(clip.x0.shape());
    for (index_t ch = 0; ch < 2; ++ch)
      for (index_t f = 0; f < 4; ++f) std::copy_n(clip.first.data() + ch * 64, 64, repeated.data() + (ch * 4 + f) * 64);
    const double m = mse(out, clip.x0), m_ema = mse(out_ema, clip.x0), m_twin = mse(clip.twin, clip.x0),
                 m_first = mse(repeated, clip.x0);
    std::printf("overfit: %lld steps %.2f s, last loss %.4f; clip MSE sampled %.4f, EMA %.4f, twin %.4f, "
                "first frame repeated %.4f\n",
                static_cast<long long>(res.steps_taken), seconds, res.last_loss, m, m_ema, m_twin, m_first);
    EXPECT_LT(m, 0.5 * m_twin);
    EXPECT_LT(m, 0.5 * m_first);
    EXPECT_LT(m_ema, m_twin);
  });
}

TEST(Sampler, TheSameSeedGivesTheSameBitsAndAnotherSeedAnotherClip) {
  fec::testing::with_threads(1, [&] {
    const Clip clip = make_clip();
    Generator init(3);
    VideoUNet<float> net(tiny_video_unet(), init);
    auto run = [&](std::uint64_t seed, const SamplerOptions& so) {
      Generator g(seed);
      return sample_latents(net, clip.first, clip.twin, {"open the drawer"}, g, so);
    };
    for (const SamplerOptions& so : {SamplerOptions{}, SamplerOptions{.steps = 5, .guidance_scale = 3.0},
                                     SamplerOptions{.steps = 4, .eta = 0.5}}) {
      const Tensor<float> a = run(1, so);
      EXPECT_EQ(a.shape(), clip.x0.shape());
      for (float x : a.span()) ASSERT_TRUE(std::isfinite(x));
      EXPECT_TRUE(fec::bitwise_equal(a, run(1, so))) << so.steps;
      EXPECT_FALSE(fec::bitwise_equal(a, run(2, so))) << so.steps;
    }
    // Guidance above 1 runs the null-prompt pass and changes the result.
    EXPECT_FALSE(fec::bitwise_equal(run(1, {.steps = 5}), run(1, {.steps = 5, .guidance_scale = 3.0})));
    // A backbone-only model samples from `frames`.
    VideoUNet<float> alone(tiny_video_unet(false), init);
    Generator g(1);
    const Tensor<float> b = sample_latents(alone, clip.first, Tensor<float>(), {"open the drawer"}, g,
                                           {.steps = 3, .frames = 3});
    EXPECT_EQ(b.shape(), fec::Shape({1, 2, 3, 8, 8}));
  });
}

TEST(Sampler, RefusesBadArgumentsBeforeDrawing) {
  const Clip clip = make_clip();
  Generator init(3), gen(8);
  VideoUNet<float> net(tiny_video_unet(), init);
  const Generator before = gen;
  auto call = [&](const Tensor<float>& first, const Tensor<float>& twin, const SamplerOptions& so,
                  std::vector<std::string> prompts = {"open the drawer"}) {
    return [&, first, twin, so, prompts] { sample_latents(net, first, twin, prompts, gen, so); };
  };
  EXPECT_TRUE(throws_with<ValueError>(call(clip.first, clip.twin, {.steps = 1001}),
                                      {"sample_latents()", "steps must be in [1, 1000]", "got 1001"}));
  EXPECT_TRUE(throws_with<ValueError>(call(clip.first, clip.twin, {.steps = 0}), {"got 0"}));
  EXPECT_TRUE(throws_with<ValueError>(call(clip.first, clip.twin, {.guidance_scale = 0.5}),
                                      {"guidance scale must be finite and >= 1, got 0.5"}));
  EXPECT_TRUE(throws_with<ValueError>(call(clip.first, clip.twin, {.guidance_scale = std::nan("")}),
                                      {"guidance scale"}));
  EXPECT_TRUE(throws_with<ValueError>(call(clip.first, clip.twin, {.eta = 2}), {"eta must be in [0, 1], got 2"}));
  EXPECT_TRUE(throws_with<ShapeError>(call(Tensor<float>::zeros({1, 3, 8, 8}), clip.twin, {}),
                                      {"latent_channels=2", "[1, 3, 8, 8]"}));
  EXPECT_TRUE(throws_with<ShapeError>(call(clip.first, Tensor<float>::zeros({1, 2, 4, 8, 4}), {}),
                                      {"twin latent must be [1, 2, T, 8, 8]", "[1, 2, 4, 8, 4]"}));
  EXPECT_TRUE(throws_with<ShapeError>(call(clip.first, Tensor<float>(), {}), {"twin latent", "none"}));
  EXPECT_TRUE(throws_with<ShapeError>(call(clip.first, clip.twin, {.frames = 3}),
                                      {"frames=3 but the twin latent has T=4"}));
  EXPECT_TRUE(throws_with<ShapeError>(call(Tensor<float>::zeros({1, 2, 5, 8}), Tensor<float>::zeros({1, 2, 4, 5, 8}), {}),
                                      {"divisible by 2", "h=5"}));
  EXPECT_TRUE(throws_with<ValueError>(call(clip.first, clip.twin, {}, {"a", "b"}), {"2 prompts for a batch of 1"}));
  VideoUNet<float> alone(tiny_video_unet(false), init);
  EXPECT_TRUE(throws_with<ValueError>([&] { sample_latents(alone, clip.first, clip.twin, {"a"}, gen); },
                                      {"no context branch"}));
  EXPECT_TRUE(throws_with<ValueError>([&] { sample_latents(alone, clip.first, Tensor<float>(), {"a"}, gen); },
                                      {"frames must be >= 1 without a twin latent, got 0"}));
  Generator g2 = before;
  EXPECT_EQ(gen(), g2());
}

}  // namespace FEC_TEST_UNIT

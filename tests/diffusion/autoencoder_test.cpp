// tests/diffusion/autoencoder_test.cpp: fec/diffusion/autoencoder.hpp and autoencoder_trainer.hpp:
// latent shapes for 4x and 8x compression, the state-dict names, refused input, the KL term
// and the posterior sample against hand computations, the video helpers against per-frame
// calls, the fitted scaling factor, a safetensors round trip, a tiny fit, and a resumed
// training run that repeats the uninterrupted one bit for bit.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <limits>
#include <string>
#include <vector>

#include "fec/diffusion/autoencoder.hpp"
#include "fec/diffusion/autoencoder_trainer.hpp"
#include "fec/core/parallel.hpp"
#include "fec/io/state_dict.hpp"
#include "support/expect_error.hpp"

namespace FEC_TEST_UNIT {

using fec::Generator;
using fec::index_t;
using fec::Shape;
using fec::ShapeError;
using fec::Tensor;
using fec::ValueError;
using fec::Var;
using fec::testing::throws_with;
using namespace fec::diffusion;

LatentAutoencoderOptions small(bool kl = false) {
  return {.base_channels = 8, .channel_mult = {1, 2, 2}, .latent_channels = 4, .groups = 4, .kl = kl};
}

Tensor<float> frames(index_t n, index_t h, index_t w, std::uint64_t seed) {
  Generator g(seed);
  return fec::rand_uniform<float>({n, 3, h, w}, g);
}

/// Smooth, image-like frames: a coloured gradient with a bright square at a per-frame place.
Tensor<float> toy_frames(index_t n, index_t s) {
  Tensor<float> t = Tensor<float>::empty({n, 3, s, s});
  for (index_t i = 0; i < n; ++i)
    for (index_t c = 0; c < 3; ++c)
      for (index_t y = 0; y < s; ++y)
        for (index_t x = 0; x < s; ++x) {
          const bool in_square = x >= i && x < i + s / 4 && y >= s / 4 && y < s / 2;
          const float base = 0.2f + 0.6f * float(c == 0 ? x : c == 1 ? y : x + y) / float(c == 2 ? 2 * s : s);
          t.data()[((i * 3 + c) * s + y) * s + x] = in_square ? 0.9f : base;
        }
  return t;
}


TEST(LatentAutoencoder, ShapesFor4xAnd8x) {
  Generator gen(1);
  LatentAutoencoder<float> ae(small(), gen);
  EXPECT_EQ(ae.factor(), 4);
  const Var<float> x(frames(2, 16, 24, 2));
  const Var<float> z = ae.encode_mean(x);
  EXPECT_EQ(z.shape(), Shape({2, 4, 4, 6}));
  EXPECT_EQ(ae.decode(z).shape(), Shape({2, 3, 16, 24}));
  EXPECT_FALSE(ae.encode(x).has_variance());

  LatentAutoencoderOptions o = small(true);
  o.downsample_levels = 3;
  o.channel_mult = {1, 1, 2, 2};
  o.latent_channels = 8;
  LatentAutoencoder<float> kl(o, gen);
  EXPECT_EQ(kl.factor(), 8);
  const LatentDistribution<float> q = kl.encode(Var<float>(frames(1, 16, 16, 3)));
  ASSERT_TRUE(q.has_variance());
  EXPECT_EQ(q.mean.shape(), Shape({1, 8, 2, 2}));
  EXPECT_EQ(q.logvar.shape(), Shape({1, 8, 2, 2}));
  EXPECT_EQ(kl.decode(q.mean).shape(), Shape({1, 3, 16, 16}));
}

TEST(LatentAutoencoder, StateDictNames) {
  Generator gen(1);
  LatentAutoencoderOptions o = small(true);
  o.downsample_levels = 1;
  o.channel_mult = {1, 2};
  LatentAutoencoder<float> ae(o, gen);
  std::vector<std::string> names;
  for (const auto& [name, t] : fec::nn::state_dict<float>(ae)) names.push_back(name);
  std::vector<std::string> expected;
  auto block = [&](const std::string& p) {
    for (const char* part : {"norm1", "conv1", "norm2", "conv2"})
      for (const char* leaf : {"weight", "bias"}) expected.push_back(p + "." + part + "." + leaf);
  };
  auto layer = [&](const std::string& p) {
    expected.push_back(p + ".weight");
    expected.push_back(p + ".bias");
  };
  layer("encoder.conv_in");
  block("encoder.down_blocks.0.resnets.0");
  layer("encoder.down_blocks.0.downsamplers.0.conv");
  block("encoder.down_blocks.1.resnets.0");
  block("encoder.mid_block.resnets.0");
  block("encoder.mid_block.resnets.1");
  layer("encoder.conv_norm_out");
  layer("encoder.conv_out");
  layer("decoder.conv_in");
  block("decoder.mid_block.resnets.0");
  block("decoder.mid_block.resnets.1");
  block("decoder.up_blocks.0.resnets.0");
  layer("decoder.up_blocks.0.upsamplers.0.conv");
  block("decoder.up_blocks.1.resnets.0");
  layer("decoder.conv_norm_out");
  layer("decoder.conv_out");
  expected.push_back("scaling_factor");
  std::sort(expected.begin(), expected.end());
  EXPECT_EQ(names, expected);  // state_dict is a sorted map
  // The KL encoder predicts mean and log-variance: twice the latent channels.
  const auto dict = fec::nn::state_dict<float>(ae);
  EXPECT_EQ(dict.at("encoder.conv_out.weight").shape(), Shape({8, 16, 3, 3}));
  EXPECT_EQ(dict.at("decoder.conv_in.weight").shape(), Shape({16, 4, 3, 3}));
  EXPECT_EQ(dict.at("encoder.down_blocks.0.downsamplers.0.conv.weight").shape(), Shape({16, 8, 3, 3}));
  EXPECT_EQ(dict.at("decoder.up_blocks.0.upsamplers.0.conv.weight").shape(), Shape({8, 16, 3, 3}));
  EXPECT_EQ(dict.at("scaling_factor").shape(), Shape({}));
}

TEST(LatentAutoencoder, RefusesBadInputNamingTheValues) {
  Generator gen(1);
  LatentAutoencoder<float> ae(small(), gen);
  EXPECT_TRUE(throws_with<ShapeError>([&] { ae.encode(Var<float>(frames(1, 18, 16, 0))); },
                                      {"encode()", "multiples of 4", "[1, 3, 18, 16]"}));
  EXPECT_TRUE(throws_with<ShapeError>([&] { ae.encode(Var<float>(frames(1, 16, 14, 0))); }, {"[1, 3, 16, 14]"}));
  EXPECT_TRUE(throws_with<ShapeError>([&] { ae.encode(Var<float>(Tensor<float>::zeros({1, 4, 16, 16}))); },
                                      {"expected frames [N, 3, H, W]", "[1, 4, 16, 16]"}));
  EXPECT_TRUE(throws_with<ShapeError>([&] { ae.decode(Var<float>(Tensor<float>::zeros({1, 8, 4, 4}))); },
                                      {"decode()", "[N, 4, h, w]", "[1, 8, 4, 4]"}));
  EXPECT_TRUE(throws_with<ShapeError>([&] { ae.encode_video(Var<float>(Tensor<float>::zeros({1, 3, 16, 16}))); },
                                      {"encode_video()", "[1, 3, 16, 16]"}));
  EXPECT_TRUE(throws_with<ShapeError>(
      [&] { ae.decode_video(Var<float>(Tensor<float>::zeros({1, 3, 2, 4, 4}))); }, {"decode_video()", "[1, 3, 2, 4, 4]"}));
  EXPECT_TRUE(throws_with<ValueError>([&] { ae.set_scaling_factor(0.0f); }, {"set_scaling_factor()", "got 0"}));
  EXPECT_EQ(ae.scaling_factor(), 1.0f);  // the refused value was not stored

  LatentAutoencoderOptions o = small();
  o.channel_mult = {1, 2};
  EXPECT_TRUE(throws_with<ValueError>([&] { LatentAutoencoder<float>(o, gen); }, {"downsample_levels + 1 = 3", "got 2"}));
  o = small();
  o.groups = 3;
  EXPECT_TRUE(throws_with<ValueError>([&] { LatentAutoencoder<float>(o, gen); }, {"groups=3", "got 8"}));
  o = small();
  o.latent_channels = 0;
  EXPECT_TRUE(throws_with<ValueError>([&] { LatentAutoencoder<float>(o, gen); }, {"latent_channels"}));
}

TEST(LatentDistribution, KlAndSampleMatchHandComputation) {
  // Two samples of one latent value each: mean {0.5, -1}, logvar {0, ln 2}.
  LatentDistribution<float> q{Var<float>(Tensor<float>::from({2, 1, 1, 1}, {0.5f, -1.0f})),
                              Var<float>(Tensor<float>::from({2, 1, 1, 1}, {0.0f, std::log(2.0f)}))};
  // 0.5 * [(0.25 + 1 - 1 - 0) + (1 + 2 - 1 - ln 2)] / 2 samples
  const double expected = 0.5 * ((0.25) + (2.0 - std::log(2.0))) / 2.0;
  EXPECT_NEAR(q.kl().item(), expected, 1e-6);
  // A standard normal posterior has KL 0.
  LatentDistribution<float> prior{Var<float>(Tensor<float>::zeros({3, 2, 2, 2})),
                                  Var<float>(Tensor<float>::zeros({3, 2, 2, 2}))};
  EXPECT_EQ(prior.kl().item(), 0.0f);
  // sample = mean + exp(logvar / 2) eps with eps drawn from the generator passed in.
  Generator g1(7), g2(7);
  const Tensor<float> s = q.sample(g1).value();
  const Tensor<float> eps = fec::randn<float>({2, 1, 1, 1}, g2);
  EXPECT_NEAR(s.data()[0], 0.5f + eps.data()[0], 1e-6);
  EXPECT_NEAR(s.data()[1], -1.0f + std::sqrt(2.0f) * eps.data()[1], 1e-6);
  // Without a variance, the sample is the mean and the KL 0, and nothing is drawn.
  LatentDistribution<float> det{q.mean, {}};
  Generator g3(7);
  EXPECT_TRUE(fec::bitwise_equal(det.sample(g3).value(), q.mean.value()));
  EXPECT_EQ(g3(), Generator(7)());
  EXPECT_EQ(det.kl().item(), 0.0f);
}

TEST(LatentAutoencoder, KlGradientReachesTheEncoder) {
  // The KL term alone must push gradients into the encoder's last conv (mean and logvar rows).
  Generator gen(3);
  LatentAutoencoder<float> ae(small(true), gen);
  ae.encode(Var<float>(frames(2, 8, 8, 4))).kl().backward();
  const auto params = fec::nn::named_parameters<float>(ae);
  for (const auto& [name, p] : params)
    if (name == "encoder.conv_out.weight") {
      ASSERT_TRUE(p.grad().defined());
      double norm = 0;
      for (index_t i = 0; i < p.grad().numel(); ++i) norm += std::abs(p.grad().data()[i]);
      EXPECT_GT(norm, 0.0);
    }
}

TEST(LatentAutoencoder, VideoHelpersAreFrameByFrame) {
  Generator gen(5);
  LatentAutoencoder<float> ae(small(), gen);
  ae.set_scaling_factor(0.5f);
  fec::NoGradGuard no_grad;
  // video [N=1, 3, T=2, 8, 8]; frame t of it is frames_t [1, 3, 8, 8].
  const Tensor<float> f0 = frames(1, 8, 8, 10), f1 = frames(1, 8, 8, 11);
  Tensor<float> video = Tensor<float>::empty({1, 3, 2, 8, 8});
  for (index_t c = 0; c < 3; ++c)
    for (index_t p = 0; p < 64; ++p) {
      video.data()[(c * 2 + 0) * 64 + p] = f0.data()[c * 64 + p];
      video.data()[(c * 2 + 1) * 64 + p] = f1.data()[c * 64 + p];
    }
  const Tensor<float> z = ae.encode_video(Var<float>(video)).value();
  ASSERT_EQ(z.shape(), Shape({1, 4, 2, 2, 2}));
  const Tensor<float> z0 = ae.encode_mean(Var<float>(f0)).value(), z1 = ae.encode_mean(Var<float>(f1)).value();
  for (index_t c = 0; c < 4; ++c)
    for (index_t p = 0; p < 4; ++p) {
      EXPECT_FLOAT_EQ(z.data()[(c * 2 + 0) * 4 + p], 0.5f * z0.data()[c * 4 + p]);
      EXPECT_FLOAT_EQ(z.data()[(c * 2 + 1) * 4 + p], 0.5f * z1.data()[c * 4 + p]);
    }
  // decode_video divides by the scaling factor again: frame 1 decodes as decode(z1).
  const Tensor<float> v = ae.decode_video(Var<float>(z)).value();
  ASSERT_EQ(v.shape(), Shape({1, 3, 2, 8, 8}));
  const Tensor<float> d1 = ae.decode(Var<float>(z1)).value();
  for (index_t c = 0; c < 3; ++c)
    for (index_t p = 0; p < 64; ++p) EXPECT_NEAR(v.data()[(c * 2 + 1) * 64 + p], d1.data()[c * 64 + p], 1e-5);
}

TEST(LatentAutoencoder, ScalingFactorGivesUnitVarianceLatents) {
  Generator gen(6);
  LatentAutoencoder<float> ae(small(), gen);
  const Tensor<float> x = frames(5, 8, 8, 12);
  const float s = fit_scaling_factor(ae, x, /*batch=*/2);
  EXPECT_EQ(ae.scaling_factor(), s);
  fec::NoGradGuard no_grad;
  const Tensor<float> z = ae.encode_mean(Var<float>(x)).value();
  double m = 0, m2 = 0;
  for (index_t i = 0; i < z.numel(); ++i) m += s * z.data()[i];
  m /= double(z.numel());
  for (index_t i = 0; i < z.numel(); ++i) m2 += (s * z.data()[i] - m) * (s * z.data()[i] - m);
  EXPECT_NEAR(m2 / double(z.numel() - 1), 1.0, 1e-4);
}

TEST(LatentAutoencoder, SafetensorsRoundTrip) {
  Generator g1(8), g2(9);
  LatentAutoencoder<float> a(small(true), g1), b(small(true), g2);
  a.set_scaling_factor(0.25f);
  const auto path = std::filesystem::temp_directory_path() / "fec_autoencoder_roundtrip.safetensors";
  fec::io::save_state_dict<float>(path, a);
  fec::io::load_state_dict<float>(path, b);
  std::filesystem::remove(path);
  EXPECT_EQ(b.scaling_factor(), 0.25f);
  fec::NoGradGuard no_grad;
  const Var<float> x(frames(1, 8, 8, 13));
  EXPECT_TRUE(fec::bitwise_equal(a.reconstruct(x).value(), b.reconstruct(x).value()));
}

/// Runs the enclosing test on one thread and restores the setting after. The fit's tensors are
/// tiny; on the shared 2-core development machine, with other jobs running, the 2-thread run
/// of the tiny fit took 44 s against 3.5 s on one (results are the same for any thread count).
struct OneThread {
  int previous = fec::num_threads();
  OneThread() { fec::set_num_threads(1); }
  ~OneThread() { fec::set_num_threads(previous); }
};

TEST(AutoencoderTrainer, TinyFitReducesReconstructionError) {
  OneThread one;
  Generator gen(21);
  LatentAutoencoder<float> ae(small(), gen);
  const Tensor<float> x = toy_frames(8, 16);
  const double before = reconstruction_metrics(ae, x).mse;
  const AutoencoderTrainResult r =
      train_autoencoder(ae, x, {.steps = 300, .batch_size = 8, .lr = 3e-3, .warmup_steps = 10, .progress = false}, gen);
  const ReconstructionMetrics after = reconstruction_metrics(ae, x);
  EXPECT_EQ(r.steps, 300);
  // Measured with this seed (GCC, x86-64): 0.0599 before, 0.00170 after (PSNR 27.7 dB); an
  // earlier 150-step run stalled at 0.0107 (the square not yet learnt), which these bounds reject.
  EXPECT_GT(before, 0.03);
  EXPECT_LT(after.mse, 0.004);
  EXPECT_GT(after.psnr, 24.0);
}

TEST(AutoencoderTrainer, ResumeRepeatsTheUninterruptedRun) {
  OneThread one;
  // KL sampling, EMA and a cosine schedule: everything a resumed run must restore.
  const Tensor<float> x = toy_frames(6, 8);
  const auto ckpt = std::filesystem::temp_directory_path() / "fec_autoencoder_resume.safetensors";
  std::filesystem::remove(ckpt);
  const AutoencoderTrainOptions o{.steps = 8, .batch_size = 4, .warmup_steps = 2, .ema_decay = 0.9, .progress = false};
  const LatentAutoencoderOptions mo = small(true);
  Generator g1(30);
  LatentAutoencoder<float> straight(mo, g1);
  train_autoencoder(straight, x, o, g1);

  // Interrupted after step 5 (the checkpoint of step 5 is the last written) ...
  AutoencoderTrainOptions part = o;
  part.checkpoint = ckpt;
  part.checkpoint_every = 5;
  part.stop_after = 5;
  Generator g2(30);
  LatentAutoencoder<float> first(mo, g2);
  EXPECT_EQ(train_autoencoder(first, x, part, g2).steps, 5);
  // ... and resumed into a model and generator that start elsewhere.
  part.stop_after = 0;
  part.resume = true;
  Generator g3(99);
  LatentAutoencoder<float> resumed(mo, g3);
  const AutoencoderTrainResult r = train_autoencoder(resumed, x, part, g3);
  std::filesystem::remove(ckpt);
  EXPECT_EQ(r.start_step, 5);
  EXPECT_EQ(r.steps, 8);
  const auto a = fec::nn::state_dict<float>(straight), b = fec::nn::state_dict<float>(resumed);
  for (const auto& [name, t] : a) EXPECT_TRUE(fec::bitwise_equal(t, b.at(name))) << name;
  // A run that was not resumed differs (the comparison can fail).
  EXPECT_FALSE(fec::bitwise_equal(a.at("decoder.conv_out.weight"), fec::nn::state_dict<float>(first).at("decoder.conv_out.weight")));
}

TEST(AutoencoderTrainer, NonFiniteLossStopsNamingTheStepOrIsSkipped) {
  OneThread one;
  Tensor<float> x = toy_frames(4, 8);
  x.data()[x.numel() - 1] = std::numeric_limits<float>::quiet_NaN();  // the last frame holds a NaN
  x.mark_modified();
  // Whole-set batches: step 1 sees the NaN. The error names the step and a parameter, and the
  // weights are those from before the step.
  Generator g(5);
  LatentAutoencoder<float> ae(small(), g);
  const auto before = fec::nn::state_dict<float>(ae);
  EXPECT_TRUE(throws_with<ValueError>(
      [&] { train_autoencoder(ae, x, {.steps = 3, .batch_size = 4, .warmup_steps = 0, .progress = false}, g); },
      {"train_autoencoder()", "step 1", "non-finite loss", "non-finite gradient of parameter '",
       "skip_non_finite"}));
  for (const auto& [name, t] : fec::nn::state_dict<float>(ae)) EXPECT_TRUE(fec::bitwise_equal(t, before.at(name))) << name;
  // Skipping: batches of 2 over a permutation of 4 frames, so half the batches hold the NaN
  // frame; those are skipped and counted, the others train, and the weights stay finite.
  Generator g2(5);
  LatentAutoencoder<float> ae2(small(), g2);
  const AutoencoderTrainResult r = train_autoencoder(
      ae2, x, {.steps = 8, .batch_size = 2, .warmup_steps = 0, .skip_non_finite = true, .progress = false}, g2);
  EXPECT_EQ(r.steps, 8);
  EXPECT_EQ(r.skipped, 4);
  EXPECT_TRUE(std::isfinite(r.final_loss));
  bool changed = false;
  for (const auto& [name, t] : fec::nn::state_dict<float>(ae2)) {
    for (float v : t.span()) EXPECT_TRUE(std::isfinite(v)) << name;
    changed = changed || !fec::bitwise_equal(t, before.at(name));
  }
  EXPECT_TRUE(changed);
}

TEST(AutoencoderTrainer, RefusesBadOptions) {
  Generator gen(1);
  LatentAutoencoder<float> ae(small(), gen);
  EXPECT_TRUE(throws_with<ShapeError>([&] { train_autoencoder(ae, frames(2, 10, 8, 0), {.steps = 1, .warmup_steps = 0}, gen); },
                                      {"train_autoencoder()", "multiples of 4", "[2, 3, 10, 8]"}));
  EXPECT_TRUE(throws_with<ValueError>([&] { train_autoencoder(ae, frames(2, 8, 8, 0), {.steps = 0}, gen); },
                                      {"steps and batch_size", "got 0"}));
  EXPECT_TRUE(throws_with<ValueError>([&] { train_autoencoder(ae, frames(2, 8, 8, 0), {.steps = 2, .warmup_steps = 0, .resume = true}, gen); },
                                      {"resume needs a checkpoint path"}));
}

}  // namespace FEC_TEST_UNIT

// tests/diffusion/trainer_test.cpp: diffusion::DiffusionTrainer (trainer.hpp): bitwise resume
// from a checkpoint, the x0-weighted loss against the v loss, the dropouts, the non-finite
// guard both ways, and the refusals. Tiny sizes, one thread.
#include <gtest/gtest.h>

#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <limits>
#include <string>
#include <vector>

#include "fec/diffusion/trainer.hpp"
#include "fec/nn/module.hpp"
#include "diffusion/tiny_video_unet.hpp"
#include "support/expect_error.hpp"
#include "support/threads.hpp"

namespace FEC_TEST_UNIT {

using fec::Generator;
using fec::index_t;
using fec::Shape;
using fec::ShapeError;
using fec::Tensor;
using fec::ValueError;
using fec::diffusion::DiffusionLoss;
using fec::diffusion::DiffusionTrainer;
using fec::diffusion::DiffusionTrainerOptions;
using fec::diffusion::LatentBatch;
using fec::diffusion::VideoUNet;
using fec::diffusion::VideoUNetOptions;
using fec::testing::throws_with;
using fec::testing::tiny_video_unet;


LatentBatch<float> random_batch(Generator& g, index_t n = 2, bool twin = true) {
  LatentBatch<float> b;
  b.target = fec::randn<float>({n, 2, 3, 4, 4}, g);
  b.first = fec::randn<float>({n, 2, 4, 4}, g);
  if (twin) b.twin = fec::randn<float>({n, 2, 3, 4, 4}, g);
  for (index_t i = 0; i < n; ++i) b.prompts.push_back(i % 2 ? "close the drawer" : "open the drawer");
  return b;
}


bool same_params(const VideoUNet<float>& a, const VideoUNet<float>& b) {
  const auto pa = fec::nn::parameters<float>(a), pb = fec::nn::parameters<float>(b);
  if (pa.size() != pb.size()) return false;
  for (std::size_t i = 0; i < pa.size(); ++i)
    if (!fec::bitwise_equal(pa[i].value(), pb[i].value())) return false;
  return true;
}

std::vector<Tensor<float>> snapshot(const VideoUNet<float>& m) {
  std::vector<Tensor<float>> out;
  for (const auto& p : fec::nn::parameters<float>(m)) out.push_back(p.value().clone());
  return out;
}

bool unchanged(const VideoUNet<float>& m, const std::vector<Tensor<float>>& snap) {
  const auto p = fec::nn::parameters<float>(m);
  for (std::size_t i = 0; i < p.size(); ++i)
    if (!fec::bitwise_equal(p[i].value(), snap[i])) return false;
  return true;
}

std::filesystem::path temp_path(const std::string& name) {
  return std::filesystem::temp_directory_path() / ("fec_dtrain_" + std::to_string(::getpid()) + "_" + name);
}

// The batch for a step, from the training generator only: what resume needs of a source.
LatentBatch<float> source(std::int64_t, Generator& g) { return random_batch(g); }

TEST(DiffusionTrainer, ResumeFromACheckpointReproducesTheUninterruptedRunBitwise) {
  fec::testing::with_threads(1, [&] {
    const DiffusionTrainerOptions opt{.adamw = {.lr = 1e-3}, .ema = {.decay = 0.9}};
    // Uninterrupted: 6 steps.
    Generator init(1), gen_a(7);
    VideoUNet<float> net_a(tiny_video_unet(), init);
    DiffusionTrainer<float> a(net_a, opt);
    const auto res = a.train(source, gen_a, {.steps = 6, .progress = false});
    EXPECT_EQ(res.steps_taken, 6);
    EXPECT_TRUE(std::isfinite(res.mean_loss));
    // Interrupted: 3 steps, checkpoint, then a new model (other initial weights), trainer and
    // generator (other seed) load it and run to 6.
    const auto path = temp_path("resume.ckpt");
    {
      Generator init_b(1), gen_b(7);
      VideoUNet<float> net_b(tiny_video_unet(), init_b);
      DiffusionTrainer<float> b(net_b, opt);
      b.train(source, gen_b, {.steps = 3, .checkpoint = path, .checkpoint_every = 2, .progress = false});
    }
    Generator init_c(99), gen_c(12345);
    VideoUNet<float> net_c(tiny_video_unet(), init_c);
    DiffusionTrainer<float> c(net_c, opt);
    EXPECT_FALSE(same_params(net_a, net_c));
    {  // A checkpoint that does not fit (a model without the branch) changes nothing.
      Generator init_d(4), gen_d(8);
      VideoUNet<float> net_d(tiny_video_unet(false), init_d);
      DiffusionTrainer<float> d(net_d, opt);
      const auto snap = snapshot(net_d);
      EXPECT_THROW(d.load_checkpoint(path, gen_d), ValueError);
      EXPECT_TRUE(unchanged(net_d, snap));
      EXPECT_EQ(d.step_count(), 0);
      Generator fresh(8);
      EXPECT_EQ(gen_d(), fresh());
    }
    c.load_checkpoint(path, gen_c);
    EXPECT_EQ(c.step_count(), 3);
    EXPECT_EQ(c.ema().num_updates(), 3);
    c.train(source, gen_c, {.steps = 6, .progress = false});
    std::filesystem::remove(path);
    EXPECT_EQ(c.step_count(), 6);
    EXPECT_TRUE(same_params(net_a, net_c));
    ASSERT_EQ(a.ema().shadow().size(), c.ema().shadow().size());
    for (std::size_t i = 0; i < a.ema().shadow().size(); ++i)
      ASSERT_TRUE(fec::bitwise_equal(a.ema().shadow()[i], c.ema().shadow()[i])) << "EMA shadow " << i;
    const auto oa = a.optimizer().state_dict(), oc = c.optimizer().state_dict();
    ASSERT_EQ(oa.size(), oc.size());
    for (const auto& [key, value] : oa) ASSERT_TRUE(fec::bitwise_equal(value, oc.at(key))) << key;
    EXPECT_EQ(gen_a(), gen_c());  // the generator resumed too
    // The EMA moved away from the weights (decay 0.9), so its check above is not the weights'.
    EXPECT_FALSE(fec::bitwise_equal(a.ema().shadow()[0], fec::nn::parameters<float>(net_a)[0].value()));
  });
}

TEST(DiffusionTrainer, X0WeightedLossEqualsTheVLossUnderVPredictionOnly) {
  fec::testing::with_threads(1, [&] {
    Generator data(3);
    const LatentBatch<float> batch = random_batch(data, 4);
    auto first_loss = [&](DiffusionLoss loss, fec::diffusion::PredictionType type) {
      Generator init(5), gen(6);
      VideoUNet<float> net(tiny_video_unet(), init);
      DiffusionTrainer<float> t(net, {.prediction_type = type, .loss = loss});
      return t.step(batch, gen).loss;
    };
    using fec::diffusion::PredictionType;
    const double v = first_loss(DiffusionLoss::target_mse, PredictionType::v_prediction);
    const double x0w = first_loss(DiffusionLoss::x0_weighted, PredictionType::v_prediction);
    EXPECT_NEAR(x0w, v, 1e-4 * v);  // w |x0_hat - x0|^2 = |v_hat - v|^2 (header comment)
    const double eps = first_loss(DiffusionLoss::target_mse, PredictionType::epsilon);
    const double eps_x0w = first_loss(DiffusionLoss::x0_weighted, PredictionType::epsilon);
    EXPECT_GT(std::abs(eps_x0w - eps), 0.01 * eps);  // 1/ab-weighted there, not equal
  });
}

TEST(DiffusionTrainer, DropoutsReplaceTheFirstFrameByZerosAndThePromptByTheNullPrompt) {
  fec::testing::with_threads(1, [&] {
    Generator data(3);
    const LatentBatch<float> batch = random_batch(data, 3);
    auto loss_of = [&](const LatentBatch<float>& b, double first_drop, double prompt_drop) {
      Generator init(5), gen(6);
      VideoUNet<float> net(tiny_video_unet(), init);
      DiffusionTrainer<float> t(net, {.first_frame_noise = false, .first_frame_dropout = first_drop,
                                      .prompt_dropout = prompt_drop});
      return t.step(b, gen).loss;
    };
    LatentBatch<float> zero_first = batch;
    zero_first.first = Tensor<float>::zeros(batch.first.shape());
    LatentBatch<float> empty_prompts = batch;
    for (auto& p : empty_prompts.prompts) p.clear();  // [null] under the default EmptyPrompt
    const double base = loss_of(batch, 0, 0);
    EXPECT_EQ(loss_of(batch, 1, 0), loss_of(zero_first, 0, 0));
    EXPECT_NE(loss_of(batch, 1, 0), base);
    EXPECT_EQ(loss_of(batch, 0, 1), loss_of(empty_prompts, 0, 0));
    EXPECT_NE(loss_of(batch, 0, 1), base);
  });
}

TEST(DiffusionTrainer, NonFiniteLossThrowsNamingStepAndParameterAndChangesNothing) {
  fec::testing::with_threads(1, [&] {
    Generator init(5), gen(6), data(3);
    VideoUNet<float> net(tiny_video_unet(), init);
    DiffusionTrainer<float> t(net, {});
    t.step(random_batch(data), gen);  // one good step first: the error must say step 2
    LatentBatch<float> bad = random_batch(data);
    bad.target.data()[5] = std::numeric_limits<float>::quiet_NaN();
    const auto snap = snapshot(net);
    const auto ema0 = t.ema().shadow()[0].clone();
    const Generator gen_before = gen;
    EXPECT_TRUE(throws_with<ValueError>([&] { t.step(bad, gen); },
                                        {"step 2", "non-finite loss", "non-finite gradient of parameter '",
                                         "skip_non_finite"}));
    EXPECT_TRUE(unchanged(net, snap));
    EXPECT_TRUE(fec::bitwise_equal(ema0, t.ema().shadow()[0]));
    EXPECT_EQ(t.step_count(), 1);
    Generator g2 = gen_before;
    EXPECT_EQ(gen(), g2());
  });
}

TEST(DiffusionTrainer, NonFiniteLossIsSkippedAndCountedWhenAsked) {
  fec::testing::with_threads(1, [&] {
    Generator init(5), gen(6), data(3);
    VideoUNet<float> net(tiny_video_unet(), init);
    DiffusionTrainer<float> t(net, {.first_frame_dropout = 0, .skip_non_finite = true});
    LatentBatch<float> bad = random_batch(data);
    bad.first.data()[0] = std::numeric_limits<float>::infinity();
    const auto snap = snapshot(net);
    const auto r = t.step(bad, gen);
    EXPECT_TRUE(r.skipped);
    EXPECT_FALSE(std::isfinite(r.loss));
    EXPECT_EQ(t.skipped(), 1);
    EXPECT_EQ(t.step_count(), 1);
    EXPECT_EQ(t.ema().num_updates(), 0);
    EXPECT_TRUE(unchanged(net, snap));
    const auto ok = t.step(random_batch(data), gen);  // training goes on
    EXPECT_FALSE(ok.skipped);
    EXPECT_TRUE(std::isfinite(ok.loss));
    EXPECT_FALSE(unchanged(net, snap));
    EXPECT_EQ(t.skipped(), 1);
  });
}

TEST(DiffusionTrainer, RefusesBadBatchesBeforeDrawingAnything) {
  Generator init(5), gen(6), data(3);
  VideoUNet<float> net(tiny_video_unet(), init);
  DiffusionTrainer<float> t(net, {});
  const Generator before = gen;
  auto with = [&](auto edit) {
    LatentBatch<float> b = random_batch(data);
    edit(b);
    return b;
  };
  EXPECT_TRUE(throws_with<ShapeError>(
      [&] { t.step(with([&](auto& b) { b.target = fec::randn<float>({2, 3, 3, 4, 4}, data); }), gen); },
      {"DiffusionTrainer::step()", "latent_channels=2", "[2, 3, 3, 4, 4]"}));
  EXPECT_TRUE(throws_with<ShapeError>(
      [&] { t.step(with([&](auto& b) { b.first = fec::randn<float>({2, 2, 4, 2}, data); }), gen); },
      {"first-frame latent must be [2, 2, 4, 4]", "[2, 2, 4, 2]"}));
  EXPECT_TRUE(throws_with<ShapeError>(
      [&] { t.step(with([&](auto& b) { b.twin = fec::randn<float>({2, 2, 5, 4, 4}, data); }), gen); },
      {"twin latent must be [2, 2, 3, 4, 4]", "[2, 2, 5, 4, 4]"}));
  EXPECT_TRUE(throws_with<ShapeError>([&] { t.step(with([&](auto& b) { b.twin = Tensor<float>(); }), gen); },
                                      {"twin latent", "none"}));
  EXPECT_TRUE(throws_with<ValueError>([&] { t.step(with([&](auto& b) { b.prompts.pop_back(); }), gen); },
                                      {"1 prompts for a batch of 2"}));
  EXPECT_TRUE(throws_with<ShapeError>(
      [&] {
        t.step(with([&](auto& b) {
                 b.target = fec::randn<float>({2, 2, 3, 3, 4}, data);
                 b.first = fec::randn<float>({2, 2, 3, 4}, data);
                 b.twin = fec::randn<float>({2, 2, 3, 3, 4}, data);
               }),
               gen);
      },
      {"divisible by 2", "h=3"}));
  VideoUNet<float> alone(tiny_video_unet(false), init);
  DiffusionTrainer<float> ta(alone, {});
  EXPECT_TRUE(throws_with<ValueError>([&] { ta.step(random_batch(data), gen); }, {"no context branch"}));
  Generator g2 = before;
  EXPECT_EQ(gen(), g2());
  EXPECT_EQ(t.step_count(), 0);
  EXPECT_TRUE(throws_with<ValueError>([&] { DiffusionTrainer<float> x(net, {.first_frame_dropout = 1.5}); },
                                      {"first_frame_dropout must be in [0, 1], got 1.5"}));
  EXPECT_TRUE(throws_with<ValueError>([&] { t.train(source, gen, {.steps = -1, .progress = false}); },
                                      {"steps=-1 is below the current step 0"}));
}

}  // namespace FEC_TEST_UNIT

// tests/policy/bc_test.cpp: policy::BCPolicy and the BC trainer on a tiny encoder: shapes and
// parameter names (a NoFuture model has no g input), the authors' loss against a hand
// computation, the arm's z-score statistics in the state dict, the dataset's history, future
// and chunk indexing, refused inputs, and a training run that fits two kinds of demonstration
// (bitwise the same for the same seed, best weights restored).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <vector>

#include "fec/encoders/conv_encoder.hpp"
#include "fec/policy/bc_trainer.hpp"
#include "support/expect_error.hpp"

namespace FEC_TEST_UNIT {

using fec::index_t;
using fec::Tensor;
using fec::Var;
using Encoder = fec::encoders::ConvEncoder<float>;
using Policy = fec::policy::BCPolicy<Encoder>;
using fec::testing::throws_with;

Encoder tiny_encoder(fec::Generator& gen) {
  return Encoder({.in_channels = 1, .width = 4, .depth = 2, .max_width = 8, .embedding_dim = 6, .groups = 0, .pool_size = 2},
                 gen);
}

fec::policy::BCPolicyOptions tiny_options(bool future = true) {
  fec::policy::BCPolicyOptions o;
  o.history = 2;
  o.proprio_dim = 3;
  o.use_future = future;
  o.future = {.frames = 4, .bins = 2, .cond_dim = 5, .layer_norm = true};
  o.num_tasks = 2;
  o.task_dim = 4;
  o.obs_dim = 8;
  o.hidden = {16, 12};
  o.chunk = 3;
  o.arm_dim = 2;
  return o;
}

Policy tiny_policy(std::uint64_t seed, bool future = true) {
  fec::Generator gen(seed);
  Encoder e = tiny_encoder(gen);
  return Policy(std::move(e), tiny_options(future), gen);
}

fec::policy::BCInput<float> tiny_input(const Policy& p, index_t n, fec::Generator& gen) {
  fec::policy::BCInput<float> in;
  in.frames = Var<float>(fec::randn<float>({n, 2, 1, 6}, gen));
  in.proprio = Var<float>(fec::randn<float>({n, 2, 3}, gen));
  if (p.options().use_future) in.g = p.future(Var<float>(fec::randn<float>({n, 4, 6}, gen)));
  in.tasks.assign(static_cast<std::size_t>(n), 1);
  return in;
}

TEST(BCPolicy, ShapesAndNames) {
  Policy p = tiny_policy(0);
  fec::Generator gen(1);
  const auto out = p.forward(tiny_input(p, 5, gen));
  EXPECT_EQ(out.features.shape(), fec::Shape({5, 12}));
  EXPECT_EQ(out.arm.shape(), fec::Shape({5, 3, 2}));
  EXPECT_EQ(out.gripper.shape(), fec::Shape({5, 3}));
  EXPECT_EQ(p.feature_dim(), 12);
  EXPECT_EQ(p.action_dim(), 3);
  const auto sd = fec::nn::state_dict<float>(p);
  EXPECT_TRUE(sd.count("future.proj.weight") && sd.count("future.norm.weight") && sd.count("action_mean") &&
              sd.count("action_std") && sd.count("encoder.head.weight") && sd.count("task.weight"));
  EXPECT_EQ(sd.at("obs_in.weight").shape(), fec::Shape({8, 2 * (6 + 3)}));
  EXPECT_EQ(sd.at("trunk.0.linear.weight").shape(), fec::Shape({16, 8 + 5 + 4}));

  Policy nf = tiny_policy(0, false);
  const auto nsd = fec::nn::state_dict<float>(nf);
  EXPECT_EQ(nsd.count("future.proj.weight"), 0u);
  EXPECT_EQ(nsd.at("trunk.0.linear.weight").shape(), fec::Shape({16, 8 + 4}));
  EXPECT_EQ(nf.cond_dim(), 0);
  EXPECT_EQ(nf.forward(tiny_input(nf, 2, gen)).arm.shape(), fec::Shape({2, 3, 2}));
}

TEST(BCPolicy, RefusesBadInputNamingTheSizes) {
  Policy p = tiny_policy(0);
  Policy nf = tiny_policy(0, false);
  fec::Generator gen(2);
  auto in = tiny_input(p, 3, gen);
  auto bad = in;
  bad.frames = Var<float>(Tensor<float>::zeros({3, 2, 1, 7}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { p.forward(bad); }, {"BCPolicy::forward()", "[N, 2, 1, 6]", "[3, 2, 1, 7]"}));
  bad = in;
  bad.proprio = Var<float>(Tensor<float>::zeros({3, 2, 4}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { p.forward(bad); }, {"proprioception [3, 2, 3]", "[3, 2, 4]"}));
  bad = in;
  bad.g = Var<float>();
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { p.forward(bad); }, {"expected g [3, 5]", "none"}));
  bad = in;
  bad.tasks = {0, 2, 1};
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { p.forward(bad); }, {"task id 2", "0..1"}));
  bad = in;
  bad.tasks = {0};
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { p.forward(bad); }, {"expected 3 task ids, got 1"}));
  auto nin = tiny_input(nf, 3, gen);
  nin.g = Var<float>(Tensor<float>::zeros({3, 5}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { nf.forward(nin); }, {"NoFuture model", "[3, 5]"}));
  EXPECT_TRUE(throws_with<fec::Error>([&] { nf.future(Var<float>(Tensor<float>::zeros({1, 4, 6}))); }, {"NoFuture"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { p.future(Var<float>(Tensor<float>::zeros({1, 3, 6}))); },
                                           {"expected T = 4 frames, got 3"}));
  fec::Generator g2(0);
  auto opt = tiny_options();
  opt.hidden = {};
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { Policy(tiny_encoder(g2), opt, g2); }, {"hidden", "0 hidden layers"}));
  const float m[2] = {0, 0}, s3[3] = {1, 1, 1};
  EXPECT_TRUE(throws_with<fec::ShapeError>(
      [&] { p.set_action_statistics(std::span<const float>(m, 2), std::span<const float>(s3, 3)); }, {"expected 2 means and stds, got 2 and 3"}));
}

TEST(BCPolicy, LossMatchesAHandComputation) {
  Policy p = tiny_policy(0);
  const float mean[2] = {0.5f, -1.0f}, stdv[2] = {2.0f, 0.5f};
  p.set_action_statistics(mean, stdv);
  // One sample, chunk 3, arm 2: predictions (z-scored) and raw targets.
  const float pred_arm[6] = {0.0f, 1.0f, 2.0f, -0.5f, 0.25f, 3.0f};
  const float pred_grip[3] = {1.0f, -2.0f, 0.0f};
  const float raw[9] = {0.5f, -1.0f, 1.0f,   4.5f, -1.25f, -1.0f,   -1.5f, 0.0f, 1.0f};
  fec::policy::BCOutput<float> out;
  out.arm = Var<float>(Tensor<float>::from({1, 3, 2}, std::span<const float>(pred_arm, 6)));
  out.gripper = Var<float>(Tensor<float>::from({1, 3}, std::span<const float>(pred_grip, 3)));
  const Tensor<float> target = Tensor<float>::from({1, 3, 3}, std::span<const float>(raw, 9));
  const auto l = p.loss(out, target);
  // z-scored targets: ((raw - mean) / std) per arm dim.
  double z[6];
  for (int h = 0; h < 3; ++h)
    for (int j = 0; j < 2; ++j) z[h * 2 + j] = (raw[h * 3 + j] - mean[j]) / stdv[j];
  auto sl1 = [](double d) { return std::abs(d) < 1 ? 0.5 * d * d : std::abs(d) - 0.5; };
  const double w[3] = {1.0, 1.5, 2.0};
  double arm = 0;
  for (int h = 0; h < 3; ++h)
    for (int j = 0; j < 2; ++j) arm += w[h] * sl1(pred_arm[h * 2 + j] - z[h * 2 + j]);
  arm = arm / 6.0 / 1.5;
  double sum = 0;
  for (int j = 0; j < 2; ++j) {
    double ps = 0, ts = 0;
    for (int h = 0; h < 3; ++h) {
      ps += pred_arm[h * 2 + j];
      ts += z[h * 2 + j];
    }
    sum += sl1(ps - ts) / 2.0;
  }
  double bce = 0;
  for (int h = 0; h < 3; ++h) {
    const double x = pred_grip[h], y = raw[h * 3 + 2] >= 0 ? 1.0 : 0.0;
    bce += ((1 - y) * x + std::log1p(std::exp(-x))) / 3.0;
  }
  EXPECT_NEAR(l.arm, arm, 1e-6);
  EXPECT_NEAR(l.chunk_sum, sum, 1e-6);
  EXPECT_NEAR(l.gripper, bce, 1e-6);
  EXPECT_NEAR(l.total.item(), arm + 0.35 * sum + 0.25 * bce, 1e-5);
}

TEST(BCPolicy, ActionsUseTheStatisticsAndTravelInTheStateDict) {
  Policy p = tiny_policy(0);
  const float mean[2] = {0.1f, -0.2f}, stdv[2] = {0.5f, 2.0f};
  p.set_action_statistics(mean, stdv);
  fec::Generator gen(3);
  const auto in = tiny_input(p, 4, gen);
  const auto out = p.forward(in);
  const Tensor<float> a = p.act(out);
  ASSERT_EQ(a.shape(), fec::Shape({4, 3}));
  const Tensor<float> chunk = p.chunk_actions(out);
  ASSERT_EQ(chunk.shape(), fec::Shape({4, 3, 3}));
  for (index_t n = 0; n < 4; ++n) {
    for (index_t j = 0; j < 2; ++j) {
      EXPECT_FLOAT_EQ(a.at({n, j}), out.arm.value().at({n, 0, j}) * stdv[j] + mean[j]);
      EXPECT_EQ(a.at({n, j}), chunk.at({n, 0, j}));
    }
    EXPECT_EQ(a.at({n, 2}), out.gripper.value().at({n, 0}) >= 0 ? 1.0f : -1.0f);
  }
  // The statistics are part of the state: a fresh policy loaded from it acts the same.
  Policy q = tiny_policy(7);
  fec::nn::load_state_dict(q, fec::nn::state_dict<float>(p));
  EXPECT_EQ(q.action_std().at({1}), 2.0f);
  const Tensor<float> b = q.act(q.forward(in));
  for (index_t i = 0; i < a.numel(); ++i) EXPECT_EQ(a.data()[i], b.data()[i]);
}

// A demonstration of L steps whose every action is `dir` (arm) and +1 (gripper); the frames
// are 8x8 images that brighten over time in a corner chosen by `corner`.
fec::policy::BCDemo<float> toy_demo(index_t steps, int corner, float dir, index_t task) {
  fec::policy::BCDemo<float> d;
  d.frames = Tensor<float>::zeros({steps + 1, 1, 1, 8, 8});
  d.proprio = Tensor<float>::zeros({steps + 1, 3});
  d.actions = Tensor<float>::empty({steps, 3});
  for (index_t t = 0; t <= steps; ++t) {
    const float v = float(t) / float(steps);
    for (int r = 0; r < 4; ++r)
      for (int c = 0; c < 4; ++c) d.frames.at({t, 0, 0, r + (corner / 2) * 4, c + (corner % 2) * 4}) = v;
    d.proprio.at({t, 0}) = v;
  }
  for (index_t t = 0; t < steps; ++t) {
    d.actions.at({t, 0}) = dir;
    d.actions.at({t, 1}) = -dir;
    d.actions.at({t, 2}) = 1.0f;
  }
  d.task = task;
  return d;
}

TEST(BCDataset, HistoryFutureAndChunkIndexing) {
  EXPECT_EQ(fec::policy::BCDataset<float>::future_indices(0, 30, 4), (std::vector<index_t>{1, 11, 20, 30}));
  EXPECT_EQ(fec::policy::BCDataset<float>::future_indices(28, 30, 4), (std::vector<index_t>{29, 29, 30, 30}));
  EXPECT_EQ(fec::policy::BCDataset<float>::future_indices(29, 30, 4), (std::vector<index_t>{30, 30, 30, 30}));
  Policy p = tiny_policy(0);
  fec::policy::BCDataset<float> data(p);
  auto demo = toy_demo(5, 1, 0.5f, 1);
  for (index_t t = 0; t < 5; ++t) demo.actions.at({t, 0}) = float(t);
  data.add(p, demo);
  EXPECT_EQ(data.num_segments(), 1);
  EXPECT_EQ(data.num_samples(), 5);
  // The cached embeddings are the encoder's, frame by frame, to float rounding: the dataset
  // encodes a demonstration's frames as one batch (the matrix-matrix GEMM kernel), this one
  // frame alone (the matrix-vector kernel, which sums in another order).
  const Tensor<float> e3 = p.embed(Var<float>(demo.frames.select0(3))).value();
  for (index_t j = 0; j < 6; ++j)
    EXPECT_NEAR(data.segment(0).embeddings.at({3, 0, j}), e3.at({0, j}), 1e-6f * std::max(1.0f, std::abs(e3.at({0, j}))));
  auto batch = data.make_batch(2);
  const std::vector<fec::policy::BCSample> s{{0, 0}, {0, 4}};
  data.fill(s, batch);
  const auto& emb = data.segment(0).embeddings;
  // The action before the step: the rest action (zeros) at step 0, a_3 at step 4.
  for (index_t j = 0; j < 3; ++j) EXPECT_EQ(batch.previous.at({0, j}), 0.0f);
  for (index_t j = 0; j < 3; ++j) EXPECT_EQ(batch.previous.at({1, j}), demo.actions.at({3, j}));
  // history K = 2: step 0 repeats frame 0; step 4 takes frames 3, 4.
  EXPECT_EQ(batch.frames.at({0, 0, 0, 2}), emb.at({0, 0, 2}));
  EXPECT_EQ(batch.frames.at({0, 1, 0, 2}), emb.at({0, 0, 2}));
  EXPECT_EQ(batch.frames.at({1, 0, 0, 2}), emb.at({3, 0, 2}));
  EXPECT_EQ(batch.frames.at({1, 1, 0, 2}), emb.at({4, 0, 2}));
  EXPECT_EQ(batch.proprio.at({1, 0, 0}), 0.6f);
  // future T = 4 of step 0 in a 5-step segment: frames rint(linspace(1, 5, 4)) = 1, 2, 4, 5.
  const index_t want[4] = {1, 2, 4, 5};
  for (int i = 0; i < 4; ++i) EXPECT_EQ(batch.future.at({0, i, 1}), emb.at({want[i], 0, 1}));
  // chunk H = 3 of step 4: action 4, then the last action repeated.
  for (int h = 0; h < 3; ++h) EXPECT_EQ(batch.actions.at({1, h, 0}), 4.0f);
  EXPECT_EQ(batch.actions.at({0, 2, 0}), 2.0f);
  EXPECT_EQ(batch.tasks, (std::vector<index_t>{1, 1}));
}

TEST(BCDataset, RefusesDemonstrationsThatDoNotFit) {
  Policy p = tiny_policy(0);
  fec::policy::BCDataset<float> data(p);
  auto d = toy_demo(4, 0, 0.1f, 0);
  d.actions = Tensor<float>::zeros({4, 7});
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { data.add(p, d); }, {"acts in 3 dimensions", "[4, 7]"}));
  d = toy_demo(4, 0, 0.1f, 0);
  d.frames = Tensor<float>::zeros({4, 1, 1, 8, 8});
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { data.add(p, d); }, {"[5, 1, C, H, W] for 4 actions", "[4, 1, 1, 8, 8]"}));
  d = toy_demo(4, 0, 0.1f, 5);
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { data.add(p, d); }, {"task id 5"}));
  d = toy_demo(4, 0, 0.1f, 0);
  d.actions.at({2, 1}) = std::nanf("");
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { data.add(p, d); }, {"not finite"}));
  EXPECT_EQ(data.num_segments(), 0);
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { fec::policy::train_bc(p, data, {.progress = false}); }, {"empty"}));
  data.add(p, toy_demo(4, 0, 0.1f, 0));
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { fec::policy::train_bc(p, data, {.progress = false}); },
                                           {"holding out 1 of 1 segments"}));
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { fec::policy::train_bc(p, data, {.epochs = 0, .progress = false}); },
                                           {"epochs must be >= 1, got 0"}));
}

// Two kinds of demonstration whose actions have opposite signs: at step 0 only the future
// (which corner brightens) tells them apart, later the frames do too.
fec::policy::BCTrainResult train_toy(Policy& p, std::uint64_t seed, int epochs) {
  fec::policy::BCDataset<float> data(p);
  for (int i = 0; i < 12; ++i) data.add(p, toy_demo(6, i % 2 == 0 ? 0 : 3, i % 2 == 0 ? 0.8f : -0.8f, 0));
  fec::policy::BCTrainOptions o;
  o.batch_size = 16;
  o.epochs = epochs;
  o.lr = 3e-3;
  o.val_fraction = 0.25;
  o.patience = 0;
  o.seed = seed;
  o.progress = false;
  return fec::policy::train_bc(p, data, o);
}

TEST(BCTrainer, LearnsTheDemonstrationsDeterministically) {
  Policy p = tiny_policy(4);
  const auto r = train_toy(p, 11, 40);
  ASSERT_EQ(r.history.size(), 40u);
  EXPECT_EQ(r.val_segments.size(), 3u);
  EXPECT_LT(r.best_val_loss, 0.25 * r.history.front().val_loss) << "first " << r.history.front().val_loss;
  // The best epoch's weights are the ones kept.
  double best = r.history.front().val_loss;
  for (const auto& e : r.history) best = std::min(best, e.val_loss);
  EXPECT_EQ(r.best_val_loss, best);
  EXPECT_EQ(r.history[r.best_epoch - 1].val_loss, best);
  // Statistics come from the training actions: the arm's first value is +-0.8, mean near 0.
  EXPECT_GT(p.action_std().at({0}), 0.5f);
  // Same seed, same run, bitwise.
  Policy q = tiny_policy(4);
  const auto r2 = train_toy(q, 11, 40);
  for (std::size_t i = 0; i < r.history.size(); ++i) {
    EXPECT_EQ(r.history[i].train_loss, r2.history[i].train_loss);
    EXPECT_EQ(r.history[i].val_loss, r2.history[i].val_loss);
  }
  // The frozen encoder did not change.
  Policy fresh = tiny_policy(4);
  EXPECT_EQ(fec::nn::state_dict<float>(p).at("encoder.head.weight").at({0, 0}),
            fec::nn::state_dict<float>(fresh).at("encoder.head.weight").at({0, 0}));
}

TEST(BCTrainer, StopsEarlyAfterPatienceEpochs) {
  Policy p = tiny_policy(4);
  fec::policy::BCDataset<float> data(p);
  for (int i = 0; i < 8; ++i) data.add(p, toy_demo(6, i % 2 == 0 ? 0 : 3, i % 2 == 0 ? 0.8f : -0.8f, 0));
  // A learning rate this large diverges, so the validation loss stops improving.
  const auto r = fec::policy::train_bc(p, data, {.batch_size = 8, .epochs = 60, .lr = 5.0, .patience = 3, .progress = false});
  EXPECT_TRUE(r.stopped_early);
  EXPECT_EQ(static_cast<int>(r.history.size()), r.best_epoch + 3);
}

TEST(BCTrainer, ANonFiniteLossStopsOrIsSkippedAndCounted) {
  // Task 1's embedding row is NaN: every batch holding a task-1 sample has a NaN loss (and
  // NaN gradients).
  auto poisoned = [] {
    Policy p = tiny_policy(4);
    for (auto& [name, v] : fec::nn::named_parameters<float>(p))
      if (name == "task.weight") v.mutable_value().at({1, 0}) = std::nanf("");
    return p;
  };
  Policy p = poisoned();
  fec::policy::BCDataset<float> data(p);
  for (int i = 0; i < 8; ++i) data.add(p, toy_demo(6, i % 2 == 0 ? 0 : 3, 0.5f, i < 6 ? 0 : 1));
  EXPECT_TRUE(throws_with<fec::ValueError>(
      [&] { fec::policy::train_bc(p, data, {.batch_size = 4, .epochs = 1, .patience = 0, .progress = false}); },
      {"train_bc(): epoch 1 step ", "the loss is nan", "skip_non_finite"}));
  Policy q = poisoned();
  fec::policy::BCTrainOptions o;
  o.batch_size = 4;
  o.epochs = 2;
  o.patience = 0;
  o.progress = false;
  o.skip_non_finite = true;
  const auto r = fec::policy::train_bc(q, data, o);
  const long steps = 2 * static_cast<long>(data.samples(r.train_segments).size() / 4);  // 2 epochs
  EXPECT_GT(r.skipped_batches, 0);
  EXPECT_LT(r.skipped_batches, steps);
  EXPECT_TRUE(std::isfinite(r.history[0].train_loss));
}

}  // namespace FEC_TEST_UNIT

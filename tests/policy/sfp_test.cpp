// tests/policy/sfp_test.cpp: policy::SfpPolicy and train_sfp on a tiny encoder: refused options
// and inputs, the chunk targets against a hand computation, the presets, streaming (re-plans
// every `execute` actions, each chunk starting from the last executed action, the same seed
// giving the same stream), and a training run whose streamed actions follow two kinds of
// demonstration (bitwise the same for the same seed; the averaged weights are what it keeps).
#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "fec/encoders/conv_encoder.hpp"
#include "fec/io/tensor_file.hpp"
#include "fec/policy/sfp_trainer.hpp"
#include "support/expect_error.hpp"

namespace FEC_TEST_UNIT {

using fec::index_t;
using fec::Tensor;
using fec::Var;
using Encoder = fec::encoders::ConvEncoder<float>;
using Policy = fec::policy::SfpPolicy<Encoder>;
using fec::testing::throws_with;

fec::policy::SfpPolicyOptions tiny_options() {
  fec::policy::SfpPolicyOptions o;
  o.history = 2;
  o.proprio_dim = 3;
  o.future = {.frames = 4, .bins = 2, .cond_dim = 5, .layer_norm = true};
  o.num_tasks = 2;
  o.task_dim = 4;
  o.obs_dim = 8;
  o.chunk = 4;
  o.execute = 2;
  o.arm_dim = 2;
  o.velocity_hidden = {32, 32};
  o.time_dim = 8;
  o.time_scale = 10;
  o.gripper_hidden = {8};
  o.flow = {.sigma0 = 0.1, .k = 2.0};
  return o;
}

Policy tiny_policy(std::uint64_t seed, const fec::policy::SfpPolicyOptions& o = tiny_options()) {
  fec::Generator gen(seed);
  Encoder e({.in_channels = 1, .width = 4, .depth = 2, .max_width = 8, .embedding_dim = 6, .groups = 0, .pool_size = 2},
            gen);
  Policy p(std::move(e), o, gen);
  fec::nn::set_requires_grad<float>(p.encoder(), false);
  return p;
}

double max_abs_diff(const Tensor<float>& a, const Tensor<float>& b) {
  EXPECT_EQ(a.shape(), b.shape());
  double m = 0;
  for (index_t i = 0; i < a.numel(); ++i) m = std::max(m, double(std::abs(a.data()[i] - b.data()[i])));
  return m;
}

fec::policy::BCInput<float> tiny_input(const Policy& p, index_t n, fec::Generator& gen) {
  fec::policy::BCInput<float> in;
  in.frames = Var<float>(fec::randn<float>({n, 2, 1, 6}, gen));
  in.proprio = Var<float>(fec::randn<float>({n, 2, 3}, gen));
  in.g = p.future(Var<float>(fec::randn<float>({n, 4, 6}, gen)));
  in.tasks.assign(static_cast<std::size_t>(n), 1);
  return in;
}

TEST(SfpPolicy, RefusesBadOptions) {
  auto with = [](auto change) {
    auto o = tiny_options();
    change(o);
    return o;
  };
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { tiny_policy(0, with([](auto& o) { o.flow.sigma0 = 0; })); },
                                           {"SfpPolicy()", "sigma0 must be > 0, got 0"}));
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { tiny_policy(0, with([](auto& o) { o.flow.k = -1; })); },
                                           {"k must be >= 0, got -1"}));
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { tiny_policy(0, with([](auto& o) { o.chunk = 1; })); },
                                           {"at least 2 points", "got 1"}));
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { tiny_policy(0, with([](auto& o) { o.execute = 4; })); },
                                           {"execute must be in 1 .. 3", "got 4"}));
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { tiny_policy(0, with([](auto& o) { o.execute = 0; })); },
                                           {"execute must be in 1 .. 3", "got 0"}));
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { tiny_policy(0, with([](auto& o) { o.steps_per_point = 0; })); },
                                           {"steps_per_point must be >= 1, got 0"}));
}

TEST(SfpPolicy, PresetsAreThePublishedValues) {
  const auto fec_o = fec::policy::sfp_fec_options();
  EXPECT_EQ(fec_o.flow.sigma0, 0.4);
  EXPECT_EQ(fec_o.flow.k, 10.0);
  EXPECT_EQ(fec_o.chunk, 8);
  const auto fec_t = fec::policy::sfp_fec_train_options();
  EXPECT_EQ(fec_t.lr, 5e-5);
  EXPECT_EQ(fec_t.batch_size, 64);
  const auto sfp_o = fec::policy::sfp_authors_options();
  EXPECT_EQ(sfp_o.flow.sigma0, 0.2);
  EXPECT_EQ(sfp_o.flow.k, 0.0);
  EXPECT_EQ(sfp_o.chunk, 16);
  EXPECT_EQ(sfp_o.execute, 8);
}

TEST(SfpPolicy, ShapesNamesAndChunkTargets) {
  Policy p = tiny_policy(0);
  fec::Generator gen(1);
  const auto in = tiny_input(p, 3, gen);
  const Var<float> ctx = p.context(in);
  EXPECT_EQ(ctx.shape(), fec::Shape({3, 8 + 5 + 4}));
  EXPECT_EQ(p.gripper_logits(ctx).shape(), fec::Shape({3, 3}));
  const auto sd = fec::nn::state_dict<float>(p);
  EXPECT_TRUE(sd.count("future.proj.weight") && sd.count("obs_in.weight") && sd.count("task.weight") &&
              sd.count("velocity.out.weight") && sd.count("gripper.1.weight") && sd.count("action_mean"));
  EXPECT_EQ(sd.at("velocity.layers.0.film.proj.weight").shape(), fec::Shape({2 * 32, 17 + 8}));

  const float mean[2] = {1.0f, -1.0f}, std[2] = {2.0f, 0.5f};
  p.set_action_statistics(mean, std);
  Tensor<float> prev = Tensor<float>::empty({1, 3}), acts = Tensor<float>::empty({1, 4, 3});
  prev.at({0, 0}) = 3.0f, prev.at({0, 1}) = -1.5f, prev.at({0, 2}) = 1.0f;
  for (index_t i = 0; i < 4; ++i) {
    acts.at({0, i, 0}) = float(i);
    acts.at({0, i, 1}) = -1.0f + 0.5f * float(i);
    acts.at({0, i, 2}) = i == 1 ? -1.0f : 1.0f;
  }
  const auto [chunks, grip] = p.chunk_targets(prev, acts);
  ASSERT_EQ(chunks.shape(), fec::Shape({1, 4, 2}));
  ASSERT_EQ(grip.shape(), fec::Shape({1, 3}));
  // sigma_0 = z(previous) = ((3 - 1) / 2, (-1.5 + 1) / 0.5); sigma_i = z(a_{i-1}).
  EXPECT_FLOAT_EQ(chunks.at({0, 0, 0}), 1.0f);
  EXPECT_FLOAT_EQ(chunks.at({0, 0, 1}), -1.0f);
  for (index_t i = 1; i < 4; ++i) {
    EXPECT_FLOAT_EQ(chunks.at({0, i, 0}), (float(i - 1) - 1.0f) / 2.0f);
    EXPECT_FLOAT_EQ(chunks.at({0, i, 1}), (-1.0f + 0.5f * float(i - 1) + 1.0f) / 0.5f);
  }
  EXPECT_EQ(grip.at({0, 0}), 1.0f);
  EXPECT_EQ(grip.at({0, 1}), 0.0f);  // a_1 closes
  EXPECT_EQ(grip.at({0, 2}), 1.0f);
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { p.chunk_targets(prev, Tensor<float>::zeros({1, 2, 3})); },
                                           {"chunk_targets()", "[N, >= 3, 3]", "[1, 2, 3]"}));

  // Displacement chunks: sigma_0 = 0, sigma_i = sum of a_j / std for j < i (not centred).
  auto o = tiny_options();
  o.chunk_space = fec::policy::SfpChunkSpace::displacement;
  Policy d = tiny_policy(0, o);
  d.set_action_statistics(mean, std);
  const auto [dc, dg] = d.chunk_targets(prev, acts);
  float sum0 = 0, sum1 = 0;
  for (index_t i = 0; i < 4; ++i) {
    EXPECT_FLOAT_EQ(dc.at({0, i, 0}), sum0);
    EXPECT_FLOAT_EQ(dc.at({0, i, 1}), sum1);
    sum0 += acts.at({0, i, 0}) / 2.0f;
    sum1 += acts.at({0, i, 1}) / 0.5f;
  }
  for (index_t i = 0; i < 3; ++i) EXPECT_EQ(dg.at({0, i}), grip.at({0, i}));
}

TEST(SfpPolicy, LossTrainsEverythingButTheFrozenEncoder) {
  Policy p = tiny_policy(0);
  fec::Generator gen(2);
  const auto in = tiny_input(p, 4, gen);
  const auto l = p.loss(in, Tensor<float>::zeros({4, 3}), fec::randn<float>({4, 4, 3}, gen), gen);
  EXPECT_TRUE(std::isfinite(l.flow) && std::isfinite(l.gripper));
  EXPECT_NEAR(l.total.item(), l.flow + 0.25 * l.gripper, 1e-5);
  l.total.backward();
  for (auto& [name, v] : fec::nn::named_parameters<float>(p)) {
    if (name.rfind("encoder.", 0) == 0) {
      EXPECT_FALSE(v.grad().defined()) << name;
    } else {
      ASSERT_TRUE(v.grad().defined()) << name;
    }
  }
}

TEST(SfpPolicy, RefusesNaNObservationsAndBatches) {
  Policy p = tiny_policy(0);
  fec::Generator gen(3);
  auto in = tiny_input(p, 1, gen);
  in.proprio.mutable_value().at({0, 1, 2}) = std::nanf("");
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { p.next_action(in, gen); },
                                           {"SfpPolicy::forward()", "proprioception value 5", "nan"}));
  in = tiny_input(p, 1, gen);
  in.frames.mutable_value().at({0, 0, 0, 1}) = INFINITY;
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { p.context(in); }, {"frame embeddings value 1", "inf"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { p.next_action(tiny_input(p, 2, gen), gen); }, {"batch 1", "[2, 2, 1, 6]"}));
}

TEST(SfpPolicy, StreamsReplansAndStartsFromTheLastAction) {
  // With a zero velocity field the flow stays where it starts, so each streamed action shows
  // where its chunk began: the rest action, then the last executed one, plus N(0, sigma0^2).
  auto o = tiny_options();
  o.flow.sigma0 = 1e-4;
  Policy p = tiny_policy(0, o);
  for (auto& [name, v] : fec::nn::named_parameters<float>(p))
    if (name.rfind("velocity.out.", 0) == 0) v.mutable_value().fill_(0.0f);
  fec::Generator gen(4);
  const auto in = tiny_input(p, 1, gen);
  p.reset_stream();
  std::vector<bool> replans;
  for (int i = 0; i < 6; ++i) {
    replans.push_back(p.replans());
    const auto a = p.next_action(in, gen);
    ASSERT_EQ(a.size(), 3u);
    EXPECT_NEAR(a[0], 0.0f, 1e-3);
    EXPECT_NEAR(a[1], 0.0f, 1e-3);
    EXPECT_TRUE(a[2] == 1.0f || a[2] == -1.0f);
  }
  EXPECT_EQ(replans, (std::vector<bool>{true, false, true, false, true, false}));
  // Streaming is not learned: it can change after training.
  p.set_streaming(3, fec::policy::FlowIntegrator::rk4, 2);
  replans.clear();
  for (int i = 0; i < 7; ++i) {
    replans.push_back(p.replans());
    p.next_action(in, gen);
  }
  EXPECT_EQ(replans, (std::vector<bool>{true, false, false, true, false, false, true}));
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { p.set_streaming(4, fec::policy::FlowIntegrator::euler, 1); },
                                           {"set_streaming()", "execute must be in 1 .. 3", "got 4"}));
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { p.set_streaming(1, fec::policy::FlowIntegrator::euler, 0); },
                                           {"steps_per_point must be >= 1, got 0"}));
  EXPECT_EQ(p.options().execute, 3);
  const float start[3] = {0.5f, -0.25f, 1.0f};
  p.reset_stream(start);
  for (int i = 0; i < 4; ++i) {
    const auto a = p.next_action(in, gen);
    EXPECT_NEAR(a[0], 0.5f, 1e-3);
    EXPECT_NEAR(a[1], -0.25f, 1e-3);
  }
  // The same seed gives the same stream, bitwise.
  Policy q = tiny_policy(5), r = tiny_policy(5);
  fec::Generator g1(6), g2(6);
  q.reset_stream();
  r.reset_stream();
  for (int i = 0; i < 5; ++i) {
    const auto a = q.next_action(in, g1);
    const std::vector<float> av(a.begin(), a.end());
    const auto b = r.next_action(in, g2);
    EXPECT_EQ(av, std::vector<float>(b.begin(), b.end()));
  }
}

TEST(SfpPolicy, DisplacementStreamsTheStepsBetweenPoints) {
  // With a zero velocity field the flow stays at its start, 0 + N(0, sigma0^2): the first
  // action of each chunk is that start noise (times std), the others zero.
  auto o = tiny_options();
  o.chunk_space = fec::policy::SfpChunkSpace::displacement;
  o.flow.sigma0 = 1e-3;
  Policy p = tiny_policy(0, o);
  for (auto& [name, v] : fec::nn::named_parameters<float>(p))
    if (name.rfind("velocity.out.", 0) == 0) v.mutable_value().fill_(0.0f);
  const float mean[2] = {5.0f, 5.0f}, std[2] = {1.0f, 1.0f};  // the mean plays no part
  p.set_action_statistics(mean, std);
  fec::Generator gen(4);
  const auto in = tiny_input(p, 1, gen);
  p.reset_stream();
  for (int i = 0; i < 6; ++i) {
    const bool first = p.replans();
    const auto a = p.next_action(in, gen);
    EXPECT_LT(std::abs(a[0]), first ? 5e-3f : 1e-6f) << i;
    EXPECT_LT(std::abs(a[1]), first ? 5e-3f : 1e-6f) << i;
  }
}

// Two kinds of demonstration whose arm actions ramp in opposite directions, as two task ids (and
// the frames' corner). Both start from the rest action, where only the context can tell the
// flow which way to go: with the corner alone, which the tiny random encoder barely separates,
// the streams pick a direction by the start noise (measured while writing this test).
fec::policy::BCDemo<float> ramp_demo(index_t steps, int corner, float dir, index_t task = 0) {
  fec::policy::BCDemo<float> d;
  d.frames = Tensor<float>::zeros({steps + 1, 1, 1, 8, 8});
  d.proprio = Tensor<float>::zeros({steps + 1, 3});
  d.actions = Tensor<float>::empty({steps, 3});
  for (index_t t = 0; t <= steps; ++t) {
    const float v = 0.2f + float(t) / float(steps);
    for (int r = 0; r < 4; ++r)
      for (int c = 0; c < 4; ++c) d.frames.at({t, 0, 0, r + (corner / 2) * 4, c + (corner % 2) * 4}) = v;
    d.proprio.at({t, 0}) = v;
  }
  for (index_t t = 0; t < steps; ++t) {
    d.actions.at({t, 0}) = dir * float(t + 1) / float(steps);
    d.actions.at({t, 1}) = -0.5f * dir;
    d.actions.at({t, 2}) = t + 2 < steps ? 1.0f : -1.0f;  // closes for the last two steps
  }
  d.task = task;
  return d;
}

struct ToyRun {
  fec::policy::BCTrainResult result;
  double stream_error = 0;  // mean |streamed - demonstrated| arm value
  int gripper_errors = 0;
};

ToyRun train_ramps(Policy& p, std::uint64_t seed, int epochs) {
  constexpr index_t kSteps = 8;
  fec::policy::BCDataset<float> data(p);
  for (int i = 0; i < 12; ++i) data.add(p, ramp_demo(kSteps, i % 2 == 0 ? 0 : 3, i % 2 == 0 ? 0.8f : -0.8f, i % 2));
  fec::policy::SfpTrainOptions o;
  o.batch_size = 16;
  o.epochs = epochs;
  o.lr = 3e-3;
  o.val_fraction = 0.25;
  o.patience = 0;
  o.seed = seed;
  o.ema_decay = 0.99;
  o.progress = false;
  ToyRun run{fec::policy::train_sfp(p, data, o)};
  // Stream every held-out segment closed loop on its own observations.
  fec::Generator gen(seed + 100);
  auto batch = data.make_batch(1);
  int count = 0;
  for (index_t s : run.result.val_segments) {
    p.reset_stream();
    for (index_t t = 0; t < kSteps; ++t) {
      const fec::policy::BCSample sample{s, t};
      data.fill(std::span(&sample, 1), batch);
      const auto a = p.next_action(batch.input(p), gen);
      const auto& demo = data.segment(s).actions;
      run.stream_error += std::abs(a[0] - demo.at({t, 0})) + std::abs(a[1] - demo.at({t, 1}));
      run.gripper_errors += (a[2] > 0) != (demo.at({t, 2}) > 0);
      count += 2;
    }
  }
  run.stream_error /= count;
  return run;
}

TEST(SfpTrainer, StreamedActionsFollowTheDemonstrationsDeterministically) {
  Policy p = tiny_policy(4);
  const ToyRun run = train_ramps(p, 11, 150);
  const auto& r = run.result;
  ASSERT_EQ(r.history.size(), 150u);
  std::printf("SFP toy: validation loss %.4f (epoch 1: %.4f), streamed arm error %.4f, gripper errors %d\n",
              r.best_val_loss, r.history.front().val_loss, run.stream_error, run.gripper_errors);
  EXPECT_LT(r.best_val_loss, 0.5 * r.history.front().val_loss);
  // The demonstrated arm values are 0.1 .. 0.8 in magnitude and the two kinds differ by
  // 2 x that: an error of 0.1 means the streams follow their own kind.
  EXPECT_LT(run.stream_error, 0.1);
  EXPECT_LE(run.gripper_errors, 2);
  // Same seed, same run and stream, bitwise.
  Policy q = tiny_policy(4);
  const ToyRun run2 = train_ramps(q, 11, 150);
  for (std::size_t i = 0; i < r.history.size(); ++i) {
    EXPECT_EQ(r.history[i].train_loss, run2.result.history[i].train_loss);
    EXPECT_EQ(r.history[i].val_loss, run2.result.history[i].val_loss);
  }
  EXPECT_EQ(run.stream_error, run2.stream_error);
}

TEST(SfpTrainer, DisplacementChunksLearnTheDemonstrationsToo) {
  auto o = tiny_options();
  o.chunk_space = fec::policy::SfpChunkSpace::displacement;
  Policy p = tiny_policy(4, o);
  const ToyRun run = train_ramps(p, 11, 150);
  std::printf("SFP toy in displacement space: validation loss %.4f (epoch 1: %.4f), streamed arm error %.4f\n",
              run.result.best_val_loss, run.result.history.front().val_loss, run.stream_error);
  EXPECT_LT(run.stream_error, 0.1);
  EXPECT_LE(run.gripper_errors, 2);
}

TEST(SfpTrainer, TheUNetVelocityNetworkIsSelectedByConfigurationAndLearnsToo) {
  auto o = tiny_options();
  o.velocity_net = fec::policy::SfpVelocityNet::unet;
  o.unet_down_dims = {16, 32};
  o.unet_groups = 4;
  Policy p = tiny_policy(4, o);
  const auto sd = fec::nn::state_dict<float>(p);
  EXPECT_EQ(sd.count("velocity.layers.0.linear.weight"), 0u);  // the MLP's
  EXPECT_EQ(sd.count("velocity.final.conv.weight"), 1u);  // the U-Net's
  std::size_t unet_entries = 0;
  for (const auto& [name, t] : sd) unet_entries += name.rfind("velocity.", 0) == 0;
  EXPECT_GT(unet_entries, 20u);
  const ToyRun run = train_ramps(p, 11, 300);
  std::printf("SFP toy with the U-Net: validation loss %.4f (epoch 1: %.4f), streamed arm error %.4f\n",
              run.result.best_val_loss, run.result.history.front().val_loss, run.stream_error);
  EXPECT_LT(run.stream_error, 0.1);
  EXPECT_LE(run.gripper_errors, 2);
}

TEST(SfpTrainer, ANonFiniteLossStopsOrIsSkippedAndCounted) {
  // Task 1's embedding row is NaN: every batch holding a task-1 sample has a NaN loss.
  auto poisoned = [] {
    Policy p = tiny_policy(4);
    for (auto& [name, v] : fec::nn::named_parameters<float>(p))
      if (name == "task.weight") v.mutable_value().at({1, 0}) = std::nanf("");
    return p;
  };
  Policy p = poisoned();
  fec::policy::BCDataset<float> data(p);
  for (int i = 0; i < 8; ++i) data.add(p, ramp_demo(6, i % 2 == 0 ? 0 : 3, 0.5f, i < 6 ? 0 : 1));
  fec::policy::SfpTrainOptions o;
  o.batch_size = 4;
  o.epochs = 2;
  o.patience = 0;
  o.progress = false;
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { fec::policy::train_sfp(p, data, o); },
                                           {"train_sfp(): epoch 1 step ", "the loss is nan", "skip_non_finite"}));
  Policy q = poisoned();
  o.skip_non_finite = true;
  const auto r = fec::policy::train_sfp(q, data, o);
  const long steps = 2 * static_cast<long>(data.samples(r.train_segments).size() / 4);
  EXPECT_GT(r.skipped_batches, 0);
  EXPECT_LT(r.skipped_batches, steps);
  EXPECT_TRUE(std::isfinite(r.history[0].train_loss));
}

TEST(SfpTrainer, KeepsTheAveragedWeightsAndWritesThem) {
  Policy p = tiny_policy(4);
  fec::policy::BCDataset<float> data(p);
  for (int i = 0; i < 8; ++i) data.add(p, ramp_demo(6, i % 2 == 0 ? 0 : 3, i % 2 == 0 ? 0.8f : -0.8f));
  const auto path = std::filesystem::temp_directory_path() / "fec_sfp_trainer_test.safetensors";
  fec::policy::SfpTrainOptions o;
  o.batch_size = 8;
  o.epochs = 3;
  o.lr = 1e-2;
  o.val_fraction = 0;
  o.ema_decay = 0.9;
  o.checkpoint = path;
  o.progress = false;
  fec::policy::train_sfp(p, data, o);
  // Without a validation split the last epoch's averaged weights are kept and written.
  const auto saved = fec::io::load_tensors<float>(path);
  const auto sd = fec::nn::state_dict<float>(p);
  for (const auto& [name, t] : sd) {
    ASSERT_TRUE(saved.count(name)) << name;
    EXPECT_EQ(max_abs_diff(saved.at(name), t), 0.0) << name;
  }
  // ... and they are not the raw weights: with ema_decay 0 the run ends elsewhere.
  Policy q = tiny_policy(4);
  o.ema_decay = 0;
  o.checkpoint.clear();
  fec::policy::train_sfp(q, data, o);
  EXPECT_GT(max_abs_diff(fec::nn::state_dict<float>(q).at("velocity.out.weight"), sd.at("velocity.out.weight")), 1e-4);
  o.ema_decay = 1.0;
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { fec::policy::train_sfp(q, data, o); }, {"ema_decay must be in [0, 1)"}));
  std::filesystem::remove(path);
}

}  // namespace FEC_TEST_UNIT

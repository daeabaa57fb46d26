// tests/kitchen/bc_test.cpp: the kitchen's side of BC (kitchen/bc.hpp): an episode as a
// BCDemo (frames in [0, 1] channel-first, proprioception, actions), the controller's history
// and future indexing, and refused policies and futures.
#include <gtest/gtest.h>

#include "kitchen/bc.hpp"
#include "kitchen_test_util.hpp"
#include "support/expect_error.hpp"

namespace FEC_TEST_UNIT {

using fec::index_t;
using fec::Tensor;
using fec::Var;
using Policy = fec::kitchen::test::SmallBCPolicy;
namespace kitchen = fec::kitchen;
using fec::testing::throws_with;

using fec::kitchen::test::small_bc_policy;

kitchen::RecordOptions small_record() { return {.width = 16, .height = 16}; }

TEST(KitchenBC, EpisodeAsDemonstration) {
  const kitchen::Episode ep = kitchen::record_episode(kitchen::TaskId::turn_on_led, 3, small_record());
  ASSERT_TRUE(ep.succeeded());
  const auto d = kitchen::to_bc_demo(ep, 1);
  const index_t n = ep.steps() + 1;
  ASSERT_EQ(d.frames.shape(), fec::Shape({n, 1, 3, 16, 16}));
  ASSERT_EQ(d.proprio.shape(), fec::Shape({n, kitchen::kProprioDim}));
  ASSERT_EQ(d.actions.shape(), fec::Shape({n - 1, 7}));
  EXPECT_EQ(d.task, 1);
  // channel-first, scaled to [0, 1]
  const auto* px = ep.frames[2].pixel(5, 9);
  for (int c = 0; c < 3; ++c) EXPECT_FLOAT_EQ(d.frames.at({2, 0, c, 9, 5}), px[c] / 255.0f);
  EXPECT_FLOAT_EQ(d.proprio.at({4, 0}), float(ep.states[4].ee.position.x()));
  EXPECT_FLOAT_EQ(d.proprio.at({4, 6}), float(ep.states[4].ee.opening));
  EXPECT_FLOAT_EQ(d.actions.at({3, 6}), float(ep.actions[3][6]));
  // It fits a dataset of a policy with the kitchen's sizes and is refused by another.
  Policy p = small_bc_policy();
  fec::policy::BCDataset<float> data(p);
  data.add(p, d);
  EXPECT_EQ(data.num_samples(), ep.steps());
  Policy q = small_bc_policy(5);
  fec::policy::BCDataset<float> other(q);
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { other.add(q, d); }, {"proprioception [", ", 5]"}));
}

TEST(KitchenBC, ControllerKeepsTheHistoryAndReadsTheFuture) {
  Policy p = small_bc_policy();
  const kitchen::Episode demo = kitchen::record_episode(kitchen::TaskId::open_drawer, 5, small_record());
  kitchen::KitchenEnv env({.task = "open_drawer", .render = true, .width = 16, .height = 16});
  kitchen::BCController<Policy> c(p, 0);
  const auto& first = env.reset(5);
  c.begin(first, fec::conditioning::FutureCondition::gt_future, &demo);
  const auto& d0 = c.decide(0);
  EXPECT_EQ(d0.features.shape(), fec::Shape({1, 16}));
  EXPECT_EQ(d0.g.shape(), fec::Shape({1, 5}));
  EXPECT_EQ(d0.action.shape(), fec::Shape({1, 7}));
  // Reset from the same seed: the first observation is the demonstration's first frame, so the
  // decision equals the policy's on a batch built by the dataset for step 0.
  fec::policy::BCDataset<float> data(p);
  data.add(p, kitchen::to_bc_demo(demo, 0));
  auto batch = data.make_batch(1);
  const std::vector<fec::policy::BCSample> s{{0, 0}};
  data.fill(s, batch);
  fec::NoGradGuard ng;
  const auto out = p.forward(batch.input(p));
  for (index_t j = 0; j < 16; ++j) EXPECT_FLOAT_EQ(d0.features.at({0, j}), out.features.value().at({0, j}));
  // Replaying the demonstration's actions keeps the controller in step with the dataset.
  for (int t = 0; t < 3; ++t) {
    const auto& r = env.step(demo.actions[t]);
    c.observe(r.observation);
  }
  const auto& d3 = c.decide(3);
  const std::vector<fec::policy::BCSample> s3{{0, 3}};
  data.fill(s3, batch);
  const auto out3 = p.forward(batch.input(p));
  for (index_t j = 0; j < 16; ++j) EXPECT_FLOAT_EQ(d3.features.at({0, j}), out3.features.value().at({0, j}));
  for (index_t j = 0; j < 5; ++j) EXPECT_FLOAT_EQ(d3.g.at({0, j}), p.future(Var<float>(batch.future)).value().at({0, j}));
}

TEST(KitchenBC, ControllerAppliesTheTemporalTransformToTheFuture) {
  // Rate warp 1.25 over T = 4: the controller reads rint(1.25 * 3) + 1 = 5 frames of the future
  // window (rint(linspace(t+1, L, 5))) and keeps those at rint(1.25 i) = 0, 1, 2, 4.
  Policy p = small_bc_policy();
  const kitchen::Episode demo = kitchen::record_episode(kitchen::TaskId::open_drawer, 5, small_record());
  kitchen::KitchenEnv env({.task = "open_drawer", .render = true, .width = 16, .height = 16});
  kitchen::BCController<Policy> c(p, 0);
  c.begin(env.reset(5), fec::conditioning::FutureCondition::gt_future, &demo, fec::conditioning::RateWarp{1.25});
  const int t = 2;
  const Tensor<float> g = c.decide(t).g;
  fec::NoGradGuard ng;
  const index_t n = static_cast<index_t>(demo.frames.size());
  const Tensor<float> emb = p.embed(Var<float>(kitchen::frames_tensor(demo.frames).reshape({n, 3, 16, 16}))).value();
  const auto src = fec::policy::BCDataset<float>::future_indices(t, demo.steps(), 5);
  const index_t d_e = emb.size(1);
  Tensor<float> clip = Tensor<float>::empty({1, 4, d_e});
  const index_t pick[4] = {0, 1, 2, 4};
  for (index_t i = 0; i < 4; ++i) std::copy_n(emb.data() + src[pick[i]] * d_e, d_e, clip.data() + i * d_e);
  const Tensor<float> g_ref = p.future(Var<float>(clip)).value();
  for (index_t j = 0; j < 5; ++j) EXPECT_FLOAT_EQ(g.at({0, j}), g_ref.at({0, j})) << j;
  // The identity reads exactly the frames of training (the test above), a shift moves them.
  c.begin(env.reset(5), fec::conditioning::FutureCondition::gt_future, &demo, fec::conditioning::Shift{2});
  const Tensor<float> g_shift = c.decide(t).g;
  bool differs = false;
  for (index_t j = 0; j < 5; ++j) differs = differs || g_shift.at({0, j}) != g.at({0, j});
  EXPECT_TRUE(differs);
  EXPECT_TRUE(throws_with<fec::ValueError>(
      [&] { c.begin(env.reset(5), fec::conditioning::FutureCondition::gt_future, &demo, fec::conditioning::Shift{4}); },
      {"shift", "4"}));
}

TEST(KitchenBC, FutureEpisodeStretchesAClipOverTheNominalLength) {
  std::vector<kitchen::Image> clip;
  for (int k = 0; k < 4; ++k) clip.push_back({2, 2, std::vector<std::uint8_t>(12, static_cast<std::uint8_t>(10 * k))});
  const kitchen::Episode ep = kitchen::future_episode(clip, 6, kitchen::TaskId::turn_on_led, 9);
  EXPECT_EQ(ep.steps(), 6);
  EXPECT_EQ(ep.task, kitchen::TaskId::turn_on_led);
  EXPECT_EQ(ep.seed, 9u);
  ASSERT_EQ(ep.frames.size(), 7u);
  // frame j = clip[rint(j * 3 / 6)], ties to even: 0, 0, 1, 2, 2, 2, 3.
  const int expected[7] = {0, 0, 1, 2, 2, 2, 3};
  for (int j = 0; j < 7; ++j) EXPECT_EQ(ep.frames[j].rgb[0], 10 * expected[j]) << j;
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { kitchen::future_episode({}, 6); }, {"future_episode()", "0 frames"}));
}

TEST(KitchenBC, RefusesPoliciesAndFuturesThatDoNotFit) {
  Policy wrong = small_bc_policy(5);
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { kitchen::BCController<Policy>(wrong, 0); },
                                           {"8 proprioception values", "1 cameras, 5"}));
  Policy p = small_bc_policy();
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { kitchen::BCController<Policy>(p, 2); }, {"task id 2", "0..1"}));
  kitchen::KitchenEnv env({.task = "turn_on_led", .render = true, .width = 16, .height = 16});
  kitchen::BCController<Policy> c(p, 0);
  EXPECT_TRUE(throws_with<fec::ValueError>(
      [&] { c.begin(env.reset(1), fec::conditioning::FutureCondition::gt_future, nullptr); }, {"GTFuture needs a demonstration"}));
  const kitchen::Episode big = kitchen::record_episode(kitchen::TaskId::turn_on_led, 1, {.width = 32, .height = 32});
  EXPECT_TRUE(throws_with<fec::ShapeError>(
      [&] { c.begin(env.reset(1), fec::conditioning::FutureCondition::wrong_future, &big); }, {"32x32", "16x16"}));
  // The null future needs no demonstration.
  c.begin(env.reset(1), fec::conditioning::FutureCondition::no_future, nullptr);
  EXPECT_EQ(c.decide(0).action.shape(), fec::Shape({1, 7}));
}

}  // namespace FEC_TEST_UNIT

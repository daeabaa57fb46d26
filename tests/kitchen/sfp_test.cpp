// tests/kitchen/sfp_test.cpp: the kitchen's side of the streaming flow policy (kitchen/sfp.hpp):
// an episode streams the policy's actions with the observer's inputs (the first action is
// next_action() on the input the dataset builds for step 0), replays exactly from its seed,
// and a policy that does not fit the kitchen is refused.
#include <gtest/gtest.h>

#include "fec/encoders/conv_encoder.hpp"
#include "kitchen/sfp.hpp"
#include "support/expect_error.hpp"

namespace FEC_TEST_UNIT {

using fec::index_t;
using Encoder = fec::encoders::ConvEncoder<float>;
using Policy = fec::policy::SfpPolicy<Encoder>;
namespace kitchen = fec::kitchen;
using fec::testing::throws_with;

Policy small_sfp(index_t proprio = kitchen::kProprioDim) {
  fec::Generator gen(0);
  Encoder e({.in_channels = 3, .width = 4, .depth = 3, .max_width = 8, .embedding_dim = 6, .groups = 0, .pool_size = 2},
            gen);
  fec::policy::SfpPolicyOptions o = fec::policy::sfp_fec_options();
  o.history = 3;
  o.proprio_dim = proprio;
  o.future = {.frames = 4, .bins = 2, .cond_dim = 5};
  o.num_tasks = 2;
  o.obs_dim = 8;
  o.velocity_hidden = {16, 16};
  o.gripper_hidden = {8};
  return Policy(std::move(e), o, gen);
}

TEST(KitchenSfp, StreamsTheObserversInputsAndReplaysFromItsSeed) {
  Policy p = small_sfp();
  const kitchen::RecordOptions rec{.width = 16, .height = 16};
  const kitchen::Episode demo = kitchen::record_episode(kitchen::TaskId::open_drawer, 5, rec);
  // The observer's input at step 0 is the dataset's for step 0 of the same seed's demonstration.
  kitchen::KitchenObserver<Policy> obs(p, 0, "test");
  kitchen::KitchenEnv env({.task = "open_drawer", .render = true, .width = 16, .height = 16});
  obs.begin(env.reset(5), fec::conditioning::FutureCondition::gt_future, &demo);
  fec::policy::BCDataset<float> data(p);
  data.add(p, kitchen::to_bc_demo(demo, 0));
  auto batch = data.make_batch(1);
  const fec::policy::BCSample s0{0, 0};
  data.fill(std::span(&s0, 1), batch);
  fec::Generator g1(9), g2(9);
  p.reset_stream();
  const auto a = p.next_action(obs.input(0), g1);
  const std::vector<float> first(a.begin(), a.end());
  p.reset_stream();
  const auto b = p.next_action(batch.input(p), g2);
  EXPECT_EQ(first, std::vector<float>(b.begin(), b.end()));
  // Whole episodes: the same seed plays the same episode.
  const kitchen::BCEvalOptions eo{.max_steps = 30, .record = rec};
  const auto r1 = kitchen::run_sfp_episode(p, kitchen::TaskId::open_drawer, 0, 5,
                                           fec::conditioning::FutureCondition::gt_future, &demo, eo);
  const auto r2 = kitchen::run_sfp_episode(p, kitchen::TaskId::open_drawer, 0, 5,
                                           fec::conditioning::FutureCondition::gt_future, &demo, eo);
  EXPECT_GT(r1.steps, 0);
  EXPECT_EQ(r1.steps, r2.steps);
  EXPECT_EQ(r1.success, r2.success);
  EXPECT_EQ(r1.invalid, r2.invalid);
  const auto wins = kitchen::evaluate_sfp(p, {kitchen::TaskId::open_drawer, kitchen::TaskId::turn_on_led}, 1,
                                          {fec::conditioning::FutureCondition::no_future}, false, eo);
  EXPECT_EQ(wins.size(), 2u);
}

TEST(KitchenSfp, RefusesAPolicyThatDoesNotFit) {
  Policy wrong = small_sfp(5);
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { kitchen::KitchenObserver<Policy>(wrong, 0, "run_sfp_episode"); },
                                           {"run_sfp_episode()", "8 proprioception values", "1 cameras, 5"}));
  Policy p = small_sfp();
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { kitchen::KitchenObserver<Policy>(p, 2, "run_sfp_episode"); },
                                           {"task id 2", "0..1"}));
}

}  // namespace FEC_TEST_UNIT

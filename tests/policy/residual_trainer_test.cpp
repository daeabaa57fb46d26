// tests/policy/residual_trainer_test.cpp: the BC+RL loop (policy::train_residual) on a toy
// ResidualTask whose BC action falls just short: the task succeeds when the arm command exceeds
// the base by more than 0.05, which only a residual can do. Checks: step 0's evaluation is BC
// alone (delta = 0: no success), the loop learns a residual that succeeds (a measured
// threshold, fixed seed), the logs (CSV, JSON lines) hold every evaluation, the same seed gives
// the same curve bitwise, and refused options.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <string>

#include "fec/policy/residual_trainer.hpp"
#include "support/expect_error.hpp"

namespace FEC_TEST_UNIT {

using fec::index_t;

/// State: a random "context" c in [-1, 1] (features = [c, 1], g = [c]); base action [0.2 c, 1].
/// Success when action[0] > base[0] + 0.05; otherwise a timeout after 5 steps.
class ShortfallTask {
 public:
  void reset(std::uint64_t seed) {
    fec::Generator g(seed);
    c_ = static_cast<float>(g.uniform(-1, 1));
    features_ = {c_, 1.0f};
    g_ = {c_};
    base_ = {0.2f * c_, 1.0f};
    steps_ = 0;
    done_ = false;
  }
  fec::policy::ResidualObservation<float> observation() const { return {features_, g_, base_}; }
  fec::rl::FecRewardEvents step(std::span<const float> action) {
    ++steps_;
    fec::rl::FecRewardEvents e;
    e.success = action[0] > base_[0] + 0.05f;
    e.timeout = !e.success && steps_ >= 5;
    done_ = e.success || e.timeout;
    return e;
  }
  bool done() const { return done_; }

 private:
  float c_ = 0;
  std::vector<float> features_, g_, base_;
  int steps_ = 0;
  bool done_ = true;
};
static_assert(fec::policy::ResidualTask<ShortfallTask, float>);

fec::policy::ResidualTD3<float> make_agent(std::uint64_t seed, fec::policy::ResidualTrainOptions& o) {
  fec::Generator gen(seed);
  fec::policy::ResidualActorOptions ao{.feature_dim = 2, .cond_dim = 1, .action_dim = 2, .hidden = {32, 32},
                                       .delta_scale = {0.1, 2.0}};
  fec::policy::ResidualCriticOptions co{.feature_dim = 2, .cond_dim = 1, .action_dim = 2, .hidden = {32, 32}};
  fec::policy::ResidualActor<float> actor(ao, gen);
  fec::policy::ResidualCritic<float> c1(co, gen), c2(co, gen);
  fec::rl::TD3Options base = fec::rl::fec_finetune();
  base.batch_size = 64;
  base.actor_lr = base.critic_lr = 1e-3;
  base.start_steps = 300;
  o.td3 = fec::policy::residual_td3_options(ao, base);
  return fec::policy::ResidualTD3<float>(std::move(actor), std::move(c1), std::move(c2), o.td3);
}

fec::policy::ResidualTrainOptions toy_options() {
  fec::policy::ResidualTrainOptions o;
  o.total_steps = 1500;
  o.update_after = 200;
  o.buffer_capacity = 5000;
  o.eval_every = 500;
  o.eval_episodes = 20;
  o.seed = 3;
  o.progress = false;
  return o;
}

TEST(ResidualTrainer, LearnsAResidualThatBCLacks) {
  const auto dir = std::filesystem::temp_directory_path() / "fec_residual_trainer_test";
  std::filesystem::create_directories(dir);
  auto o = toy_options();
  o.csv = dir / "eval.csv";
  o.jsonl = dir / "eval.jsonl";
  auto agent = make_agent(1, o);
  ShortfallTask task, eval_task;
  const auto r = fec::policy::train_residual<float>(agent, task, eval_task, o);
  ASSERT_EQ(r.evaluations.size(), 4u);  // steps 0, 500, 1000, 1500
  EXPECT_EQ(r.evaluations.front().step, 0);
  EXPECT_EQ(r.evaluations.front().success_rate, 0.0);  // delta = 0: the BC action alone
  EXPECT_EQ(r.evaluations.front().mean_length, 5.0);
  EXPECT_GE(r.evaluations.back().success_rate, 0.9) << "measured " << r.evaluations.back().success_rate;
  EXPECT_EQ(r.evaluations.back().updates, 1500 - 200 + 1);
  EXPECT_GT(r.episodes, 0);
  // The logs: a header and one row per evaluation; one JSON object per line.
  std::ifstream csv(o.csv), jsonl(o.jsonl);
  std::string line;
  int rows = 0;
  std::getline(csv, line);
  EXPECT_EQ(line.rfind("step,success_rate,", 0), 0u);
  while (std::getline(csv, line)) ++rows;
  EXPECT_EQ(rows, 4);
  rows = 0;
  while (std::getline(jsonl, line)) {
    const auto j = nlohmann::json::parse(line);
    EXPECT_EQ(j.at("step").get<index_t>(), r.evaluations[rows].step);
    EXPECT_EQ(j.at("success_rate").get<double>(), r.evaluations[rows].success_rate);
    ++rows;
  }
  EXPECT_EQ(rows, 4);
  // Same seeds, same curve.
  auto o2 = toy_options();
  auto agent2 = make_agent(1, o2);
  ShortfallTask task2, eval2;
  const auto r2 = fec::policy::train_residual<float>(agent2, task2, eval2, o2);
  for (std::size_t i = 0; i < r.evaluations.size(); ++i) {
    EXPECT_EQ(r.evaluations[i].mean_return, r2.evaluations[i].mean_return);
    EXPECT_EQ(r.evaluations[i].critic_loss, r2.evaluations[i].critic_loss);
  }
  std::filesystem::remove_all(dir);
}

TEST(ResidualTrainer, RefusesOptionsThatDoNotFit) {
  auto o = toy_options();
  auto agent = make_agent(1, o);
  ShortfallTask task, eval_task;
  auto bad = o;
  bad.update_after = 10;  // below the batch of 64
  EXPECT_TRUE(fec::testing::throws_with<fec::ValueError>(
      [&] { fec::policy::train_residual<float>(agent, task, eval_task, bad); }, {"update_after 10", "batch size 64"}));
  bad = o;
  bad.eval_episodes = 0;
  EXPECT_TRUE(fec::testing::throws_with<fec::ValueError>(
      [&] { fec::policy::train_residual<float>(agent, task, eval_task, bad); }, {"eval_episodes must be >= 1"}));
  // An agent whose target bounds are not the actor's limits.
  auto o3 = toy_options();
  fec::Generator gen(0);
  fec::policy::ResidualActorOptions ao{.feature_dim = 2, .cond_dim = 1, .action_dim = 2, .hidden = {8},
                                       .delta_scale = {0.1, 2.0}};
  fec::policy::ResidualCriticOptions co{.feature_dim = 2, .cond_dim = 1, .action_dim = 2, .hidden = {8}};
  auto td3 = fec::rl::fec_finetune();
  td3.batch_size = 64;
  td3.action_bounds = {1.0, 1.0};
  fec::policy::ResidualTD3<float> wrong(fec::policy::ResidualActor<float>(ao, gen), fec::policy::ResidualCritic<float>(co, gen),
                                        fec::policy::ResidualCritic<float>(co, gen), td3);
  EXPECT_TRUE(fec::testing::throws_with<fec::ValueError>(
      [&] { fec::policy::train_residual<float>(wrong, task, eval_task, o3); }, {"action_bounds", "delta_scale"}));
  // A task whose sizes differ from the actor's.
  fec::policy::ResidualActorOptions ao4 = ao;
  ao4.feature_dim = 3;
  fec::policy::ResidualCriticOptions co4 = co;
  co4.feature_dim = 3;
  fec::policy::ResidualTD3<float> big(fec::policy::ResidualActor<float>(ao4, gen), fec::policy::ResidualCritic<float>(co4, gen),
                                      fec::policy::ResidualCritic<float>(co4, gen), fec::policy::residual_td3_options(ao4, td3));
  auto o4 = toy_options();
  o4.total_steps = 1;
  EXPECT_TRUE(fec::testing::throws_with<fec::ShapeError>(
      [&] { fec::policy::train_residual<float>(big, task, eval_task, o4); }, {"features 3", "the task gives 2"}));
}

}  // namespace FEC_TEST_UNIT

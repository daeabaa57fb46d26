// tests/bad_input/bad_input_test.cpp: rows of docs/bad_input.md that the areas' own tests do
// not assert in the table's form (error type and the values the message names): conditioning,
// encoders, convolution options, optimizers, the kitchen and Pendulum environments, the replay
// buffer and grounding.
#include <gtest/gtest.h>

#include <limits>
#include <span>
#include <utility>
#include <vector>

#include "fec/conditioning/future_condition.hpp"
#include "fec/conditioning/future_conditioner.hpp"
#include "fec/conditioning/temporal_bins.hpp"
#include "fec/encoders/conv_encoder.hpp"
#include "fec/encoders/resnet.hpp"
#include "fec/grounding.hpp"
#include "fec/nn/conv.hpp"
#include "fec/optim/adam.hpp"
#include "fec/optim/clip_grad.hpp"
#include "fec/optim/lr_scheduler.hpp"
#include "fec/rl/replay_buffer.hpp"
#include "grounding/grounding_fixtures.hpp"
#include "kitchen/env.hpp"
#include "pendulum.hpp"
#include "support/expect_error.hpp"

namespace FEC_TEST_UNIT {

using fec::Generator;
using fec::IoError;
using fec::ParseError;
using fec::ShapeError;
using fec::Tensor;
using fec::ValueError;
using fec::Var;
using fec::testing::throws_with;

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

TEST(BadInput, TemporalBinsRefusesZeroBinsEmptyClipsAndWrongRank) {
  const Var<float> e(Tensor<float>::zeros({2, 8, 4}));
  EXPECT_TRUE(throws_with<ValueError>([&] { fec::conditioning::temporal_bins(e, 0); },
                                      {"temporal_bins()", "got B = 0"}));
  EXPECT_TRUE(throws_with<ValueError>(
      [&] { fec::conditioning::temporal_bins(Var<float>(Tensor<float>::zeros({2, 0, 4})), 2); },
      {"temporal_bins()", "the clip is empty (T = 0)"}));
  EXPECT_TRUE(throws_with<ShapeError>(
      [&] { fec::conditioning::temporal_bins(Var<float>(Tensor<float>::zeros({5})), 2); },
      {"temporal_bins(): expected embeddings [..., T, d_e], got [5]"}));
}

TEST(BadInput, FutureConditionerRefusesZeroBinsEmptyClipsAndOtherChannels) {
  using Conditioner = fec::conditioning::FutureConditioner<fec::encoders::ConvEncoder<float>>;
  Generator gen(1);
  auto make = [&](fec::index_t bins) {
    return Conditioner(fec::encoders::ConvEncoder<float>({.width = 4, .depth = 2, .embedding_dim = 8, .groups = 2}, gen),
                       {.frames = 4, .bins = bins, .cond_dim = 8}, gen);
  };
  EXPECT_TRUE(throws_with<ValueError>([&] { make(0); }, {"FutureConditioner", "got B = 0"}));
  Conditioner c = make(2);
  EXPECT_TRUE(throws_with<ValueError>([&] { c.embed(Var<float>(Tensor<float>::zeros({1, 0, 3, 8, 8}))); },
                                      {"FutureConditioner::embed()", "[1, 0, 3, 8, 8]", "is empty"}));
  EXPECT_TRUE(throws_with<ShapeError>([&] { c.embed(Var<float>(Tensor<float>::zeros({1, 4, 1, 8, 8}))); },
                                      {"FutureConditioner::embed()", "takes 3 channels", "[1, 4, 1, 8, 8]"}));
}

TEST(BadInput, UnknownFutureConditionNamesListTheValidOnes) {
  EXPECT_TRUE(throws_with<ValueError>([] { fec::conditioning::parse_future_condition("GoodFuture"); },
                                      {"unknown condition 'GoodFuture'", "NoFuture, GTFuture, GenFuture, WrongFuture"}));
}

TEST(BadInput, EncodersRefuseWrongRanksAndAConstForwardInTrainingMode) {
  Generator gen(2);
  const fec::encoders::ConvEncoder<float> conv({.width = 4, .depth = 2, .embedding_dim = 8, .groups = 2}, gen);
  EXPECT_TRUE(throws_with<ShapeError>([&] { conv.forward(Var<float>(Tensor<float>::zeros({3, 16, 16}))); },
                                      {"ConvEncoder::forward()", "got [3, 16, 16]"}));
  fec::encoders::ResNet18<float> resnet({.width = 4}, gen);
  EXPECT_TRUE(throws_with<ShapeError>([&] { resnet.forward(Var<float>(Tensor<float>::zeros({3, 32, 32}))); },
                                      {"ResNet18::forward(): expected rank-4 input (N,C,H,W), got [3, 32, 32]"}));
  // Training mode updates batch norm's running statistics: a const model cannot.
  fec::nn::train<float>(resnet);
  const Var<float> x(Tensor<float>::zeros({2, 3, 32, 32}));
  EXPECT_TRUE(throws_with<ValueError>([&] { std::as_const(resnet).forward(x); },
                                      {"BatchNorm2d::forward()", "which a const module cannot"}));
}

TEST(BadInput, ConvolutionsRefuseANegativeKernelSize) {
  Generator gen(3);
  EXPECT_TRUE(throws_with<ValueError>([&] { fec::nn::Conv2d<float>({.in = 2, .out = 2, .kernel = -1}, gen); },
                                      {"Conv2d: kernel size must be >= 1, got (-1, -1)"}));
  EXPECT_TRUE(throws_with<ValueError>(
      [&] { fec::nn::Conv3d<float>({.in = 2, .out = 2, .kernel = {1, 3, -3}}, gen); },
      {"Conv3d: kernel size must be >= 1, got (1, 3, -3)"}));
}

TEST(BadInput, OptimizersSchedulersAndClippingRefuseInvalidOptions) {
  Var<float> w(Tensor<float>::ones({3}), true);
  EXPECT_TRUE(throws_with<ValueError>([&] { fec::optim::AdamW<float>({w}, {.lr = -1}); },
                                      {"AdamW", "invalid learning rate -1"}));
  fec::optim::AdamW<float> opt({w});
  EXPECT_TRUE(throws_with<ValueError>([&] { fec::optim::StepLR(opt, {.step_size = 0}); },
                                      {"StepLR: step_size must be >= 1, got 0"}));
  EXPECT_TRUE(throws_with<ValueError>([&] { fec::optim::clip_grad_norm_<float>({w}, -1.0); },
                                      {"clip_grad_norm_(): max_norm must be >= 0, got -1"}));
}

TEST(BadInput, KitchenEnvRefusesNaNActionsWrongSizesAndUnknownTasks) {
  fec::kitchen::KitchenEnv env({.task = "open_drawer"});
  env.reset(1);
  const std::vector<double> nan_action{0, 0, kNaN, 0, 0, 0, 1}, six(6, 0.0);
  EXPECT_TRUE(throws_with<ValueError>([&] { env.step(nan_action); }, {"KitchenEnv::step()", "action[2] is nan"}));
  EXPECT_TRUE(throws_with<ValueError>([&] { env.step(six); }, {"KitchenEnv::step()", "got 6 values"}));
  EXPECT_TRUE(throws_with<ValueError>([] { fec::kitchen::KitchenEnv({.task = "open_fridge"}); },
                                      {"unknown task 'open_fridge'", "valid tasks: "}));
}

TEST(BadInput, PendulumRefusesANaNTorque) {
  fec::examples::Pendulum env;
  env.reset(0);
  const double nan = kNaN;
  EXPECT_TRUE(throws_with<ValueError>([&] { env.step(std::span<const double>(&nan, 1)); },
                                      {"Pendulum::step(): the torque is NaN"}));
  EXPECT_TRUE(throws_with<ValueError>([&] { env.restore(0.0, 1.0, 200); },
                                      {"Pendulum::restore()", "episode_steps 200"}));
}

TEST(BadInput, ReplayBufferRefusesANaNAction) {
  fec::rl::ReplayBuffer<float> buffer(4, {{"obs", {2}}, {"action", {1}}});
  const float obs[2] = {0, 0}, nan = std::numeric_limits<float>::quiet_NaN();
  EXPECT_TRUE(throws_with<ValueError>(
      [&] { buffer.add({std::span<const float>(obs), std::span<const float>(&nan, 1)}); },
      {"ReplayBuffer::add()", "field 'action' value 0 is nan"}));
  EXPECT_EQ(buffer.size(), 0);
}

TEST(BadInput, GroundingRefusesUnknownTasksUnreadableFilesAndCommandsItCannotGround) {
  using namespace fec::grounding;
  EXPECT_TRUE(throws_with<IoError>([] { load_ontology("/nonexistent/ontology.json", "calvin"); },
                                   {"cannot open", "/nonexistent/ontology.json"}));
  EXPECT_TRUE(throws_with<ParseError>([] { TaskSpec::parse("{\"scene\": calvin}"); }, {"is not valid JSON"}));
  const Ontology oi = fec::test::kitchen("calvin").initialise(fec::test::default_state("calvin"));
  TaskSpec spec = canonical_spec(oi, *oi.find_task("open_drawer"));
  spec.task = "fly_away";
  EXPECT_TRUE(throws_with<ValueError>([&] { check_spec(spec, oi); },
                                      {"check_spec()", "'fly_away' is not a task of scene calvin"}));
  EXPECT_TRUE(throws_with<GroundingError>([&] { RuleReasoner().ground("bake a cake", oi); },
                                          {"RuleReasoner::ground(): no task of scene calvin matches"}));
  TaskSpec short_spec = canonical_spec(oi, *oi.find_task("open_drawer"));
  short_spec.constraints.frames = 1;
  EXPECT_TRUE(throws_with<ValueError>([&] { roll_out(short_spec, oi); }, {"roll_out()", "got 1"}));
}

}  // namespace FEC_TEST_UNIT

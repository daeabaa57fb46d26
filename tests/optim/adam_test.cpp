// Adam and AdamW: PyTorch parity (fixtures from make_fixtures.py), per-parameter step counts,
// option checks, and a learning test (Adam fits a linear regression).
#include <gtest/gtest.h>

#include <cmath>
#include <iostream>

#include "fec/core.hpp"
#include "fec/nn/linear.hpp"
#include "optim_test_util.hpp"

namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)
using fec::Tensor;
using fec::Var;
using fec::optim::Adam;
using fec::optim::AdamW;

const char* const kAdamConfigs[] = {"adam", "adam_amsgrad", "adam_l2", "adamw", "adamw_amsgrad"};

TEST(Adam, MatchesTorchInDouble) {
  for (const char* name : kAdamConfigs) fec::testing::check_parity<double>(name, 1e-12);
}

TEST(Adam, MatchesTorchInFloat) {
  for (const char* name : kAdamConfigs) fec::testing::check_parity<float>(name, 1e-5);
}

TEST(Adam, StepIsCountedPerParameter) {
  fec::testing::ParityProblem<double> prob;
  auto opt = fec::testing::make_parity_optimizer<double>("adam", prob.params);
  for (int step = 1; step <= 10; ++step) {
    prob.set_grads(step);
    opt->step();
  }
  EXPECT_EQ(opt->param_step(0), 10);
  EXPECT_EQ(opt->param_step(1), 8);  // no gradient on steps 3 and 7
}

TEST(Adam, FirstStepMovesEachElementByAboutLr) {
  // m_hat = g, v_hat = g^2 at t = 1, so the update is lr * g / (|g| + eps).
  Var<double> p = fec::param(Tensor<double>::from({3}, {0.0, 1.0, -2.0}));
  Adam<double> opt({p}, {.lr = 0.01});
  p.mutable_grad() = Tensor<double>::from({3}, {3.0, -0.5, 1e-3});
  opt.step();
  EXPECT_NEAR(p.value()[0], -0.01 * 3.0 / (3.0 + 1e-8), 1e-15);
  EXPECT_NEAR(p.value()[1], 1.0 + 0.01 * 0.5 / (0.5 + 1e-8), 1e-15);
  EXPECT_NEAR(p.value()[2], -2.0 - 0.01 * 1e-3 / (1e-3 + 1e-8), 1e-15);
}

TEST(AdamW, DecaysWeightsEvenWithoutGradientSignal) {
  // A zero gradient leaves m = v = 0, so AdamW's update is p * (1 - lr * wd) exactly.
  Var<double> p = fec::param(Tensor<double>::from({2}, {2.0, -4.0}));
  AdamW<double> opt({p}, {.lr = 0.1, .weight_decay = 0.5});
  p.mutable_grad() = Tensor<double>::zeros({2});
  opt.step();
  EXPECT_DOUBLE_EQ(p.value()[0], 2.0 * (1 - 0.05));
  EXPECT_DOUBLE_EQ(p.value()[1], -4.0 * (1 - 0.05));
  EXPECT_DOUBLE_EQ(AdamW<float>({fec::param(Tensor<float>::ones({1}))}).weight_decay(), double(1e-2f));  // torch's default
  EXPECT_EQ(Adam<float>({fec::param(Tensor<float>::ones({1}))}).weight_decay(), 0.0);
}

TEST(Adam, RejectsInvalidOptions) {
  auto message = [](fec::optim::AdamOptions o) {
    try {
      Adam<float>({fec::param(Tensor<float>::ones({1}))}, o);
    } catch (const fec::ValueError& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  EXPECT_NE(message({.lr = -1e-3}).find("Adam: invalid learning rate -0.001"), std::string::npos);
  EXPECT_NE(message({.betas = {1.0, 0.999}}).find("Adam: invalid beta1 1"), std::string::npos);
  EXPECT_NE(message({.betas = {0.9, -0.1}}).find("Adam: invalid beta2 -0.1"), std::string::npos);
  EXPECT_NE(message({.eps = 0}).find("Adam: invalid eps 0"), std::string::npos);
  EXPECT_NE(message({.weight_decay = -0.1}).find("Adam: invalid weight_decay -0.1"), std::string::npos);
  EXPECT_NE(message({.lr = std::nan("")}).find("invalid learning rate"), std::string::npos);
  try {
    AdamW<float>({fec::param(Tensor<float>::ones({1}))}, {.eps = -1});
    ADD_FAILURE() << "no error";
  } catch (const fec::ValueError& e) {
    EXPECT_NE(std::string(e.what()).find("AdamW: invalid eps -1"), std::string::npos) << e.what();
  }
}

TEST(Adam, FitsALinearRegression) {
  // y = X w + b + 0.01 noise, 256 samples, 5 features; full-batch Adam on nn::Linear.
  fec::Generator gen(2024);
  const Tensor<float> x = fec::randn<float>({256, 5}, gen);
  const Tensor<float> w_true = Tensor<float>::from({5}, {1.5f, -2.0f, 0.5f, 3.0f, -1.0f});
  const float b_true = 0.7f;
  const Tensor<float> noise = fec::randn<float>({256}, gen, 0.0, 0.01);
  Tensor<float> y = Tensor<float>::empty({256, 1});
  for (fec::index_t i = 0; i < 256; ++i) {
    float s = b_true + noise[i];
    for (fec::index_t j = 0; j < 5; ++j) s += x.at({i, j}) * w_true[j];
    y[i] = s;
  }
  fec::nn::Linear<float> model({.in = 5, .out = 1}, gen);
  Adam<float> opt(fec::nn::parameters<float>(model), {.lr = 0.05});
  const Var<float> xv(x), yv(y);
  float first = 0, last = 0;
  for (int it = 0; it < 300; ++it) {
    opt.zero_grad();
    Var<float> loss = fec::mse_loss(model(xv), yv);
    if (it == 0) first = loss.item();
    last = loss.item();
    loss.backward();
    opt.step();
  }
  std::cout << "[ measured ] linear regression: loss " << first << " -> " << last << " after 300 Adam steps\n";
  // Measured (seed 2024): initial loss 15.66, after 300 steps 9.3e-5 (noise variance 1e-4).
  EXPECT_GT(first, 5.0f);
  EXPECT_LT(last, 2e-4f) << "initial loss " << first;
  for (fec::index_t j = 0; j < 5; ++j) EXPECT_NEAR(model.weight().value()[j], w_true[j], 5e-3);
  EXPECT_NEAR(model.bias().value()[0], b_true, 5e-3);
}
}  // namespace FEC_TEST_UNIT

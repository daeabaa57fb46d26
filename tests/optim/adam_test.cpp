// Adam and AdamW: PyTorch parity (fixtures from make_fixtures.py), per-parameter step counts,
// option checks, and a learning test (Adam fits a linear regression).
#include <gtest/gtest.h>

#include <bit>
#include <cstdint>
#include <vector>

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

TEST(Adam, VectorPathGivesTheScalarLoopsBits) {
  // adam_kernel runs whole SIMD vectors (in -march builds with AVX2+FMA or AVX-512) and the
  // rest through adam_element; each element must get the same bits either way, so that the
  // result does not depend on where a chunk (or the thread count) cuts a parameter. Runs of
  // odd lengths, every option combination, and zero / negative-zero / tiny / huge gradients.
  constexpr fec::index_t n = 53;
  std::vector<float> g0(n), w0(n), m0(n), v0(n), vmax0(n);
  fec::Generator gen(7);
  for (fec::index_t i = 0; i < n; ++i) {
    g0[i] = static_cast<float>(gen.normal()) * (i % 7 == 0 ? 1e-20f : i % 11 == 0 ? 1e6f : 1.0f);
    w0[i] = static_cast<float>(gen.normal());
    m0[i] = static_cast<float>(gen.normal()) * 0.1f;
    v0[i] = static_cast<float>(gen.uniform01()) * 0.01f;
    vmax0[i] = i % 2 ? v0[i] * 2 : v0[i] * 0.5f;
  }
  g0[3] = 0.0f;
  g0[4] = -0.0f;
  w0[3] = 0.0f;
  m0[3] = 0.0f;
  const fec::optim::detail::AdamConstants<float> c{.b1 = 0.9f, .b2 = 0.999f, .one_minus_b1 = 0.1f,
                                                   .one_minus_b2 = 0.001f, .eps = 1e-8f,
                                                   .bias_correction2_sqrt = 0.0447f, .neg_step_size = -3e-3f,
                                                   .wd = 0.01f, .decay_factor = 0.99999f};
  for (int bits = 0; bits < 16; ++bits) {
    const fec::optim::detail::AdamFlags f{.maximize = (bits & 1) != 0, .decoupled = (bits & 2) != 0,
                                          .l2 = (bits & 6) == 4, .amsgrad = (bits & 8) != 0};
    std::vector<float> w1 = w0, m1 = m0, v1 = v0, x1 = vmax0, w2 = w0, m2 = m0, v2 = v0, x2 = vmax0;
    fec::optim::detail::adam_kernel(c, f, 0, n, w1.data(), g0.data(), m1.data(), v1.data(), x1.data());
    for (fec::index_t i = 0; i < n; ++i)
      fec::optim::detail::adam_element(c, f, i, w2.data(), g0.data(), m2.data(), v2.data(), x2.data());
    for (fec::index_t i = 0; i < n; ++i) {
      EXPECT_EQ(std::bit_cast<std::uint32_t>(w1[i]), std::bit_cast<std::uint32_t>(w2[i])) << bits << " w " << i;
      EXPECT_EQ(std::bit_cast<std::uint32_t>(m1[i]), std::bit_cast<std::uint32_t>(m2[i])) << bits << " m " << i;
      EXPECT_EQ(std::bit_cast<std::uint32_t>(v1[i]), std::bit_cast<std::uint32_t>(v2[i])) << bits << " v " << i;
      EXPECT_EQ(std::bit_cast<std::uint32_t>(x1[i]), std::bit_cast<std::uint32_t>(x2[i])) << bits << " vmax " << i;
    }
    EXPECT_NE(w1, w0);  // the update did something
  }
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

// tests/policy/sfp_toy_test.cpp: what flow policies are for, on a 2-D toy.
// Demonstrations go from (0, 0) to (0, 1) around an obstacle at (0, 0.5), left
// or right, 30/70. A FlowVelocityMLP trained on SFP's stabilised target (sigma0
// = 0.05, k = 2.5: the SFP authors' toy values) and rolled out with FlowStream
// from the start plus N(0, sigma0^2) ends in the two modes within 10 percentage
// points of the demonstrated split, with fewer than 5% of the rollouts between
// them
// (|x| < 0.25 at mid-course). An MSE-regression policy on the same data
// collapses onto the mean, between the modes. Fixed seeds.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <vector>

#include "fec/nn/linear.hpp"
#include "fec/ops/loss.hpp"
#include "fec/optim/adam.hpp"
#include "fec/policy/flow_matching.hpp"
#include "fec/policy/flow_stream.hpp"
#include "fec/policy/flow_velocity.hpp"

namespace FEC_TEST_UNIT {

using fec::index_t;
using fec::Tensor;
using fec::Var;

constexpr index_t kH = 8, kDemos = 2000;
constexpr double kRightShare = 0.7;

// kDemos chunks [kDemos, H, 2]: x = s 0.5 sin(pi tau), y = tau; s = +1 with
// probability 0.7.
Tensor<float> demonstrations(fec::Generator &gen) {
  Tensor<float> c = Tensor<float>::empty({kDemos, kH, 2});
  for (index_t n = 0; n < kDemos; ++n) {
    const double s = gen.uniform01() < kRightShare ? 1.0 : -1.0;
    for (index_t i = 0; i < kH; ++i) {
      const double tau = double(i) / double(kH - 1);
      c.at({n, i, 0}) = float(s * 0.5 * std::sin(std::numbers::pi * tau));
      c.at({n, i, 1}) = float(tau);
    }
  }
  return c;
}

// Mid-course x of a rollout: the mean of points 3 and 4 (demonstrations:
// +-0.487).
struct Split {
  double right = 0, left = 0, between = 0;
};
Split classify(const std::vector<double> &mid_x) {
  Split s;
  for (double x : mid_x)
    (x > 0.25    ? s.right
     : x < -0.25 ? s.left
                 : s.between) += 1.0 / double(mid_x.size());
  return s;
}

TEST(SfpToy, FlowKeepsBothModesRegressionCollapses) {
  fec::Generator gen(0);
  const Tensor<float> demos = demonstrations(gen);
  const fec::policy::SfpFlowOptions sfp{.sigma0 = 0.05, .k = 2.5};
  fec::policy::FlowVelocityMLP<float> v({.dim = 2,
                                         .context_dim = 0,
                                         .hidden = {64, 64, 64},
                                         .time_dim = 16,
                                         .time_scale = 10.0},
                                        gen);
  fec::optim::Adam<float> adam(fec::nn::parameters<float>(v), {.lr = 2e-3});
  const index_t batch = 256;
  Tensor<float> chunk = Tensor<float>::empty({batch, kH, 2});
  for (int step = 0; step < 3000; ++step) {
    for (index_t b = 0; b < batch; ++b) {
      const index_t n = gen.integer(0, kDemos - 1);
      std::copy_n(demos.data() + n * kH * 2, kH * 2, chunk.data() + b * kH * 2);
    }
    const auto target = fec::policy::sfp_flow_target(chunk, gen, sfp);
    adam.zero_grad();
    fec::mse_loss(v.forward(Var<float>(target.x), target.t),
                  Var<float>(target.velocity))
        .backward();
    adam.step();
  }
  // Rollouts, streamed point by point.
  std::vector<double> mid;
  {
    fec::NoGradGuard ng;
    fec::policy::FlowStream<float> stream(
        {.dim = 2, .chunk = kH, .steps_per_point = 4});
    Tensor<float> x1 = Tensor<float>::empty({1, 2}),
                  t1 = Tensor<float>::empty({1, 1});
    auto velocity = [&](std::span<const float> x, double t,
                        std::span<float> out) {
      x1.data()[0] = x[0];
      x1.data()[1] = x[1];
      t1.data()[0] = float(t);
      const Tensor<float> r = v.forward(Var<float>(x1), t1).value();
      out[0] = r.data()[0];
      out[1] = r.data()[1];
    };
    for (int r = 0; r < 500; ++r) {
      const float start[2] = {float(gen.normal() * sfp.sigma0),
                              float(gen.normal() * sfp.sigma0)};
      stream.begin(start);
      float p[2];
      double m = 0;
      while (!stream.done()) {
        stream.next(velocity, std::span<float>(p, 2));
        if (stream.position() == 3 || stream.position() == 4)
          m += 0.5 * p[0];
      }
      mid.push_back(m);
    }
  }
  const Split flow = classify(mid);
  std::printf("SFP rollouts: right %.3f, left %.3f, between %.3f (demonstrated "
              "0.7 / 0.3)\n",
              flow.right, flow.left, flow.between);
  EXPECT_NEAR(flow.right, kRightShare, 0.10);
  EXPECT_NEAR(flow.left, 1 - kRightShare, 0.10);
  EXPECT_LT(flow.between, 0.05);

  // MSE regression of the whole chunk (from a constant input: nothing tells the
  // modes apart).
  fec::Generator g2(1);
  fec::nn::Linear<float> l1({.in = 1, .out = 64}, g2),
      l2({.in = 64, .out = kH * 2}, g2);
  auto params = fec::nn::parameters<float>(l1);
  for (auto &p : fec::nn::parameters<float>(l2))
    params.push_back(p);
  fec::optim::Adam<float> adam2(params, {.lr = 2e-3});
  {
    const Var<float> ones(Tensor<float>::ones({batch, 1}));
    for (int step = 0; step < 1500; ++step) {
      for (index_t b = 0; b < batch; ++b) {
        const index_t n = g2.integer(0, kDemos - 1);
        std::copy_n(demos.data() + n * kH * 2, kH * 2,
                    chunk.data() + b * kH * 2);
      }
      adam2.zero_grad();
      fec::mse_loss(l2(fec::relu(l1(ones))),
                    Var<float>(chunk.reshape({batch, kH * 2})))
          .backward();
      adam2.step();
    }
  }
  const Tensor<float> pred =
      l2(fec::relu(l1(Var<float>(Tensor<float>::ones({1, 1}))))).value();
  const double reg_mid = 0.5 * (pred.data()[3 * 2] + pred.data()[4 * 2]);
  std::printf(
      "MSE regression: mid-course x %.3f (the mean of the modes is %.3f)\n",
      reg_mid, 0.4 * 0.4875);
  EXPECT_LT(std::abs(reg_mid),
            0.25); // between the modes: it collapsed onto the mean
  EXPECT_NEAR(reg_mid, 0.4 * 0.5 * std::sin(3.0 * std::numbers::pi / 7.0),
              0.06);
}

} // namespace FEC_TEST_UNIT

// tests/policy/flow_unet_test.cpp: policy::FlowVelocityUNet1D, the 1-D temporal U-Net
// velocity network. PyTorch parity of the output and of every gradient (x, context, each
// parameter) for both resampling modes, against tests/data/policy/flow_unet.safetensors
// (tests/fixtures/gen_flow_unet.py: a float64 reference with Diffusion Policy's
// ConditionalUnet1D semantics, its state-dict names mapped onto fec's); refused options and
// shapes; and a small fit of a context-dependent velocity field, fixed seed.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numbers>
#include <string>

#include "fec/ops/loss.hpp"
#include "fec/optim/adam.hpp"
#include "fec/policy/flow_unet.hpp"
#include "support/expect_error.hpp"
#include "support/fixtures.hpp"

namespace FEC_TEST_UNIT {

using fec::index_t;
using fec::Tensor;
using fec::Var;
using fec::policy::FlowUNetResample;
using fec::policy::FlowVelocityUNet1D;
using fec::policy::FlowVelocityUNet1DOptions;
using fec::testing::allclose;
using fec::testing::fixture_entry;
using fec::testing::throws_with;

using Fixture = std::map<std::string, Tensor<float>>;

// The options gen_flow_unet.py used for each case.
FlowVelocityUNet1DOptions case_options(const std::string& c) {
  FlowVelocityUNet1DOptions o{.dim = 2, .context_dim = 3, .groups = 2, .time_dim = 8, .time_scale = 100.0};
  if (c == "linear1") {
    o.length = 1;
    o.down_dims = {4, 8};
    o.kernel_size = 5;
    o.resample = FlowUNetResample::linear;
  } else {
    o.length = 8;
    o.down_dims = {4, 8, 8};
    o.kernel_size = 3;
    o.resample = FlowUNetResample::conv;
  }
  return o;
}

// Rows repeated `copies` times along the batch.
Tensor<float> repeat_rows(const Tensor<float>& a, index_t copies) {
  fec::Shape s = a.shape();
  s[0] *= copies;
  Tensor<float> out = Tensor<float>::empty(s);
  for (index_t k = 0; k < copies; ++k) std::copy_n(a.data(), a.numel(), out.data() + k * a.numel());
  return out;
}

// The fixture's batch of 3, or (copies > 1) that batch repeated: samples are independent,
// so the output and the x / context gradients repeat and the parameter gradients scale by
// `copies`. Repeating to 18 rows takes same_conv1d's Linear form at length 1 (batches of 16
// or more), the batch of 3 its conv form.
void check_parity(const std::string& c, index_t copies) {
  SCOPED_TRACE("case " + c + ", copies " + std::to_string(copies));
  const Fixture f = fec::testing::load_fixture<float>("policy/flow_unet.safetensors");
  fec::Generator gen(0);
  FlowVelocityUNet1D<float> net(case_options(c), gen);
  fec::nn::StateDict<float> state;
  const std::string prefix = c + "/state/";
  for (const auto& [name, t] : f)
    if (name.rfind(prefix, 0) == 0) state.emplace(name.substr(prefix.size()), t);
  // Strict: every fec name has a reference entry and every reference entry a fec parameter.
  fec::nn::load_state_dict(net, state, /*strict=*/true);
  auto rep = [&](const std::string& e) { return repeat_rows(fixture_entry(f, c + "/" + e), copies); };
  Var<float> x = fec::param(rep("x"));
  Var<float> ctx = fec::param(rep("context"));
  const Var<float> y = net.forward(x, rep("t"), ctx);
  // float32 against the float64 reference. Relative 2e-4, and an absolute floor of 1e-5 for
  // entries near zero: the worst gradient misses measured were ~3e-6 absolute on tensors of
  // maximum 3 to 14 (float rounding, e.g. of the sinusoid of 100 t), 5e-4 relative there.
  constexpr double rtol = 2e-4, atol = 1e-5;
  EXPECT_TRUE(allclose(y.value(), rep("output"), rtol, atol));
  y.backward(rep("grad_output"));
  EXPECT_TRUE(allclose(x.grad(), rep("grad_x"), rtol, atol));
  EXPECT_TRUE(allclose(ctx.grad(), rep("grad_context"), rtol, atol));
  index_t checked = 0;
  for (const auto& [name, p] : fec::nn::named_parameters<float>(net)) {
    ASSERT_TRUE(p.grad().defined()) << name;
    Tensor<float> expected = fixture_entry(f, c + "/grad/" + name).clone();
    for (index_t i = 0; i < expected.numel(); ++i) expected.data()[i] *= float(copies);
    EXPECT_TRUE(allclose(p.grad(), expected, rtol, atol * double(copies))) << name;
    ++checked;
  }
  // Entries per case: 7 (x, t, context, output, grad_output, grad_x, grad_context) plus a
  // state and a gradient entry per parameter.
  EXPECT_EQ(checked * 2 + 7, static_cast<index_t>(std::count_if(f.begin(), f.end(), [&](const auto& e) {
              return e.first.rfind(c + "/", 0) == 0;
            })));
}

TEST(FlowUNet, MatchesTorchLinearResampleLength1) {
  check_parity("linear1", 1);
  check_parity("linear1", 6);
}
TEST(FlowUNet, MatchesTorchConvResampleLength8) {
  check_parity("conv8", 1);
  check_parity("conv8", 6);
}

TEST(FlowUNet, ReturnsTheShapeOfX) {
  fec::Generator gen(1);
  FlowVelocityUNet1D<float> flat({.dim = 3, .length = 1, .down_dims = {8, 16}, .groups = 4}, gen);
  const Tensor<float> t = Tensor<float>::full({5, 1}, 0.5f);
  EXPECT_EQ(flat.forward(Var<float>(Tensor<float>::zeros({5, 3})), t).shape(), fec::Shape({5, 3}));
  EXPECT_EQ(flat.forward(Var<float>(Tensor<float>::zeros({5, 1, 3})), t).shape(), fec::Shape({5, 1, 3}));
  FlowVelocityUNet1D<float> seq(
      {.dim = 3, .length = 4, .down_dims = {8, 8, 16}, .groups = 4, .resample = FlowUNetResample::conv}, gen);
  EXPECT_EQ(seq.forward(Var<float>(Tensor<float>::zeros({5, 4, 3})), t).shape(), fec::Shape({5, 4, 3}));
  // Linear resampling keeps any length, including one conv could not halve.
  FlowVelocityUNet1D<float> odd({.dim = 3, .length = 3, .down_dims = {8, 16}, .groups = 4}, gen);
  EXPECT_EQ(odd.forward(Var<float>(Tensor<float>::zeros({2, 3, 3})), Tensor<float>::full({2, 1}, 0.1f)).shape(),
            fec::Shape({2, 3, 3}));
}

TEST(FlowUNet, RefusesBadOptions) {
  fec::Generator gen(2);
  using E = fec::ValueError;
  auto make = [&](FlowVelocityUNet1DOptions o) { return [&gen, o] { FlowVelocityUNet1D<float> n(o, gen); }; };
  const FlowVelocityUNet1DOptions ok{.dim = 2, .down_dims = {8, 16}, .groups = 4};
  auto with = [&](auto edit) {
    FlowVelocityUNet1DOptions o = ok;
    edit(o);
    return o;
  };
  EXPECT_TRUE(throws_with<E>(make(with([](auto& o) { o.dim = 0; })), {"FlowVelocityUNet1D()", "dim=0"}));
  EXPECT_TRUE(throws_with<E>(make(with([](auto& o) { o.length = 0; })), {"FlowVelocityUNet1D()", "length=0"}));
  EXPECT_TRUE(throws_with<E>(make(with([](auto& o) { o.context_dim = -1; })), {"context_dim=-1"}));
  EXPECT_TRUE(throws_with<E>(make(with([](auto& o) { o.down_dims = {}; })), {"down_dims", "at least one level"}));
  EXPECT_TRUE(throws_with<E>(make(with([](auto& o) { o.down_dims = {8, 12}; o.groups = 8; })),
                             {"groups=8", "divide every width", "[8, 12]"}));
  EXPECT_TRUE(throws_with<E>(make(with([](auto& o) { o.groups = 0; })), {"groups must be >= 1, got 0"}));
  EXPECT_TRUE(throws_with<E>(make(with([](auto& o) { o.kernel_size = 4; })), {"kernel_size must be odd", "got 4"}));
  EXPECT_TRUE(throws_with<E>(make(with([](auto& o) { o.time_dim = 7; })), {"time_dim", "got 7"}));
  EXPECT_TRUE(throws_with<E>(make(with([](auto& o) { o.time_dim = 2; })), {"time_dim", "got 2"}));
  EXPECT_TRUE(throws_with<E>(make(with([](auto& o) { o.time_scale = 0; })), {"time_scale", "got 0"}));
  // conv resampling: length 1 cannot be halved; 6 is not divisible by 2^(3-1).
  EXPECT_TRUE(throws_with<E>(make(with([](auto& o) { o.resample = FlowUNetResample::conv; })),
                             {"divisible by 2", "length=1", "resample = linear"}));
  EXPECT_TRUE(throws_with<E>(make(with([](auto& o) {
                               o.resample = FlowUNetResample::conv;
                               o.length = 6;
                               o.down_dims = {8, 8, 16};
                             })),
                             {"3 levels", "divisible by 4", "length=6"}));
  // A single level has no resampling, so conv accepts any length.
  EXPECT_NO_THROW(make(with([](auto& o) {
    o.resample = FlowUNetResample::conv;
    o.length = 3;
    o.down_dims = {8};
  }))());
}

TEST(FlowUNet, RefusesBadShapes) {
  fec::Generator gen(3);
  using E = fec::ShapeError;
  const FlowVelocityUNet1D<float> net({.dim = 2, .length = 4, .context_dim = 3, .down_dims = {8, 16}, .groups = 4},
                                      gen);
  const Var<float> x(Tensor<float>::zeros({2, 4, 2})), c(Tensor<float>::zeros({2, 3}));
  const Tensor<float> t = Tensor<float>::zeros({2, 1});
  const char* call = "FlowVelocityUNet1D::forward()";
  EXPECT_NO_THROW(net.forward(x, t, c));
  EXPECT_TRUE(throws_with<E>([&] { net.forward(Var<float>(Tensor<float>::zeros({2, 2})), t, c); },
                             {call, "expected x [N, 4, 2]", "got [2, 2]"}));
  EXPECT_TRUE(throws_with<E>([&] { net.forward(Var<float>(Tensor<float>::zeros({2, 4, 3})), t, c); },
                             {call, "got [2, 4, 3]"}));
  EXPECT_TRUE(throws_with<E>([&] { net.forward(x, Tensor<float>::zeros({2}), c); }, {call, "expected t [2, 1]"}));
  EXPECT_TRUE(throws_with<E>([&] { net.forward(x, t, Var<float>(Tensor<float>::zeros({2, 4}))); },
                             {call, "expected context [2, 3]", "got [2, 4]"}));
  EXPECT_TRUE(throws_with<E>([&] { net.forward(x, t); }, {call, "expected context [2, 3]", "none"}));
  const FlowVelocityUNet1D<float> uncond({.dim = 2, .down_dims = {8, 16}, .groups = 4}, gen);
  EXPECT_TRUE(throws_with<E>([&] { uncond.forward(Var<float>(Tensor<float>::zeros({2, 2})), t, c); },
                             {call, "takes no context"}));
  EXPECT_TRUE(throws_with<E>([&] { uncond.forward(Var<float>(Tensor<float>::zeros({2, 3, 2})), t); },
                             {call, "expected x [N, 1, 2] or [N, 2]", "got [2, 3, 2]"}));
}

// A velocity field that depends on the context, on t and, for L > 1, on the position:
//   v*[i, 0] = c_0 s_i - x[i, 0],  v*[i, 1] = c_1 (1 - t) s_i - x[i, 1],  s_i = cos(pi i / L).
struct Batch {
  Tensor<float> x, t, c, v;
};
Batch draw(fec::Generator& gen, index_t n, index_t length) {
  Batch b{Tensor<float>::empty({n, length, 2}), Tensor<float>::empty({n, 1}), Tensor<float>::empty({n, 2}),
          Tensor<float>::empty({n, length, 2})};
  for (index_t k = 0; k < n; ++k) {
    b.t.data()[k] = float(gen.uniform01());
    b.c.data()[2 * k] = float(gen.normal());
    b.c.data()[2 * k + 1] = float(gen.normal());
    for (index_t i = 0; i < length; ++i) {
      const double s = std::cos(std::numbers::pi * double(i) / double(length));
      for (index_t d = 0; d < 2; ++d) {
        const index_t at = (k * length + i) * 2 + d;
        b.x.data()[at] = float(gen.normal());
        const double drive = d == 0 ? b.c.data()[2 * k] : b.c.data()[2 * k + 1] * (1.0 - b.t.data()[k]);
        b.v.data()[at] = float(drive * s - b.x.data()[at]);
      }
    }
  }
  return b;
}

struct Fit {
  double before, after, wrong_context;
};

// Held-out loss (512 fresh samples) before and after `steps` Adam steps at batch 64, and
// after them with each row given the next row's context (the wrong one).
Fit fit(FlowVelocityUNet1D<float>& net, fec::Generator& gen, int steps) {
  const index_t length = net.options().length, n = 512;
  const Batch held = draw(gen, n, length);
  Tensor<float> rotated = Tensor<float>::empty({n, 2});
  for (index_t k = 0; k < n; ++k)
    for (index_t d = 0; d < 2; ++d) rotated.data()[2 * k + d] = held.c.data()[2 * ((k + 1) % n) + d];
  auto held_loss = [&](const Tensor<float>& c) {
    fec::NoGradGuard ng;
    return double(fec::mse_loss(net.forward(Var<float>(held.x), held.t, Var<float>(c)), Var<float>(held.v)).value()[0]);
  };
  Fit r{};
  r.before = held_loss(held.c);
  fec::optim::Adam<float> adam(fec::nn::parameters<float>(net), {.lr = 3e-3});
  for (int s = 0; s < steps; ++s) {
    const Batch b = draw(gen, 64, length);
    adam.zero_grad();
    fec::mse_loss(net.forward(Var<float>(b.x), b.t, Var<float>(b.c)), Var<float>(b.v)).backward();
    adam.step();
  }
  r.after = held_loss(held.c);
  r.wrong_context = held_loss(rotated);
  std::printf("L = %lld: held-out loss %.4f before, %.4f after %d steps, %.4f with the wrong context\n",
              static_cast<long long>(length), r.before, r.after, steps, r.wrong_context);
  return r;
}

TEST(FlowUNet, FitsAConditionalVelocityLinearLength1) {
  fec::Generator gen(7);
  FlowVelocityUNet1D<float> net(
      {.dim = 2, .length = 1, .context_dim = 2, .down_dims = {16, 32}, .groups = 4, .time_dim = 16, .time_scale = 10.0},
      gen);
  // Measured (seed 7): 1.655 before, 0.085 after, 1.322 with the wrong context.
  const Fit r = fit(net, gen, 300);
  EXPECT_LT(r.after, 0.13);
  EXPECT_LT(r.after, r.before / 10);
  EXPECT_GT(r.wrong_context, 8 * r.after);
}

TEST(FlowUNet, FitsAConditionalVelocityConvLength8) {
  fec::Generator gen(8);
  FlowVelocityUNet1D<float> net({.dim = 2,
                                 .length = 8,
                                 .context_dim = 2,
                                 .down_dims = {8, 16},
                                 .groups = 4,
                                 .time_dim = 16,
                                 .time_scale = 10.0,
                                 .resample = FlowUNetResample::conv},
                                gen);
  // Measured (seed 8): 1.476 before, 0.085 after, 0.624 with the wrong context (the context
  // drives half the variance here: s_i^2 averages 1/2 over the 8 points).
  const Fit r = fit(net, gen, 200);
  EXPECT_LT(r.after, 0.13);
  EXPECT_LT(r.after, r.before / 10);
  EXPECT_GT(r.wrong_context, 4 * r.after);
}

}  // namespace FEC_TEST_UNIT

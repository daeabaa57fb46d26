// tests/autograd/var_test.cpp: the reverse-mode engine of fec/autograd/var.hpp: gradient
// accumulation, shared sub-expressions, grad modes, detach, grad() for input gradients
// (TD3's dQ/da), retain_grad, and the errors backward() and set_requires_grad() raise.
#include <gtest/gtest.h>

#include <thread>

#include "fec/core.hpp"
#include "support/expect_error.hpp"

namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

using fec::Shape;
using fec::Tensor;
using fec::Var;
using Vec = std::vector<double>;

Var<double> leaf(Shape s, Vec v) { return fec::param(Tensor<double>::from(std::move(s), v)); }

TEST(Autograd, GradientsAccumulateAcrossBackwardCalls) {
  Var<double> x = leaf({3}, {1, 2, 3});
  const Var<double> y = fec::sum(fec::square(x));
  y.backward(/*retain_graph=*/true);
  EXPECT_EQ(x.grad().to_vector(), (Vec{2, 4, 6}));
  y.backward();  // retained, so the graph is still usable; .grad adds up like PyTorch's
  EXPECT_EQ(x.grad().to_vector(), (Vec{4, 8, 12}));
  fec::sum(x * 10.0).backward();  // a different graph into the same leaf
  EXPECT_EQ(x.grad().to_vector(), (Vec{14, 18, 22}));
  x.zero_grad();
  EXPECT_FALSE(x.grad().defined());
  fec::sum(x).backward();
  EXPECT_EQ(x.grad().to_vector(), (Vec{1, 1, 1}));
}

TEST(Autograd, AccumulatedGradientDoesNotAliasGraphBuffers) {
  // x + x sends the same output-gradient buffer to x twice; the leaf must own a copy.
  Var<double> x = leaf({2}, {1, 2});
  const Var<double> y = x + x;
  y.backward(Tensor<double>::from({2}, {1, 10}));
  EXPECT_EQ(x.grad().to_vector(), (Vec{2, 20}));
  // A view op hands back a view of the caller's seed; accumulating twice must not write
  // into the seed (nor into the previous pass's buffers).
  Var<double> z = leaf({2}, {0, 0});
  const Var<double> v = fec::reshape(z, {2, 1});
  const Tensor<double> seed = Tensor<double>::from({2, 1}, {1, 5});
  v.backward(seed, /*retain_graph=*/true);
  v.backward(seed);
  EXPECT_EQ(z.grad().to_vector(), (Vec{2, 10}));
  EXPECT_EQ(seed.to_vector(), (Vec{1, 5}));
  EXPECT_FALSE(z.grad().shares_storage_with(seed));
}

TEST(Autograd, DiamondGraphSumsBothPaths) {
  // y = sum(a * b) with a = 2x and b = x^2 (x feeds both): dy/dx = 2 x^2 + 2x * 2x = 6 x^2.
  Var<double> x = leaf({3}, {1, -2, 0.5});
  const Var<double> a = x * 2.0, b = fec::square(x);
  fec::sum(a * b).backward();
  const Vec g = x.grad().to_vector();
  for (int i = 0; i < 3; ++i) EXPECT_DOUBLE_EQ(g[i], 6 * x.value()[i] * x.value()[i]);
  // A shared intermediate used by two consumers: z = h + h * h, h = x + 1.
  Var<double> w = leaf({1}, {2});
  const Var<double> h = w + 1.0;
  fec::sum(h + h * h).backward();
  EXPECT_DOUBLE_EQ(w.grad()[0], 1 + 2 * 3.0);
}

TEST(Autograd, NoGradGuardRecordsNothingAndNests) {
  Var<double> x = leaf({2}, {1, 2});
  EXPECT_TRUE(fec::autograd::is_grad_enabled());
  {
    fec::NoGradGuard outer;
    const Var<double> y = fec::sum(x * 3.0);
    EXPECT_FALSE(y.requires_grad());
    EXPECT_TRUE(y.is_leaf());
    EXPECT_TRUE(fec::testing::throws_with<fec::ValueError>([&] { y.backward(); },
                                                           {"backward()", "does not require a gradient", "NoGradGuard"}));
    {
      fec::NoGradGuard inner;
      EXPECT_FALSE(fec::autograd::is_grad_enabled());
    }
    EXPECT_FALSE(fec::autograd::is_grad_enabled());  // the inner guard restored "off"
    {
      fec::EnableGradGuard on;
      const Var<double> z = fec::sum(x * 3.0);
      EXPECT_TRUE(z.requires_grad());
      z.backward();
      EXPECT_EQ(x.grad().to_vector(), (Vec{3, 3}));
    }
    EXPECT_FALSE(fec::sum(x).requires_grad());
  }
  EXPECT_TRUE(fec::autograd::is_grad_enabled());
  EXPECT_TRUE(fec::sum(x).requires_grad());
}

TEST(Autograd, GradModeIsPerThread) {
  fec::NoGradGuard off;
  bool other_thread_enabled = false;
  std::thread([&] { other_thread_enabled = fec::autograd::is_grad_enabled(); }).join();
  EXPECT_TRUE(other_thread_enabled);
  EXPECT_FALSE(fec::autograd::is_grad_enabled());
}

TEST(Autograd, ResultOfConstantsNeedsNoGradient) {
  const Var<double> c(Tensor<double>::ones({2}));
  const Var<double> y = fec::sum(c * 2.0);
  EXPECT_FALSE(y.requires_grad());
  EXPECT_THROW(y.backward(), fec::ValueError);
  // Only the input that requires a gradient gets one.
  Var<double> x = leaf({2}, {1, 2});
  fec::sum(x * c).backward();
  EXPECT_TRUE(x.grad().defined());
  EXPECT_FALSE(c.grad().defined());
}

TEST(Autograd, DetachCutsTheGraph) {
  Var<double> x = leaf({2}, {3, 4});
  const Var<double> d = x.detach();
  EXPECT_FALSE(d.requires_grad());
  EXPECT_TRUE(d.value().shares_storage_with(x.value()));
  fec::sum(d * x).backward();  // only the non-detached factor carries a gradient: d/dx = d
  EXPECT_EQ(x.grad().to_vector(), (Vec{3, 4}));
  const Var<double> h = fec::square(x);
  const Var<double> hd = h.detach();
  EXPECT_TRUE(hd.is_leaf());
  EXPECT_FALSE(fec::sum(hd * 2.0).requires_grad());
}

// TD3's actor update: Q = sum(W a); dQ/da = W^T 1, with W's accumulated gradient untouched.
TEST(Autograd, GradWithRespectToInputsLeavesParameterGradsAlone) {
  Var<double> w = leaf({2, 3}, {1, 2, 3, 4, 5, 6});
  Var<double> a = leaf({3}, {0.5, -1, 2});
  fec::sum(w).backward();  // give W a gradient to watch
  const Tensor<double> w_grad_before = w.grad().clone();
  const Var<double> q = fec::sum(fec::matmul(w, a));
  const auto grads = fec::grad(q, {a}, {}, /*retain_graph=*/true);
  ASSERT_EQ(grads.size(), 1u);
  EXPECT_EQ(grads[0].to_vector(), (Vec{5, 7, 9}));
  EXPECT_TRUE(fec::bitwise_equal(w.grad(), w_grad_before));
  EXPECT_FALSE(a.grad().defined());
  // Several wrt at once, in order, with a Var the output does not depend on getting zeros.
  Var<double> unrelated = leaf({2}, {1, 1});
  const auto g2 = fec::grad(q, {w, a, unrelated}, {}, /*retain_graph=*/true);
  EXPECT_EQ(g2[0].to_vector(), (Vec{0.5, -1, 2, 0.5, -1, 2}));
  EXPECT_EQ(g2[1].to_vector(), (Vec{5, 7, 9}));
  EXPECT_EQ(g2[2].to_vector(), (Vec{0, 0}));
  EXPECT_TRUE(fec::bitwise_equal(w.grad(), w_grad_before));
  // An explicit output gradient for a non-scalar output; an intermediate in wrt.
  const Var<double> y = fec::matmul(w, a);
  const auto g3 = fec::grad(y, {a}, Tensor<double>::from({2}, {1, 0}));
  EXPECT_EQ(g3[0].to_vector(), (Vec{1, 2, 3}));
  const Var<double> h = w * 2.0;
  const auto g4 = fec::grad(fec::sum(fec::square(h)), {h});
  EXPECT_EQ(g4[0].to_vector(), (Vec{4, 8, 12, 16, 20, 24}));
}

// Regression: a Var listed twice in wrt got its gradient only the first time (the second
// entry came back as zeros because the captured gradient had been moved out).
TEST(Autograd, GradWithAVarListedTwice) {
  Var<double> a = leaf({2}, {1, 2});
  const auto g = fec::grad(fec::sum(a * a), {a, a});
  ASSERT_EQ(g.size(), 2u);
  EXPECT_EQ(g[0].to_vector(), (Vec{2, 4}));
  EXPECT_EQ(g[1].to_vector(), (Vec{2, 4}));
}

TEST(Autograd, GradErrors) {
  using fec::testing::throws_with;
  Var<double> x = leaf({2}, {1, 2});
  const Var<double> y = x * 2.0;
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { fec::grad(y, {x}); }, {"grad()", "[2]", "grad_output"}));
  const Var<double> c(Tensor<double>::ones({2}));
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { fec::grad(fec::sum(y), {c}); }, {"grad()", "require"}));
  // A failed grad() leaves the engine usable.
  EXPECT_EQ(fec::grad(fec::sum(y), {x}, {}, /*retain_graph=*/true)[0].to_vector(), (Vec{2, 2}));
  fec::sum(y).backward();
  EXPECT_EQ(x.grad().to_vector(), (Vec{2, 2}));
}

TEST(Autograd, RetainGradKeepsAnIntermediateOtherwiseFreed) {
  Var<double> x = leaf({2}, {1, 3});
  Var<double> h = x * 2.0;
  Var<double> k = x * 3.0;
  h.retain_grad();
  fec::sum(fec::square(h) + k).backward();
  ASSERT_TRUE(h.grad().defined());
  EXPECT_EQ(h.grad().to_vector(), (Vec{4, 12}));  // 2 h
  EXPECT_FALSE(k.grad().defined());
  EXPECT_EQ(x.grad().to_vector(), (Vec{11, 27}));  // 2 h * 2 + 3
}

TEST(Autograd, BackwardShapeErrors) {
  using fec::testing::throws_with;
  Var<double> x = leaf({2, 3}, {1, 2, 3, 4, 5, 6});
  const Var<double> y = x * 2.0;
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { y.backward(); }, {"backward()", "[2, 3]", "explicit gradient"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { y.backward(Tensor<double>::ones({3, 2})); },
                                           {"backward()", "[3, 2]", "[2, 3]"}));
  // Regression: an undefined output gradient used to run nothing, silently.
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { y.backward(Tensor<double>()); }, {"backward()", "undefined"}));
  EXPECT_FALSE(x.grad().defined());  // nothing ran
  y.backward(Tensor<double>::ones({2, 3}));
  EXPECT_EQ(x.grad().to_vector(), (Vec{2, 2, 2, 2, 2, 2}));
}

TEST(Autograd, SetRequiresGradOnlyOnLeaves) {
  Var<double> x = leaf({2}, {1, 2});
  Var<double> y = x * 2.0;
  EXPECT_TRUE(fec::testing::throws_with<fec::ValueError>([&] { y.set_requires_grad(false); },
                                                         {"set_requires_grad()", "leaf", "mul_scalar", "detach()"}));
  EXPECT_TRUE(y.requires_grad());
  Var<double> c(Tensor<double>::ones({2}));
  c.set_requires_grad(true);
  fec::sum(c * c).backward();
  EXPECT_EQ(c.grad().to_vector(), (Vec{2, 2}));
  x.set_requires_grad(false);
  EXPECT_FALSE(fec::sum(x).requires_grad());
}

TEST(Autograd, UndefinedVarThrows) {
  const Var<double> u;
  EXPECT_FALSE(u.defined());
  EXPECT_TRUE(fec::testing::throws_with<fec::ValueError>([&] { (void)u.value(); }, {"undefined Var"}));
}

TEST(Autograd, LeafBackwardAndScalarSeed) {
  Var<double> s = fec::param(Tensor<double>::scalar(4));
  s.backward();
  EXPECT_EQ(s.grad().item(), 1);
  EXPECT_EQ(s.op_name(), std::string("leaf"));
}

}  // namespace FEC_TEST_UNIT

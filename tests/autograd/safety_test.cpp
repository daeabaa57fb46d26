// tests/autograd/safety_test.cpp: what keeps training code from silently computing the
// wrong gradient: version counters on in-place writes, graphs released by backward(),
// nested grad(), parameters that keep their leaves (copy assignment, copy_from,
// frozen_copy), and activation checkpointing.
#include <gtest/gtest.h>

#include "fec/core.hpp"
#include "fec/nn.hpp"
#include "fec/optim.hpp"
#include "support/expect_error.hpp"

namespace fec {
namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

using fec::testing::throws_with;
using Vec = std::vector<double>;

Var<double> leaf(Shape s, Vec v) { return param(Tensor<double>::from(std::move(s), v)); }

/// A two-layer MLP, the shape of a TD3 actor or critic.
struct Mlp : nn::Module {
  nn::Linear<float> fc1, fc2;
  Mlp(index_t in, index_t out, Generator& gen) : fc1({.in = in, .out = 16}, gen), fc2({.in = 16, .out = out}, gen) {}
  Var<float> forward(const Var<float>& x) const { return fc2(tanh(fc1(x))); }
  Var<float> operator()(const Var<float>& x) const { return forward(x); }
  void visit(nn::Visitor<float>& v) {
    v.module("fc1", fc1);
    v.module("fc2", fc2);
  }
};

// The example: forward the critic and actor losses, step the critic optimizer,
// then backward the actor loss. The actor loss goes through the critic's weights, which
// the step changed: linear's backward must refuse to use the new ones.
TEST(VersionCounter, ActorLossAfterCriticStepThrowsNamingOpAndParameter) {
  Generator gen(1);
  Mlp actor(3, 2, gen), critic(5, 1, gen);
  optim::Adam<float> critic_opt(nn::parameters<float>(critic), {.lr = 1e-2});
  const Var<float> s(Tensor<float>::ones({4, 3}));
  const Var<float> a = actor(s);
  const Var<float> q = critic(concat(std::vector<Var<float>>{s, a}, 1));
  const Var<float> critic_loss = mean(square(q - 1.0f));
  const Var<float> actor_loss = -mean(q);
  critic_loss.backward(/*retain_graph=*/true);
  critic_opt.step();
  EXPECT_TRUE(throws_with<Error>([&] { actor_loss.backward(); },
                                 {"backward()", "linear", "fc2.weight", "[1, 16]", "modified in place"}));
  // The right order works: actor loss computed again after the critic's step.
  const Var<float> q2 = critic(concat(std::vector<Var<float>>{s, actor(s)}, 1));
  (-mean(q2)).backward();
  EXPECT_TRUE(nn::parameters<float>(actor)[0].grad().defined());
}

TEST(VersionCounter, EveryInPlaceWriteIsSeen) {
  Generator gen(2);
  Mlp net(3, 1, gen), other(3, 1, gen);
  const Var<float> x(Tensor<float>::ones({2, 3}));
  auto fresh_loss = [&] { return sum(net(x)); };
  // fc2.weight: read by fc2's backward for the gradient of its input. (fc1's backward
  // never reads fc1.weight here: its input x needs no gradient, so writing it is harmless.)
  auto w = nn::parameters<float>(net)[2];
  {
    const Var<float> loss = fresh_loss();
    w.mutable_value().copy_(other.fc2.weight().value());
    EXPECT_TRUE(throws_with<Error>([&] { loss.backward(); }, {"linear", "fc2.weight", "modified in place"}));
  }
  {
    const Var<float> loss = fresh_loss();
    optim::polyak_update(nn::parameters<float>(net), nn::parameters<float>(other), 0.5);
    EXPECT_THROW(loss.backward(), Error);
  }
  {
    const Var<float> loss = fresh_loss();
    nn::load_state_dict(net, nn::state_dict<float>(other));
    EXPECT_THROW(loss.backward(), Error);
  }
  {
    const Var<float> loss = fresh_loss();
    w.mutable_value().fill_(0.5f);
    EXPECT_THROW(loss.backward(), Error);
  }
  {  // a data input written in place (a replay buffer sampling into the same tensor)
    Tensor<float> batch = Tensor<float>::ones({2, 3});
    const Var<float> loss = sum(net(Var<float>(batch)));
    batch.fill_(2.0f);
    EXPECT_TRUE(throws_with<Error>([&] { loss.backward(); }, {"linear", "input 0", "[2, 3]"}));
  }
  {  // the op's own output written in place (tanh's backward reads its output)
    Var<double> p = leaf({2}, {0.1, 0.2});
    Var<double> y = tanh(p);
    const Var<double> s = sum(y);
    y.mutable_value().fill_(0.0);
    EXPECT_TRUE(throws_with<Error>([&] { s.backward(); }, {"tanh", "its output"}));
  }
}

TEST(VersionCounter, WritesARuleDoesNotReadAreAllowed) {
  // add's backward reads neither operand: changing one after the forward is harmless,
  // as in PyTorch.
  Var<double> a = leaf({2}, {1, 2});
  Var<double> b = leaf({2}, {3, 4});
  const Var<double> y = sum(a + b);
  b.mutable_value().fill_(9.0);
  y.backward();
  EXPECT_EQ(a.grad().to_vector(), (Vec{1, 1}));
  EXPECT_EQ(b.grad().to_vector(), (Vec{1, 1}));
}

TEST(ReleasedGraph, SecondBackwardThrowsUnlessRetained) {
  Var<double> x = leaf({3}, {1, 2, 3});
  const Var<double> y = sum(square(x));
  y.backward();
  EXPECT_TRUE(throws_with<Error>([&] { y.backward(); }, {"backward()", "already released", "retain_graph"}));
  EXPECT_EQ(x.grad().to_vector(), (Vec{2, 4, 6}));  // the failed call added nothing
  // A new graph from an intermediate of the released one also refuses (as in PyTorch).
  Var<double> x2 = leaf({2}, {1, 2});
  const Var<double> h = square(x2);
  sum(h).backward();
  EXPECT_THROW(sum(h * 2.0).backward(), Error);
  // grad() releases too; retain_graph keeps the graph for a later backward().
  Var<double> z = leaf({2}, {1, 2});
  const Var<double> q = sum(z * z);
  (void)grad(q, {z}, {}, /*retain_graph=*/true);
  q.backward();
  EXPECT_EQ(z.grad().to_vector(), (Vec{2, 4}));
  EXPECT_THROW((void)grad(q, {z}), Error);
}

TEST(ReleasedGraph, NodesDropRuleSavedValuesAndEdges) {
  Var<double> x = leaf({4}, {1, 2, 3, 4});
  const Var<double> h = tanh(x);  // its rule's closure and its input edge
  const Var<double> y = sum(h * 3.0);
  ASSERT_EQ(h.node()->num_inputs(), 1u);
  y.backward();
  for (auto* n : {h.node(), y.node()}) {
    EXPECT_TRUE(n->released);
    EXPECT_EQ(n->num_inputs(), 0u);
    EXPECT_FALSE(static_cast<bool>(n->backward));
    EXPECT_FALSE(n->is_leaf());
  }
  EXPECT_EQ(x.node_ptr().use_count(), 1);  // nothing in the released graph holds the leaf any more
}

TEST(ReleasedGraph, DetachKeepsAValueWithoutItsGraph) {
  Var<double> x = leaf({3}, {1, 2, 3});
  const Var<double> h = square(x);
  const Var<double> kept = h.detach();
  EXPECT_EQ(kept.node(), nullptr);
  EXPECT_TRUE(kept.value().shares_storage_with(h.value()));
  EXPECT_EQ(x.node_ptr().use_count(), 2);  // x and h's edge; the detached value holds no node
}

// A backward rule that itself calls grad() (as a checkpointed block's recompute does):
// the outer grad() must keep its capture. Before, the inner call reset it to null, so the
// outer gradient came back as zeros and the leaf's .grad was written instead.
TEST(NestedGrad, InnerGradRestoresTheOuterCapture) {
  Var<double> x = leaf({2}, {1, 2});
  const Var<double> y = x * 3.0;
  // A custom op whose backward runs an unrelated grad() first, then passes g through.
  const Var<double> z = autograd::record(y.value().clone(), "custom", {&y}, [](autograd::Node<double>& n) {
    EnableGradGuard on;  // backward rules run with recording off
    Var<double> inner = param(Tensor<double>::from({1}, {5.0}));
    const auto gi = grad(sum(inner * inner), {inner});
    EXPECT_EQ(gi[0].item(), 10.0);
    ops::detail::send(n, 0, n.grad.clone());
  });
  const auto g = grad(sum(z), {x});
  EXPECT_EQ(g[0].to_vector(), (Vec{3, 3}));
  EXPECT_FALSE(x.grad().defined());
}

TEST(Parameters, CopyAssignmentWritesIntoTheLiveLeaf) {
  Generator gen(3);
  Mlp actor(3, 2, gen);
  const Mlp bc(3, 2, gen);
  optim::Adam<float> opt(nn::parameters<float>(actor), {.lr = 1e-2});
  const auto before = nn::parameters<float>(actor);
  actor = bc;  // load a BC policy into the actor being optimized
  const auto after = nn::parameters<float>(actor);
  for (std::size_t i = 0; i < before.size(); ++i) {
    EXPECT_EQ(before[i].node(), after[i].node());
    EXPECT_TRUE(bitwise_equal(after[i].value(), nn::parameters<float>(bc)[i].value()));
    EXPECT_FALSE(after[i].value().shares_storage_with(nn::parameters<float>(bc)[i].value()));
  }
  // The optimizer still trains the live parameters.
  sum(actor(Var<float>(Tensor<float>::ones({1, 3})))).backward();
  opt.step();
  EXPECT_FALSE(bitwise_equal(nn::parameters<float>(actor)[0].value(), nn::parameters<float>(bc)[0].value()));
  // Shapes must match.
  Mlp wide(4, 2, gen);
  EXPECT_TRUE(throws_with<ShapeError>([&] { actor = wide; }, {"Parameter::operator=()", "[16, 4]", "[16, 3]"}));
}

TEST(Parameters, CopyFromAndFrozenCopy) {
  Generator gen(4);
  Mlp a(3, 2, gen);
  const Mlp b(3, 2, gen);
  const auto leaves = nn::parameters<float>(a);
  nn::copy_from<float>(a, b);
  for (std::size_t i = 0; i < leaves.size(); ++i) {
    EXPECT_EQ(leaves[i].node(), nn::parameters<float>(a)[i].node());
    EXPECT_TRUE(bitwise_equal(leaves[i].value(), nn::parameters<float>(b)[i].value()));
  }
  Mlp other_shape(5, 2, gen);
  const Tensor<float> w0 = leaves[0].value().clone();
  EXPECT_TRUE(throws_with<ShapeError>([&] { nn::copy_from<float>(a, other_shape); },
                                      {"copy_from()", "fc1.weight", "[16, 3]", "[16, 5]"}));
  EXPECT_TRUE(bitwise_equal(leaves[0].value(), w0));  // nothing copied

  const Mlp target = nn::frozen_copy<float>(a);
  for (const auto& p : nn::parameters<float>(target)) EXPECT_FALSE(p.requires_grad());
  for (std::size_t i = 0; i < leaves.size(); ++i) {
    EXPECT_TRUE(bitwise_equal(nn::parameters<float>(target)[i].value(), leaves[i].value()));
    EXPECT_FALSE(nn::parameters<float>(target)[i].value().shares_storage_with(leaves[i].value()));
  }
  EXPECT_FALSE(target(Var<float>(Tensor<float>::ones({1, 3}))).requires_grad());
  for (const auto& p : nn::parameters<float>(a)) EXPECT_TRUE(p.requires_grad());
}

/// A residual block y = x + W2 relu(W1 x + b1) + b2.
struct ResidualBlock : nn::Module {
  nn::Linear<double> fc1, fc2;
  ResidualBlock(index_t d, Generator& gen) : fc1({.in = d, .out = 4 * d}, gen), fc2({.in = 4 * d, .out = d}, gen) {}
  Var<double> operator()(const Var<double>& x) const { return x + fc2(relu(fc1(x))); }
  void visit(nn::Visitor<double>& v) {
    v.module("fc1", fc1);
    v.module("fc2", fc2);
  }
};

struct Stack {
  std::vector<ResidualBlock> blocks;
  Stack(int n, index_t d, Generator& gen) {
    for (int i = 0; i < n; ++i) blocks.emplace_back(d, gen);
  }
  Var<double> forward(Var<double> x, bool checkpointed) const {
    for (const auto& b : blocks) x = checkpointed ? checkpoint([&b](const Var<double>& h) { return b(h); }, x) : b(x);
    return x;
  }
  std::vector<Var<double>> params() const {
    std::vector<Var<double>> out;
    for (const auto& b : blocks)
      for (const auto& p : nn::parameters<double>(b)) out.push_back(p);
    return out;
  }
};

TEST(Checkpoint, GradientsEqualThePlainOnesBitwiseAndSaveMemory) {
  Generator gen(5);
  const Stack net(10, 32, gen);
  const Tensor<double> x0 = randn<double>({64, 32}, gen);
  const auto params = net.params();
  std::size_t peak[2] = {0, 0};
  std::vector<Tensor<double>> grads[2];
  for (int ck = 0; ck < 2; ++ck) {
    for (auto p : params) p.zero_grad();
    Var<double> x = param(x0.clone());
    release_cached_buffers();
    reset_peak_memory();
    const std::size_t base = memory_stats().live_bytes;
    const Var<double> loss = sum(square(net.forward(x, ck == 1)));
    loss.backward();
    peak[ck] = memory_stats().peak_bytes - base;
    for (const auto& p : params) grads[ck].push_back(p.grad().clone());
    grads[ck].push_back(x.grad().clone());
  }
  ASSERT_EQ(grads[0].size(), grads[1].size());
  for (std::size_t i = 0; i < grads[0].size(); ++i) EXPECT_TRUE(bitwise_equal(grads[0][i], grads[1][i])) << i;
  // Plain: every block keeps fc1's output, relu's output and more; checkpointed: block
  // outputs only, plus one block's activations during its recompute.
  std::printf("checkpoint: peak live bytes over forward + backward of 10 residual blocks (64 x 32 -> 128): "
              "plain %zu, checkpointed %zu (%.2fx less)\n",
              peak[0], peak[1], double(peak[0]) / double(peak[1]));
  EXPECT_LT(peak[1] * 2, peak[0]);
}

TEST(Checkpoint, ParametersOnlyUnderGradAndNesting) {
  Generator gen(6);
  const ResidualBlock block(4, gen);
  const Var<double> data(randn<double>({3, 4}, gen));  // needs no gradient: only the parameters do
  const auto params = nn::parameters<double>(block);
  const auto plain = grad(sum(square(block(data))), params);
  const auto ck = grad(sum(square(checkpoint([&](const Var<double>& h) { return block(h); }, data))), params);
  for (std::size_t i = 0; i < params.size(); ++i) EXPECT_TRUE(bitwise_equal(plain[i], ck[i]));
  for (const auto& p : params) EXPECT_FALSE(p.grad().defined());  // grad() leaves .grad alone
  // A checkpoint inside a checkpoint, and an input also captured by the block.
  Var<double> x = param(randn<double>({3, 4}, gen));
  auto twice = [&](const Var<double>& h) {
    return checkpoint([&](const Var<double>& k) { return block(k) * x; }, block(h));
  };
  const auto ref = grad(sum(block(block(x)) * x), {x});
  const auto got = grad(sum(checkpoint(twice, x)), {x});
  // x's three contributions are summed in another order here, so equal to rounding only.
  for (index_t i = 0; i < ref[0].numel(); ++i) EXPECT_NEAR(ref[0][i], got[0][i], 1e-12 * (1 + std::abs(ref[0][i])));
  // Under NoGradGuard it is just the block.
  NoGradGuard off;
  EXPECT_TRUE(bitwise_equal(checkpoint([&](const Var<double>& h) { return block(h); }, x).value(), block(x).value()));
}

}  // namespace FEC_TEST_UNIT
}  // namespace fec

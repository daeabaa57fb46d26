// Tests for fec/nn/module.hpp: named_parameters order and names for nested modules,
// buffers and state_dict, deep copies, moves keeping leaves, train/eval recursion,
// zero_grad / set_requires_grad, strict and non-strict load_state_dict reports.
#include <gtest/gtest.h>

#include "fec/core.hpp"
#include "fec/nn.hpp"
#include "layer_fixture.hpp"

namespace fec {
namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

using testing::layers::throws_with;

/// fc1 -> ln -> fc2 (no bias), like a torch module declaring its children in that order.
struct Block : nn::Module {
  nn::Linear<float> fc1;
  nn::LayerNorm<float> ln;
  nn::Linear<float> fc2;
  explicit Block(Generator& gen)
      : fc1({.in = 3, .out = 4}, gen), ln(4), fc2({.in = 4, .out = 2, .bias = false}, gen) {}
  Var<float> forward(const Var<float>& x) const { return fc2(relu(ln(fc1(x)))); }
  void visit(nn::Visitor<float>& v) {
    v.module("fc1", fc1);
    v.module("ln", ln);
    v.module("fc2", fc2);
  }
};

/// Nested: a parameter of its own, a child block, a list, a batch norm with buffers.
struct Net : nn::Module {
  nn::Parameter<float> scale;
  Block block;
  nn::ModuleList<nn::Linear<float>> heads;
  nn::BatchNorm1d<float> bn;
  explicit Net(Generator& gen) : scale(Tensor<float>::ones({2})), block(gen), bn({.num_features = 2}) {
    heads.push_back(nn::Linear<float>({.in = 2, .out = 2}, gen)).push_back(nn::Linear<float>({.in = 2, .out = 1}, gen));
  }
  Var<float> forward(const Var<float>& x) {
    const Var<float> h = bn(block.forward(x) * scale.var());
    return heads[1](heads[0](h));
  }
  void visit(nn::Visitor<float>& v) {
    v.parameter("scale", scale);
    v.module("block", block);
    v.module("heads", heads);
    v.module("bn", bn);
  }
};

std::vector<std::string> names_of(const std::vector<std::pair<std::string, Var<float>>>& ps) {
  std::vector<std::string> out;
  for (const auto& [n, p] : ps) out.push_back(n);
  return out;
}

TEST(Module, NamedParametersFollowVisitOrderWithDottedNames) {
  Generator gen(1);
  Net net(gen);
  EXPECT_EQ(names_of(nn::named_parameters<float>(net)),
            (std::vector<std::string>{"scale", "block.fc1.weight", "block.fc1.bias", "block.ln.weight", "block.ln.bias",
                                      "block.fc2.weight", "heads.0.weight", "heads.0.bias", "heads.1.weight",
                                      "heads.1.bias", "bn.weight", "bn.bias"}));
  std::vector<std::string> buffers;
  for (const auto& [n, b] : nn::named_buffers<float>(net)) buffers.push_back(n);
  EXPECT_EQ(buffers, (std::vector<std::string>{"bn.running_mean", "bn.running_var", "bn.num_batches_tracked"}));
  EXPECT_EQ(nn::state_dict<float>(net).size(), 15u);
  EXPECT_EQ(nn::num_parameters<float>(net), 2 + (12 + 4) + (4 + 4) + 8 + (4 + 2) + (2 + 1) + (2 + 2));
  // The Vars are the module's leaves: a backward fills the module's gradients.
  const Var<float> y = net.forward(Var<float>(Tensor<float>::ones({3, 3})));
  sum(y).backward();
  EXPECT_TRUE(net.block.fc1.weight().grad().defined());
  EXPECT_TRUE(net.heads[1].bias().grad().defined());
}

TEST(Module, CopyIsDeep) {
  Generator gen(2);
  Net a(gen);
  Net b = a;
  b.block.fc1.weight().mutable_value()[0] = 42.f;
  b.bn.running_mean().mutable_value()[0] = 7.f;
  EXPECT_NE(a.block.fc1.weight().value()[0], 42.f);
  EXPECT_EQ(a.bn.running_mean().value()[0], 0.f);
  const auto pa = nn::parameters<float>(a), pb = nn::parameters<float>(b);
  for (std::size_t i = 0; i < pa.size(); ++i) {
    EXPECT_NE(pa[i].node(), pb[i].node());
    EXPECT_FALSE(pa[i].value().shares_storage_with(pb[i].value()));
  }
  Net c = nn::clone(a);
  EXPECT_TRUE(bitwise_equal(c.block.fc1.weight().value(), a.block.fc1.weight().value()));
}

TEST(Module, MoveKeepsLeaves) {
  Generator gen(3);
  Net a(gen);
  const auto before = nn::parameters<float>(a);  // what an optimizer would hold
  Net b = std::move(a);
  const auto after = nn::parameters<float>(b);
  ASSERT_EQ(before.size(), after.size());
  for (std::size_t i = 0; i < before.size(); ++i) EXPECT_EQ(before[i].node(), after[i].node());
}

TEST(Module, TrainAndEvalReachEveryModule) {
  Generator gen(4);
  Net net(gen);
  nn::eval<float>(net);
  EXPECT_FALSE(net.is_training());
  EXPECT_FALSE(net.block.ln.is_training());
  EXPECT_FALSE(net.heads.is_training());
  EXPECT_FALSE(net.heads[1].is_training());
  EXPECT_FALSE(net.bn.is_training());
  nn::train<float>(net);
  EXPECT_TRUE(net.bn.is_training());
  EXPECT_TRUE(net.heads[0].is_training());
}

TEST(Module, ZeroGradAndRequiresGrad) {
  Generator gen(5);
  Net net(gen);
  sum(net.forward(Var<float>(Tensor<float>::ones({3, 3})))).backward();
  nn::zero_grad<float>(net);
  for (const auto& p : nn::parameters<float>(net)) EXPECT_FALSE(p.grad().defined());
  nn::set_requires_grad<float>(net, false);
  for (const auto& p : nn::parameters<float>(net)) EXPECT_FALSE(p.requires_grad());
  EXPECT_FALSE(net.forward(Var<float>(Tensor<float>::ones({3, 3}))).requires_grad());
}

TEST(Module, StrictLoadReportsEveryProblemInOneErrorAndLoadsNothing) {
  Generator gen(6);
  Net net(gen);
  auto dict = nn::state_dict<float>(net);
  for (auto& [n, t] : dict) t.fill_(0.5f);
  dict.erase("block.ln.bias");                                          // missing
  dict.emplace("block.fc3.weight", Tensor<float>::zeros({1}));         // unexpected
  dict["heads.1.weight"] = Tensor<float>::zeros({3, 3});               // mis-shaped
  const auto before = nn::state_dict<float>(net);
  EXPECT_TRUE(throws_with<ValueError>([&] { nn::load_state_dict(net, dict, true); },
                                      {"load_state_dict()", "missing keys (1): block.ln.bias",
                                       "unexpected keys (1): block.fc3.weight", "mis-shaped keys (1): heads.1.weight",
                                       "module [1, 2]", "file [3, 3]"}));
  for (const auto& [n, t] : nn::state_dict<float>(net)) EXPECT_TRUE(bitwise_equal(t, before.at(n))) << n;
}

TEST(Module, NonStrictLoadReturnsTheReportAndLoadsWhatFits) {
  Generator gen(7);
  Net net(gen);
  auto dict = nn::state_dict<float>(net);
  for (auto& [n, t] : dict) t.fill_(0.5f);
  dict.erase("scale");
  dict.emplace("extra", Tensor<float>::zeros({1}));
  dict["bn.running_var"] = Tensor<float>::zeros({5});
  const nn::LoadReport r = nn::load_state_dict(net, dict, false);
  EXPECT_FALSE(r.ok());
  EXPECT_EQ(r.missing, std::vector<std::string>{"scale"});
  EXPECT_EQ(r.unexpected, std::vector<std::string>{"extra"});
  ASSERT_EQ(r.mismatched.size(), 1u);
  EXPECT_EQ(r.mismatched[0].name, "bn.running_var");
  EXPECT_EQ(r.loaded.size(), 13u);
  EXPECT_EQ(net.block.fc1.weight().value()[0], 0.5f);
  EXPECT_EQ(net.bn.num_batches_tracked().value().item(), 0.5f);
  EXPECT_EQ(net.scale.value()[0], 1.f);               // missing: untouched
  EXPECT_EQ(net.bn.running_var().value()[0], 1.f);    // mis-shaped: untouched
}

TEST(Module, StateDictRoundTripsIntoAFreshModule) {
  Generator g1(8), g2(9);
  Net a(g1), b(g2);
  a.bn.running_mean().mutable_value().fill_(0.25f);
  const nn::LoadReport r = nn::load_state_dict(b, nn::state_dict<float>(a), true);
  EXPECT_TRUE(r.ok());
  const auto sa = nn::state_dict<float>(a), sb = nn::state_dict<float>(b);
  for (const auto& [n, t] : sa) EXPECT_TRUE(bitwise_equal(t, sb.at(n))) << n;
  // The loaded copy owns its values.
  EXPECT_FALSE(a.block.fc1.weight().value().shares_storage_with(b.block.fc1.weight().value()));
}

}  // namespace FEC_TEST_UNIT
}  // namespace fec

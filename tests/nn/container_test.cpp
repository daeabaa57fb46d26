// Tests for fec/nn/container.hpp: Sequential, AnyModule and ModuleList — PyTorch's state
// names ("0.weight", "1.running_mean", nested "0.0.weight"), parity of whole stacks with
// torch (a TD3-style LayerNorm MLP, a BatchNorm MLP in train and eval, a GroupNorm ->
// SiLU -> FiLM block), deep copies, train/eval reaching held modules, typed access.
#include <gtest/gtest.h>

#include "fec/core.hpp"
#include "fec/nn.hpp"
#include "layer_fixture.hpp"
#include "support/gradcheck.hpp"

namespace fec {
namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

using testing::allclose;
using testing::fixture_entry;
using testing::layers::check_case;
using testing::layers::Fixture;
using testing::layers::throws_with;

// Parity tolerance for stacks: 1e-5 relative (+1e-6 absolute), float32 on both sides.
constexpr double kRtol = 1e-5;

const Fixture& fixture() {
  static const Fixture f = testing::load_fixture<float>("nn/container_layers.safetensors");
  return f;
}

template <class M>
std::vector<std::string> state_names(const M& m) {
  std::vector<std::string> out;
  for (const auto& [n, p] : nn::named_parameters<float>(m)) out.push_back(n);
  for (const auto& [n, b] : nn::named_buffers<float>(m)) out.push_back(n);
  return out;
}

nn::Sequential<float> td3_actor(Generator& gen) {
  return nn::Sequential<float>(nn::Linear<float>({.in = 5, .out = 16}, gen), nn::LayerNorm<float>(16),
                               nn::ReLU<float>(), nn::Linear<float>({.in = 16, .out = 16}, gen),
                               nn::LayerNorm<float>(16), nn::ReLU<float>(), nn::Linear<float>({.in = 16, .out = 3}, gen),
                               nn::Tanh<float>());
}

TEST(Sequential, Td3StyleLayerNormMlpMatchesTorch) {
  Generator gen(1);
  nn::Sequential<float> mlp = td3_actor(gen);
  EXPECT_EQ(state_names(mlp), (std::vector<std::string>{"0.weight", "0.bias", "1.weight", "1.bias", "3.weight", "3.bias",
                                                        "4.weight", "4.bias", "6.weight", "6.bias"}));
  check_case(mlp, fixture(), "td3_actor", kRtol);
}

TEST(Sequential, BatchNormMlpTrainThenEvalMatchesTorch) {
  Generator gen(2);
  // No bias before the batch norm: its gradient is exactly 0 and torch's is rounding noise.
  nn::Sequential<float> seq(nn::Linear<float>({.in = 4, .out = 6, .bias = false}, gen),
                            nn::BatchNorm1d<float>({.num_features = 6}),
                            nn::SiLU<float>(), nn::Dropout<float>({.p = 0.3}, gen),
                            nn::Linear<float>({.in = 6, .out = 2}, gen));
  EXPECT_EQ(state_names(seq), (std::vector<std::string>{"0.weight", "1.weight", "1.bias", "4.weight", "4.bias",
                                                        "1.running_mean", "1.running_var", "1.num_batches_tracked"}));
  nn::train<float>(seq);
  seq.get<nn::Dropout<float>>(3).set_training_flag(false);  // torch's mask cannot be reproduced
  check_case(seq, fixture(), "bn_mlp_train", kRtol);
  EXPECT_TRUE(testing::layers::buffers_match(seq, fixture(), "bn_mlp_train", kRtol));
  nn::eval<float>(seq);
  EXPECT_FALSE(seq.get<nn::BatchNorm1d<float>>(1).is_training());
  check_case(seq, fixture(), "bn_mlp_eval", kRtol);
}

TEST(Sequential, ConvBatchNormReluPoolMatchesTorch) {
  Generator gen(9);
  nn::Sequential<float> seq(nn::Conv2d<float>({.in = 3, .out = 4, .kernel = 3, .padding = 1, .bias = false}, gen),
                            nn::BatchNorm2d<float>({.num_features = 4}), nn::ReLU<float>(),
                            nn::MaxPool2d<float>({.kernel = 2}));
  nn::train<float>(seq);
  check_case(seq, fixture(), "conv_bn_relu_pool_train", kRtol);
  EXPECT_TRUE(testing::layers::buffers_match(seq, fixture(), "conv_bn_relu_pool_train", kRtol));
  nn::eval<float>(seq);
  check_case(seq, fixture(), "conv_bn_relu_pool_eval", kRtol);
}

TEST(Sequential, NestedSequentialNamesAndParity) {
  Generator gen(3);
  nn::Sequential<float> nested(nn::Sequential<float>(nn::Linear<float>({.in = 3, .out = 4}, gen), nn::GELU<float>()),
                               nn::Flatten<float>({.start_dim = 0}), nn::LayerNorm<float>(8));
  EXPECT_EQ(state_names(nested), (std::vector<std::string>{"0.0.weight", "0.0.bias", "2.weight", "2.bias"}));
  check_case(nested, fixture(), "nested", kRtol);
}

/// A U-Net residual block's core, as a plain module with named children.
struct NormBlock : nn::Module {
  nn::GroupNorm<float> norm;
  nn::FiLM<float> film;
  explicit NormBlock(Generator& gen)
      : norm({.num_groups = 4, .num_channels = 8}), film({.cond_dim = 6, .channels = 8}, gen) {}
  Var<float> forward(const Var<float>& x, const Var<float>& c) const { return film(silu(norm(x)), c); }
  void visit(nn::Visitor<float>& v) {
    v.module("norm", norm);
    v.module("film", film);
  }
};

TEST(Composition, GroupNormSiluFilmMatchesTorch) {
  Generator gen(4);
  NormBlock block(gen);
  const Var<float> c = param(fixture_entry(fixture(), "groupnorm_silu_film/cond").clone());
  check_case(block, fixture(), "groupnorm_silu_film", kRtol,
             [&c](NormBlock& m, const Var<float>& x) { return m.forward(x, c); });
  EXPECT_TRUE(allclose(c.grad(), fixture_entry(fixture(), "groupnorm_silu_film/grad_cond"), kRtol));
}

TEST(Sequential, GradcheckThroughTheStack) {
  Generator gen(5);
  nn::Sequential<double> seq(nn::Linear<double>({.in = 3, .out = 4}, gen), nn::LayerNorm<double>(4), nn::Mish<double>(),
                             nn::Linear<double>({.in = 4, .out = 2}, gen));
  EXPECT_TRUE(testing::gradcheck(
      [&seq](const std::vector<Var<double>>& v) {
        seq.get<nn::Linear<double>>(0).weight().var() = v[1];
        return seq(v[0]);
      },
      {randn<double>({5, 3}, gen), randn<double>({4, 3}, gen)}));
}

TEST(Sequential, CopiesAreDeepAndMovesKeepLeaves) {
  Generator gen(6);
  nn::Sequential<float> a = td3_actor(gen);
  nn::Sequential<float> b = a;
  b.get<nn::Linear<float>>(0).weight().mutable_value()[0] += 1.f;
  EXPECT_NE(a.get<nn::Linear<float>>(0).weight().value()[0], b.get<nn::Linear<float>>(0).weight().value()[0]);
  EXPECT_NE(nn::parameters<float>(a)[0].node(), nn::parameters<float>(b)[0].node());
  const auto before = nn::parameters<float>(a);
  nn::Sequential<float> moved = std::move(a);
  const auto after = nn::parameters<float>(moved);
  ASSERT_EQ(before.size(), after.size());
  for (std::size_t i = 0; i < before.size(); ++i) EXPECT_EQ(before[i].node(), after[i].node());
}

TEST(Sequential, PushBackTypedAccessAndErrors) {
  Generator gen(7);
  nn::Sequential<float> seq;
  seq.push_back(nn::Linear<float>({.in = 2, .out = 3}, gen)).push_back(nn::ReLU<float>());
  EXPECT_EQ(seq.size(), 2);
  EXPECT_EQ(seq.get<nn::Linear<float>>(0).options().out, 3);
  EXPECT_EQ(seq[1].try_get<nn::Linear<float>>(), nullptr);
  EXPECT_TRUE(seq[1].type() == typeid(nn::ReLU<float>));
  EXPECT_TRUE(throws_with<ValueError>([&] { seq.get<nn::Linear<float>>(1); }, {"AnyModule::get()"}));
  EXPECT_TRUE(throws_with<ValueError>([&] { seq.at(2); }, {"Sequential", "index 2", "2 modules"}));
  EXPECT_TRUE(throws_with<ShapeError>([&] { seq(Var<float>(Tensor<float>::zeros({1, 5}))); }, {"Linear::forward()"}));
  nn::AnyModule<float> empty;
  EXPECT_TRUE(throws_with<ValueError>([&] { empty(Var<float>(Tensor<float>::zeros({1}))); }, {"holds no module"}));
  EXPECT_EQ(seq(Var<float>(Tensor<float>::zeros({4, 2}))).shape(), (Shape{4, 3}));
}

TEST(ModuleList, NamesByIndexAndPropagatesTrainEval) {
  Generator gen(8);
  nn::ModuleList<nn::BatchNorm1d<float>> list;
  list.push_back(nn::BatchNorm1d<float>({.num_features = 2})).push_back(nn::BatchNorm1d<float>({.num_features = 3}));
  EXPECT_EQ(state_names(list), (std::vector<std::string>{"0.weight", "0.bias", "1.weight", "1.bias", "0.running_mean",
                                                         "0.running_var", "0.num_batches_tracked", "1.running_mean",
                                                         "1.running_var", "1.num_batches_tracked"}));
  nn::eval<float>(list);
  for (const auto& bn : list) EXPECT_FALSE(bn.is_training());
  nn::ModuleList<nn::AnyModule<float>> mixed;
  mixed.push_back(nn::Linear<float>({.in = 2, .out = 2}, gen)).push_back(nn::Sequential<float>(nn::LayerNorm<float>(2)));
  EXPECT_EQ(state_names(mixed), (std::vector<std::string>{"0.weight", "0.bias", "1.0.weight", "1.0.bias"}));
  nn::train<float>(mixed, false);
  EXPECT_FALSE(mixed[1].get<nn::Sequential<float>>()[0].get<nn::LayerNorm<float>>().is_training());
  EXPECT_TRUE(throws_with<ValueError>([&] { mixed.at(5); }, {"ModuleList", "index 5"}));
}

}  // namespace FEC_TEST_UNIT
}  // namespace fec

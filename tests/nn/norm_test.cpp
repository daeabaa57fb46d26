// Tests for fec/nn/norm.hpp and fec/ops/norm.hpp: BatchNorm1d/2d, GroupNorm, LayerNorm,
// InstanceNorm1d/2d/3d, RMSNorm and their functional forms (plus native_layer_norm's
// statistics) against PyTorch fixtures (tests/fixtures/gen_nn_layers.py), finite-difference
// gradient checks in double, running-statistics rules, errors and thread independence.
#include <gtest/gtest.h>

#include "fec/core.hpp"
#include "fec/nn/norm.hpp"
#include "layer_fixture.hpp"
#include "support/gradcheck.hpp"
#include "support/threads.hpp"

namespace fec {
namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

using testing::allclose;
using testing::fixture_entry;
using testing::gradcheck;
using testing::layers::check_case;
using testing::layers::Fixture;
using testing::layers::throws_with;

// Parity tolerance: relative 1e-5 (plus the 1e-6 absolute floor of allclose) for
// outputs and every gradient, all float32 on both sides.
constexpr double kRtol = 1e-5;

const Fixture& bn_fixture() {
  static const Fixture f = testing::load_fixture<float>("nn/norm_batchnorm.safetensors");
  return f;
}

template <int D>
void check_batchnorm(const std::string& c, const nn::BatchNormOptions& opt) {
  const Fixture& f = bn_fixture();
  nn::BatchNormNd<float, D> bn(opt);
  nn::train<float>(bn);
  check_case(bn, f, c + "/train", kRtol);
  EXPECT_TRUE(testing::layers::buffers_match(bn, f, c + "/train", kRtol));
  nn::eval<float>(bn);  // the eval case starts from the state after the train step
  check_case(bn, f, c + "/eval", kRtol);
  EXPECT_TRUE(testing::layers::buffers_match(bn, f, c + "/eval", kRtol));  // eval changes nothing
}

TEST(BatchNorm, MatchesTorchBatchNorm2d) { check_batchnorm<2>("bn2d", {.num_features = 3}); }
TEST(BatchNorm, MatchesTorchCumulativeAverageWithMomentumNone) {
  check_batchnorm<2>("bn2d_momentum_none", {.num_features = 3, .momentum = std::nullopt});
}
TEST(BatchNorm, MatchesTorchWithoutAffine) {
  check_batchnorm<2>("bn2d_no_affine", {.num_features = 4, .eps = 1e-3, .momentum = 0.3, .affine = false});
}
TEST(BatchNorm, MatchesTorchBatchNorm1dOnRank2AndRank3) {
  check_batchnorm<1>("bn1d_2d", {.num_features = 6});
  check_batchnorm<1>("bn1d_3d", {.num_features = 4});
}
TEST(BatchNorm, UntrackedUsesBatchStatisticsInEval) {
  check_batchnorm<1>("bn1d_untracked", {.num_features = 5, .track_running_stats = false});
}

TEST(BatchNorm, StateNamesAndDefaultsAreTorchs) {
  nn::BatchNorm2d<float> bn({.num_features = 4});
  std::vector<std::string> names;
  for (const auto& [n, t] : nn::state_dict<float>(bn)) names.push_back(n);
  // torchvision's ResNet-18 state dict has bn1.num_batches_tracked: the key must exist.
  EXPECT_EQ(names, (std::vector<std::string>{"bias", "num_batches_tracked", "running_mean", "running_var", "weight"}));
  EXPECT_TRUE(bitwise_equal(bn.weight().value(), Tensor<float>::ones({4})));
  EXPECT_TRUE(bitwise_equal(bn.bias().value(), Tensor<float>::zeros({4})));
  EXPECT_TRUE(bitwise_equal(bn.running_mean().value(), Tensor<float>::zeros({4})));
  EXPECT_TRUE(bitwise_equal(bn.running_var().value(), Tensor<float>::ones({4})));
  EXPECT_EQ(bn.num_batches_tracked().shape(), Shape{});
  EXPECT_EQ(bn.num_batches_tracked().value().item(), 0.f);
  const auto params = nn::named_parameters<float>(bn);
  ASSERT_EQ(params.size(), 2u);
  EXPECT_EQ(params[0].first, "weight");
  EXPECT_EQ(params[1].first, "bias");
}

TEST(BatchNorm, RunningStatisticsFollowTorchsRule) {
  // Hand-computed: one channel, values 1..4: mean 2.5, biased var 1.25, unbiased 5/3.
  nn::BatchNorm1d<double> bn({.num_features = 1, .momentum = 0.25});
  const Var<double> x(Tensor<double>::from({4, 1}, {1, 2, 3, 4}));
  const Var<double> y = bn(x);
  EXPECT_NEAR(bn.running_mean().value()[0], 0.75 * 0 + 0.25 * 2.5, 1e-15);
  EXPECT_NEAR(bn.running_var().value()[0], 0.75 * 1 + 0.25 * (5.0 / 3.0), 1e-15);
  EXPECT_EQ(bn.num_batches_tracked().value().item(), 1.0);
  EXPECT_NEAR(y.value()[0], (1 - 2.5) / std::sqrt(1.25 + 1e-5), 1e-12);
}

TEST(BatchNorm, BadInputThrowsAndChangesNothing) {
  nn::BatchNorm2d<float> bn({.num_features = 3});
  Generator gen(3);
  const auto before = nn::state_dict<float>(bn);
  EXPECT_TRUE(throws_with<ShapeError>([&] { bn(Var<float>(randn<float>({2, 3}, gen))); },
                                      {"BatchNorm2d::forward()", "rank-4", "(N,C,H,W)", "[2, 3]"}));
  EXPECT_TRUE(throws_with<ShapeError>([&] { bn(Var<float>(randn<float>({2, 5, 4, 4}, gen))); },
                                      {"BatchNorm2d::forward()", "3 channels", "[2, 5, 4, 4]"}));
  EXPECT_TRUE(throws_with<ValueError>([&] { bn(Var<float>(randn<float>({1, 3, 1, 1}, gen))); },
                                      {"batch_norm()", "more than 1 value per channel", "[1, 3, 1, 1]"}));
  nn::BatchNorm1d<float> bn1({.num_features = 3});
  EXPECT_TRUE(throws_with<ShapeError>([&] { bn1(Var<float>(randn<float>({2, 3, 4, 4}, gen))); },
                                      {"BatchNorm1d::forward()", "[2, 3, 4, 4]"}));
  for (const auto& [name, t] : nn::state_dict<float>(bn)) EXPECT_TRUE(bitwise_equal(t, before.at(name))) << name;
  EXPECT_THROW(nn::BatchNorm2d<float>({.num_features = 0}), ValueError);
  EXPECT_THROW(nn::BatchNorm2d<float>({.num_features = 2, .momentum = 1.5}), ValueError);
}

TEST(BatchNorm, FunctionalChecksItsArguments) {
  Generator gen(4);
  const Var<float> x(randn<float>({4, 3, 2}, gen));
  Tensor<float> rm = Tensor<float>::zeros({3}), rv = Tensor<float>::ones({3}), bad = Tensor<float>::zeros({2});
  const Var<float> w(Tensor<float>::ones({2}));
  EXPECT_TRUE(throws_with<ValueError>([&] { batch_norm<float>(x, nullptr, nullptr, nullptr, nullptr, false); },
                                      {"batch_norm()", "running_mean"}));
  EXPECT_TRUE(throws_with<ShapeError>([&] { batch_norm<float>(x, &bad, &rv, nullptr, nullptr, true); },
                                      {"batch_norm()", "[3]", "[2]"}));
  EXPECT_TRUE(throws_with<ShapeError>([&] { batch_norm<float>(x, &rm, &rv, &w, nullptr, true); },
                                      {"batch_norm()", "weight", "[2]"}));
  EXPECT_TRUE(bitwise_equal(rm, Tensor<float>::zeros({3})));
}

// Gradient checks in double for the functional forms, training and evaluation, with and
// without affine parameters, and for the modules through their own parameters.
TEST(BatchNorm, GradcheckFunctionalTrainingAndEval) {
  Generator gen(5);
  const Tensor<double> x = randn<double>({4, 3, 2, 3}, gen), w = randn<double>({3}, gen), b = randn<double>({3}, gen);
  for (bool training : {true, false}) {
    EXPECT_TRUE(gradcheck(
        [training](const std::vector<Var<double>>& v) {
          Tensor<double> rm = Tensor<double>::from({3}, {0.1, -0.2, 0.3}), rv = Tensor<double>::from({3}, {0.5, 1.5, 2});
          return batch_norm(v[0], &rm, &rv, &v[1], &v[2], training, 0.1, 1e-5);
        },
        {x, w, b}))
        << "training=" << training;
    EXPECT_TRUE(gradcheck(
        [training](const std::vector<Var<double>>& v) {
          Tensor<double> rm = Tensor<double>::from({3}, {0.1, -0.2, 0.3}), rv = Tensor<double>::from({3}, {0.5, 1.5, 2});
          return batch_norm<double>(v[0], &rm, &rv, nullptr, nullptr, training);
        },
        {x}))
        << "training=" << training << " no affine";
  }
}

TEST(BatchNorm, GradcheckModuleParameters) {
  Generator gen(6);
  nn::BatchNorm1d<double> bn({.num_features = 4});
  EXPECT_TRUE(gradcheck(
      [&bn](const std::vector<Var<double>>& v) {
        bn.weight().var() = v[1];
        bn.bias().var() = v[2];
        return bn(v[0]);
      },
      {randn<double>({5, 4}, gen), randn<double>({4}, gen), randn<double>({4}, gen)}));
}

const Fixture& gn_fixture() {
  static const Fixture f = testing::load_fixture<float>("nn/norm_groupnorm.safetensors");
  return f;
}

TEST(GroupNorm, MatchesTorch) {
  const Fixture& f = gn_fixture();
  const std::vector<std::pair<std::string, nn::GroupNormOptions>> cases = {
      {"g4_c8", {.num_groups = 4, .num_channels = 8}},
      {"g32_c64_unet", {.num_groups = 32, .num_channels = 64}},
      {"g1_c6_layerlike", {.num_groups = 1, .num_channels = 6, .eps = 1e-3}},
      {"g3_c3_noaffine", {.num_groups = 3, .num_channels = 3, .affine = false}},
      {"g2_c12_rank2", {.num_groups = 2, .num_channels = 12}},
  };
  for (const auto& [name, opt] : cases) {
    nn::GroupNorm<float> gn(opt);
    check_case(gn, f, name, kRtol);
  }
}

TEST(GroupNorm, GradcheckFunctionalAndModule) {
  Generator gen(7);
  const Tensor<double> x = randn<double>({2, 6, 2, 3}, gen), w = randn<double>({6}, gen), b = randn<double>({6}, gen);
  EXPECT_TRUE(gradcheck([](const std::vector<Var<double>>& v) { return group_norm(v[0], 3, v[1], v[2]); }, {x, w, b}));
  EXPECT_TRUE(gradcheck([](const std::vector<Var<double>>& v) { return group_norm<double>(v[0], 2); }, {x}));
  nn::GroupNorm<double> gn({.num_groups = 2, .num_channels = 6});
  EXPECT_TRUE(gradcheck(
      [&gn](const std::vector<Var<double>>& v) {
        gn.weight().var() = v[1];
        gn.bias().var() = v[2];
        return gn(v[0]);
      },
      {x, w, b}));
}

TEST(GroupNorm, BadInputThrows) {
  Generator gen(8);
  EXPECT_TRUE(throws_with<ValueError>([] { nn::GroupNorm<float>({.num_groups = 32, .num_channels = 48}); },
                                      {"GroupNorm", "num_groups=32", "num_channels=48"}));
  nn::GroupNorm<float> gn({.num_groups = 2, .num_channels = 4});
  EXPECT_TRUE(throws_with<ShapeError>([&] { gn(Var<float>(randn<float>({2, 6, 3}, gen))); },
                                      {"GroupNorm::forward()", "(N, 4, *)", "[2, 6, 3]"}));
  EXPECT_TRUE(throws_with<ValueError>([&] { group_norm(Var<float>(randn<float>({2, 6, 3}, gen)), 4); },
                                      {"group_norm()", "num_groups 4", "6 channels"}));
  EXPECT_TRUE(throws_with<ShapeError>([&] { group_norm(Var<float>(randn<float>({6}, gen)), 2); },
                                      {"group_norm()", "rank >= 2", "[6]"}));
}

const Fixture& ln_fixture() {
  static const Fixture f = testing::load_fixture<float>("nn/norm_layernorm.safetensors");
  return f;
}

TEST(LayerNorm, MatchesTorch) {
  const Fixture& f = ln_fixture();
  const std::vector<std::pair<std::string, nn::LayerNormOptions>> cases = {
      {"last6", {.normalized_shape = {6}}},
      {"last2dims", {.normalized_shape = {4, 6}}},
      {"mlp256", {.normalized_shape = {256}}},
      {"noaffine_eps", {.normalized_shape = {5}, .eps = 1e-3, .elementwise_affine = false}},
  };
  for (const auto& [name, opt] : cases) {
    nn::LayerNorm<float> ln(opt);
    check_case(ln, f, name, kRtol);
  }
}

TEST(LayerNorm, GradcheckFunctionalAndModule) {
  Generator gen(9);
  const Tensor<double> x = randn<double>({3, 2, 5}, gen), w = randn<double>({2, 5}, gen), b = randn<double>({2, 5}, gen);
  EXPECT_TRUE(gradcheck([](const std::vector<Var<double>>& v) { return layer_norm(v[0], {2, 5}, v[1], v[2]); },
                        {x, w, b}));
  EXPECT_TRUE(gradcheck([](const std::vector<Var<double>>& v) { return layer_norm<double>(v[0], {5}); }, {x}));
  nn::LayerNorm<double> ln(5);
  EXPECT_TRUE(gradcheck(
      [&ln](const std::vector<Var<double>>& v) {
        ln.weight().var() = v[1];
        ln.bias().var() = v[2];
        return ln(v[0]);
      },
      {x, randn<double>({5}, gen), randn<double>({5}, gen)}));
  nn::LayerNorm<double> no_bias({.normalized_shape = {5}, .bias = false});
  EXPECT_FALSE(no_bias.bias().defined());
  EXPECT_TRUE(gradcheck(
      [&no_bias](const std::vector<Var<double>>& v) {
        no_bias.weight().var() = v[1];
        return no_bias(v[0]);
      },
      {x, randn<double>({5}, gen)}));
}

TEST(LayerNorm, BadInputThrows) {
  Generator gen(10);
  nn::LayerNorm<float> ln({.normalized_shape = {4, 6}});
  EXPECT_TRUE(throws_with<ShapeError>([&] { ln(Var<float>(randn<float>({2, 6, 4}, gen))); },
                                      {"LayerNorm::forward()", "[..., 4, 6]", "[2, 6, 4]"}));
  EXPECT_TRUE(throws_with<ShapeError>(
      [&] {
        const Var<float> w(Tensor<float>::ones({5}));
        layer_norm(Var<float>(randn<float>({2, 6}, gen)), {6}, &w);
      },
      {"layer_norm()", "[6]", "[5]"}));
  EXPECT_THROW(nn::LayerNorm<float>({.normalized_shape = {}}), ValueError);
}

// Per-channel and per-row reductions run in a fixed order: the thread count changes
// nothing, bitwise.
TEST(Norms, ResultsDoNotDependOnTheThreadCount) {
  FEC_SKIP_WITHOUT_TWO_THREADS();
  Generator gen(11);
  const Tensor<float> x = randn<float>({4, 64, 8, 8}, gen), g = randn<float>({4, 64, 8, 8}, gen);
  const Tensor<float> xl = randn<float>({64, 256}, gen), gl = randn<float>({64, 256}, gen);
  auto run = [&](int threads) {
    set_num_threads(threads);
    std::vector<Tensor<float>> out;
    nn::GroupNorm<float> gn({.num_groups = 32, .num_channels = 64});
    nn::BatchNorm2d<float> bn({.num_features = 64});
    nn::LayerNorm<float> ln(256);
    for (int which = 0; which < 3; ++which) {
      const Var<float> xv = param((which == 2 ? xl : x).clone());
      const Var<float> y = which == 0 ? gn(xv) : which == 1 ? bn(xv) : ln(xv);
      y.backward(which == 2 ? gl : g);
      out.push_back(y.value());
      out.push_back(xv.grad());
    }
    for (auto* m : {&gn.weight(), &bn.weight(), &ln.weight()}) out.push_back(m->grad());
    out.push_back(bn.running_var().value());
    return out;
  };
  const int before = num_threads();
  const auto one = run(1), two = run(2);
  set_num_threads(before);
  for (std::size_t i = 0; i < one.size(); ++i) EXPECT_TRUE(bitwise_equal(one[i], two[i])) << i;
}

TEST(Norms, NoGradRecordsNothing) {
  Generator gen(12);
  nn::LayerNorm<float> ln(8);
  NoGradGuard ng;
  const Var<float> y = ln(Var<float>(randn<float>({2, 8}, gen)));
  EXPECT_FALSE(y.requires_grad());
  EXPECT_TRUE(y.is_leaf());
}

const Fixture& in_fixture() {
  static const Fixture f = testing::load_fixture<float>("nn/norm_instancenorm.safetensors");
  return f;
}

TEST(InstanceNorm, MatchesTorch) {
  const Fixture& f = in_fixture();
  {
    nn::InstanceNorm1d<float> m({.num_features = 3});
    check_case(m, f, "in1d_default", kRtol);
  }
  {
    nn::InstanceNorm2d<float> m({.num_features = 4, .affine = true});
    check_case(m, f, "in2d_affine", kRtol);
  }
  {
    nn::InstanceNorm3d<float> m({.num_features = 2, .eps = 1e-3, .affine = true});
    check_case(m, f, "in3d_affine_eps", kRtol);
  }
  {
    nn::InstanceNorm1d<float> m({.num_features = 3, .affine = true});
    check_case(m, f, "in1d_unbatched_affine", kRtol);  // (C, L)
  }
  {
    nn::InstanceNorm2d<float> m({.num_features = 2});
    check_case(m, f, "in2d_unbatched", kRtol);  // (C, H, W)
  }
}

template <int D>
void check_instance_norm_tracking(const std::string& c, const nn::InstanceNormOptions& opt) {
  const Fixture& f = in_fixture();
  nn::InstanceNormNd<float, D> m(opt);
  nn::train<float>(m);
  check_case(m, f, c + "/train", kRtol);
  EXPECT_TRUE(testing::layers::buffers_match(m, f, c + "/train", kRtol));  // num_batches_tracked unchanged too
  nn::eval<float>(m);
  check_case(m, f, c + "/eval", kRtol);
  EXPECT_TRUE(testing::layers::buffers_match(m, f, c + "/eval", kRtol));
}

TEST(InstanceNorm, RunningStatisticsMatchTorch) {
  check_instance_norm_tracking<2>("in2d_track",
                                  {.num_features = 3, .momentum = 0.3, .affine = true, .track_running_stats = true});
  check_instance_norm_tracking<1>("in1d_track_noaffine", {.num_features = 4, .track_running_stats = true});
  check_instance_norm_tracking<3>("in3d_track_unbatched",
                                  {.num_features = 2, .affine = true, .track_running_stats = true});
}

TEST(InstanceNorm, StateNamesAndDefaultsAreTorchs) {
  nn::InstanceNorm2d<float> plain({.num_features = 4});
  EXPECT_TRUE(nn::state_dict<float>(plain).empty());  // torch: no affine, no running stats by default
  nn::InstanceNorm2d<float> full({.num_features = 4, .affine = true, .track_running_stats = true});
  std::vector<std::string> names;
  for (const auto& [n, t] : nn::state_dict<float>(full)) names.push_back(n);
  EXPECT_EQ(names, (std::vector<std::string>{"bias", "num_batches_tracked", "running_mean", "running_var", "weight"}));
  EXPECT_TRUE(bitwise_equal(full.weight().value(), Tensor<float>::ones({4})));
  EXPECT_TRUE(bitwise_equal(full.bias().value(), Tensor<float>::zeros({4})));
  EXPECT_TRUE(bitwise_equal(full.running_mean().value(), Tensor<float>::zeros({4})));
  EXPECT_TRUE(bitwise_equal(full.running_var().value(), Tensor<float>::ones({4})));
  EXPECT_EQ(full.num_batches_tracked().value().item(), 0.f);
}

TEST(InstanceNorm, RunningStatisticsFollowTorchsRule) {
  // Two samples, one channel, L = 3: instance means 2 and 5, unbiased variances 1 and 4.
  nn::InstanceNorm1d<double> m({.num_features = 1, .momentum = 0.25, .track_running_stats = true});
  const Var<double> x(Tensor<double>::from({2, 1, 3}, {1, 2, 3, 3, 5, 7}));
  const Var<double> y = m(x);
  EXPECT_NEAR(m.running_mean().value()[0], 0.25 * 3.5, 1e-15);
  EXPECT_NEAR(m.running_var().value()[0], 0.75 + 0.25 * 2.5, 1e-15);
  EXPECT_EQ(m.num_batches_tracked().value().item(), 0.0);
  EXPECT_NEAR(y.value()[0], (1 - 2) / std::sqrt(2.0 / 3 + 1e-5), 1e-12);  // biased variance 2/3
  nn::eval<double>(m);
  const Var<double> z = m(x);
  const double rm = m.running_mean().value()[0], rv = m.running_var().value()[0];
  EXPECT_NEAR(z.value()[4], (5 - rm) / std::sqrt(rv + 1e-5), 1e-12);
}

TEST(InstanceNorm, GradcheckFunctionalAndModule) {
  Generator gen(13);
  const Tensor<double> x = randn<double>({2, 3, 4}, gen), w = randn<double>({3}, gen), b = randn<double>({3}, gen);
  EXPECT_TRUE(gradcheck(
      [](const std::vector<Var<double>>& v) { return instance_norm<double>(v[0], nullptr, nullptr, &v[1], &v[2]); },
      {x, w, b}));
  EXPECT_TRUE(gradcheck([](const std::vector<Var<double>>& v) { return instance_norm(v[0]); }, {x}));
  for (bool use_input_stats : {true, false})
    EXPECT_TRUE(gradcheck(
        [use_input_stats](const std::vector<Var<double>>& v) {
          Tensor<double> rm = Tensor<double>::from({3}, {0.1, -0.2, 0.3}), rv = Tensor<double>::from({3}, {0.5, 1.5, 2});
          return instance_norm(v[0], &rm, &rv, &v[1], &v[2], use_input_stats, 0.1, 1e-5);
        },
        {x, w, b}))
        << "use_input_stats=" << use_input_stats;
  nn::InstanceNorm2d<double> m({.num_features = 3, .affine = true});
  EXPECT_TRUE(gradcheck(
      [&m](const std::vector<Var<double>>& v) {
        m.weight().var() = v[1];
        m.bias().var() = v[2];
        return m(v[0]);
      },
      {randn<double>({3, 2, 3}, gen), w, b}));  // unbatched (C, H, W)
}

TEST(InstanceNorm, BadInputThrows) {
  Generator gen(14);
  nn::InstanceNorm2d<float> m({.num_features = 3, .affine = true});
  EXPECT_TRUE(throws_with<ShapeError>([&] { m(Var<float>(randn<float>({2, 3}, gen))); },
                                      {"InstanceNorm2d::forward()", "rank-3", "rank-4", "[2, 3]"}));
  EXPECT_TRUE(throws_with<ShapeError>([&] { m(Var<float>(randn<float>({2, 4, 3, 3}, gen))); },
                                      {"InstanceNorm2d::forward()", "3 channels", "[2, 4, 3, 3]"}));
  EXPECT_TRUE(throws_with<ValueError>([&] { m(Var<float>(randn<float>({2, 3, 1, 1}, gen))); },
                                      {"instance_norm()", "more than 1 spatial element", "[2, 3, 1, 1]"}));
  // Without affine parameters or running statistics the channel count is not used (torch).
  nn::InstanceNorm1d<float> loose({.num_features = 3});
  EXPECT_EQ(loose(Var<float>(randn<float>({2, 5, 4}, gen))).shape(), (Shape{2, 5, 4}));
  Tensor<float> rm = Tensor<float>::zeros({2}), rv = Tensor<float>::ones({2});
  EXPECT_TRUE(throws_with<ShapeError>(
      [&] { instance_norm(Var<float>(randn<float>({2, 3, 4}, gen)), &rm, &rv); },
      {"instance_norm()", "running_mean", "[3]", "[2]"}));
  EXPECT_TRUE(throws_with<ValueError>(
      [&] { instance_norm<float>(Var<float>(randn<float>({2, 3, 4}, gen)), nullptr, nullptr, nullptr, nullptr, false); },
      {"instance_norm()", "use_input_stats = false"}));
  EXPECT_THROW(nn::InstanceNorm1d<float>({.num_features = 0}), ValueError);
  EXPECT_THROW(nn::InstanceNorm1d<float>({.num_features = 2, .momentum = 2}), ValueError);
}

const Fixture& rms_fixture() {
  static const Fixture f = testing::load_fixture<float>("nn/norm_rmsnorm.safetensors");
  return f;
}

TEST(RMSNorm, MatchesTorchsDefinition) {
  const Fixture& f = rms_fixture();
  const std::vector<std::pair<std::string, nn::RMSNormOptions>> cases = {
      {"rms_last8", {.normalized_shape = {8}}},  // eps: finfo(float32).eps
      {"rms_2dims_eps", {.normalized_shape = {4, 6}, .eps = 1e-5}},
      {"rms_noaffine", {.normalized_shape = {16}, .elementwise_affine = false}},
      {"rms_mlp256", {.normalized_shape = {256}}},
  };
  for (const auto& [name, opt] : cases) {
    nn::RMSNorm<float> m(opt);
    check_case(m, f, name, kRtol);
  }
}

TEST(RMSNorm, ValuesAndDefaultEps) {
  // One row (3, 4): mean square 12.5; eps defaults to the machine epsilon of T.
  const Var<double> x(Tensor<double>::from({2}, {3, 4}));
  const double r = 1 / std::sqrt(12.5 + std::numeric_limits<double>::epsilon());
  EXPECT_NEAR(rms_norm(x, {2}).value()[0], 3 * r, 1e-15);
  const Var<double> w(Tensor<double>::from({2}, {2, -1}));
  EXPECT_NEAR(rms_norm(x, {2}, w, 0.5).value()[1], -4 / std::sqrt(13.0), 1e-15);
  const Var<float> xf(Tensor<float>::from({1, 2}, {0, 0}));
  // eps = finfo(float).eps keeps an all-zero row finite.
  EXPECT_EQ(rms_norm(xf, {2}).value()[0], 0.f);
}

TEST(RMSNorm, GradcheckFunctionalAndModule) {
  Generator gen(15);
  const Tensor<double> x = randn<double>({3, 2, 5}, gen), w = randn<double>({2, 5}, gen);
  EXPECT_TRUE(gradcheck([](const std::vector<Var<double>>& v) { return rms_norm(v[0], {2, 5}, v[1]); }, {x, w}));
  EXPECT_TRUE(gradcheck([](const std::vector<Var<double>>& v) { return rms_norm(v[0], {5}, nullptr, 1e-3); }, {x}));
  nn::RMSNorm<double> m(5);
  EXPECT_TRUE(gradcheck(
      [&m](const std::vector<Var<double>>& v) {
        m.weight().var() = v[1];
        return m(v[0]);
      },
      {x, randn<double>({5}, gen)}));
}

TEST(RMSNorm, LongRowsInFloatAgreeWithDouble) {
  // Rows longer than the 1024-element summation block, in float, against the same in double.
  Generator gen(16);
  const Tensor<double> x = randn<double>({2, 3000}, gen), w = randn<double>({3000}, gen), g = randn<double>({2, 3000}, gen);
  auto run = [&](auto zero) {
    using T = decltype(zero);
    Var<T> xv = param(x.to<T>()), wv = param(w.to<T>());
    Var<T> y = rms_norm(xv, {3000}, wv);
    y.backward(g.to<T>());
    return std::vector<Tensor<double>>{y.value().template to<double>(), xv.grad().template to<double>(),
                                       wv.grad().template to<double>()};
  };
  const auto f = run(0.f), d = run(0.0);
  for (std::size_t i = 0; i < f.size(); ++i) EXPECT_TRUE(allclose(f[i], d[i], 1e-4)) << i;
}

TEST(RMSNorm, BadInputThrows) {
  Generator gen(17);
  EXPECT_TRUE(throws_with<ShapeError>([&] { rms_norm(Var<float>(randn<float>({2, 6}, gen)), {4}); },
                                      {"rms_norm()", "[..., 4]", "[2, 6]"}));
  EXPECT_TRUE(throws_with<ShapeError>(
      [&] { rms_norm(Var<float>(randn<float>({2, 6}, gen)), {6}, Var<float>(Tensor<float>::ones({5}))); },
      {"rms_norm()", "weight", "[6]", "[5]"}));
  EXPECT_TRUE(throws_with<ValueError>([&] { rms_norm(Var<float>(randn<float>({2, 6}, gen)), {6}, nullptr, -1.0); },
                                      {"rms_norm()", "eps", "-1"}));
  EXPECT_THROW(nn::RMSNorm<float>({.normalized_shape = {}}), ValueError);
}

TEST(LayerNorm, NativeLayerNormReturnsTorchsStatistics) {
  const Fixture& f = testing::load_fixture<float>("nn/norm_layernorm_stats.safetensors");
  const std::vector<std::pair<std::string, nn::LayerNormOptions>> cases = {
      {"ln_stats_last6", {.normalized_shape = {6}}},
      {"ln_stats_2dims_eps", {.normalized_shape = {4, 6}, .eps = 1e-3}},
      {"ln_stats_noaffine", {.normalized_shape = {5}, .elementwise_affine = false}},
  };
  for (const auto& [name, opt] : cases) {
    nn::LayerNorm<float> ln(opt);
    Tensor<float> mean, rstd;
    check_case(ln, f, name, kRtol, [&, o = opt](nn::LayerNorm<float>& m, const Var<float>& x) {
      auto r = native_layer_norm(x, o.normalized_shape, m.weight().defined() ? &m.weight().var() : nullptr,
                                 m.bias().defined() ? &m.bias().var() : nullptr, o.eps);
      mean = r.mean;
      rstd = r.rstd;
      EXPECT_TRUE(bitwise_equal(r.out.value(), m(x).value()));  // the same op as layer_norm
      return r.out;
    });
    EXPECT_TRUE(allclose(mean, fixture_entry(f, name + "/mean"), kRtol)) << name;
    EXPECT_TRUE(allclose(rstd, fixture_entry(f, name + "/rstd"), kRtol)) << name;
  }
}

TEST(LayerNorm, NativeLayerNormStatisticsAreCopies) {
  Generator gen(18);
  const Tensor<double> x = randn<double>({3, 4}, gen), w = randn<double>({4}, gen), b = randn<double>({4}, gen);
  EXPECT_TRUE(gradcheck(
      [](const std::vector<Var<double>>& v) {
        auto r = native_layer_norm(v[0], {4}, v[1], v[2]);
        r.mean.fill_(100);  // must not reach backward
        r.rstd.fill_(-3);
        return r.out;
      },
      {x, w, b}));
  const auto r = native_layer_norm(Var<double>(x), {4});
  EXPECT_EQ(r.mean.shape(), (Shape{3, 1}));
  for (index_t i = 0; i < 3; ++i) {
    double m = 0, v = 0;
    for (index_t k = 0; k < 4; ++k) m += x.at({i, k}) / 4;
    for (index_t k = 0; k < 4; ++k) v += (x.at({i, k}) - m) * (x.at({i, k}) - m) / 4;
    EXPECT_NEAR(r.mean[i], m, 1e-15);
    EXPECT_NEAR(r.rstd[i], 1 / std::sqrt(v + 1e-5), 1e-12);
  }
}

TEST(Norms, InstanceAndRMSNormDoNotDependOnTheThreadCount) {
  FEC_SKIP_WITHOUT_TWO_THREADS();
  Generator gen(19);
  const Tensor<float> x = randn<float>({4, 16, 8, 8}, gen), g = randn<float>({4, 16, 8, 8}, gen);
  const Tensor<float> xl = randn<float>({64, 512}, gen), gl = randn<float>({64, 512}, gen);
  auto run = [&](int threads) {
    set_num_threads(threads);
    nn::InstanceNorm2d<float> in({.num_features = 16, .affine = true, .track_running_stats = true});
    nn::RMSNorm<float> rn(512);
    std::vector<Tensor<float>> out;
    const Var<float> a = param(x.clone()), b = param(xl.clone());
    const Var<float> ya = in(a), yb = rn(b);
    ya.backward(g);
    yb.backward(gl);
    for (const Tensor<float>& t : {ya.value(), a.grad(), in.weight().grad(), in.bias().grad(),
                                   in.running_var().value(), yb.value(), b.grad(), rn.weight().grad()})
      out.push_back(t);
    return out;
  };
  const int before = num_threads();
  const auto one = run(1), two = run(2);
  set_num_threads(before);
  for (std::size_t i = 0; i < one.size(); ++i) EXPECT_TRUE(bitwise_equal(one[i], two[i])) << i;
}

}  // namespace FEC_TEST_UNIT
}  // namespace fec

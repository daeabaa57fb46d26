// Tests for fec/nn/attention.hpp: scaled_dot_product_attention (masks, causal, scale)
// and nn::MultiheadAttention (self/cross, batch_first, unbatched, masks, weights) against
// PyTorch fixtures; gradient checks in double; init; errors; thread independence.
#include <gtest/gtest.h>

#include <cmath>

#include "fec/core.hpp"
#include "fec/nn/attention.hpp"
#include "layer_fixture.hpp"
#include "support/gradcheck.hpp"

namespace fec {
namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

using testing::allclose;
using testing::fixture_entry;
using testing::gradcheck;
using testing::layers::Fixture;
using testing::layers::throws_with;

// Parity tolerance: relative 1e-5 plus the 1e-6 absolute floor, float32 on both sides.
constexpr double kRtol = 1e-5;

const Fixture& sdpa_fixture() {
  static const Fixture f = testing::load_fixture<float>("nn/attention_sdpa.safetensors");
  return f;
}
const Fixture& mha_fixture() {
  static const Fixture f = testing::load_fixture<float>("nn/attention_mha.safetensors");
  return f;
}

std::vector<bool> flags(const Tensor<float>& t) {
  std::vector<bool> out;
  for (float v : t.span()) out.push_back(v != 0.f);
  return out;
}

TEST(ScaledDotProductAttention, MatchesTorch) {
  const Fixture& f = sdpa_fixture();
  const auto additive = AttentionMask<float>::additive(fixture_entry(f, "sdpa_additive/mask").clone());
  const Tensor<float>& keep = fixture_entry(f, "sdpa_bool/keep");
  const auto allowed = AttentionMask<float>::allowed(flags(keep), keep.shape());
  const std::vector<std::pair<std::string, AttentionOptions<float>>> cases = {
      {"sdpa_plain", {}},
      {"sdpa_additive", {.mask = &additive}},
      {"sdpa_bool", {.mask = &allowed}},
      {"sdpa_causal", {.is_causal = true}},
      {"sdpa_scale", {.scale = 0.3}},
  };
  for (const auto& [c, opt] : cases) {
    SCOPED_TRACE(c);
    const Var<float> q = param(fixture_entry(f, c + "/query").clone());
    const Var<float> k = param(fixture_entry(f, c + "/key").clone());
    const Var<float> v = param(fixture_entry(f, c + "/value").clone());
    const Var<float> y = scaled_dot_product_attention(q, k, v, opt);
    EXPECT_TRUE(allclose(y.value(), fixture_entry(f, c + "/output"), kRtol));
    y.backward(fixture_entry(f, c + "/grad_output"));
    EXPECT_TRUE(allclose(q.grad(), fixture_entry(f, c + "/grad_query"), kRtol));
    EXPECT_TRUE(allclose(k.grad(), fixture_entry(f, c + "/grad_key"), kRtol));
    EXPECT_TRUE(allclose(v.grad(), fixture_entry(f, c + "/grad_value"), kRtol));
  }
}

TEST(ScaledDotProductAttention, Gradcheck) {
  Generator gen(1);
  const Tensor<double> q = randn<double>({2, 3, 4}, gen), k = randn<double>({2, 5, 4}, gen),
                       v = randn<double>({2, 5, 3}, gen);
  const auto mask = AttentionMask<double>::additive(randn<double>({2, 1, 5}, gen));
  const auto blocked = AttentionMask<double>::blocked({false, true, false, false, true}, {5});
  for (const AttentionOptions<double>& opt :
       {AttentionOptions<double>{}, AttentionOptions<double>{.mask = &mask},
        AttentionOptions<double>{.mask = &blocked, .is_causal = true, .scale = 0.7}}) {
    EXPECT_TRUE(gradcheck(
        [&opt](const std::vector<Var<double>>& x) { return scaled_dot_product_attention(x[0], x[1], x[2], opt); },
        {q, k, v}));
  }
}

TEST(ScaledDotProductAttention, CausalAndFullyMaskedRows) {
  Generator gen(2);
  const Var<float> q(randn<float>({3, 2}, gen)), k(randn<float>({3, 2}, gen)), v(randn<float>({3, 2}, gen));
  // Causal: the first query sees only the first key, so its output is v[0].
  const Var<float> y = scaled_dot_product_attention(q, k, v, {.is_causal = true});
  EXPECT_FLOAT_EQ(y.value().at({0, 0}), v.value().at({0, 0}));
  EXPECT_FLOAT_EQ(y.value().at({0, 1}), v.value().at({0, 1}));
  // A query with every key blocked attends to nothing: zeros, not NaN, and no gradient.
  const auto m = AttentionMask<float>::allowed({false, false, false, true, true, true, true, false, true}, {3, 3});
  const Var<float> qq = param(q.value().clone());
  const Var<float> z = scaled_dot_product_attention(qq, k, v, {.mask = &m});
  EXPECT_EQ(z.value().at({0, 0}), 0.f);
  EXPECT_EQ(z.value().at({0, 1}), 0.f);
  z.backward(Tensor<float>::ones({3, 2}));
  EXPECT_EQ(qq.grad().at({0, 0}), 0.f);
  for (float g : qq.grad().span()) EXPECT_TRUE(std::isfinite(g));
}

TEST(ScaledDotProductAttention, BadInputThrows) {
  Generator gen(3);
  const Var<float> q(randn<float>({2, 3, 4}, gen)), k(randn<float>({2, 5, 4}, gen)), v(randn<float>({2, 5, 6}, gen));
  EXPECT_TRUE(throws_with<ShapeError>(
      [&] { scaled_dot_product_attention(q, Var<float>(randn<float>({2, 5, 3}, gen)), v); },
      {"scaled_dot_product_attention()", "[2, 3, 4]", "[2, 5, 3]"}));
  EXPECT_TRUE(throws_with<ShapeError>(
      [&] { scaled_dot_product_attention(q, Var<float>(randn<float>({3, 5, 4}, gen)), v); },
      {"scaled_dot_product_attention()", "batch dims"}));
  const auto bad = AttentionMask<float>::additive(Tensor<float>::zeros({4, 5}));
  EXPECT_TRUE(throws_with<ShapeError>([&] { scaled_dot_product_attention(q, k, v, {.mask = &bad}); },
                                      {"scaled_dot_product_attention()", "mask [4, 5]", "[2, 3, 5]"}));
  EXPECT_TRUE(throws_with<ShapeError>([] { AttentionMask<float>::allowed({true, false}, {3}); },
                                      {"AttentionMask::allowed()", "2 flags", "[3]"}));
}

TEST(MultiheadAttention, StateNamesAndInitAreTorchs) {
  Generator gen(4);
  nn::MultiheadAttention<double> mha({.embed_dim = 64, .num_heads = 4}, gen);
  std::vector<std::string> names;
  for (const auto& [n, p] : nn::named_parameters<double>(mha)) names.push_back(n);
  EXPECT_EQ(names, (std::vector<std::string>{"in_proj_weight", "in_proj_bias", "out_proj.weight", "out_proj.bias"}));
  EXPECT_EQ(mha.in_proj_weight().shape(), (Shape{192, 64}));
  // xavier_uniform_ on [192, 64]: bound sqrt(6 / 256); the variance of U(-b, b) is b^2 / 3.
  const double bound = std::sqrt(6.0 / 256.0);
  double ss = 0;
  for (double w : mha.in_proj_weight().value().span()) {
    EXPECT_LE(std::abs(w), bound);
    ss += w * w;
  }
  EXPECT_NEAR(ss / (192 * 64), bound * bound / 3, 0.05 * bound * bound / 3);
  EXPECT_TRUE(bitwise_equal(mha.in_proj_bias().value(), Tensor<double>::zeros({192})));
  EXPECT_TRUE(bitwise_equal(mha.out_proj().bias().value(), Tensor<double>::zeros({64})));
  for (double w : mha.out_proj().weight().value().span()) EXPECT_LE(std::abs(w), 1.0 / 8.0);
}

TEST(MultiheadAttention, SelfAttentionMatchesTorch) {
  const Fixture& f = mha_fixture();
  Generator gen(5);
  nn::MultiheadAttention<float> mha({.embed_dim = 8, .num_heads = 2}, gen);
  testing::layers::check_case(mha, f, "mha_self", kRtol);
  NoGradGuard ng;
  const Var<float> x(fixture_entry(f, "mha_self/input"));
  EXPECT_TRUE(allclose(mha.forward_with_weights(x, x, x).weights, fixture_entry(f, "mha_self/weights"), kRtol));
}

TEST(MultiheadAttention, CrossAttentionWithMasksMatchesTorch) {
  const Fixture& f = mha_fixture();
  Generator gen(6);
  nn::MultiheadAttention<float> mha({.embed_dim = 8, .num_heads = 4, .batch_first = true}, gen);
  nn::load_state_dict(mha, testing::layers::with_prefix(f, "mha_cross/state/"), true);
  const Tensor<float>& kpm_t = fixture_entry(f, "mha_cross/key_padding_mask");
  const auto kpm = AttentionMask<float>::blocked(flags(kpm_t), kpm_t.shape());
  const auto attn = AttentionMask<float>::additive(fixture_entry(f, "mha_cross/attn_mask").clone());
  const Var<float> q = param(fixture_entry(f, "mha_cross/query").clone());
  const Var<float> k = param(fixture_entry(f, "mha_cross/key").clone());
  const Var<float> v = param(fixture_entry(f, "mha_cross/value").clone());
  const auto r = mha.forward_with_weights(q, k, v, &attn, &kpm);
  EXPECT_TRUE(allclose(r.output.value(), fixture_entry(f, "mha_cross/output"), kRtol));
  EXPECT_TRUE(allclose(r.weights, fixture_entry(f, "mha_cross/weights"), kRtol));
  r.output.backward(fixture_entry(f, "mha_cross/grad_output"));
  EXPECT_TRUE(allclose(q.grad(), fixture_entry(f, "mha_cross/grad_query"), kRtol));
  EXPECT_TRUE(allclose(k.grad(), fixture_entry(f, "mha_cross/grad_key"), kRtol));
  EXPECT_TRUE(allclose(v.grad(), fixture_entry(f, "mha_cross/grad_value"), kRtol));
  EXPECT_TRUE(testing::layers::parameter_grads_match(mha, f, "mha_cross", kRtol));
}

TEST(MultiheadAttention, UnbatchedCausalWithoutBiasMatchesTorch) {
  const Fixture& f = mha_fixture();
  Generator gen(7);
  nn::MultiheadAttention<float> mha({.embed_dim = 6, .num_heads = 3, .bias = false}, gen);
  std::vector<bool> blocked;
  for (int i = 0; i < 5; ++i)
    for (int j = 0; j < 5; ++j) blocked.push_back(j > i);
  const auto mask = AttentionMask<float>::blocked(blocked, {5, 5});
  testing::layers::check_case(mha, f, "mha_causal_nobias", kRtol,
                              [&mask](auto& m, const Var<float>& x) { return m.forward(x, x, x, &mask); });
  // is_causal gives the same result as the explicit mask.
  NoGradGuard ng;
  const Var<float> x(fixture_entry(f, "mha_causal_nobias/input"));
  EXPECT_TRUE(allclose(mha.forward(x, x, x, nullptr, nullptr, true).value(),
                       fixture_entry(f, "mha_causal_nobias/output"), kRtol));
}

TEST(MultiheadAttention, GradcheckInputsAndParameters) {
  Generator gen(8);
  nn::MultiheadAttention<double> mha({.embed_dim = 4, .num_heads = 2}, gen);
  const Tensor<double> w = mha.in_proj_weight().value().clone(), b = randn<double>({12}, gen),
                       ow = mha.out_proj().weight().value().clone(), ob = randn<double>({4}, gen);
  auto with_params = [&mha](const std::vector<Var<double>>& v) {
    mha.in_proj_weight().var() = v[v.size() - 4];
    mha.in_proj_bias().var() = v[v.size() - 3];
    mha.out_proj().weight().var() = v[v.size() - 2];
    mha.out_proj().bias().var() = v[v.size() - 1];
  };
  // Self-attention (one fused projection) and cross-attention (three sliced projections).
  EXPECT_TRUE(gradcheck(
      [&](const std::vector<Var<double>>& v) {
        with_params(v);
        return mha(v[0]);
      },
      {randn<double>({3, 2, 4}, gen), w, b, ow, ob}));
  const auto kpm = AttentionMask<double>::blocked({false, false, true, false, false, false, false, true}, {2, 4});
  EXPECT_TRUE(gradcheck(
      [&](const std::vector<Var<double>>& v) {
        with_params(v);
        return mha.forward(v[0], v[1], v[2], nullptr, &kpm);
      },
      {randn<double>({3, 2, 4}, gen), randn<double>({4, 2, 4}, gen), randn<double>({4, 2, 4}, gen), w, b, ow, ob}));
}

TEST(MultiheadAttention, BadInputThrows) {
  Generator gen(9);
  EXPECT_TRUE(throws_with<ValueError>([&] { nn::MultiheadAttention<float>({.embed_dim = 10, .num_heads = 4}, gen); },
                                      {"MultiheadAttention", "embed_dim=10", "num_heads=4"}));
  nn::MultiheadAttention<float> mha({.embed_dim = 8, .num_heads = 2}, gen);
  EXPECT_TRUE(throws_with<ShapeError>([&] { mha(Var<float>(randn<float>({5, 2, 6}, gen))); },
                                      {"MultiheadAttention::forward()", "embed dim 8", "[5, 2, 6]"}));
  EXPECT_TRUE(throws_with<ShapeError>([&] { mha(Var<float>(randn<float>({8}, gen))); },
                                      {"MultiheadAttention::forward()", "(L, N, E)", "[8]"}));
  const Var<float> x(randn<float>({5, 2, 8}, gen));
  const auto bad = AttentionMask<float>::additive(Tensor<float>::zeros({4, 5}));
  EXPECT_TRUE(throws_with<ShapeError>([&] { mha.forward(x, x, x, &bad); },
                                      {"MultiheadAttention::forward()", "attn_mask", "(5, 5)", "[4, 5]"}));
  EXPECT_TRUE(throws_with<ShapeError>([&] { mha.forward(x, x, x, nullptr, &bad); },
                                      {"MultiheadAttention::forward()", "key_padding_mask", "[2, 5]"}));
}

TEST(Attention, ResultsDoNotDependOnTheThreadCount) {
  Generator gen(10);
  const Tensor<float> q = randn<float>({4, 4, 32, 16}, gen), k = randn<float>({4, 4, 40, 16}, gen),
                      v = randn<float>({4, 4, 40, 16}, gen), g = randn<float>({4, 4, 32, 16}, gen);
  auto run = [&](int threads) {
    set_num_threads(threads);
    const Var<float> qv = param(q.clone()), kv = param(k.clone()), vv = param(v.clone());
    const Var<float> y = scaled_dot_product_attention(qv, kv, vv, {.is_causal = true});
    y.backward(g);
    return std::vector<Tensor<float>>{y.value(), qv.grad(), kv.grad(), vv.grad()};
  };
  const int before = num_threads();
  const auto one = run(1), two = run(2);
  set_num_threads(before);
  for (std::size_t i = 0; i < one.size(); ++i) EXPECT_TRUE(bitwise_equal(one[i], two[i])) << i;
}

}  // namespace FEC_TEST_UNIT
}  // namespace fec

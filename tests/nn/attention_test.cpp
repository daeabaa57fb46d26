// Tests for fec/ops/attention.hpp (scaled_dot_product_attention: masks, causal, scale;
// its row-blocked and materialised paths, kernels/attention.hpp) and fec/nn/attention.hpp
// (nn::MultiheadAttention: self/cross, kdim/vdim, batch_first, unbatched, masks, weights)
// against PyTorch fixtures (tests/fixtures/gen_nn_layers.py); gradient checks in double;
// init; errors; thread independence.
#include <gtest/gtest.h>

#include <cmath>
#include <type_traits>

#include "fec/core.hpp"
#include "fec/nn/attention.hpp"
#include "layer_fixture.hpp"
#include "support/gradcheck.hpp"
#include "support/threads.hpp"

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

// ---- the row-blocked path against the materialised one ----------------------------

/// Output and the three input gradients of one attention call.
template <class T>
std::vector<Tensor<T>> sdpa_run(const std::vector<Tensor<T>>& qkvg, AttentionOptions<T> opt, AttentionPath path) {
  opt.path = path;
  const Var<T> q = param(qkvg[0].clone()), k = param(qkvg[1].clone()), v = param(qkvg[2].clone());
  const Var<T> y = scaled_dot_product_attention(q, k, v, opt);
  y.backward(qkvg[3]);
  return {y.value(), q.grad(), k.grad(), v.grad()};
}

/// Max |a - b| / (|b| + RMS(b)) <= tol for every tensor: float sums taken in another
/// order differ by rounding relative to the tensor's scale, not to a near-zero element.
template <class T>
::testing::AssertionResult all_close_to(const std::vector<Tensor<T>>& a, const std::vector<Tensor<T>>& b, double tol) {
  for (std::size_t i = 0; i < a.size(); ++i) {
    double sq = 0;
    for (index_t j = 0; j < b[i].numel(); ++j) sq += double(b[i][j]) * double(b[i][j]);
    const double rms = std::sqrt(sq / double(std::max<index_t>(b[i].numel(), 1)));
    auto r = allclose(a[i], b[i], tol, std::max(tol * rms, 1e-300));
    if (!r) return r << " (tensor " << i << ": 0 output, 1 dq, 2 dk, 3 dv)";
  }
  return ::testing::AssertionSuccess();
}

Tensor<double> to_double(const Tensor<float>& t) {
  Tensor<double> out = Tensor<double>::empty(t.shape());
  for (index_t i = 0; i < t.numel(); ++i) out[i] = t[i];
  return out;
}

/// ||a - b|| / ||b|| (Frobenius): a float result's overall rounding error against a double one.
double norm_error(const Tensor<float>& a, const Tensor<double>& b) {
  double d = 0, n = 0;
  for (index_t i = 0; i < b.numel(); ++i) {
    d += (a[i] - b[i]) * (a[i] - b[i]);
    n += b[i] * b[i];
  }
  return std::sqrt(d / std::max(n, 1e-300));
}

// Odd sizes with several row blocks (S = 1031 keeps a block at 63 float / 32 double rows),
// L > S and L < S under causal cuts, broadcast additive and boolean masks and a fully
// masked query row: the row-blocked path (lse saved, probabilities recomputed) matches
// the materialised one to rounding: 1e-12 relative per element in double. In float: 1e-6
// relative in norm (||a - b|| / ||b||) to the materialised result and to a double
// reference (both paths measured <= 4.5e-7 from it), and 1e-5 of the scale per element
// (measured up to 3e-6 on dk, a sum over 1100 queries taken in other groupings).
template <class T>
void expect_row_blocked_matches_materialized(double tol) {
  Generator gen(31);
  struct Case {
    index_t l, s, e, ev;
  };
  for (const Case c : {Case{157, 1031, 5, 3}, Case{1100, 203, 4, 6}}) {
    const std::vector<Tensor<T>> qkvg = {randn<T>({2, 3, c.l, c.e}, gen), randn<T>({2, 3, c.s, c.e}, gen),
                                         randn<T>({2, 3, c.s, c.ev}, gen), randn<T>({2, 3, c.l, c.ev}, gen)};
    kernels::AttentionGeometry g;
    g.l = c.l;
    g.s = c.s;
    ASSERT_LT(kernels::rows_per_attention_block<T>(g), c.l) << "one block only: the test would not cut rows";
    const auto additive = AttentionMask<T>::additive(randn<T>({3, 1, c.s}, gen));
    std::vector<bool> allow(static_cast<std::size_t>(c.l * c.s));
    for (std::size_t i = 0; i < allow.size(); ++i) allow[i] = (i * 2654435761u) % 7 != 0;
    for (index_t j = 0; j < c.s; ++j) allow[static_cast<std::size_t>(5 * c.s + j)] = false;  // query 5 sees nothing
    const auto allowed = AttentionMask<T>::allowed(allow, {c.l, c.s});
    const std::vector<std::pair<std::string, AttentionOptions<T>>> opts = {
        {"plain", {}},
        {"additive", {.mask = &additive, .scale = 0.4}},
        {"causal", {.is_causal = true}},
        {"bool + causal", {.mask = &allowed, .is_causal = true}},
    };
    for (const auto& [name, opt] : opts) {
      SCOPED_TRACE(name + ", L = " + std::to_string(c.l) + ", S = " + std::to_string(c.s));
      const auto blocked = sdpa_run(qkvg, opt, AttentionPath::row_blocked);
      const auto full = sdpa_run(qkvg, opt, AttentionPath::materialized);
      EXPECT_TRUE(all_close_to(blocked, full, tol));
      if constexpr (std::is_same_v<T, float>) {  // both as close to a double reference
        std::vector<Tensor<double>> qkvg_d;
        for (const auto& t : qkvg) qkvg_d.push_back(to_double(t));
        AttentionMask<double> mask_d;
        if (opt.mask) mask_d = AttentionMask<double>::additive(to_double(opt.mask->bias()));
        const auto exact = sdpa_run<double>(
            qkvg_d, {.mask = opt.mask ? &mask_d : nullptr, .is_causal = opt.is_causal, .scale = opt.scale},
            AttentionPath::materialized);
        for (std::size_t i = 0; i < exact.size(); ++i) {
          EXPECT_LE(norm_error(blocked[i], exact[i]), 1e-6) << "tensor " << i;  // measured <= 4.1e-7
          EXPECT_LE(norm_error(full[i], exact[i]), 1e-6) << "tensor " << i;     // measured <= 4.5e-7
          EXPECT_LE(norm_error(blocked[i], to_double(full[i])), 1e-6) << "tensor " << i;
        }
      }
      for (const auto& t : blocked)
        for (T x : t.span()) ASSERT_TRUE(std::isfinite(x));
      if (name == "bool + causal") {
        for (index_t j = 0; j < c.ev; ++j) EXPECT_EQ(blocked[0].at({1, 2, 5, j}), T(0));
      }
    }
  }
}

TEST(ScaledDotProductAttention, RowBlockedMatchesMaterializedInDouble) {
  expect_row_blocked_matches_materialized<double>(1e-12);
}

TEST(ScaledDotProductAttention, RowBlockedMatchesMaterializedInFloat) {
  expect_row_blocked_matches_materialized<float>(1e-5);
}

// The default path: materialised while a slice takes <= 4 MiB and the call <= 64 MiB.
TEST(ScaledDotProductAttention, AutoPicksThePathBySize) {
  using fec::detail::attention_materializes;
  EXPECT_TRUE(attention_materializes<float>(AttentionPath::automatic, 64, 64, 64));
  EXPECT_TRUE(attention_materializes<float>(AttentionPath::automatic, 16, 1024, 1024));  // 4 MiB each, 64 in all
  EXPECT_FALSE(attention_materializes<float>(AttentionPath::automatic, 17, 1024, 1024));
  EXPECT_FALSE(attention_materializes<float>(AttentionPath::automatic, 1, 1024, 1025));
  EXPECT_FALSE(attention_materializes<double>(AttentionPath::automatic, 1, 1024, 1024));
  EXPECT_FALSE(attention_materializes<float>(AttentionPath::automatic, 1, 4096, 4096));
  EXPECT_FALSE(attention_materializes<float>(AttentionPath::row_blocked, 1, 4, 4));
  EXPECT_TRUE(attention_materializes<float>(AttentionPath::materialized, 1, 4096, 4096));
  Generator gen(33);
  const Var<float> q(randn<float>({2, 5, 4}, gen)), k(randn<float>({2, 7, 4}, gen)), v(randn<float>({2, 7, 3}, gen));
  EXPECT_TRUE(bitwise_equal(scaled_dot_product_attention(q, k, v).value(),
                            scaled_dot_product_attention(q, k, v, {.path = AttentionPath::materialized}).value()));
}

TEST(ScaledDotProductAttention, RowBlockedGradcheck) {
  Generator gen(34);
  // S = 1100 in double: 29-row blocks floor at 32, so L = 70 spans three blocks.
  const Tensor<double> q = randn<double>({1, 70, 3}, gen), k = randn<double>({1, 1100, 3}, gen),
                       v = randn<double>({1, 1100, 2}, gen);
  kernels::AttentionGeometry g;
  g.l = 70;
  g.s = 1100;
  ASSERT_LT(kernels::rows_per_attention_block<double>(g), 70);
  const auto mask = AttentionMask<double>::additive(randn<double>({70, 1100}, gen));
  for (const AttentionOptions<double>& opt :
       {AttentionOptions<double>{.mask = &mask, .path = AttentionPath::row_blocked},
        AttentionOptions<double>{.is_causal = true, .scale = 0.9, .path = AttentionPath::row_blocked}}) {
    EXPECT_TRUE(gradcheck(
        [&opt](const std::vector<Var<double>>& x) { return scaled_dot_product_attention(x[0], x[1], x[2], opt); },
        {q, k, v}));
  }
}

// The row-blocked backward reads the mask again: it keeps its own copy, so changing the
// caller's mask tensor after the forward does not change the gradients.
TEST(ScaledDotProductAttention, RowBlockedBackwardUsesTheMaskOfTheForward) {
  Generator gen(35);
  const std::vector<Tensor<double>> qkvg = {randn<double>({2, 9, 3}, gen), randn<double>({2, 11, 3}, gen),
                                            randn<double>({2, 11, 2}, gen), randn<double>({2, 9, 2}, gen)};
  Tensor<double> bias = randn<double>({9, 11}, gen);
  const auto mask = AttentionMask<double>::additive(bias);  // shares bias's storage
  const auto expected = sdpa_run(qkvg, {.mask = &mask}, AttentionPath::materialized);
  const Var<double> q = param(qkvg[0].clone()), k = param(qkvg[1].clone()), v = param(qkvg[2].clone());
  const Var<double> y = scaled_dot_product_attention(q, k, v, {.mask = &mask, .path = AttentionPath::row_blocked});
  bias.fill_(3.0);
  y.backward(qkvg[3]);
  EXPECT_TRUE(all_close_to<double>({y.value(), q.grad(), k.grad(), v.grad()}, expected, 1e-12));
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

TEST(MultiheadAttention, KdimVdimStateNamesAndInitAreTorchs) {
  Generator gen(11);
  nn::MultiheadAttention<double> mha({.embed_dim = 8, .num_heads = 2, .kdim = 5, .vdim = 3}, gen);
  EXPECT_FALSE(mha.same_embed_dim());
  EXPECT_FALSE(mha.in_proj_weight().defined());
  std::vector<std::string> names;
  std::vector<Shape> shapes;
  for (const auto& [n, p] : nn::named_parameters<double>(mha)) {
    names.push_back(n);
    shapes.push_back(p.shape());
  }
  EXPECT_EQ(names, (std::vector<std::string>{"q_proj_weight", "k_proj_weight", "v_proj_weight", "in_proj_bias",
                                             "out_proj.weight", "out_proj.bias"}));
  EXPECT_EQ(shapes, (std::vector<Shape>{{8, 8}, {8, 5}, {8, 3}, {24}, {8, 8}, {8}}));
  // xavier_uniform_ per weight: bound sqrt(6 / (fan_in + fan_out)).
  const std::vector<std::pair<const nn::Parameter<double>*, double>> bounds = {
      {&mha.q_proj_weight(), std::sqrt(6.0 / 16)}, {&mha.k_proj_weight(), std::sqrt(6.0 / 13)},
      {&mha.v_proj_weight(), std::sqrt(6.0 / 11)}};
  for (const auto& [p, bound] : bounds) {
    double most = 0;
    for (double w : p->value().span()) most = std::max(most, std::abs(w));
    EXPECT_LE(most, bound);
    EXPECT_GT(most, 0.5 * bound);
  }
  // kdim = vdim = embed_dim given explicitly is the packed layout.
  nn::MultiheadAttention<double> same({.embed_dim = 8, .num_heads = 2, .kdim = 8, .vdim = 8}, gen);
  EXPECT_TRUE(same.same_embed_dim());
  EXPECT_EQ(same.in_proj_weight().shape(), (Shape{24, 8}));
}

TEST(MultiheadAttention, KdimVdimCrossAttentionMatchesTorch) {
  const Fixture& f = mha_fixture();
  Generator gen(12);
  nn::MultiheadAttention<float> mha({.embed_dim = 8, .num_heads = 2, .kdim = 5, .vdim = 3}, gen);
  nn::load_state_dict(mha, testing::layers::with_prefix(f, "mha_kdim_vdim/state/"), true);
  const Tensor<float>& kpm_t = fixture_entry(f, "mha_kdim_vdim/key_padding_mask");
  const auto kpm = AttentionMask<float>::blocked(flags(kpm_t), kpm_t.shape());
  const Var<float> q = param(fixture_entry(f, "mha_kdim_vdim/query").clone());
  const Var<float> k = param(fixture_entry(f, "mha_kdim_vdim/key").clone());
  const Var<float> v = param(fixture_entry(f, "mha_kdim_vdim/value").clone());
  const auto r = mha.forward_with_weights(q, k, v, nullptr, &kpm);
  EXPECT_TRUE(allclose(r.output.value(), fixture_entry(f, "mha_kdim_vdim/output"), kRtol));
  EXPECT_TRUE(allclose(r.weights, fixture_entry(f, "mha_kdim_vdim/weights"), kRtol));
  r.output.backward(fixture_entry(f, "mha_kdim_vdim/grad_output"));
  EXPECT_TRUE(allclose(q.grad(), fixture_entry(f, "mha_kdim_vdim/grad_query"), kRtol));
  EXPECT_TRUE(allclose(k.grad(), fixture_entry(f, "mha_kdim_vdim/grad_key"), kRtol));
  EXPECT_TRUE(allclose(v.grad(), fixture_entry(f, "mha_kdim_vdim/grad_value"), kRtol));
  EXPECT_TRUE(testing::layers::parameter_grads_match(mha, f, "mha_kdim_vdim", kRtol));
  // forward() (no weights: the default attention path) gives the same output.
  NoGradGuard ng;
  EXPECT_TRUE(allclose(mha.forward(q, k, v, nullptr, &kpm).value(), fixture_entry(f, "mha_kdim_vdim/output"), kRtol));
}

TEST(MultiheadAttention, KdimVdimGradcheckInputsAndParameters) {
  Generator gen(13);
  nn::MultiheadAttention<double> mha({.embed_dim = 4, .num_heads = 2, .batch_first = true, .kdim = 3, .vdim = 5}, gen);
  auto with_params = [&mha](const std::vector<Var<double>>& v) {
    mha.q_proj_weight().var() = v[3];
    mha.k_proj_weight().var() = v[4];
    mha.v_proj_weight().var() = v[5];
    mha.in_proj_bias().var() = v[6];
    mha.out_proj().weight().var() = v[7];
    mha.out_proj().bias().var() = v[8];
  };
  const auto kpm = AttentionMask<double>::blocked({false, true, false, false, false, false, false, true}, {2, 4});
  EXPECT_TRUE(gradcheck(
      [&](const std::vector<Var<double>>& v) {
        with_params(v);
        return mha.forward(v[0], v[1], v[2], nullptr, &kpm);
      },
      {randn<double>({2, 3, 4}, gen), randn<double>({2, 4, 3}, gen), randn<double>({2, 4, 5}, gen),
       mha.q_proj_weight().value().clone(), mha.k_proj_weight().value().clone(),
       mha.v_proj_weight().value().clone(), randn<double>({12}, gen), mha.out_proj().weight().value().clone(),
       randn<double>({4}, gen)}));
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
  nn::MultiheadAttention<float> cross({.embed_dim = 8, .num_heads = 2, .kdim = 3, .vdim = 4}, gen);
  const Var<float> kx(randn<float>({6, 2, 3}, gen)), vx(randn<float>({6, 2, 4}, gen));
  EXPECT_TRUE(throws_with<ShapeError>([&] { cross.forward(x, kx, kx); },
                                      {"MultiheadAttention::forward()", "key dim 3", "value dim 4", "[6, 2, 3]"}));
  EXPECT_NO_THROW(cross.forward(x, kx, vx));
  EXPECT_TRUE(throws_with<ValueError>(
      [&] { nn::MultiheadAttention<float>({.embed_dim = 8, .num_heads = 2, .kdim = -1}, gen); },
      {"MultiheadAttention", "kdim=-1"}));
}

// The figure: peak live bytes of forward + backward at L = S = 4096 (B = 1, one
// head, E = 64, float), above q, k, v and the output gradient, from the allocator's counter.
// The materialised path keeps the [L, S] probabilities (64 MiB) and a dS buffer of the same
// size; the row-blocked one keeps the log-sum-exp and one score block per worker.
TEST(Attention, RowBlockedPeakMemoryAtL4096) {
  Generator gen(41);
  const index_t l = 4096, e = 64;
  const std::vector<Tensor<float>> qkvg = {randn<float>({1, l, e}, gen), randn<float>({1, l, e}, gen),
                                           randn<float>({1, l, e}, gen), randn<float>({1, l, e}, gen)};
  std::size_t peak[2] = {0, 0};
  const AttentionPath paths[2] = {AttentionPath::materialized, AttentionPath::row_blocked};
  for (int i = 0; i < 2; ++i) {
    const Var<float> q = param(qkvg[0].clone()), k = param(qkvg[1].clone()), v = param(qkvg[2].clone());
    reset_peak_memory();
    const std::size_t before = memory_stats().live_bytes;
    const Var<float> y = scaled_dot_product_attention(q, k, v, {.path = paths[i]});
    y.backward(qkvg[3]);
    peak[i] = memory_stats().peak_bytes - before;
  }
  std::printf("scaled_dot_product_attention, L = S = 4096, E = 64, float: peak live bytes of forward + backward "
              "materialized %.1f MiB, row_blocked %.1f MiB\n",
              double(peak[0]) / (1 << 20), double(peak[1]) / (1 << 20));
  EXPECT_GE(peak[0], std::size_t{128} << 20);  // both [L, S] buffers
  EXPECT_LE(peak[1], std::size_t{16} << 20);
}

TEST(Attention, ResultsDoNotDependOnTheThreadCount) {
  FEC_SKIP_WITHOUT_TWO_THREADS();
  Generator gen(10);
  // 16 slices of 32 x 40 (materialised or row-blocked in one block), one slice of 300 x 700
  // (row-blocked: several blocks; GEMMs threaded inside the slice).
  for (const Shape& qs : {Shape{4, 4, 32, 16}, Shape{1, 300, 8}}) {
    Shape ks = qs;
    ks[ks.size() - 2] = qs.size() == 4 ? 40 : 700;
    const Tensor<float> q = randn<float>(qs, gen), k = randn<float>(ks, gen), v = randn<float>(ks, gen),
                        g = randn<float>(qs, gen);
    for (AttentionPath path : {AttentionPath::materialized, AttentionPath::row_blocked}) {
      auto run = [&] { return sdpa_run<float>({q, k, v, g}, {.is_causal = true}, path); };
      const auto one = testing::with_threads(1, run), two = testing::with_threads(2, run);
      for (std::size_t i = 0; i < one.size(); ++i)
        EXPECT_TRUE(bitwise_equal(one[i], two[i])) << to_string(qs) << " path " << int(path) << " tensor " << i;
    }
  }
}

}  // namespace FEC_TEST_UNIT
}  // namespace fec

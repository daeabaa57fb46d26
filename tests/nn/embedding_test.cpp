// Tests for fec/nn/embedding.hpp: nn::Embedding against torch.nn.Embedding (padding_idx
// excluded from the gradient), default init, errors; the sinusoidal timestep embedding
// against diffusers' get_timestep_embedding (formula copied into gen_nn_layers.py).
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

#include "fec/core.hpp"
#include "fec/nn/embedding.hpp"
#include "layer_fixture.hpp"
#include "support/gradcheck.hpp"

namespace fec {
namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

using testing::allclose;
using testing::fixture_entry;
using testing::layers::Fixture;
using testing::layers::throws_with;

const Fixture& fixture() {
  static const Fixture f = testing::load_fixture<float>("nn/embedding_layers.safetensors");
  return f;
}

std::vector<index_t> indices_of(const Tensor<float>& t) {
  std::vector<index_t> out;
  for (float v : t.span()) out.push_back(static_cast<index_t>(v));
  return out;
}

TEST(Embedding, MatchesTorchWithPaddingIdx) {
  const Fixture& f = fixture();
  Generator gen(1);
  nn::Embedding<float> emb({.num_embeddings = 10, .dim = 4, .padding_idx = 2}, gen);
  nn::load_state_dict(emb, testing::layers::with_prefix(f, "lookup/state/"), true);
  const Tensor<float>& idx = fixture_entry(f, "lookup/indices");
  const Var<float> y = emb(indices_of(idx), idx.shape());
  // A lookup copies rows: bitwise equal; the gradient sums at most two rows: 1e-6.
  EXPECT_TRUE(bitwise_equal(y.value(), fixture_entry(f, "lookup/output")));
  y.backward(fixture_entry(f, "lookup/grad_output"));
  EXPECT_TRUE(allclose(emb.weight().grad(), fixture_entry(f, "lookup/grad/weight"), 1e-6));
  for (index_t j = 0; j < 4; ++j) EXPECT_EQ(emb.weight().grad().at({2, j}), 0.f);  // padding row
}

TEST(Embedding, DefaultInitIsStandardNormalWithZeroPaddingRow) {
  Generator gen(2);
  nn::Embedding<double> emb({.num_embeddings = 400, .dim = 50, .padding_idx = -1}, gen);
  EXPECT_EQ(*emb.options().padding_idx, 399);
  const Tensor<double>& w = emb.weight().value();
  double s = 0, ss = 0;
  for (index_t i = 0; i < 399 * 50; ++i) {
    s += w[i];
    ss += w[i] * w[i];
  }
  const double n = 399 * 50, mean = s / n, var = ss / n - mean * mean;
  EXPECT_NEAR(mean, 0.0, 0.03);  // sd of the mean ~ 0.007
  EXPECT_NEAR(var, 1.0, 0.05);   // sd of the variance ~ 0.01
  for (index_t j = 0; j < 50; ++j) EXPECT_EQ(w.at({399, j}), 0.0);
}

TEST(Embedding, GradcheckRepeatedIndices) {
  Generator gen(3);
  EXPECT_TRUE(testing::gradcheck(
      [](const std::vector<Var<double>>& v) { return embedding(std::vector<index_t>{0, 3, 3, 1, 0, 4}, {2, 3}, v[0]); },
      {randn<double>({5, 3}, gen)}));
  // With padding_idx the padding row's gradient is zero by definition (torch's rule), not
  // the true derivative, so it is checked directly rather than by finite differences.
  const Var<double> w = param(randn<double>({4, 2}, gen));
  embedding(std::vector<index_t>{1, 2, 1}, {3}, w, index_t{1}).backward(Tensor<double>::ones({3, 2}));
  EXPECT_TRUE(bitwise_equal(w.grad(), Tensor<double>::from({4, 2}, {0, 0, 0, 0, 1, 1, 0, 0})));
}

TEST(Embedding, BadInputThrows) {
  Generator gen(4);
  nn::Embedding<float> emb({.num_embeddings = 5, .dim = 2}, gen);
  EXPECT_TRUE(throws_with<ValueError>([&] { emb({1, 5}, {2}); }, {"Embedding::forward()", "index 5", "5 embeddings"}));
  EXPECT_TRUE(throws_with<ShapeError>([&] { emb({1, 2, 3}, {2, 2}); }, {"embedding()", "3 indices", "[2, 2]"}));
  EXPECT_TRUE(throws_with<ValueError>([&] { nn::Embedding<float>({.num_embeddings = 5, .dim = 2, .padding_idx = 5}, gen); },
                                      {"Embedding", "padding_idx 5"}));
}

TEST(TimestepEmbedding, MatchesDiffusersGetTimestepEmbedding) {
  const Fixture& f = fixture();
  const Tensor<float>& t = fixture_entry(f, "timesteps");
  struct Case {
    std::string name;
    index_t dim;
    TimestepEmbeddingOptions opt;
  };
  const std::vector<Case> cases = {
      {"default_d8", 8, {}},
      {"unet_d32_flip_shift0", 32, {.flip_sin_to_cos = true, .downscale_freq_shift = 0}},
      {"odd_d7_scale2_period1000", 7, {.scale = 2, .max_period = 1000}},
  };
  for (const auto& c : cases) {
    // Same float32 operation order as diffusers; sin/cos of arguments up to ~2000 differ by
    // the libm's last-ulp rounding of the argument, so 2e-4 absolute (values are in [-1, 1]).
    EXPECT_TRUE(allclose(timestep_embedding(t, c.dim, c.opt), fixture_entry(f, c.name + "/output"), 1e-5, 2e-4))
        << c.name;
  }
  nn::Timesteps<float> ts({.num_channels = 32, .flip_sin_to_cos = true, .downscale_freq_shift = 0});
  EXPECT_TRUE(bitwise_equal(ts(t).value(), timestep_embedding(t, 32, {.flip_sin_to_cos = true, .downscale_freq_shift = 0})));
}

TEST(TimestepEmbedding, FollowsTheFormulaInDouble) {
  const Tensor<double> t = Tensor<double>::from({2}, {3.0, 17.5});
  const index_t dim = 6, half = 3;
  const Tensor<double> e = timestep_embedding(t, dim, {.flip_sin_to_cos = true, .downscale_freq_shift = 0.5});
  for (index_t r = 0; r < 2; ++r)
    for (index_t i = 0; i < half; ++i) {
      const double arg = t[r] * std::exp(-std::log(10000.0) * i / (half - 0.5));
      EXPECT_NEAR(e.at({r, i}), std::cos(arg), 1e-12);
      EXPECT_NEAR(e.at({r, half + i}), std::sin(arg), 1e-12);
    }
  EXPECT_TRUE(throws_with<ShapeError>([] { timestep_embedding(Tensor<float>::zeros({2, 1}), 8); },
                                      {"timestep_embedding()", "[2, 1]"}));
  EXPECT_TRUE(throws_with<ValueError>([] { timestep_embedding(Tensor<float>::zeros({2}), 2); },
                                      {"timestep_embedding()", "downscale_freq_shift"}));
}

}  // namespace FEC_TEST_UNIT
}  // namespace fec

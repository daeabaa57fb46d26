// Temporal binning (torch's adaptive_avg_pool1d rule), the conditioner g = P([u_1..u_B]),
// the temporal-shift protocol on embeddings, gradients and bad input.
#include <gtest/gtest.h>

#include "fec/conditioning/future_conditioner.hpp"
#include "fec/encoders/conv_encoder.hpp"
#include "support/fixtures.hpp"
#include "support/gradcheck.hpp"

namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

using fec::Tensor;
using fec::Var;
using namespace fec::conditioning;
using Encoder = fec::encoders::ConvEncoder<double>;

/// Bin b of B over T covers [floor(bT/B), ceil((b+1)T/B)) — computed here independently.
Tensor<double> reference_bins(const Tensor<double>& e, fec::index_t bins) {
  const fec::index_t t = e.size(0), d = e.size(1);
  Tensor<double> u = Tensor<double>::zeros({bins, d});
  for (fec::index_t b = 0; b < bins; ++b) {
    const auto lo = static_cast<fec::index_t>(std::floor(double(b * t) / bins));
    const auto hi = static_cast<fec::index_t>(std::ceil(double((b + 1) * t) / bins));
    for (fec::index_t j = 0; j < d; ++j) {
      double s = 0;
      for (fec::index_t i = lo; i < hi; ++i) s += e.at({i, j});
      u.at({b, j}) = s / double(hi - lo);
    }
  }
  return u;
}

class BinsTest : public ::testing::TestWithParam<std::pair<fec::index_t, fec::index_t>> {};

TEST_P(BinsTest, MatchTheUnevenBinRule) {
  const fec::index_t t = GetParam().first;
  const fec::index_t b = GetParam().second;  // not a structured binding: clang 14 cannot capture one
  fec::Generator gen(t * 100 + b);
  const Tensor<double> e = fec::randn<double>({t, 5}, gen);
  const Var<double> u = temporal_bins(Var<double>(e), b);
  EXPECT_TRUE(fec::testing::allclose(u.value(), reference_bins(e, b), 1e-12));
  // Batched [N, T, d] gives the same per clip; binned_features is bin-major.
  const Var<double> batched = temporal_bins(Var<double>(e.reshape({1, t, 5})), b);
  EXPECT_TRUE(fec::bitwise_equal(batched.value().reshape({b, 5}), u.value()));
  const Var<double> flat = binned_features(Var<double>(e), b);
  ASSERT_EQ(flat.shape(), (fec::Shape{b * 5}));
  if (b > 1) {
    EXPECT_EQ(flat.value()[5], u.value().at({1, 0}));  // bin 1 follows bin 0
  }
  EXPECT_TRUE(fec::testing::gradcheck([b](const std::vector<Var<double>>& x) { return binned_features(x[0], b); }, {e}));
}
INSTANTIATE_TEST_SUITE_P(Shapes, BinsTest,
                         ::testing::Values(std::pair<fec::index_t, fec::index_t>{16, 4}, std::pair{10, 4},
                                           std::pair{5, 3}, std::pair{16, 16}, std::pair{7, 1}));

TEST(TemporalBins, BadInput) {
  const Var<double> e(Tensor<double>::zeros({3, 4}));
  EXPECT_THROW(temporal_bins(e, 4), fec::ValueError);  // T = 3 < B = 4
  EXPECT_THROW(temporal_bins(e, 0), fec::ValueError);
  EXPECT_THROW(temporal_bins(Var<double>(Tensor<double>::zeros({0, 4})), 1), fec::ValueError);
  EXPECT_THROW(temporal_bins(Var<double>(Tensor<double>::zeros({4})), 1), fec::ShapeError);
  try {
    temporal_bins(e, 4);
  } catch (const fec::ValueError& m) {
    EXPECT_NE(std::string(m.what()).find("B = 4"), std::string::npos) << m.what();
    EXPECT_NE(std::string(m.what()).find("T = 3"), std::string::npos) << m.what();
  }
}

FutureConditioner<Encoder, double> small_conditioner(fec::Generator& gen, bool layer_norm = false) {
  Encoder enc({.width = 4, .depth = 2, .max_width = 8, .embedding_dim = 6, .groups = 2}, gen);
  return FutureConditioner<Encoder, double>(std::move(enc), {.frames = 8, .bins = 4, .cond_dim = 5, .layer_norm = layer_norm},
                                            gen);
}

TEST(FutureConditioner, ShapesForClipAndBatchOfClips) {
  fec::Generator gen(1);
  auto fc = small_conditioner(gen);
  const Var<double> clip(fec::rand_uniform<double>({8, 3, 16, 16}, gen));
  EXPECT_EQ(fc.embed(clip).shape(), (fec::Shape{8, 6}));
  EXPECT_EQ(fc(clip).shape(), (fec::Shape{5}));
  const Var<double> clips(fec::rand_uniform<double>({3, 8, 3, 16, 16}, gen));
  EXPECT_EQ(fc(clips).shape(), (fec::Shape{3, 5}));
  // Each clip of the batch gives the same g as on its own.
  const Var<double> g_batch = fc(clips);
  const Var<double> g1 = fc(Var<double>(clips.value().select0(1)));
  EXPECT_TRUE(fec::testing::allclose(g_batch.value().select0(1), g1.value(), 1e-12));
  EXPECT_EQ(fec::nn::named_parameters<double>(fc).back().first, "proj.bias");
}

// The paper's protocol: shifting the embedding sequence before binning equals encoding the
// shifted frames, without encoding again.
TEST(FutureConditioner, ShiftOnEmbeddingsEqualsShiftOnFrames) {
  fec::Generator gen(2);
  auto fc = small_conditioner(gen);
  const Tensor<double> frames = fec::rand_uniform<double>({8, 3, 16, 16}, gen);
  const Var<double> e = fc.embed(Var<double>(frames));
  for (fec::index_t s : {-6, -2, 0, 2, 6}) {
    const Var<double> g_embed = fc.condition(e, Shift{s});
    const Var<double> shifted_frames = fec::index_select(Var<double>(frames), 0, shift_indices(8, s));
    const Var<double> g_frames = fc(shifted_frames);
    EXPECT_TRUE(fec::testing::allclose(g_embed.value(), g_frames.value(), 1e-12)) << "shift " << s;
  }
  EXPECT_FALSE(fec::bitwise_equal(fc.condition(e, Shift{4}).value(), fc.condition(e).value()));
  // A window and a warp pick from a longer source; the null future is the first frame.
  const Var<double> source = fc.embed(Var<double>(fec::rand_uniform<double>({20, 3, 16, 16}, gen)));
  EXPECT_EQ(fc.condition(source, DistinctWindow{0, 6}).shape(), (fec::Shape{5}));
  EXPECT_EQ(fc.condition(source, RateWarp{1.25}).shape(), (fec::Shape{5}));
  EXPECT_THROW(fc.condition(source, DistinctWindow{7, 6}), fec::ValueError);  // would need 21 frames
  const Var<double> null_g = fc.condition(source, NullFuture{});
  const Var<double> first = fec::index_select(source, 0, std::vector<fec::index_t>(8, 0));
  EXPECT_TRUE(fec::bitwise_equal(null_g.value(), fc.condition(first).value()));
}

TEST(FutureConditioner, GradientsReachEmbeddingsAndProjection) {
  fec::Generator gen(3);
  auto fc = small_conditioner(gen, /*layer_norm=*/true);
  const Tensor<double> e = fec::randn<double>({2, 8, 6}, gen);
  EXPECT_TRUE(fec::testing::gradcheck([&](const std::vector<Var<double>>& x) { return fc.condition(x[0], Shift{2}); }, {e}));
  fec::testing::GradCheckOptions opt;
  opt.max_checks_per_input = 16;
  EXPECT_TRUE(fec::testing::gradcheck([&](const std::vector<Var<double>>& x) { return fc(x[0]); },
                                      {fec::rand_uniform<double>({8, 3, 16, 16}, gen)}, opt));
}

TEST(FutureConditioner, BadInput) {
  fec::Generator gen(4);
  Encoder enc({.width = 4, .depth = 2, .max_width = 8, .embedding_dim = 6, .groups = 2}, gen);
  EXPECT_THROW((FutureConditioner<Encoder, double>(enc, {.frames = 3, .bins = 4}, gen)), fec::ValueError);
  EXPECT_THROW((FutureConditioner<Encoder, double>(enc, {.frames = 8, .bins = 0}, gen)), fec::ValueError);
  auto fc = small_conditioner(gen);
  auto expect = [&](auto&& fn, const std::string& needle) {
    try {
      fn();
      FAIL() << "expected an error mentioning " << needle;
    } catch (const fec::Error& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
    }
  };
  expect([&] { fc.embed(Var<double>(Tensor<double>::zeros({3, 16, 16}))); }, "[3, 16, 16]");
  expect([&] { fc.embed(Var<double>(Tensor<double>::zeros({8, 1, 16, 16}))); }, "takes 3 channels");
  expect([&] { fc.embed(Var<double>(Tensor<double>::zeros({0, 3, 16, 16}))); }, "empty");
  expect([&] { fc.condition(Var<double>(Tensor<double>::zeros({7, 6}))); }, "expected T = 8");
  expect([&] { fc.condition(Var<double>(Tensor<double>::zeros({8, 6})), Shift{8}); }, "shift 8");
}

}  // namespace FEC_TEST_UNIT

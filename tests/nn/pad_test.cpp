// Tests of fec/ops/pad.hpp (kernels/pad.hpp): torch.nn.functional.pad parity from
// tests/data/nn/pad.safetensors (tests/fixtures/gen_nn_resample.py) for every mode on 1, 2
// and 3 trailing dimensions, asymmetric and negative amounts; random 1-D paddings against a
// reference built by concatenation; gradient checks in double; errors.
#include <gtest/gtest.h>

#include <random>

#include "conv_fixture_case.hpp"
#include "fec/ops/pad.hpp"
#include "support/expect_error.hpp"
#include "support/gradcheck.hpp"

namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

using fec::Generator;
using fec::index_t;
using fec::PadMode;
using fec::Shape;
using fec::Tensor;
using fec::Var;
using fec::testing::expect_op_matches_torch;
using fec::testing::FixtureCase;
using fec::testing::gradcheck;
using fec::testing::throws_with;

// Padding copies values and sums at most a few gradients: 1e-6 relative to
// |reference| + RMS(reference) (conv_fixture_case.hpp).
constexpr double kRtol = 1e-6;

struct PadCase {
  const char* name;
  std::vector<index_t> pads;
  PadMode mode;
  std::optional<double> value;
};

TEST(PadParity, MatchesTorch) {
  const std::vector<PadCase> cases = {
      {"constant_1d", {1, 2}, PadMode::constant, {}},
      {"constant_value_crop", {-1, 2}, PadMode::constant, 1.5},
      {"constant_2d", {2, 0, 1, 3}, PadMode::constant, -0.5},
      {"constant_3d_crop", {1, -1, 0, 2, -1, 1}, PadMode::constant, {}},
      {"constant_all_dims", {1, 0, 0, 1, 1, 1, 0, 1}, PadMode::constant, {}},
      {"reflect_1d", {3, 1}, PadMode::reflect, {}},
      {"reflect_2d", {1, 2, 2, 0}, PadMode::reflect, {}},
      {"reflect_3d", {1, 1, 2, 1, 1, 2}, PadMode::reflect, {}},
      {"reflect_crop", {-1, 2}, PadMode::reflect, {}},
      {"reflect_unbatched", {2, 1, 1, 2}, PadMode::reflect, {}},
      {"replicate_1d", {4, 2}, PadMode::replicate, {}},
      {"replicate_2d", {1, 3, 0, 2}, PadMode::replicate, {}},
      {"replicate_3d", {2, 0, 1, 1, 0, 3}, PadMode::replicate, {}},
      {"replicate_crop", {-2, 3}, PadMode::replicate, {}},
      {"circular_1d", {2, 3}, PadMode::circular, {}},
      {"circular_2d", {1, 2, 3, 1}, PadMode::circular, {}},
      {"circular_3d", {1, 1, 1, 1, 2, 0}, PadMode::circular, {}},
      {"circular_crop", {-1, 2}, PadMode::circular, {}}};
  for (const auto& c : cases)
    expect_op_matches_torch(
        FixtureCase("nn/pad.safetensors", c.name),
        [&](const Var<float>& x) { return fec::pad(x, std::span<const index_t>(c.pads), c.mode, c.value); }, kRtol);
}

/// One row padded as torch defines it, by concatenation: reflect / replicate / constant pad
/// the positive amounts and then crop the negative ones; circular crops first and then
/// wraps the cropped row (cat(x[-l:], x, x[:r])).
std::vector<double> reference_pad_row(std::vector<double> x, index_t l, index_t r, PadMode mode, double value) {
  auto crop = [](std::vector<double> v, index_t cl, index_t cr) {
    return std::vector<double>(v.begin() + cl, v.end() - cr);
  };
  if (mode == PadMode::circular) {
    x = crop(x, std::max<index_t>(-l, 0), std::max<index_t>(-r, 0));
    const index_t n = static_cast<index_t>(x.size()), pl = std::max<index_t>(l, 0), pr = std::max<index_t>(r, 0);
    std::vector<double> out(x.end() - pl, x.end());
    out.insert(out.end(), x.begin(), x.end());
    out.insert(out.end(), x.begin(), x.begin() + std::min(pr, n));
    return out;
  }
  const index_t n = static_cast<index_t>(x.size()), pl = std::max<index_t>(l, 0), pr = std::max<index_t>(r, 0);
  std::vector<double> out;
  for (index_t k = pl; k >= 1; --k)
    out.push_back(mode == PadMode::constant ? value : mode == PadMode::reflect ? x[k] : x[0]);
  out.insert(out.end(), x.begin(), x.end());
  for (index_t k = 1; k <= pr; ++k)
    out.push_back(mode == PadMode::constant ? value : mode == PadMode::reflect ? x[n - 1 - k] : x[n - 1]);
  return crop(out, std::max<index_t>(-l, 0), std::max<index_t>(-r, 0));
}

TEST(Pad, RandomRowsMatchConcatenationReference) {
  std::mt19937_64 rng(5);
  auto pick = [&](index_t lo, index_t hi) { return std::uniform_int_distribution<index_t>(lo, hi)(rng); };
  Generator gen(6);
  int tested = 0;
  for (int trial = 0; trial < 400; ++trial) {
    const PadMode mode = static_cast<PadMode>(trial % 4);
    const index_t n = pick(1, 6), l = pick(-n, n), r = pick(-n, n);
    const index_t kept = n + std::min<index_t>(l, 0) + std::min<index_t>(r, 0), out = n + l + r;
    const bool valid = mode == PadMode::constant    ? out >= 0
                       : mode == PadMode::reflect   ? l < n && r < n && out >= 1
                       : mode == PadMode::replicate ? out >= 1
                                                    : kept >= 0 && l <= kept && r <= kept && out >= 0;
    if (!valid) continue;
    const Tensor<double> x = fec::randn<double>({2, 1, n}, gen);
    const std::optional<double> value = mode == PadMode::constant ? std::optional<double>(0.25) : std::nullopt;
    const Tensor<double> y = fec::pad(Var<double>(x), {l, r}, mode, value).value();
    ASSERT_EQ(y.shape(), (Shape{2, 1, out})) << to_string(mode) << " (" << l << ", " << r << ") n=" << n;
    for (index_t b = 0; b < 2; ++b) {
      std::vector<double> row(x.data() + b * n, x.data() + (b + 1) * n);
      const std::vector<double> ref = reference_pad_row(row, l, r, mode, 0.25);
      ASSERT_EQ(static_cast<index_t>(ref.size()), out);
      for (index_t o = 0; o < out; ++o)
        ASSERT_EQ(y.at({b, 0, o}), ref[o]) << to_string(mode) << " (" << l << ", " << r << ") n=" << n << " o=" << o;
    }
    ++tested;
  }
  EXPECT_GT(tested, 200);
}

// Constant padding may crop a dimension to nothing, as torch; the gradient is then zero.
TEST(Pad, CropToEmptyAndBack) {
  Var<double> x = fec::param(Tensor<double>::ones({1, 2, 3}));
  Var<double> y = fec::pad(x, {-2, -1});
  EXPECT_EQ(y.shape(), (Shape{1, 2, 0}));
  y.backward(Tensor<double>::zeros({1, 2, 0}));
  EXPECT_TRUE(fec::bitwise_equal(x.grad(), Tensor<double>::zeros({1, 2, 3})));
  EXPECT_EQ(fec::pad(x, {}).shape(), (Shape{1, 2, 3}));  // no amounts: a copy
}

TEST(PadGradcheck, EveryMode) {
  Generator g(2);
  for (PadMode mode : {PadMode::constant, PadMode::reflect, PadMode::replicate, PadMode::circular}) {
    SCOPED_TRACE(to_string(mode));
    EXPECT_TRUE(gradcheck([mode](const std::vector<Var<double>>& v) { return fec::pad(v[0], {2, 1}, mode); },
                          {fec::randn<double>({2, 2, 4}, g)}));
    EXPECT_TRUE(gradcheck([mode](const std::vector<Var<double>>& v) { return fec::pad(v[0], {1, 2, 2, 0}, mode); },
                          {fec::randn<double>({1, 2, 3, 4}, g)}));
    EXPECT_TRUE(gradcheck(
        [mode](const std::vector<Var<double>>& v) { return fec::pad(v[0], {1, 0, 1, 2, 2, 1}, mode); },
        {fec::randn<double>({1, 2, 3, 3, 4}, g)}));
    EXPECT_TRUE(gradcheck([mode](const std::vector<Var<double>>& v) { return fec::pad(v[0], {-1, 2}, mode); },
                          {fec::randn<double>({2, 3, 4}, g)}));
  }
  EXPECT_TRUE(gradcheck([](const std::vector<Var<double>>& v) { return fec::pad(v[0], {1, -1, 0, 1, 1, 0}, PadMode::constant, 2.0); },
                        {fec::randn<double>({2, 2, 3}, g)}));
}

TEST(Pad, NoGradRecordsNothing) {
  Generator g(3);
  fec::NoGradGuard ng;
  const Var<float> y = fec::pad(fec::param(fec::randn<float>({1, 1, 3}, g)), {1, 1}, PadMode::reflect);
  EXPECT_FALSE(y.requires_grad());
  EXPECT_TRUE(y.is_leaf());
}

TEST(PadErrors, NameTheCallAndValues) {
  const Var<float> x(Tensor<float>::zeros({1, 2, 4}));
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { fec::pad(x, {1, 2, 3}); },
                                           {"pad(): padding length must be even", "got 3 values (1, 2, 3)"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { fec::pad(x, {1, 1, 1, 1, 1, 1, 1, 1}); },
                                           {"pad(): 8 padding values", "pad 4 dimensions, input [1, 2, 4] has 3"}));
  EXPECT_TRUE(throws_with<fec::ValueError>(
      [&] { fec::pad(x, {4, 0}, PadMode::reflect); },
      {"pad(): reflect padding (4, 0) must be smaller than the size 4 of dimension 2 of input [1, 2, 4]"}));
  EXPECT_TRUE(throws_with<fec::ValueError>(
      [&] { fec::pad(x, {0, 5}, PadMode::circular); },
      {"pad(): circular padding (0, 5) wraps around more than once", "keeps 4 elements"}));
  EXPECT_NO_THROW(fec::pad(x, {1, 1}, PadMode::replicate));
  EXPECT_TRUE(throws_with<fec::ShapeError>(
      [&] { fec::pad(Var<float>(Tensor<float>::zeros({1, 2, 3, 4})), {1, 1}, PadMode::replicate); },
      {"pad(): replicate padding (1, 1) pads 1 trailing dimensions and needs a rank-2 or rank-3 input, got input "
       "[1, 2, 3, 4]"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>(
      [&] { fec::pad(x, {1, 1, 1, 1, 1, 1, 1, 1}, PadMode::reflect); },
      {"pad(): reflect padding", "pads 4 trailing dimensions and needs 2, 4 or 6 values"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { fec::pad(x, {-3, -2}); },
                                           {"pad(): padding (-3, -2) leaves dimension 2 of input [1, 2, 4] with -1 elements"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { fec::pad(x, {-2, -2}, PadMode::reflect); },
                                           {"pad(): reflect padding (-2, -2) leaves dimension 2", "empty"}));
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { fec::pad(x, {1, 1}, PadMode::reflect, 1.0); },
                                           {"pad(): reflect padding takes no value"}));
}

}  // namespace FEC_TEST_UNIT

// tests/diffusion/schedule_test.cpp: fec/diffusion/schedule.hpp: the beta schedules and ᾱ
// against the published values (REFERENCES.md section 3) and the float64 reference
// (tests/fixtures/gen_diffusion_schedules.py), zero-terminal SNR and SNR shift, the timestep
// lists of the three spacings, add_noise / velocity / x0 and eps conversions, and refused input.
#include <gtest/gtest.h>

#include <cmath>
#include <string>
#include <vector>

#include "fec/core/random.hpp"
#include "fec/diffusion/schedule.hpp"
#include "support/expect_error.hpp"
#include "support/fixtures.hpp"

namespace FEC_TEST_UNIT {

using fec::index_t;
using fec::Tensor;
using fec::ValueError;
using fec::ShapeError;
using fec::testing::throws_with;
using namespace fec::diffusion;

const auto& fixture() {
  static const auto f = fec::testing::load_fixture<double>("diffusion/schedules.safetensors");
  return f;
}
const Tensor<double>& entry(const std::string& name) { return fec::testing::fixture_entry(fixture(), name); }

NoiseScheduleOptions cogvideox_like() {
  return {.beta_start = 0.00085, .beta_end = 0.012, .beta_schedule = BetaSchedule::scaled_linear,
          .rescale_zero_terminal_snr = true};
}

void expect_table(const NoiseSchedule& s, const std::string& name, double rtol) {
  const Tensor<double>& want = entry(name);
  ASSERT_EQ(want.numel(), s.num_train_timesteps()) << name;
  for (index_t t = 0; t < want.numel(); ++t) {
    const double w = want[t], g = s.alphabar(t);
    ASSERT_LE(std::abs(g - w), rtol * std::abs(w) + 1e-300) << name << " t=" << t << ": " << g << " vs " << w;
  }
}

TEST(DiffusionSchedule, PublishedAlphabarAtTheLastStep) {
  // REFERENCES.md: alphabar[999] = 4.0358e-5 (linear 1e-4..0.02), 4.66010e-3 (scaled_linear
  // 0.00085..0.012, double precision).
  const NoiseSchedule lin;
  EXPECT_NEAR(lin.alphabar(999), 4.0358e-5, 5e-10);
  const NoiseSchedule sc({.beta_start = 0.00085, .beta_end = 0.012, .beta_schedule = BetaSchedule::scaled_linear});
  EXPECT_NEAR(sc.alphabar(999), 4.66010e-3, 5e-9);
}

TEST(DiffusionSchedule, TablesMatchTheFloat64Reference) {
  expect_table(NoiseSchedule{}, "ab_linear", 1e-12);
  expect_table(NoiseSchedule({.beta_start = 0.00085, .beta_end = 0.012, .beta_schedule = BetaSchedule::scaled_linear}),
               "ab_scaled", 1e-12);
  expect_table(NoiseSchedule({.beta_schedule = BetaSchedule::squaredcos_cap_v2}), "ab_cos", 1e-10);
  expect_table(NoiseSchedule(cogvideox_like()), "ab_scaled_zsnr", 1e-10);
  NoiseScheduleOptions shifted = cogvideox_like();
  shifted.snr_shift_scale = 3.0;
  expect_table(NoiseSchedule(shifted), "ab_scaled_shift3_zsnr", 1e-10);
  expect_table(NoiseSchedule({.snr_shift_scale = 2.0}), "ab_linear_shift2", 1e-12);
}

TEST(DiffusionSchedule, ZeroTerminalSnrKeepsTheFirstAlphabarAndEndsAtZero) {
  const NoiseSchedule plain({.beta_start = 0.00085, .beta_end = 0.012, .beta_schedule = BetaSchedule::scaled_linear});
  const NoiseSchedule z(cogvideox_like());
  EXPECT_EQ(z.alphabar(999), 0.0);
  EXPECT_EQ(z.snr(999), 0.0);
  EXPECT_NEAR(z.alphabar(0), plain.alphabar(0), 1e-15);
  for (index_t t = 1; t < 1000; ++t) ASSERT_LT(z.alphabar(t), z.alphabar(t - 1)) << t;
  // The last beta that gives ᾱ = 0 is 1, as diffusers' beta form of the rescaling has it.
  EXPECT_EQ(z.betas().back(), 1.0);
}

TEST(DiffusionSchedule, SnrShiftDividesTheSnr) {
  const NoiseSchedule plain;
  const NoiseSchedule shifted({.snr_shift_scale = 3.0});
  for (index_t t : {0, 10, 500, 999}) EXPECT_NEAR(shifted.snr(t), plain.snr(t) / 3.0, 1e-9 * plain.snr(t)) << t;
}

TEST(DiffusionSchedule, CosineBetasAreCapped) {
  const auto b = make_betas({.num_train_timesteps = 1000, .beta_schedule = BetaSchedule::squaredcos_cap_v2});
  EXPECT_EQ(b.back(), 0.999);  // f(1) = cos(pi/2)^2 ~ 0 -> 1 - ~0 capped
  EXPECT_GT(b.front(), 0.0);
}

TEST(DiffusionSchedule, NamesRoundTripAndUnknownNamesListTheKnownOnes) {
  for (auto s : {BetaSchedule::linear, BetaSchedule::scaled_linear, BetaSchedule::squaredcos_cap_v2})
    EXPECT_EQ(parse_beta_schedule(to_string(s)), s);
  for (auto s : {TimestepSpacing::leading, TimestepSpacing::trailing, TimestepSpacing::linspace})
    EXPECT_EQ(parse_timestep_spacing(to_string(s)), s);
  for (auto p : {PredictionType::epsilon, PredictionType::v_prediction, PredictionType::sample})
    EXPECT_EQ(parse_prediction_type(to_string(p)), p);
  for (auto v : {VarianceType::fixed_small, VarianceType::fixed_small_log, VarianceType::fixed_large})
    EXPECT_EQ(parse_variance_type(to_string(v)), v);
  EXPECT_TRUE(throws_with<ValueError>([] { parse_beta_schedule("cosine"); },
                                      {"parse_beta_schedule()", "'cosine'", "linear, scaled_linear, squaredcos_cap_v2"}));
  EXPECT_TRUE(throws_with<ValueError>([] { parse_timestep_spacing("uniform"); },
                                      {"'uniform'", "leading, trailing, linspace"}));
  EXPECT_TRUE(throws_with<ValueError>([] { parse_prediction_type("v"); }, {"'v'", "epsilon, v_prediction, sample"}));
  EXPECT_TRUE(throws_with<ValueError>([] { parse_variance_type("learned"); }, {"'learned'", "fixed_small"}));
}

TEST(DiffusionSchedule, PublishedTimestepLists) {
  // REFERENCES.md: 5 leading steps with offset 1 -> [801, 601, 401, 201, 1]; 10 trailing ->
  // [999, 899, ..., 99].
  EXPECT_EQ(make_timesteps(1000, 5, TimestepSpacing::leading, 1), (std::vector<index_t>{801, 601, 401, 201, 1}));
  EXPECT_EQ(make_timesteps(1000, 10, TimestepSpacing::trailing),
            (std::vector<index_t>{999, 899, 799, 699, 599, 499, 399, 299, 199, 99}));
}

TEST(DiffusionSchedule, TimestepListsMatchNumpy) {
  struct Case {
    const char* spacing;
    index_t n, steps, offset;
  };
  // Includes halves (10/4 = 2.5, 999/2 = 499.5: numpy rounds half to even) and 61 of 1000,
  // where numpy's arange gives one value too many (fec gives exactly `steps`).
  const Case cases[] = {{"leading", 1000, 5, 1},   {"leading", 1000, 50, 0},    {"leading", 1000, 1, 0},
                        {"leading", 10, 3, 2},     {"trailing", 1000, 10, 0},   {"trailing", 1000, 3, 0},
                        {"trailing", 1000, 20, 0}, {"trailing", 1000, 61, 0},   {"trailing", 10, 4, 0},
                        {"trailing", 1000, 1, 0},  {"trailing", 1000, 1000, 0}, {"linspace", 1000, 3, 0},
                        {"linspace", 1000, 7, 0},  {"linspace", 10, 4, 0},      {"linspace", 1000, 1, 0}};
  for (const Case& c : cases) {
    const std::string name = std::string("ts_") + c.spacing + "_" + std::to_string(c.n) + "_" +
                             std::to_string(c.steps) + "_" + std::to_string(c.offset);
    const auto got = make_timesteps(c.n, c.steps, parse_timestep_spacing(c.spacing), c.offset);
    const Tensor<double>& want = entry(name);
    ASSERT_EQ(static_cast<index_t>(got.size()), want.numel()) << name;
    for (index_t i = 0; i < want.numel(); ++i) EXPECT_EQ(got[i], static_cast<index_t>(want[i])) << name << " [" << i << "]";
  }
}

TEST(DiffusionSchedule, TimestepErrorsNameTheValues) {
  EXPECT_TRUE(throws_with<ValueError>([] { make_timesteps(1000, 1001, TimestepSpacing::trailing); },
                                      {"make_timesteps()", "1001", "1000"}));
  EXPECT_TRUE(throws_with<ValueError>([] { make_timesteps(1000, 0, TimestepSpacing::leading); },
                                      {"num_inference_steps must be >= 1, got 0"}));
  // Leading 1000 of 1000 with offset 1 would reach timestep 1000.
  EXPECT_TRUE(throws_with<ValueError>([] { make_timesteps(1000, 1000, TimestepSpacing::leading, 1); },
                                      {"steps_offset 1", "1000 > 999"}));
  EXPECT_TRUE(throws_with<ValueError>([] { make_timesteps(1000, 5, TimestepSpacing::leading, -1); },
                                      {"steps_offset must be >= 0, got -1"}));
}

TEST(DiffusionSchedule, BadBetaRangesAndOptionsAreRefused) {
  EXPECT_TRUE(throws_with<ValueError>([] { NoiseSchedule({.beta_start = 0.02, .beta_end = 0.01}); },
                                      {"make_betas()", "linear", "beta_start 0.02", "beta_end 0.01"}));
  EXPECT_TRUE(throws_with<ValueError>([] { NoiseSchedule({.beta_start = 0.0}); }, {"beta_start 0"}));
  EXPECT_TRUE(throws_with<ValueError>(
      [] { NoiseSchedule({.beta_end = 1.0, .beta_schedule = BetaSchedule::scaled_linear}); },
      {"scaled_linear", "beta_end 1"}));
  EXPECT_TRUE(throws_with<ValueError>([] { NoiseSchedule({.beta_start = std::nan("")}); }, {"beta_start nan"}));
  EXPECT_TRUE(throws_with<ValueError>([] { NoiseSchedule({.num_train_timesteps = 0}); },
                                      {"num_train_timesteps must be >= 1, got 0"}));
  EXPECT_TRUE(throws_with<ValueError>([] { NoiseSchedule({.snr_shift_scale = 0.0}); }, {"snr_shift_scale", "got 0"}));
  EXPECT_TRUE(throws_with<ValueError>(
      [] { NoiseSchedule({.num_train_timesteps = 1, .rescale_zero_terminal_snr = true}); },
      {"rescale_zero_terminal_snr", "got 1"}));
  // The cosine schedule does not read the beta range, so a nonsense range is not an error there.
  EXPECT_NO_THROW(NoiseSchedule({.beta_start = 5, .beta_end = -1, .beta_schedule = BetaSchedule::squaredcos_cap_v2}));
}

TEST(DiffusionSchedule, AddNoiseAndVelocityPerBatchItemMatchTheReference) {
  const NoiseSchedule s(cogvideox_like());
  const std::vector<index_t> t{0, 500, 999};
  const Tensor<double>& x0 = entry("fwd_x0");
  const Tensor<double>& eps = entry("fwd_noise");
  EXPECT_TRUE(fec::testing::allclose(s.add_noise(x0, eps, t), entry("fwd_add_noise"), 1e-12));
  EXPECT_TRUE(fec::testing::allclose(s.velocity(x0, eps, t), entry("fwd_velocity"), 1e-12));
  // At ᾱ = 0 (row 2) x_t is the noise and v is -x0, exactly.
  const Tensor<double> xt = s.add_noise(x0, eps, t), v = s.velocity(x0, eps, t);
  for (index_t j = 0; j < 5; ++j) {
    EXPECT_EQ(xt.at({2, j}), eps.at({2, j}));
    EXPECT_EQ(v.at({2, j}), -x0.at({2, j}));
  }
}

TEST(DiffusionSchedule, ConversionsInvertTheForwardProcess) {
  const NoiseSchedule s;
  fec::Generator gen(3);
  const Tensor<double> x0 = fec::randn<double>({4, 6}, gen), eps = fec::randn<double>({4, 6}, gen);
  for (index_t t : {0, 37, 500, 999}) {
    const Tensor<double> xt = s.add_noise(x0, eps, t);
    for (auto p : {PredictionType::epsilon, PredictionType::v_prediction, PredictionType::sample}) {
      const Tensor<double> out = s.target(p, x0, eps, t);
      EXPECT_TRUE(fec::testing::allclose(s.predict_x0(p, out, xt, t), x0, 1e-9, 1e-9)) << to_string(p) << " t=" << t;
      EXPECT_TRUE(fec::testing::allclose(s.predict_epsilon(p, out, xt, t), eps, 1e-9, 1e-9))
          << to_string(p) << " t=" << t;
    }
  }
}

TEST(DiffusionSchedule, EpsilonAtZeroAlphabarStaysFinite) {
  // ᾱ_999 = 0: x0 = (x - eps) / sqrt(ᾱ) would divide by zero; the floor 2^-24 makes it a
  // finite (large) multiple of x - eps. v and sample predictions need no floor.
  const NoiseSchedule s(cogvideox_like());
  fec::Generator gen(4);
  const Tensor<float> x = fec::randn<float>({8}, gen), out = fec::randn<float>({8}, gen);
  const Tensor<float> x0 = s.predict_x0(PredictionType::epsilon, out, x, 999);
  for (index_t i = 0; i < 8; ++i) {
    ASSERT_TRUE(std::isfinite(x0[i]));
    EXPECT_NEAR(x0[i], (x[i] - out[i]) * 4096.0f, 1e-3f * std::abs((x[i] - out[i]) * 4096.0f));
  }
  for (auto p : {PredictionType::v_prediction, PredictionType::sample}) {
    for (const Tensor<float>& r : {s.predict_x0(p, out, x, 999), s.predict_epsilon(p, out, x, 999)})
      for (index_t i = 0; i < 8; ++i) ASSERT_TRUE(std::isfinite(r[i])) << to_string(p);
  }
}

TEST(DiffusionSchedule, ForwardProcessErrorsNameTheValues) {
  const NoiseSchedule s;
  const Tensor<float> a = Tensor<float>::zeros({3, 2}), b = Tensor<float>::zeros({3, 3});
  EXPECT_TRUE(throws_with<ValueError>([&] { s.add_noise(a, a, 1000); }, {"add_noise()", "timestep 1000", "[0, 999]"}));
  EXPECT_TRUE(throws_with<ValueError>([&] { s.velocity(a, a, -1); }, {"velocity()", "timestep -1"}));
  EXPECT_TRUE(throws_with<ValueError>([&] { (void)s.alphabar(1000); }, {"alphabar()", "1000"}));
  EXPECT_TRUE(throws_with<ShapeError>([&] { s.add_noise(a, b, 3); }, {"same shape", "[3, 2]", "[3, 3]"}));
  const std::vector<index_t> two{1, 2};
  EXPECT_TRUE(throws_with<ShapeError>([&] { s.add_noise(a, a, two); }, {"2 timesteps", "[3, 2]"}));
}

}  // namespace FEC_TEST_UNIT

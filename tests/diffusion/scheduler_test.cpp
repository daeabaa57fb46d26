// tests/diffusion/scheduler_test.cpp: fec/diffusion/scheduler.hpp: DDIM and DDPM variances
// against diffusers' published test values, trajectories of a few steps against the float64
// reference (tests/fixtures/gen_diffusion_schedules.py), the zero-SNR first step, a single-step
// schedule, DDIM's determinism at eta = 0 and seeded reproducibility at eta > 0, guidance, and
// refused input that leaves the generator untouched.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <string>
#include <vector>

#include "fec/diffusion/scheduler.hpp"
#include "support/expect_error.hpp"
#include "support/fixtures.hpp"

namespace FEC_TEST_UNIT {

using fec::Generator;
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

/// The fixture's stand-in network: tanh(x) (t + 1) / N + 0.1 base.
template <class T>
Tensor<T> model(const Tensor<T>& x, index_t t, const Tensor<T>& base) {
  Tensor<T> out = Tensor<T>::empty(x.shape());
  for (index_t i = 0; i < x.numel(); ++i)
    out.data()[i] = std::tanh(x[i]) * static_cast<T>((t + 1) / 1000.0) + static_cast<T>(0.1) * base[i];
  return out;
}

bool bitwise_equal(const Tensor<float>& a, const Tensor<float>& b) {
  return a.shape() == b.shape() && std::memcmp(a.data(), b.data(), sizeof(float) * a.numel()) == 0;
}

bool all_finite(const Tensor<float>& a) {
  for (index_t i = 0; i < a.numel(); ++i)
    if (!std::isfinite(a[i])) return false;
  return true;
}

TEST(DDIMScheduler, PublishedVariances) {
  // diffusers' DDIM test values (linear 1e-4..0.02, 1000 steps).
  const DDIMScheduler s;
  EXPECT_NEAR(s.variance(0, 0), 0.0, 1e-12);
  EXPECT_NEAR(s.variance(420, 400), 0.14771, 1e-5);
  EXPECT_NEAR(s.variance(980, 960), 0.32460, 1e-5);
  EXPECT_NEAR(s.variance(487, 486), 0.00979, 1e-5);
  EXPECT_NEAR(s.variance(999, 998), 0.02, 1e-5);
}

TEST(DDPMScheduler, PublishedVariances) {
  // diffusers' DDPM test values (fixed_small, before set_timesteps: prev = t - 1).
  const DDPMScheduler s;
  EXPECT_NEAR(s.variance(0), 0.0, 1e-12);
  EXPECT_NEAR(s.variance(487), 0.00979, 1e-5);
  EXPECT_NEAR(s.variance(999), 0.02, 1e-5);
  // fixed_large is beta_t itself.
  const DDPMScheduler large({.variance_type = VarianceType::fixed_large});
  EXPECT_NEAR(large.variance(999), 0.02, 1e-12);
}

TEST(DDIMScheduler, ZeroSnrVPredictionTrajectoryMatchesTheReference) {
  DDIMScheduler s({.schedule = cogvideox_like(), .prediction_type = PredictionType::v_prediction,
                   .timestep_spacing = TimestepSpacing::trailing});
  s.set_timesteps(5);
  ASSERT_EQ(s.timesteps(), (std::vector<index_t>{999, 799, 599, 399, 199}));
  const Tensor<double>& base = entry("base");
  Tensor<double> x = entry("ddim_v_x0");
  for (index_t k = 0; k < 5; ++k) {
    const index_t t = s.timesteps()[k];
    const auto r = s.step(model(x, t, base), t, x);
    EXPECT_TRUE(fec::testing::allclose(r.pred_original_sample, entry("ddim_v_pred" + std::to_string(k)), 1e-10))
        << "step " << k;
    EXPECT_TRUE(fec::testing::allclose(r.prev_sample, entry("ddim_v_x" + std::to_string(k + 1)), 1e-10))
        << "step " << k;
    x = r.prev_sample;
  }
}

TEST(DDIMScheduler, EpsilonTrajectoryWithEtaAndGivenNoiseMatchesTheReference) {
  DDIMScheduler s({.timestep_spacing = TimestepSpacing::leading, .steps_offset = 1});
  s.set_timesteps(4);
  const Tensor<double>& base = entry("base");
  const Tensor<double>& noise = entry("ddim_eps_noise");
  Tensor<double> x = entry("ddim_eps_x0");
  for (index_t k = 0; k < 4; ++k) {
    const index_t t = s.timesteps()[k];
    const auto r = s.step(model(x, t, base), t, x, 0.5, noise.select0(k).clone());
    EXPECT_TRUE(fec::testing::allclose(r.prev_sample, entry("ddim_eps_x" + std::to_string(k + 1)), 1e-10))
        << "step " << k;
    x = r.prev_sample;
  }
}

TEST(DDPMScheduler, TrajectoriesWithGivenNoiseMatchTheReference) {
  struct Case {
    const char* name;
    DDPMSchedulerOptions o;
    index_t steps;
  };
  const Case cases[] = {
      {"ddpm_eps", {.variance_type = VarianceType::fixed_small}, 5},
      {"ddpm_v",
       {.schedule = cogvideox_like(), .prediction_type = PredictionType::v_prediction,
        .variance_type = VarianceType::fixed_large, .timestep_spacing = TimestepSpacing::trailing},
       4}};
  const Tensor<double>& base = entry("base");
  for (const Case& c : cases) {
    DDPMScheduler s(c.o);
    s.set_timesteps(c.steps);
    const Tensor<double>& noise = entry(std::string(c.name) + "_noise");
    Tensor<double> x = entry(std::string(c.name) + "_x0");
    for (index_t k = 0; k < c.steps; ++k) {
      const index_t t = s.timesteps()[k];
      const auto r = s.step(model(x, t, base), t, x, noise.select0(k).clone());
      EXPECT_TRUE(fec::testing::allclose(r.pred_original_sample, entry(c.name + std::string("_pred") + std::to_string(k)),
                                         1e-10))
          << c.name << " step " << k;
      EXPECT_TRUE(fec::testing::allclose(r.prev_sample, entry(c.name + std::string("_x") + std::to_string(k + 1)), 1e-10))
          << c.name << " step " << k;
      x = r.prev_sample;
    }
  }
}

TEST(DDIMScheduler, EveryZeroSnrStepStaysFiniteForEachPrediction) {
  // The first trailing timestep is 999, where ᾱ = 0. v and sample need no guard; epsilon goes
  // through the 2^-24 floor (schedule.hpp). Float, 20 steps, eta 0 and 1.
  for (auto p : {PredictionType::v_prediction, PredictionType::sample, PredictionType::epsilon}) {
    for (double eta : {0.0, 1.0}) {
      DDIMScheduler s({.schedule = cogvideox_like(), .prediction_type = p,
                       .timestep_spacing = TimestepSpacing::trailing, .clip_sample = p == PredictionType::epsilon});
      s.set_timesteps(20);
      Generator gen(5);
      Tensor<float> x = fec::randn<float>({2, 4, 3, 3}, gen);
      const Tensor<float> base = fec::randn<float>({2, 4, 3, 3}, gen);
      for (index_t t : s.timesteps()) {
        x = s.step(model(x, t, base), t, x, eta, gen).prev_sample;
        ASSERT_TRUE(all_finite(x)) << to_string(p) << " eta " << eta << " t " << t;
      }
    }
  }
}

TEST(DDPMScheduler, EveryZeroSnrStepStaysFinite) {
  DDPMScheduler s({.schedule = cogvideox_like(), .prediction_type = PredictionType::v_prediction,
                   .timestep_spacing = TimestepSpacing::trailing});
  s.set_timesteps(10);
  Generator gen(6);
  Tensor<float> x = fec::randn<float>({3, 8}, gen);
  const Tensor<float> base = fec::randn<float>({3, 8}, gen);
  for (index_t t : s.timesteps()) {
    x = s.step(model(x, t, base), t, x, gen).prev_sample;
    ASSERT_TRUE(all_finite(x)) << "t " << t;
  }
}

TEST(DDIMScheduler, SingleStepScheduleReturnsThePredictedSample) {
  // One trailing step: t = 999, prev = -1, ᾱ_prev = 1, so x_prev is x0 (v-prediction: -v at ᾱ = 0).
  DDIMScheduler s({.schedule = cogvideox_like(), .prediction_type = PredictionType::v_prediction,
                   .timestep_spacing = TimestepSpacing::trailing});
  s.set_timesteps(1);
  ASSERT_EQ(s.timesteps(), std::vector<index_t>{999});
  Generator gen(7);
  const Tensor<double> x = fec::randn<double>({5}, gen), v = fec::randn<double>({5}, gen);
  const auto r = s.step(v, 999, x);
  for (index_t i = 0; i < 5; ++i) {
    EXPECT_EQ(r.prev_sample[i], -v[i]);
    EXPECT_EQ(r.pred_original_sample[i], -v[i]);
  }
  // DDPM's single step from 999 goes to prev = -1: the mean is x0 and the posterior variance
  // 0, clamped at 1e-20 as diffusers does, so the noise adds at most ~1e-10 per element.
  DDPMScheduler d({.schedule = cogvideox_like(), .prediction_type = PredictionType::v_prediction,
                   .timestep_spacing = TimestepSpacing::trailing});
  d.set_timesteps(1);
  const auto rd = d.step(v, 999, x, gen);
  for (index_t i = 0; i < 5; ++i) EXPECT_NEAR(rd.prev_sample[i], -v[i], 1e-9);
}

TEST(DDIMScheduler, EtaZeroIsDeterministicAndEtaPositiveReproducesBitwise) {
  DDIMScheduler s({.schedule = cogvideox_like(), .prediction_type = PredictionType::v_prediction,
                   .timestep_spacing = TimestepSpacing::trailing});
  s.set_timesteps(8);
  Generator init(8);
  const Tensor<float> x0 = fec::randn<float>({2, 3, 4, 4}, init), base = fec::randn<float>({2, 3, 4, 4}, init);
  auto run = [&](double eta, std::uint64_t seed) {
    Generator gen(seed);
    Tensor<float> x = x0.clone();
    for (index_t t : s.timesteps()) x = s.step(model(x, t, base), t, x, eta, gen).prev_sample;
    return x;
  };
  // eta = 0 draws nothing: different seeds give the same bits, and the same as the
  // generator-free overload.
  const Tensor<float> a = run(0.0, 1), b = run(0.0, 2);
  EXPECT_TRUE(bitwise_equal(a, b));
  Tensor<float> c = x0.clone();
  for (index_t t : s.timesteps()) c = s.step(model(c, t, base), t, c).prev_sample;
  EXPECT_TRUE(bitwise_equal(a, c));
  // eta > 0: the same seed gives the same bits, another seed another trajectory.
  const Tensor<float> d = run(0.7, 11), e = run(0.7, 11), f = run(0.7, 12);
  EXPECT_TRUE(bitwise_equal(d, e));
  EXPECT_FALSE(bitwise_equal(d, f));
  EXPECT_FALSE(bitwise_equal(d, a));
}

TEST(DDPMScheduler, SameSeedReproducesBitwise) {
  DDPMScheduler s;
  s.set_timesteps(6);
  Generator init(9);
  const Tensor<float> x0 = fec::randn<float>({4, 4}, init), base = fec::randn<float>({4, 4}, init);
  auto run = [&](std::uint64_t seed) {
    Generator gen(seed);
    Tensor<float> x = x0.clone();
    for (index_t t : s.timesteps()) x = s.step(model(x, t, base), t, x, gen).prev_sample;
    return x;
  };
  EXPECT_TRUE(bitwise_equal(run(3), run(3)));
  EXPECT_FALSE(bitwise_equal(run(3), run(4)));
}

TEST(DDPMScheduler, FixedSmallLogIsTheSameStandardDeviation) {
  // diffusers computes fixed_small_log's deviation as exp(0.5 log var): the same number as
  // sqrt(var) up to rounding.
  DDPMScheduler a, b({.variance_type = VarianceType::fixed_small_log});
  a.set_timesteps(10);
  b.set_timesteps(10);
  Generator gen(13);
  const Tensor<double> x = fec::randn<double>({6}, gen), out = fec::randn<double>({6}, gen), z = fec::randn<double>({6}, gen);
  for (index_t t : a.timesteps()) {
    const auto ra = a.step(out, t, x, z), rb = b.step(out, t, x, z);
    EXPECT_TRUE(fec::testing::allclose(rb.prev_sample, ra.prev_sample, 1e-14)) << "t " << t;
  }
}

TEST(DDPMScheduler, PreviousTimestepFollowsTheList) {
  DDPMScheduler s({.timestep_spacing = TimestepSpacing::trailing});
  EXPECT_EQ(s.previous_timestep(500), 499);  // before set_timesteps
  s.set_timesteps(3);
  ASSERT_EQ(s.timesteps(), (std::vector<index_t>{999, 666, 332}));
  EXPECT_EQ(s.previous_timestep(999), 666);
  EXPECT_EQ(s.previous_timestep(332), -1);
  EXPECT_TRUE(throws_with<ValueError>([&] { s.previous_timestep(500); }, {"timestep 500", "not one of the 3"}));
  // DDIM's rule is t - N // n whatever the list: 999 - 333.
  DDIMScheduler d({.timestep_spacing = TimestepSpacing::trailing});
  d.set_timesteps(3);
  EXPECT_EQ(d.previous_timestep(999), 666);
  EXPECT_EQ(d.previous_timestep(666), 333);
}

TEST(DDIMScheduler, FinalAlphabarIsOneOrTheFirst) {
  DDIMScheduler one, first({.set_alpha_to_one = false});
  one.set_timesteps(10);
  first.set_timesteps(10);
  EXPECT_EQ(one.alphabar_prev(-1), 1.0);
  EXPECT_EQ(first.alphabar_prev(-1), first.schedule().alphabar(0));
}

TEST(DDIMScheduler, ClipSampleClampsThePredictedSample) {
  DDIMScheduler s({.prediction_type = PredictionType::sample, .clip_sample = true, .clip_sample_range = 0.5});
  s.set_timesteps(10);
  const Tensor<double> x = Tensor<double>::from({3}, {0.0, 0.0, 0.0});
  const Tensor<double> out = Tensor<double>::from({3}, {-2.0, 0.25, 3.0});
  const auto r = s.step(out, 900, x);
  EXPECT_EQ(r.pred_original_sample.to_vector(), (std::vector<double>{-0.5, 0.25, 0.5}));
}

TEST(ClassifierFreeGuidance, CombinesAndRefusesScalesBelowOne) {
  const Tensor<float> u = Tensor<float>::from({2}, {1.0f, -2.0f}), c = Tensor<float>::from({2}, {3.0f, 0.0f});
  EXPECT_EQ(classifier_free_guidance(u, c, 1.0).to_vector(), c.to_vector());
  // Scale 1 is the conditional output exactly, even where u + (c - u) would round away from c.
  const Tensor<float> big = Tensor<float>::from({1}, {1e8f}), one = Tensor<float>::from({1}, {1.0f});
  EXPECT_EQ(classifier_free_guidance(big, one, 1.0)[0], 1.0f);
  EXPECT_EQ(classifier_free_guidance(u, c, 2.5).to_vector(), (std::vector<float>{6.0f, 3.0f}));
  EXPECT_TRUE(throws_with<ValueError>([&] { classifier_free_guidance(u, c, 0.5); },
                                      {"classifier_free_guidance()", ">= 1, got 0.5"}));
  EXPECT_TRUE(throws_with<ShapeError>([&] { classifier_free_guidance(u, Tensor<float>::zeros({3}), 2.0); },
                                      {"[2]", "[3]"}));
}

TEST(Schedulers, RefusedInputNamesTheValuesAndLeavesTheGeneratorAlone) {
  DDIMScheduler s;
  const Tensor<float> x = Tensor<float>::zeros({2, 3}), bad = Tensor<float>::zeros({3, 2});
  Generator gen(10);
  const auto before = gen.snapshot();
  EXPECT_TRUE(throws_with<ValueError>([&] { s.step(x, 10, x); }, {"DDIMScheduler::step()", "set_timesteps()"}));
  EXPECT_TRUE(throws_with<ValueError>([&] { s.set_timesteps(1001); }, {"1001", "1000"}));
  EXPECT_TRUE(throws_with<ValueError>([&] { s.set_timesteps(0); }, {"got 0"}));
  s.set_timesteps(10);
  EXPECT_TRUE(throws_with<ValueError>([&] { s.step(x, 1000, x, 0.5, gen); }, {"timestep 1000", "[0, 999]"}));
  EXPECT_TRUE(throws_with<ValueError>([&] { s.step(x, -3, x); }, {"timestep -3"}));
  EXPECT_TRUE(throws_with<ShapeError>([&] { s.step(x, 900, bad, 0.5, gen); }, {"[2, 3]", "[3, 2]"}));
  EXPECT_TRUE(throws_with<ValueError>([&] { s.step(x, 900, x, 1.5, gen); }, {"eta must be in [0, 1], got 1.5"}));
  EXPECT_TRUE(throws_with<ShapeError>([&] { s.step(x, 900, x, 0.5, bad); }, {"variance_noise", "[3, 2]"}));
  DDPMScheduler d;
  EXPECT_TRUE(throws_with<ValueError>([&] { d.step(x, 1000, x, gen); }, {"DDPMScheduler::step()", "timestep 1000"}));
  EXPECT_TRUE(throws_with<ShapeError>([&] { d.step(x, 10, bad, gen); }, {"DDPMScheduler::step()", "[3, 2]"}));
  d.set_timesteps(4);
  EXPECT_TRUE(throws_with<ValueError>([&] { d.step(x, 1, x, gen); }, {"timestep 1", "not one of the 4"}));
  EXPECT_TRUE(gen.snapshot() == before);
  // The scheduler itself is unchanged by the refused calls.
  EXPECT_EQ(s.num_inference_steps(), 10);
  EXPECT_EQ(d.num_inference_steps(), 4);
}

}  // namespace FEC_TEST_UNIT

// polyak_update (TD3's soft target update) and ExponentialMovingAverage.
#include <gtest/gtest.h>

#include "fec/nn/linear.hpp"
#include "fec/optim/ema.hpp"

namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)
using fec::Tensor;
using fec::Var;
using fec::optim::ExponentialMovingAverage;
using fec::optim::polyak_update;

/// A module with a parameter and a buffer, to see that buffers are copied.
struct Stats : fec::nn::Module {
  fec::nn::Parameter<double> weight{Tensor<double>::full({2}, 1.0)};
  fec::nn::Buffer<double> running_mean{Tensor<double>::full({2}, 0.0)};
  void visit(fec::nn::Visitor<double>& v) {
    v.parameter("weight", weight);
    v.buffer("running_mean", running_mean);
  }
};

TEST(PolyakUpdate, MovesTargetsTauOfTheWayToTheSource) {
  Var<double> t = fec::param(Tensor<double>::from({2}, {1.0, -2.0})), s = fec::param(Tensor<double>::from({2}, {3.0, 2.0}));
  polyak_update<double>({t}, {s}, 0.005);
  EXPECT_DOUBLE_EQ(t.value()[0], 1.0 * 0.995 + 0.005 * 3.0);
  EXPECT_DOUBLE_EQ(t.value()[1], -2.0 * 0.995 + 0.005 * 2.0);
  EXPECT_TRUE(fec::bitwise_equal(s.value(), Tensor<double>::from({2}, {3.0, 2.0})));
  polyak_update<double>({t}, {s}, 1.0);  // tau = 1: a hard copy
  EXPECT_TRUE(fec::bitwise_equal(t.value(), s.value()));
}

TEST(PolyakUpdate, OnModulesAveragesParametersAndCopiesBuffers) {
  fec::Generator gen(3);
  fec::nn::Linear<float> actor({.in = 3, .out = 2}, gen);
  fec::nn::Linear<float> target = actor;  // a deep copy, as TD3 makes its target networks
  const Tensor<float> w0 = target.weight().value().clone();
  actor.weight().mutable_value().fill_(1.0f);
  polyak_update<float>(target, actor, 0.25);
  for (fec::index_t i = 0; i < w0.numel(); ++i)
    EXPECT_FLOAT_EQ(target.weight().value()[i], w0[i] * 0.75f + 0.25f * 1.0f);

  Stats src, dst;
  src.weight.mutable_value().fill_(3.0);
  src.running_mean.mutable_value().fill_(5.0);
  polyak_update<double>(dst, src, 0.5);
  EXPECT_EQ(dst.weight.value()[0], 2.0);
  EXPECT_EQ(dst.running_mean.value()[1], 5.0);
}

TEST(PolyakUpdate, RejectsMismatchesBeforeChangingAnything) {
  Var<float> a = fec::param(Tensor<float>::ones({2})), b = fec::param(Tensor<float>::ones({3}));
  Var<float> c = fec::param(Tensor<float>::zeros({2}));
  EXPECT_THROW(polyak_update<float>({a, b}, {c, c}, 0.5), fec::ShapeError);
  EXPECT_EQ(a.value()[0], 1.0f);
  EXPECT_THROW(polyak_update<float>({a}, {c, c}, 0.5), fec::ValueError);
  EXPECT_THROW(polyak_update<float>({a}, {c}, 1.5), fec::ValueError);
  EXPECT_THROW(polyak_update<float>({a}, {c}, -0.1), fec::ValueError);
  fec::Generator gen(1);
  fec::nn::Linear<float> small({.in = 2, .out = 2}, gen), big({.in = 3, .out = 2}, gen),
      nobias({.in = 2, .out = 2, .bias = false}, gen);
  EXPECT_THROW(polyak_update<float>(small, big, 0.1), fec::ShapeError);
  EXPECT_THROW(polyak_update<float>(small, nobias, 0.1), fec::ValueError);
}

TEST(ExponentialMovingAverage, TracksTheDecayedAverage) {
  Var<double> p = fec::param(Tensor<double>::from({1}, {0.0}));
  ExponentialMovingAverage<double> ema({p}, {.decay = 0.9});
  double expect = 0.0;
  for (int k = 1; k <= 5; ++k) {
    p.mutable_value()[0] = k;
    ema.update();
    expect = expect * 0.9 + 0.1 * k;
  }
  EXPECT_NEAR(ema.shadow()[0][0], expect, 1e-15);
  EXPECT_EQ(ema.num_updates(), 5);
}

TEST(ExponentialMovingAverage, WarmupUsesTheNumUpdatesRule) {
  Var<double> p = fec::param(Tensor<double>::from({1}, {1.0}));
  ExponentialMovingAverage<double> ema({p}, {.decay = 0.999, .warmup = true});
  EXPECT_DOUBLE_EQ(ema.next_decay(), 2.0 / 11.0);  // n = 1: (1 + n) / (10 + n)
  p.mutable_value()[0] = 12.0;
  ema.update();
  EXPECT_DOUBLE_EQ(ema.shadow()[0][0], 1.0 * (2.0 / 11.0) + (1 - 2.0 / 11.0) * 12.0);
  EXPECT_DOUBLE_EQ(ema.next_decay(), 3.0 / 12.0);
  for (int k = 0; k < 20000; ++k) ema.update();
  EXPECT_DOUBLE_EQ(ema.next_decay(), 0.999);  // capped at decay
}

TEST(ExponentialMovingAverage, ApplyToAndRestore) {
  Var<float> p = fec::param(Tensor<float>::from({2}, {1.0f, 2.0f}));
  ExponentialMovingAverage<float> ema({p}, {.decay = 0.5});
  p.mutable_value().fill_(3.0f);
  ema.update();  // shadow = 0.5 * (1, 2) + 0.5 * 3 = (2, 2.5)
  ema.apply_to();
  EXPECT_TRUE(fec::bitwise_equal(p.value(), Tensor<float>::from({2}, {2.0f, 2.5f})));
  EXPECT_THROW(ema.apply_to(), fec::ValueError);
  EXPECT_THROW(ema.update(), fec::ValueError);
  ema.restore();
  EXPECT_TRUE(fec::bitwise_equal(p.value(), Tensor<float>::full({2}, 3.0f)));
  EXPECT_THROW(ema.restore(), fec::ValueError);
}

TEST(ExponentialMovingAverage, StateDictRoundTripAndErrors) {
  Var<float> p = fec::param(Tensor<float>::from({2}, {1.0f, 2.0f}));
  ExponentialMovingAverage<float> ema({p}, {.decay = 0.9, .warmup = true});
  for (int k = 0; k < 3; ++k) {
    p.mutable_value().fill_(float(k));
    ema.update();
  }
  const auto state = ema.state_dict();
  ExponentialMovingAverage<float> resumed({p}, {.decay = 0.9, .warmup = true});
  resumed.load_state_dict(state);
  EXPECT_EQ(resumed.num_updates(), 3);
  ema.update();
  resumed.update();
  EXPECT_TRUE(fec::bitwise_equal(resumed.shadow()[0], ema.shadow()[0]));

  auto bad = state;
  bad.erase("num_updates");
  bad.insert_or_assign("shadow.0", Tensor<float>::zeros({3}));
  bad.emplace("shadow.1", Tensor<float>::zeros({2}));
  try {
    resumed.load_state_dict(bad);
    ADD_FAILURE() << "no error";
  } catch (const fec::ValueError& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find("num_updates: missing"), std::string::npos) << msg;
    EXPECT_NE(msg.find("shadow.0: shape [3]"), std::string::npos) << msg;
    EXPECT_NE(msg.find("shadow.1: unexpected entry"), std::string::npos) << msg;
  }
  EXPECT_EQ(resumed.num_updates(), 4);
  EXPECT_THROW(ExponentialMovingAverage<float>({p}, {.decay = 1.5}), fec::ValueError);
  EXPECT_THROW(ExponentialMovingAverage<float>(std::vector<Var<float>>{}), fec::ValueError);
}
}  // namespace FEC_TEST_UNIT

// SGD: PyTorch parity (fixtures from make_fixtures.py), the first-step momentum rule, and
// torch's option checks.
#include <gtest/gtest.h>

#include "optim_test_util.hpp"

namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)
using fec::Tensor;
using fec::Var;
using fec::optim::SGD;

const char* const kSgdConfigs[] = {"sgd_plain",        "sgd_momentum", "sgd_dampening", "sgd_nesterov",
                                   "sgd_weight_decay", "sgd_maximize"};

TEST(SGD, MatchesTorchInDouble) {
  for (const char* name : kSgdConfigs) fec::testing::check_parity<double>(name, 1e-12);
}

TEST(SGD, MatchesTorchInFloat) {
  for (const char* name : kSgdConfigs) fec::testing::check_parity<float>(name, 1e-5);
}

TEST(SGD, FirstStepMomentumBufferIsTheGradientUndamped) {
  Var<double> p = fec::param(Tensor<double>::from({3}, {1.0, 2.0, 3.0}));
  SGD<double> opt({p}, {.lr = 0.5, .momentum = 0.9, .dampening = 0.5});
  p.mutable_grad() = Tensor<double>::from({3}, {0.2, -0.4, 1.0});
  opt.step();
  const auto s = opt.state_dict();
  EXPECT_TRUE(fec::bitwise_equal(s.at("state.0.momentum_buffer"), Tensor<double>::from({3}, {0.2, -0.4, 1.0})));
  EXPECT_DOUBLE_EQ(p.value()[0], 1.0 - 0.5 * 0.2);
  // Second step: buf = 0.9 * buf + (1 - 0.5) * g.
  p.mutable_grad() = Tensor<double>::from({3}, {1.0, 1.0, 1.0});
  opt.step();
  EXPECT_DOUBLE_EQ(opt.state_dict().at("state.0.momentum_buffer")[0], 0.9 * 0.2 + 0.5 * 1.0);
  EXPECT_DOUBLE_EQ(p.value()[0], 1.0 - 0.5 * 0.2 - 0.5 * (0.9 * 0.2 + 0.5));
}

TEST(SGD, PlainSgdKeepsNoState) {
  Var<float> p = fec::param(Tensor<float>::ones({2}));
  SGD<float> opt({p}, {.lr = 0.1});
  p.mutable_grad() = Tensor<float>::ones({2});
  opt.step();
  for (const auto& [key, value] : opt.state_dict()) EXPECT_FALSE(key.starts_with("state.")) << key;
  EXPECT_FLOAT_EQ(p.value()[0], 0.9f);
}

TEST(SGD, RejectsTorchsInvalidOptions) {
  auto make = [](fec::optim::SGDOptions o) { return SGD<float>({fec::param(Tensor<float>::ones({1}))}, o); };
  auto message = [&](fec::optim::SGDOptions o) {
    try {
      make(o);
    } catch (const fec::ValueError& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  EXPECT_NE(message({.lr = -0.1}).find("SGD: invalid learning rate -0.1"), std::string::npos);
  EXPECT_NE(message({.momentum = -0.5}).find("SGD: invalid momentum -0.5"), std::string::npos);
  EXPECT_NE(message({.weight_decay = -1}).find("SGD: invalid weight_decay -1"), std::string::npos);
  EXPECT_NE(message({.nesterov = true}).find("Nesterov momentum requires"), std::string::npos);
  EXPECT_NE(message({.momentum = 0.9, .dampening = 0.1, .nesterov = true}).find("dampening 0.1"), std::string::npos);
  EXPECT_NO_THROW(make({.momentum = 0.9, .nesterov = true}));
}
}  // namespace FEC_TEST_UNIT

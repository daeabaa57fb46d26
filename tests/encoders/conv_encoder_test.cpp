#include <gtest/gtest.h>

#include "fec/encoders/conv_encoder.hpp"
#include "fec/encoders/frame_encoder.hpp"
#include "fec/encoders/resnet.hpp"
#include "support/gradcheck.hpp"

namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

using fec::Var;
using fec::encoders::ConvEncoder;

static_assert(fec::encoders::FrameEncoder<ConvEncoder<float>, float>);
static_assert(fec::encoders::FrameEncoder<fec::encoders::ResNet18<float>, float>);
static_assert(!fec::encoders::FrameEncoder<fec::nn::Linear<float>, float>);  // no embedding_dim()

TEST(ConvEncoder, ShapesDepthAndWidthAreConfigurable) {
  fec::Generator gen(0);
  ConvEncoder<float> enc({.width = 8, .depth = 3, .embedding_dim = 32}, gen);
  EXPECT_EQ(enc(Var<float>(fec::rand_uniform<float>({5, 3, 64, 64}, gen))).shape(), (fec::Shape{5, 32}));
  EXPECT_EQ(enc(Var<float>(fec::rand_uniform<float>({1, 3, 8, 20}, gen))).shape(), (fec::Shape{1, 32}));
  const auto names = fec::nn::named_parameters<float>(enc);
  EXPECT_EQ(names.front().first, "stages.0.conv.weight");
  EXPECT_EQ(names.front().second.shape(), (fec::Shape{8, 3, 3, 3}));
  ConvEncoder<float> no_norm({.depth = 2, .groups = 0}, gen);
  EXPECT_EQ(fec::nn::named_parameters<float>(no_norm).size(), 6u);  // 2 convs + head, weights and biases
}

TEST(ConvEncoder, GradientCheckInDouble) {
  fec::Generator gen(1);
  ConvEncoder<double> enc({.width = 4, .depth = 2, .max_width = 8, .embedding_dim = 3, .groups = 2}, gen);
  EXPECT_TRUE(fec::testing::gradcheck([&](const std::vector<Var<double>>& x) { return enc(x[0]); },
                                      {fec::rand_uniform<double>({2, 3, 8, 8}, gen)}));
}

TEST(ConvEncoder, BadInput) {
  fec::Generator gen(2);
  ConvEncoder<float> enc({.depth = 4}, gen);
  EXPECT_THROW(enc(Var<float>(fec::Tensor<float>::zeros({1, 3, 8, 8}))), fec::ShapeError);   // < 16x16
  EXPECT_THROW(enc(Var<float>(fec::Tensor<float>::zeros({1, 4, 64, 64}))), fec::ShapeError);  // channels
  EXPECT_THROW(ConvEncoder<float>({.width = 6, .groups = 4}, gen), fec::ValueError);          // 4 !| 6
}

}  // namespace FEC_TEST_UNIT

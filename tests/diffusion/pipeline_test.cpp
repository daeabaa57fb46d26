// tests/diffusion/pipeline_test.cpp: diffusion::RobotInpaintingPipeline (pipeline.hpp): frames in,
// frames out, equal bit for bit to the codec, sampler and decoder called by hand; seeded; the
// backbone-only model without a twin; the refusals. Tiny sizes.
#include <gtest/gtest.h>


#include "diffusion/tiny_video_unet.hpp"
#include "fec/diffusion/pipeline.hpp"
#include "support/expect_error.hpp"

namespace FEC_TEST_UNIT {

using fec::Generator;
using fec::index_t;
using fec::ShapeError;
using fec::Tensor;
using fec::ValueError;
using fec::diffusion::LatentAutoencoder;
using fec::diffusion::RobotInpaintingPipeline;
using fec::diffusion::VideoUNet;
using fec::testing::throws_with;
using fec::testing::tiny_video_unet;


fec::diffusion::LatentAutoencoderOptions tiny_codec(index_t latent_channels = 2) {
  return {.base_channels = 4, .downsample_levels = 1, .channel_mult = {1, 2}, .mid_block = false,
          .latent_channels = latent_channels, .groups = 2};
}

TEST(RobotInpaintingPipeline, GenerateIsCodecSamplerDecoderBitForBit) {
  Generator g(3);
  LatentAutoencoder<float> codec(tiny_codec(), g);
  codec.set_scaling_factor(1.7f);
  VideoUNet<float> unet(tiny_video_unet(), g);
  const Tensor<float> first = fec::rand_uniform<float>({2, 3, 8, 8}, g), twin = fec::rand_uniform<float>({2, 3, 3, 8, 8}, g);
  const std::vector<std::string> prompts{"open the drawer", "turn on the led"};
  RobotInpaintingPipeline<float> pipe(codec, unet);
  Generator a(11), b(11), c(12), byhand(11);
  const Tensor<float> v = pipe.generate(first, twin, prompts, a, {.steps = 4});
  EXPECT_EQ(v.shape(), (fec::Shape{2, 3, 3, 8, 8}));
  EXPECT_TRUE(fec::bitwise_equal(v, pipe.generate(first, twin, prompts, b, {.steps = 4})));
  EXPECT_FALSE(fec::bitwise_equal(v, pipe.generate(first, twin, prompts, c, {.steps = 4})));
  // By hand: frame latents at the codec's scale, 4 DDIM steps, decoded.
  fec::NoGradGuard no_grad;
  const Tensor<float> z_first =
      codec.encode_video(fec::Var<float>(first.reshape({2, 3, 1, 8, 8}))).value().reshape({2, 2, 4, 4});
  const Tensor<float> z_twin = codec.encode_video(fec::Var<float>(twin)).value();
  EXPECT_TRUE(fec::bitwise_equal(pipe.first_latent(first), z_first));
  const Tensor<float> z = fec::diffusion::sample_latents(unet, z_first, z_twin, prompts, byhand, {.steps = 4});
  EXPECT_TRUE(fec::bitwise_equal(v, codec.decode_video(fec::Var<float>(z)).value()));
}

TEST(RobotInpaintingPipeline, BackboneAloneTakesNoTwin) {
  Generator g(4);
  LatentAutoencoder<float> codec(tiny_codec(), g);
  VideoUNet<float> unet(tiny_video_unet(false), g);
  RobotInpaintingPipeline<float> pipe(codec, unet);
  Generator s(1);
  const Tensor<float> v = pipe.generate(fec::rand_uniform<float>({1, 3, 8, 8}, g), Tensor<float>(), {"x"}, s,
                                        {.steps = 2, .frames = 5});
  EXPECT_EQ(v.shape(), (fec::Shape{1, 3, 5, 8, 8}));
}

TEST(RobotInpaintingPipeline, RefusesWhatDoesNotFit) {
  Generator g(5);
  LatentAutoencoder<float> codec4(tiny_codec(4), g), codec(tiny_codec(), g);
  VideoUNet<float> unet(tiny_video_unet(), g);
  EXPECT_TRUE(throws_with<ValueError>([&] { RobotInpaintingPipeline<float>(codec4, unet); },
                                      {"RobotInpaintingPipeline()", "4-channel", "takes 2"}));
  RobotInpaintingPipeline<float> pipe(codec, unet);
  const Tensor<float> first = fec::rand_uniform<float>({1, 3, 8, 8}, g);
  Generator s(1);
  const auto before = s.snapshot();
  EXPECT_TRUE(throws_with<ShapeError>([&] { pipe.generate(fec::rand_uniform<float>({3, 8, 8}, g), Tensor<float>(), {"x"}, s); },
                                      {"generate()", "[N, 3, H, W]", "[3, 8, 8]"}));
  EXPECT_TRUE(throws_with<ShapeError>(
      [&] { pipe.generate(first, fec::rand_uniform<float>({1, 3, 2, 8, 16}, g), {"x"}, s); },
      {"generate()", "twin video must be [1, 3, T, 8, 8]", "[1, 3, 2, 8, 16]"}));
  // The U-Net has a branch: no twin is the sampler's refusal, before anything is drawn.
  EXPECT_TRUE(throws_with<ShapeError>([&] { pipe.generate(first, Tensor<float>(), {"x"}, s); }, {"twin latent"}));
  EXPECT_TRUE(s.snapshot() == before);
}

}  // namespace FEC_TEST_UNIT

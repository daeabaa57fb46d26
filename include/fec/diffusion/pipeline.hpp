// fec/diffusion/pipeline.hpp: frames in, frames out: the twin-to-robot generation of paper
// Sec. III-C (issue 12) as one call, the latent codec and the video U-Net together.
//
//   RobotInpaintingPipeline<float> pipe(codec, unet);          // both kept by reference
//   Tensor<float> video = pipe.generate(first, twin, {"open the drawer"}, gen);
//   // first [N, 3, H, W] (the frame with the robot), twin [N, 3, T, H, W] (robot-free), in [0, 1];
//   // video [N, 3, T, H, W], about [0, 1] (decoded, not clamped)
//
// generate(): the first frame's latent (codec.encode_video of it as a one-frame video, scaled)
// and the twin's latents, then sample_latents (SamplerOptions: 20 DDIM steps by default), then
// codec.decode_video. A model without a context branch (the ablation) gets no twin: pass an
// undefined twin and SamplerOptions::frames. No gradient is recorded. Seeded: the same
// generator state gives the same bits. Refused before anything is drawn, naming the shapes: a
// codec whose latent channels are not the U-Net's, frames that are not [N, 3, H, W] /
// [N, 3, T, H, W] or whose N, H or W disagree; the sampler refuses the rest (sampler.hpp).
#pragma once

#include <string>
#include <vector>

#include "fec/diffusion/autoencoder.hpp"
#include "fec/diffusion/sampler.hpp"

namespace fec::diffusion {

template <std::floating_point T = float>
class RobotInpaintingPipeline {
 public:
  RobotInpaintingPipeline(const LatentAutoencoder<T>& codec, const VideoUNet<T>& unet) : codec_(&codec), unet_(&unet) {
    FEC_CHECK(codec.options().latent_channels == unet.options().latent_channels, ValueError,
              "RobotInpaintingPipeline(): the codec makes ", codec.options().latent_channels,
              "-channel latents, the U-Net takes ", unet.options().latent_channels);
  }

  /// The first frame's scaled latent [N, C, h, w] (what sample_latents takes as `first`).
  Tensor<T> first_latent(const Tensor<T>& first) const {
    FEC_CHECK(first.defined() && first.dim() == 4, ShapeError,
              "RobotInpaintingPipeline::first_latent(): first frame must be [N, 3, H, W], got ",
              first.defined() ? to_string(first.shape()) : std::string("none"));
    NoGradGuard no_grad;
    const Shape s = first.shape();
    const Tensor<T> z = codec_->encode_video(Var<T>(first.reshape({s[0], s[1], 1, s[2], s[3]}))).value();
    return z.reshape({z.size(0), z.size(1), z.size(3), z.size(4)});
  }

  /// The twin video's scaled latents [N, C, T, h, w].
  Tensor<T> video_latents(const Tensor<T>& video) const {
    NoGradGuard no_grad;
    return codec_->encode_video(Var<T>(video)).value();
  }

  /// Latents [N, C, T, h, w] -> video [N, 3, T, H, W] (not clamped).
  Tensor<T> decode(const Tensor<T>& latents) const {
    NoGradGuard no_grad;
    return codec_->decode_video(Var<T>(latents)).value();
  }

  /// (first frame, twin video, prompts) -> the generated video [N, 3, T, H, W].
  Tensor<T> generate(const Tensor<T>& first, const Tensor<T>& twin, const std::vector<std::string>& prompts,
                     Generator& gen, const SamplerOptions& so = {}) const {
    constexpr const char* call = "RobotInpaintingPipeline::generate()";
    FEC_CHECK(first.defined() && first.dim() == 4, ShapeError, call, ": first frame must be [N, 3, H, W], got ",
              first.defined() ? to_string(first.shape()) : std::string("none"));
    if (twin.defined())
      FEC_CHECK(twin.dim() == 5 && twin.size(0) == first.size(0) && twin.size(1) == first.size(1) &&
                    twin.size(3) == first.size(2) && twin.size(4) == first.size(3),
                ShapeError, call, ": twin video must be [", first.size(0), ", ", first.size(1), ", T, ", first.size(2),
                ", ", first.size(3), "] to match the first frame ", to_string(first.shape()), ", got ",
                to_string(twin.shape()));
    const Tensor<T> z_first = first_latent(first);
    const Tensor<T> z_twin = twin.defined() ? video_latents(twin) : Tensor<T>();
    return decode(sample_latents(*unet_, z_first, z_twin, prompts, gen, so));
  }

  const LatentAutoencoder<T>& codec() const { return *codec_; }
  const VideoUNet<T>& unet() const { return *unet_; }

 private:
  const LatentAutoencoder<T>* codec_;
  const VideoUNet<T>* unet_;
};

}  // namespace fec::diffusion

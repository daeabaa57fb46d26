// kitchen_codec.hpp: the kitchen codec's options, shared by fec_train_codec (which trains it)
// and fec_train_vdm (which loads it): the run docs/diffusion.md reports, 16x16x8 latents of
// 64x64 frames. Both programs take the same --codec-* flags to change them.
#pragma once

#include <CLI/CLI.hpp>

#include <fec/diffusion/autoencoder.hpp>

namespace fec::examples {

inline diffusion::LatentAutoencoderOptions kitchen_codec_options() {
  return {.base_channels = 16, .channel_mult = {1, 2, 4}, .mid_block = false, .latent_channels = 8};
}

/// Adds the flags that change the codec's architecture; call finish_codec_options() after parsing.
inline void add_codec_options(CLI::App& app, diffusion::LatentAutoencoderOptions& mo) {
  app.add_option("--base-channels", mo.base_channels, "codec: channels of the first level");
  app.add_option("--channel-mult", mo.channel_mult, "codec: channel multiplier per level (levels = its size - 1)");
  app.add_option("--layers", mo.layers_per_block, "codec: residual blocks per level");
  app.add_option("--latent-channels", mo.latent_channels, "codec: latent channels");
  app.add_option("--groups", mo.groups, "codec: GroupNorm groups");
  app.add_flag("--kl", mo.kl, "codec: KL-regularised (mean and log-variance)");
  app.add_flag("--mid", mo.mid_block, "codec: add the mid blocks (two residual blocks at the lowest resolution)");
}

inline void finish_codec_options(diffusion::LatentAutoencoderOptions& mo) {
  mo.downsample_levels = static_cast<index_t>(mo.channel_mult.size()) - 1;
}

}  // namespace fec::examples

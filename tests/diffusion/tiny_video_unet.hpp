// tests/diffusion/tiny_video_unet.hpp: the small VideoUNet the diffusion tests share: C = 2, two
// levels of widths 8 and 16, attention at level 1 and in the mid block, a one-layer 16-wide
// text encoder.
#pragma once

#include "fec/diffusion/video_unet.hpp"

namespace fec::testing {

inline diffusion::VideoUNetOptions tiny_video_unet(bool branch = true, index_t branch_levels = 1) {
  diffusion::VideoUNetOptions o;
  o.latent_channels = 2;
  o.channels = {8, 16};
  o.attention_levels = {1};
  o.norm_groups = 4;
  o.head_dim = 8;
  o.use_branch = branch;
  o.branch_levels = branch_levels;
  o.text.dim = 16;
  o.text.heads = 2;
  o.text.layers = 1;
  return o;
}

}  // namespace fec::testing

// fec/diffusion.hpp: diffusion: noise schedules (betas, zero-terminal SNR, SNR shift, timestep
// spacing, add_noise / velocity / x0 and eps conversions), DDIM and DDPM steps and
// classifier-free guidance; the latent codec (LatentAutoencoder) and its trainer; the video
// U-Net over latents with its context branch and text encoder; the training step and loop
// (trainer.hpp), the DDIM sampler (sampler.hpp) and frames-in, frames-out generation
// (pipeline.hpp) (docs/diffusion.md).
#pragma once

#include "fec/diffusion/autoencoder.hpp"
#include "fec/diffusion/autoencoder_trainer.hpp"
#include "fec/diffusion/pipeline.hpp"
#include "fec/diffusion/schedule.hpp"
#include "fec/diffusion/scheduler.hpp"
#include "fec/diffusion/sampler.hpp"
#include "fec/diffusion/text_encoder.hpp"
#include "fec/diffusion/trainer.hpp"
#include "fec/diffusion/video_unet.hpp"

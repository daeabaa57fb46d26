// fec/diffusion/sampler.hpp: (first-frame latent, twin-video latent, prompt) -> latent clip
// with the video U-Net (issue 12, "Sampling"; REFERENCES.md section 3; docs/diffusion.md
// "Sampling").
//
//   SamplerOptions so;                                   // 20 DDIM steps, trailing, eta 0
//   so.guidance_scale = 3.0;
//   Tensor<float> clip = sample_latents(unet, first, twin, {"open the drawer"}, gen, so);
//
// x_T ~ N(0, 1) of shape [N, C, T, h, w] (T from the twin latent, or SamplerOptions::frames for
// a model without a branch) is drawn from `gen`; then for each DDIM timestep t (trailing
// spacing: 999, 949, ..., 49 for 20 of 1000):
//   out = model.predict(x, t, first, twin, prompt)                     (guidance_scale = 1)
//   out = u + s (c - u), u with the null prompt, c with the prompt     (guidance_scale s > 1)
//   x   = DDIMScheduler::step(out, t, x, eta, gen).prev_sample
// At eta = 0 only x_T is drawn; the same seed gives the same bits (sampler_test.cpp checks a
// repeat, and that another seed gives another clip). Guidance's unconditional pass drops only the prompt (the
// first frame and twin stay), as the training's prompt dropout does.
// Refused before anything is drawn, naming the values: steps < 1 or > the training steps, a
// guidance scale < 1 or not finite, eta outside [0, 1], latents whose channels, frame
// counts, spatial sizes or batch do not match the model and each other, a twin latent for a
// model without a branch (or none for one with), and a prompt count other than N.
#pragma once

#include <cmath>
#include <string>
#include <vector>

#include "fec/autograd/var.hpp"
#include "fec/core/random.hpp"
#include "fec/diffusion/scheduler.hpp"
#include "fec/diffusion/trainer.hpp"
#include "fec/diffusion/video_unet.hpp"

namespace fec::diffusion {

/// The paper's sampler: DDIM over the training schedule (paper_noise_schedule()), v-prediction,
/// trailing spacing, eta 0, 20 steps.
inline DDIMSchedulerOptions paper_ddim() {
  return {.schedule = paper_noise_schedule(), .prediction_type = PredictionType::v_prediction,
          .timestep_spacing = TimestepSpacing::trailing};
}

struct SamplerOptions {
  DDIMSchedulerOptions scheduler = paper_ddim();  ///< must match the training schedule
  index_t steps = 20;                ///< DDIM steps, 1..training steps
  double guidance_scale = 1.0;       ///< >= 1; 1 runs no unconditional pass
  double eta = 0.0;                  ///< DDIM eta in [0, 1]; > 0 draws per-step noise from the generator
  index_t frames = 0;                ///< latent frames when there is no twin latent (backbone-only model)
};

/// Generates N latent clips [N, C, T, h, w] (header comment). `first` [N, C, h, w]; `twin`
/// [N, C, T, h, w], or undefined for a model built with use_branch = false.
template <std::floating_point T>
Tensor<T> sample_latents(const VideoUNet<T>& model, const Tensor<T>& first, const Tensor<T>& twin,
                         const std::vector<std::string>& prompts, Generator& gen, const SamplerOptions& so = {}) {
  constexpr const char* call = "sample_latents()";
  const VideoUNetOptions& mo = model.options();
  const index_t n_train = so.scheduler.schedule.num_train_timesteps;
  FEC_CHECK(so.steps >= 1 && so.steps <= n_train, ValueError, call, ": steps must be in [1, ", n_train,
            "] (the training steps), got ", so.steps);
  FEC_CHECK(std::isfinite(so.guidance_scale) && so.guidance_scale >= 1, ValueError, call,
            ": guidance scale must be finite and >= 1, got ", so.guidance_scale);
  FEC_CHECK(std::isfinite(so.eta) && so.eta >= 0 && so.eta <= 1, ValueError, call, ": eta must be in [0, 1], got ",
            so.eta);
  const index_t c = mo.latent_channels, factor = index_t{1} << (model.levels() - 1);
  FEC_CHECK(first.defined() && first.dim() == 4 && first.size(1) == c, ShapeError, call,
            ": first-frame latent must be [N, ", c, ", h, w] (latent_channels=", c, "), got ",
            first.defined() ? to_string(first.shape()) : std::string("none"));
  const index_t n = first.size(0), h = first.size(2), w = first.size(3);
  FEC_CHECK(n >= 1, ShapeError, call, ": empty batch");
  FEC_CHECK(h % factor == 0 && w % factor == 0, ShapeError, call, ": latent h and w must be divisible by ", factor,
            " (2^(levels-1)), got h=", h, " w=", w);
  index_t frames = so.frames;
  if (mo.use_branch) {
    FEC_CHECK(twin.defined() && twin.dim() == 5 && twin.size(0) == n && twin.size(1) == c && twin.size(3) == h &&
                  twin.size(4) == w,
              ShapeError, call, ": twin latent must be [", n, ", ", c, ", T, ", h, ", ", w,
              "] to match the first-frame latent ", to_string(first.shape()), ", got ",
              twin.defined() ? to_string(twin.shape()) : std::string("none"));
    FEC_CHECK(so.frames == 0 || so.frames == twin.size(2), ShapeError, call, ": frames=", so.frames,
              " but the twin latent has T=", twin.size(2));
    frames = twin.size(2);
  } else {
    FEC_CHECK(!twin.defined(), ValueError, call,
              ": got a twin latent but the model has no context branch (use_branch = false)");
  }
  FEC_CHECK(frames >= 1, ValueError, call, ": frames must be >= 1 without a twin latent, got ", frames);
  FEC_CHECK(static_cast<index_t>(prompts.size()) == n, ValueError, call, ": ", prompts.size(),
            " prompts for a batch of ", n);

  DDIMScheduler ddim(so.scheduler);
  ddim.set_timesteps(so.steps);
  NoGradGuard no_grad;
  const TextContext<T> cond = model.encode_text(prompts);
  TextContext<T> uncond;
  if (so.guidance_scale > 1) uncond = model.encode_text(prompts, std::vector<bool>(prompts.size(), true));
  const Var<T> first_v(first), twin_v = twin.defined() ? Var<T>(twin) : Var<T>();
  Tensor<T> x = randn<T>({n, c, frames, h, w}, gen);
  Tensor<T> tt = Tensor<T>::empty({n});
  for (index_t t : ddim.timesteps()) {
    for (index_t i = 0; i < n; ++i) tt.data()[i] = static_cast<T>(t);
    const Var<T> xv(x);
    Tensor<T> out = model.predict(xv, tt, first_v, twin_v, cond).value();
    if (so.guidance_scale > 1)
      out = classifier_free_guidance(model.predict(xv, tt, first_v, twin_v, uncond).value(), out, so.guidance_scale);
    x = so.eta > 0 ? ddim.step(out, t, x, so.eta, gen).prev_sample : ddim.step(out, t, x).prev_sample;
  }
  return x;
}

}  // namespace fec::diffusion

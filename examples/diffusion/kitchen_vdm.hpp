// kitchen_vdm.hpp: the kitchen data of the video diffusion model, shared by fec_train_codec,
// fec_train_vdm and fec-experiment: codec training frames, videos as tensors and back, paired
// clips as scaled latents, and training batches drawn from them.
#pragma once

#include <algorithm>
#include <cstdint>
#include <string>
#include <vector>

#include <fec/diffusion.hpp>
#include <kitchen/video_clips.hpp>

namespace fec::examples {

/// Codec training frames: every `stride`-th step of the expert's episodes of each of the ten
/// tasks (seeds seed0 .. seed0 + episodes - 1), rendered with the arm and robot-free in turn.
struct FrameSet {
  std::vector<kitchen::Image> images;
  std::vector<std::string> tags;  ///< "task/seed/step/view"
};

inline void collect_codec_frames(FrameSet& set, std::uint64_t seed0, int episodes, int stride, int size) {
  for (const auto& info : kitchen::kTasks)
    for (int e = 0; e < episodes; ++e) {
      const std::uint64_t seed = seed0 + static_cast<std::uint64_t>(e);
      const kitchen::Episode ep = kitchen::record_episode(info.id, seed, {.width = size, .height = size});
      for (std::size_t i = 0; i < ep.frames.size(); i += static_cast<std::size_t>(stride)) {
        const std::string tag = std::string(info.name) + "/" + std::to_string(seed) + "/" + std::to_string(i);
        set.images.push_back(ep.frames[i]);
        set.tags.push_back(tag + "/robot");
        set.images.push_back(ep.robot_free_frames[i]);
        set.tags.push_back(tag + "/robot_free");
      }
    }
}

/// One paired clip per expert episode of each of the ten tasks, seeds seed0 ...
inline std::vector<kitchen::PairedClip> record_clips(std::uint64_t seed0, int episodes, int frames, int size) {
  std::vector<kitchen::PairedClip> clips;
  for (const auto& info : kitchen::kTasks)
    for (int e = 0; e < episodes; ++e)
      clips.push_back(kitchen::record_paired_clip(info.id, seed0 + static_cast<std::uint64_t>(e), frames, size));
  return clips;
}

/// Frames -> a video [1, 3, T, H, W] in [0, 1].
inline Tensor<float> video_tensor(const std::vector<kitchen::Image>& frames) {
  const Tensor<float> x = kitchen::images_to_tensor(frames);  // [T, 3, H, W]
  return permute(Var<float>(x.reshape({1, x.size(0), 3, x.size(2), x.size(3)})), {0, 2, 1, 3, 4}).value();
}

/// A decoded video [1, 3, T, H, W] -> frames (clamped, 8-bit).
inline std::vector<kitchen::Image> video_frames(const Tensor<float>& video) {
  const Tensor<float> x = permute(Var<float>(video), {0, 2, 1, 3, 4}).value().select0(0);  // [T, 3, H, W]
  std::vector<kitchen::Image> out;
  for (index_t t = 0; t < x.size(0); ++t) out.push_back(kitchen::tensor_to_image(x.select0(t)));
  return out;
}

struct ClipLatents {
  Tensor<float> robot, twin;  ///< [C, T, h, w] each, scaled
  Tensor<float> first;        ///< [C, h, w]: latent frame 0 of `robot`
};

/// Latent frame 0 of a clip's latents [C, T, h, w] -> [C, h, w].
inline Tensor<float> first_latent_frame(const Tensor<float>& lat) {
  const index_t c = lat.size(0), t = lat.size(1), hw = lat.size(2) * lat.size(3);
  Tensor<float> out = Tensor<float>::empty({c, lat.size(2), lat.size(3)});
  for (index_t k = 0; k < c; ++k) std::copy_n(lat.data() + k * t * hw, hw, out.data() + k * hw);
  return out;
}

/// The clips' scaled latents (the twin's too when `with_twin`), encoded once.
inline std::vector<ClipLatents> encode_clips(const diffusion::LatentAutoencoder<float>& codec,
                                             const std::vector<kitchen::PairedClip>& clips, bool with_twin) {
  NoGradGuard no_grad;
  std::vector<ClipLatents> out;
  for (const kitchen::PairedClip& c : clips) {
    ClipLatents l;
    l.robot = codec.encode_video(Var<float>(video_tensor(c.robot))).value().select0(0);
    l.first = first_latent_frame(l.robot);
    if (with_twin) l.twin = codec.encode_video(Var<float>(video_tensor(c.twin))).value().select0(0);
    out.push_back(std::move(l));
  }
  return out;
}

/// DiffusionTrainer's batch source: `batch` clips drawn uniformly (with replacement) by the
/// training generator; the twin latents only with the context branch.
inline auto clip_batch_source(const std::vector<ClipLatents>& latents, const std::vector<kitchen::PairedClip>& clips,
                              index_t batch, bool with_twin) {
  return [&latents, &clips, batch, with_twin](std::int64_t, Generator& g) {
    std::vector<Var<float>> target, first, twin;
    std::vector<std::string> prompts;
    for (index_t i = 0; i < batch; ++i) {
      const auto k = static_cast<std::size_t>(g.integer(0, static_cast<std::int64_t>(latents.size()) - 1));
      target.emplace_back(latents[k].robot);
      first.emplace_back(latents[k].first);
      if (with_twin) twin.emplace_back(latents[k].twin);
      prompts.push_back(clips[k].instruction);
    }
    NoGradGuard no_grad;
    return diffusion::LatentBatch<float>{stack(target, 0).value(), stack(first, 0).value(),
                                         with_twin ? stack(twin, 0).value() : Tensor<float>(), prompts};
  };
}

}  // namespace fec::examples

// kitchen/video_clips.hpp: the paired clips the video diffusion model (issue 12, paper
// Sec. III-C) learns from, and the PSNR it is measured by.
//
// A clip is `frames` (16) frames of one expert rollout at the episode steps
// rint(linspace(0, L, frames)) of its L steps: frame 0 is the first observation (the image the
// model starts from) and the last frame the end of the demonstration, so a clip shows the whole
// task, as the future clip of kitchen/bc.hpp does. Each frame is there twice, from the same
// rollout: with the arm (the target) and robot-free (the digital-twin video, where the objects
// move by themselves), plus the robot mask of the frame with the arm (re-rendered from the
// recorded state; for the metric only, never a model input).
#pragma once

#include <cmath>
#include <cstdint>
#include <limits>
#include <string>
#include <vector>

#include "kitchen/dataset.hpp"
#include "kitchen/renderer.hpp"

namespace fec::kitchen {

struct PairedClip {
  TaskId task = TaskId::open_drawer;
  std::uint64_t seed = 0;
  std::string instruction;
  std::vector<int> steps;        ///< the episode step of each frame
  std::vector<Image> robot;      ///< with the arm: what the model must generate
  std::vector<Image> twin;       ///< robot-free, same states: the digital-twin video
  std::vector<Mask> robot_mask;  ///< 1 where `robot` shows the arm (metrics only)

  int frames() const { return static_cast<int>(robot.size()); }
};

/// rint(linspace(0, steps, frames)): the episode steps a clip of `frames` frames shows.
inline std::vector<int> clip_steps(int steps, int frames) {
  FEC_CHECK(steps >= 1 && frames >= 2, ValueError, "clip_steps(): need steps >= 1 and frames >= 2, got steps=", steps,
            " frames=", frames);
  std::vector<int> out(static_cast<std::size_t>(frames));
  for (int i = 0; i < frames; ++i)
    out[static_cast<std::size_t>(i)] = static_cast<int>(std::nearbyint(double(steps) * i / (frames - 1)));
  return out;
}

/// The clip of a recorded episode (its frames and states; see record_episode()).
inline PairedClip paired_clip(const Episode& ep, int frames = 16) {
  FEC_CHECK(!ep.frames.empty() && ep.frames.size() == ep.robot_free_frames.size() &&
                ep.frames.size() == ep.states.size(),
            ValueError, "paired_clip(): the episode needs frames, robot-free frames and states of one length, got ",
            ep.frames.size(), ", ", ep.robot_free_frames.size(), ", ", ep.states.size());
  PairedClip c;
  c.task = ep.task;
  c.seed = ep.seed;
  c.instruction = ep.instruction;
  c.steps = clip_steps(ep.steps(), frames);
  Renderer renderer;
  for (int s : c.steps) {
    const auto i = static_cast<std::size_t>(s);
    const Image& f = ep.frames[i];
    c.robot.push_back(f);
    c.twin.push_back(ep.robot_free_frames[i]);
    Mask m;
    renderer.render(ep.states[i], static_camera(ep.states[i].scene, f.width, f.height), true, {.robot_mask = &m});
    c.robot_mask.push_back(std::move(m));
  }
  return c;
}

/// Records the expert's episode of `task` on `seed` at `size` x `size` and cuts its clip.
inline PairedClip record_paired_clip(TaskId task, std::uint64_t seed, int frames = 16, int size = 64) {
  return paired_clip(record_episode(task, seed, {.width = size, .height = size}), frames);
}

/// A pooled squared error over 8-bit RGB values scaled to [0, 1], and its PSNR
/// 10 log10(1 / MSE) (infinite for a zero error, NaN when nothing was added).
struct SquaredError {
  double sum = 0;
  std::int64_t count = 0;

  double mse() const { return count > 0 ? sum / double(count) : std::numeric_limits<double>::quiet_NaN(); }
  double psnr() const {
    const double m = mse();
    return m > 0 ? -10.0 * std::log10(m) : (m == 0 ? std::numeric_limits<double>::infinity() : m);
  }
  SquaredError& operator+=(const SquaredError& o) {
    sum += o.sum;
    count += o.count;
    return *this;
  }
};

/// The error of `pred` against `truth` over the whole frames (`whole`) and over the pixels
/// where `mask` is 1 (`masked`); each pixel counts its 3 channels.
struct ClipError {
  SquaredError whole, masked;
  ClipError& operator+=(const ClipError& o) {
    whole += o.whole;
    masked += o.masked;
    return *this;
  }
};

inline ClipError clip_error(const std::vector<Image>& pred, const std::vector<Image>& truth,
                            const std::vector<Mask>& mask) {
  FEC_CHECK(pred.size() == truth.size() && truth.size() == mask.size(), ValueError,
            "clip_error(): frame counts differ: ", pred.size(), " predicted, ", truth.size(), " true, ", mask.size(),
            " masks");
  ClipError e;
  for (std::size_t f = 0; f < pred.size(); ++f) {
    const Image& p = pred[f];
    const Image& t = truth[f];
    FEC_CHECK(p.width == t.width && p.height == t.height && mask[f].width == t.width && mask[f].height == t.height,
              ValueError, "clip_error(): frame ", f, " is ", p.width, "x", p.height, " predicted, ", t.width, "x",
              t.height, " true, ", mask[f].width, "x", mask[f].height, " mask");
    const std::size_t n = static_cast<std::size_t>(t.width) * t.height;
    for (std::size_t i = 0; i < n; ++i) {
      double s = 0;
      for (std::size_t c = 0; c < 3; ++c) {
        const double d = (double(p.rgb[3 * i + c]) - double(t.rgb[3 * i + c])) / 255.0;
        s += d * d;
      }
      e.whole.sum += s;
      e.whole.count += 3;
      if (mask[f].data[i]) {
        e.masked.sum += s;
        e.masked.count += 3;
      }
    }
  }
  return e;
}

}  // namespace fec::kitchen

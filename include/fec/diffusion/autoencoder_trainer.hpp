// fec/diffusion/autoencoder_trainer.hpp: training and evaluating the latent codec
// (diffusion/autoencoder.hpp) on a set of frames held in memory.
//
//   loss = reconstruction(decode(z), x) + beta_kl * kl,   z = posterior sample (kl) or mean
// reconstruction is the mean absolute (l1) or squared (mse) error per value. AdamW with a
// warm-up + cosine learning rate, batches drawn epoch by epoch from a permutation of the
// frames (Generator `gen`, which also draws the posterior samples), an optional EMA of the
// weights (what evaluation and the returned model use when on), checkpoints every
// `checkpoint_every` steps (model, optimizer, scheduler, EMA shadow, generator, step) and
// resume from one, and a ProgressBar with the running loss.
// Non-finite guard: a NaN or infinite loss or gradient throws a ValueError naming the step and
// the first parameter whose gradient is not finite, before the optimizer, scheduler or EMA
// move (the model keeps the previous step's weights); with `skip_non_finite` the batch is
// skipped instead (no update; the learning-rate schedule moves on) and counted in `skipped`.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <limits>
#include <optional>
#include <string>
#include <vector>

#include "fec/core/progress.hpp"
#include "fec/diffusion/autoencoder.hpp"
#include "fec/io/checkpoint.hpp"
#include "fec/ops/loss.hpp"
#include "fec/optim/adam.hpp"
#include "fec/optim/clip_grad.hpp"
#include "fec/optim/ema.hpp"
#include "fec/optim/lr_scheduler.hpp"

namespace fec::diffusion {

enum class ReconstructionLoss { l1, mse };

struct AutoencoderTrainOptions {
  index_t steps = 1000;
  index_t batch_size = 16;
  double lr = 2e-3;
  double min_lr = 1e-5;          ///< the cosine's end
  index_t warmup_steps = 50;
  double weight_decay = 1e-4;    ///< AdamW's decoupled decay
  ReconstructionLoss loss = ReconstructionLoss::l1;
  double beta_kl = 1e-6;         ///< weight of the KL term (used only by kl models)
  double ema_decay = 0;          ///< 0: no EMA; else decay with the (1 + n) / (10 + n) warm-up
  std::filesystem::path checkpoint{};  ///< when set, written every checkpoint_every steps and at the end
  index_t checkpoint_every = 500;
  bool resume = false;           ///< continue from `checkpoint` when that file exists
  index_t stop_after = 0;        ///< > 0: return after this step (the schedule still spans `steps`)
  bool skip_non_finite = false;  ///< skip and count non-finite steps instead of throwing
  bool progress = true;
};

struct AutoencoderTrainResult {
  index_t start_step = 0;        ///< > 0 after a resume
  index_t steps = 0;             ///< the step reached
  double final_loss = std::numeric_limits<double>::quiet_NaN();  ///< mean loss of the last 50 finite steps
  index_t skipped = 0;           ///< steps of this call skipped for a non-finite loss or gradient
  double seconds = 0;
};

/// Mean squared error of the clamped reconstruction per frame, and the PSNR of [0, 1] images.
struct ReconstructionMetrics {
  double mse = 0;        ///< over every value of every frame
  double psnr = 0;       ///< 10 log10(1 / mse): PSNR of the pooled error
  double mean_psnr = 0;  ///< mean over frames of each frame's PSNR
};

/// Reconstructs `frames` [N, C, H, W] in [0, 1] through the posterior mean, `batch` at a time
/// without gradients, the output clamped to [0, 1] as an image would be.
template <std::floating_point T>
ReconstructionMetrics reconstruction_metrics(const LatentAutoencoder<T>& model, const Tensor<T>& frames,
                                             index_t batch = 32) {
  FEC_CHECK(frames.defined() && frames.dim() == 4 && frames.size(0) >= 1, ShapeError,
            "reconstruction_metrics(): expected frames [N, C, H, W], got ",
            frames.defined() ? to_string(frames.shape()) : std::string("none"));
  FEC_CHECK(batch >= 1, ValueError, "reconstruction_metrics(): batch must be >= 1, got ", batch);
  NoGradGuard no_grad;
  const index_t n = frames.size(0), per = frames.numel() / n;
  double total = 0, psnr_sum = 0;
  for (index_t i = 0; i < n; i += batch) {
    const index_t b = std::min(batch, n - i);
    const Tensor<T> x = frames.narrow0(i, b);
    const Tensor<T> y = model.reconstruct(Var<T>(x)).value();
    for (index_t f = 0; f < b; ++f) {
      double se = 0;
      for (index_t k = f * per; k < (f + 1) * per; ++k) {
        const double d = std::clamp<double>(y.data()[k], 0.0, 1.0) - double(x.data()[k]);
        se += d * d;
      }
      total += se;
      psnr_sum += 10 * std::log10(1.0 / std::max(se / double(per), 1e-12));
    }
  }
  ReconstructionMetrics m;
  m.mse = total / double(n * per);
  m.psnr = 10 * std::log10(1.0 / std::max(m.mse, 1e-12));
  m.mean_psnr = psnr_sum / double(n);
  return m;
}

/// Trains `model` on `frames` [N, C, H, W] in [0, 1]. With ema_decay > 0 the model holds the
/// averaged weights on return.
template <std::floating_point T>
AutoencoderTrainResult train_autoencoder(LatentAutoencoder<T>& model, const Tensor<T>& frames,
                                         const AutoencoderTrainOptions& opt, Generator& gen) {
  constexpr const char* call = "train_autoencoder()";
  FEC_CHECK(frames.defined() && frames.dim() == 4 && frames.size(0) >= 1 &&
                frames.size(1) == model.options().in_channels,
            ShapeError, call, ": expected frames [N, ", model.options().in_channels, ", H, W], got ",
            frames.defined() ? to_string(frames.shape()) : std::string("none"));
  FEC_CHECK(opt.steps >= 1 && opt.batch_size >= 1, ValueError, call, ": steps and batch_size must be >= 1, got ",
            opt.steps, " and ", opt.batch_size);
  FEC_CHECK(opt.lr > 0 && opt.min_lr >= 0 && opt.min_lr <= opt.lr, ValueError, call,
            ": need lr > 0 and 0 <= min_lr <= lr, got lr ", opt.lr, " min_lr ", opt.min_lr);
  FEC_CHECK(opt.warmup_steps >= 0 && opt.warmup_steps <= opt.steps, ValueError, call,
            ": warmup_steps must be in [0, steps = ", opt.steps, "], got ", opt.warmup_steps);
  FEC_CHECK(opt.beta_kl >= 0 && std::isfinite(opt.beta_kl), ValueError, call, ": beta_kl must be >= 0, got ",
            opt.beta_kl);
  FEC_CHECK(opt.ema_decay >= 0 && opt.ema_decay < 1, ValueError, call, ": ema_decay must be in [0, 1), got ",
            opt.ema_decay);
  FEC_CHECK(opt.checkpoint_every >= 1, ValueError, call, ": checkpoint_every must be >= 1, got ",
            opt.checkpoint_every);
  FEC_CHECK(!opt.resume || !opt.checkpoint.empty(), ValueError, call, ": resume needs a checkpoint path");
  FEC_CHECK(opt.stop_after >= 0, ValueError, call, ": stop_after must be >= 0, got ", opt.stop_after);
  // Check the frame size before any work (encode() would, but only at the first step).
  const index_t f = model.factor();
  FEC_CHECK(frames.size(2) % f == 0 && frames.size(3) % f == 0, ShapeError, call, ": H and W must be multiples of ",
            f, ", got ", to_string(frames.shape()));

  std::vector<Var<T>> params = nn::parameters<T>(model);
  std::vector<std::string> names;
  for (auto& [name, var] : nn::named_parameters<T>(model)) names.push_back(name);
  optim::AdamW<T> adamw(params, {.lr = opt.lr, .weight_decay = opt.weight_decay});
  optim::WarmupCosineLR sched(adamw, {.warmup_steps = opt.warmup_steps, .total_steps = opt.steps, .min_lr = opt.min_lr});
  std::optional<optim::ExponentialMovingAverage<T>> ema;
  if (opt.ema_decay > 0) ema.emplace(params, optim::EmaOptions{.decay = opt.ema_decay, .warmup = true});

  const index_t n = frames.size(0), bs = std::min(opt.batch_size, n), per = frames.numel() / n;
  // The epoch's permutation and where in it the next batch starts: part of the checkpoint, so
  // a resumed run draws the same batches.
  Tensor<T> order = Tensor<T>::zeros({n});
  index_t cursor = n;  // n: draw a new permutation first
  AutoencoderTrainResult result;

  auto save = [&](index_t step) {
    std::vector<std::pair<std::string, Tensor<T>>> tensors{{"order", order},
                                                           {"cursor", Tensor<T>::scalar(static_cast<T>(cursor))}};
    if (ema)
      for (auto& [k, v] : ema->state_dict()) tensors.emplace_back("ema." + k, v);
    io::save_checkpoint<T>(opt.checkpoint, {.module = model, .optimizer = &adamw, .scheduler = &sched,
                                            .tensors = tensors, .generators = {{"data", &gen}}, .step = step});
  };
  // After `done` steps: a checkpoint every checkpoint_every steps and at the schedule's end.
  auto save_due = [&](index_t done) {
    if (!opt.checkpoint.empty() && (done % opt.checkpoint_every == 0 || done == opt.steps)) save(done);
  };
  if (opt.resume && std::filesystem::exists(opt.checkpoint)) {
    Tensor<T> cur;
    std::vector<std::pair<std::string, Tensor<T>*>> targets{{"order", &order}, {"cursor", &cur}};
    std::vector<std::pair<std::string, Tensor<T>>> ema_keys;
    if (ema)
      for (auto& [k, v] : ema->state_dict()) ema_keys.emplace_back("ema." + k, v);
    for (auto& [k, v] : ema_keys) targets.emplace_back(k, &v);
    const io::CheckpointInfo info = io::load_checkpoint<T>(
        opt.checkpoint, {.module = model, .optimizer = &adamw, .scheduler = &sched, .tensors = targets,
                         .generators = {{"data", &gen}}});
    FEC_CHECK(order.numel() == n, ValueError, call, ": checkpoint ", opt.checkpoint.string(), " was made with ",
              order.numel(), " frames, got ", n);
    cursor = static_cast<index_t>(cur.item());
    if (ema) {
      optim::OptimizerState<T> state;
      for (auto& [k, v] : ema_keys) state.emplace(k.substr(4), v);
      ema->load_state_dict(state);
    }
    result.start_step = info.step;
  }

  nn::train<T>(model);
  Tensor<T> batch = Tensor<T>::empty({bs, frames.size(1), frames.size(2), frames.size(3)});
  std::vector<double> recent;
  const index_t last = opt.stop_after > 0 ? std::min(opt.stop_after, opt.steps) : opt.steps;
  ProgressBar bar("codec", static_cast<long>(std::max<index_t>(last - result.start_step, 1)), stderr, opt.progress);
  for (index_t step = result.start_step; step < last; ++step) {
    for (index_t k = 0; k < bs; ++k) {
      if (cursor >= n) {
        const std::vector<index_t> perm = gen.permutation(n);
        for (index_t i = 0; i < n; ++i) order.data()[i] = static_cast<T>(perm[i]);
        cursor = 0;
      }
      const index_t src = static_cast<index_t>(order.data()[cursor++]);
      std::copy(frames.data() + src * per, frames.data() + (src + 1) * per, batch.data() + k * per);
    }
    batch.mark_modified();
    adamw.zero_grad();
    const Var<T> x(batch);
    const LatentDistribution<T> q = model.encode(x);
    const Var<T> y = model.decode(q.sample(gen));
    Var<T> loss = opt.loss == ReconstructionLoss::l1 ? mean(abs(y - x)) : mse_loss(y, x);
    if (q.has_variance() && opt.beta_kl > 0) loss = loss + q.kl() * static_cast<T>(opt.beta_kl);
    loss.backward();
    const double value = loss.item();
    const index_t bad = optim::first_non_finite_grad(params);
    if (!std::isfinite(value) || bad >= 0) {
      adamw.zero_grad();
      const std::string what =
          (std::isfinite(value) ? std::string("loss is finite") : "non-finite loss " + std::to_string(value)) +
          (bad >= 0 ? ", non-finite gradient of parameter '" + names[static_cast<std::size_t>(bad)] + "'" : "");
      FEC_CHECK(opt.skip_non_finite, ValueError, call, ": step ", step + 1, ": ", what,
                " (set skip_non_finite to skip such batches)");
      ++result.skipped;
      sched.step(adamw);
      result.steps = step + 1;
      save_due(step + 1);
      continue;
    }
    adamw.step();
    sched.step(adamw);
    if (ema) ema->update();
    recent.push_back(value);
    if (recent.size() > 50) recent.erase(recent.begin());
    double avg = 0;
    for (double r : recent) avg += r;
    avg /= double(recent.size());
    result.final_loss = avg;
    result.steps = step + 1;
    char status[64];
    std::snprintf(status, sizeof status, "loss %.5f", avg);
    bar.update(static_cast<long>(step + 1 - result.start_step), status);
    save_due(step + 1);
  }
  char status[64];
  std::snprintf(status, sizeof status, "loss %.5f", result.final_loss);
  bar.finish(status);
  result.seconds = bar.seconds();
  if (result.steps == 0) result.steps = result.start_step;
  nn::eval<T>(model);
  if (ema) {
    ema->apply_to();
    ema = std::nullopt;  // the averaged weights stay in the model
  }
  return result;
}

}  // namespace fec::diffusion

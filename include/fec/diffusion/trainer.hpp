// fec/diffusion/trainer.hpp: training the video U-Net (video_unet.hpp) on latent clips: one
// step, and a loop over a user-supplied batch source with checkpoints and exact resume
// (issue 12, "Training"; REFERENCES.md section 3; docs/diffusion.md "Training").
//
//   DiffusionTrainer<float> trainer(unet, {});                   // paper defaults
//   DiffusionStepResult r = trainer.step(batch, gen);            // one AdamW step
//   trainer.train([&](std::int64_t step, Generator& g) { return next_batch(step, g); }, gen,
//                 {.steps = 10000, .checkpoint = "run.ckpt", .checkpoint_every = 500});
//   // later, in a new process with a freshly built trainer and generator:
//   trainer.load_checkpoint("run.ckpt", gen);                    // model, EMA, AdamW, step, gen
//   trainer.train(source, gen, {.steps = 10000, ...});           // continues at the saved step
//
// One step on a batch (x0 = target [N, C, T, h, w], first [N, C, h, w], twin [N, C, T, h, w],
// N prompts), every random draw from the Generator passed in, in this order:
//   1. t_i = floor(U[0,1) * N_train) for each item (uniform over the training steps);
//   2. noise ~ N(0, 1) of x0's shape;
//   3. first-frame noise augmentation: sigma_i = exp(N(log_mean, log_std)) per item, then
//      first_i += sigma_i * N(0, 1) (first_frame_noise = false skips both draws);
//   4. first-frame latent dropout: item i's first-frame latent is zeroed when U < p (5%);
//   5. prompt dropout (prompt_dropout(), p = 10%): the prompt becomes the null prompt, which
//      is what guidance's unconditional pass feeds.
//   x_t = sqrt(ab_t) x0 + sqrt(1 - ab_t) noise; out = model.predict(x_t, t, first, twin, text).
//   Loss (DiffusionLoss):
//     target_mse   mean((out - target)^2), target = v (v_prediction, the default), noise
//                  (epsilon) or x0 (sample): schedule.target().
//     x0_weighted  mean_i(w_i * mean((x0_hat_i - x0_i)^2)), w_i = 1 / (1 - ab_t_i), x0_hat the
//                  model's x0 (NoiseSchedule::predict_x0's formula): CogVideoX's training loss
//                  (REFERENCES.md section 3). Under v-prediction x0_hat - x0 = -sqrt(1-ab)
//                  (v_hat - v), so this equals target_mse up to rounding
//                  (tests/diffusion/trainer_test.cpp checks it); it differs for epsilon and
//                  sample prediction. Under epsilon prediction at ab = 0 the x0 formula uses
//                  epsilon_alphabar_floor, as predict_x0 does.
//   backward; non-finite guard (below); gradient-norm clipping (grad_clip > 0); AdamW step;
//   EMA update of every parameter.
// Non-finite guard: a NaN or infinite loss or gradient either throws a ValueError naming the
// step and the first parameter whose gradient is not finite (the default), or, with
// skip_non_finite, skips the update (no AdamW or EMA change), counts it in skipped(), and
// moves the step on. When it throws, parameters, optimizer, EMA, step and the Generator are
// as they were before the call. Bad shapes are refused before anything is drawn.
//
// Checkpoints (io::save_checkpoint, one safetensors file written atomically): module "model",
// optimizer "optimizer" (AdamW's moments and step counts), tensors "ema.shadow.<i>", generator
// "train" (the Generator given to train()/save_checkpoint()), the step, and metadata (skipped
// count, EMA update count). Resuming from a checkpoint written at step k and training to step
// n gives bit for bit the parameters, EMA, optimizer state and generator of an uninterrupted
// run to n, provided the batch source is a function of (step, generator) only
// (trainer_test.cpp checks it).
#pragma once

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <functional>
#include <limits>
#include <string>
#include <vector>

#include "fec/core/progress.hpp"
#include "fec/core/random.hpp"
#include "fec/diffusion/schedule.hpp"
#include "fec/diffusion/text_encoder.hpp"
#include "fec/diffusion/video_unet.hpp"
#include "fec/io/checkpoint.hpp"
#include "fec/ops/loss.hpp"
#include "fec/ops/reduce.hpp"
#include "fec/optim/adam.hpp"
#include "fec/optim/clip_grad.hpp"
#include "fec/optim/ema.hpp"

namespace fec::diffusion {

/// The training loss (header comment).
enum class DiffusionLoss { target_mse, x0_weighted };

inline const char* to_string(DiffusionLoss l) {
  return l == DiffusionLoss::target_mse ? "target_mse" : "x0_weighted";
}

/// One batch of latent clips.
template <std::floating_point T = float>
struct LatentBatch {
  Tensor<T> target;                  ///< [N, C, T, h, w]: the clip to generate (x0)
  Tensor<T> first;                   ///< [N, C, h, w]: the first-frame latent
  Tensor<T> twin;                    ///< [N, C, T, h, w]: the twin-video latent; undefined without a branch
  std::vector<std::string> prompts;  ///< N prompts
};

/// The paper's schedule (REFERENCES.md section 3): 1000 steps, scaled_linear 0.00085..0.012,
/// zero-terminal SNR.
inline NoiseScheduleOptions paper_noise_schedule() {
  return {.beta_start = 0.00085, .beta_end = 0.012, .beta_schedule = BetaSchedule::scaled_linear,
          .rescale_zero_terminal_snr = true};
}

struct DiffusionTrainerOptions {
  NoiseScheduleOptions schedule = paper_noise_schedule();
  PredictionType prediction_type = PredictionType::v_prediction;
  DiffusionLoss loss = DiffusionLoss::target_mse;
  /// First-frame noise augmentation: sigma = exp(N(log_mean, log_std)) per item, median
  /// exp(-3) = 0.05. The rule and values of public CogVideoX image-to-video training code,
  /// which adds the noise to the image before encoding; here it goes on the latent.
  bool first_frame_noise = true;
  double first_frame_noise_log_mean = -3.0;
  double first_frame_noise_log_std = 0.5;
  double first_frame_dropout = 0.05;  ///< probability that an item's first-frame latent is zeroed
  double prompt_dropout = 0.1;        ///< probability that an item's prompt becomes the null prompt
  optim::AdamWOptions adamw{.lr = 1e-4, .weight_decay = 1e-2};
  double grad_clip = 1.0;             ///< max gradient 2-norm; 0 turns clipping off
  optim::EmaOptions ema{.decay = 0.999, .warmup = true};
  bool skip_non_finite = false;       ///< skip and count non-finite steps instead of throwing
};

struct DiffusionStepResult {
  double loss = 0;        ///< the batch loss (NaN/inf when skipped)
  double grad_norm = 0;   ///< the gradient 2-norm before clipping (0 when skipped)
  bool skipped = false;   ///< a non-finite loss or gradient skipped the update
};

struct DiffusionLoopOptions {
  std::int64_t steps = 1000;             ///< train until step() == steps
  std::filesystem::path checkpoint{};    ///< when set, written every checkpoint_every steps and at the end
  std::int64_t checkpoint_every = 0;     ///< 0: only at the end
  bool progress = true;                  ///< a ProgressBar on stderr (loss, rate, elapsed and ETA)
  std::FILE* progress_out = stderr;
};

struct DiffusionTrainResult {
  double last_loss = 0;          ///< loss of the last step taken (NaN if it was skipped)
  double mean_loss = 0;          ///< mean loss over the steps this call took and did not skip
  std::int64_t steps_taken = 0;  ///< steps this call ran
  std::int64_t skipped = 0;      ///< of those, skipped for a non-finite loss or gradient
  double seconds = 0;
};

template <std::floating_point T = float>
class DiffusionTrainer {
 public:
  using Options = DiffusionTrainerOptions;
  /// (step about to run, the training generator) -> the batch for that step.
  using BatchSource = std::function<LatentBatch<T>(std::int64_t, Generator&)>;

  /// Trains `model` (kept by reference; it must outlive the trainer).
  DiffusionTrainer(VideoUNet<T>& model, const Options& o = {})
      : o_(checked(o)),
        model_(&model),
        schedule_(o.schedule),
        names_(param_names(model)),
        params_(nn::parameters<T>(model)),
        opt_(params_, o.adamw),
        ema_(params_, o.ema) {}

  DiffusionTrainer(const DiffusionTrainer&) = delete;
  DiffusionTrainer& operator=(const DiffusionTrainer&) = delete;

  const Options& options() const { return o_; }
  const NoiseSchedule& schedule() const { return schedule_; }
  VideoUNet<T>& model() { return *model_; }
  optim::AdamW<T>& optimizer() { return opt_; }
  /// The EMA of every parameter: ema().apply_to() before sampling, ema().restore() after.
  optim::ExponentialMovingAverage<T>& ema() { return ema_; }
  const optim::ExponentialMovingAverage<T>& ema() const { return ema_; }
  std::int64_t step_count() const { return step_; }
  std::int64_t skipped() const { return skipped_; }

  /// Checks a batch against the model (ShapeError/ValueError naming the shapes).
  void check_batch(const LatentBatch<T>& b) const {
    constexpr const char* call = "DiffusionTrainer::step()";
    const VideoUNetOptions& mo = model_->options();
    const index_t c = mo.latent_channels, factor = index_t{1} << (model_->levels() - 1);
    FEC_CHECK(b.target.defined() && b.target.dim() == 5 && b.target.size(1) == c, ShapeError, call,
              ": target latent must be [N, ", c, ", T, h, w] (latent_channels=", c, "), got ",
              b.target.defined() ? to_string(b.target.shape()) : std::string("none"));
    const Shape& s = b.target.shape();
    FEC_CHECK(s[0] >= 1 && s[2] >= 1, ShapeError, call, ": target latent ", to_string(s), " is empty");
    FEC_CHECK(s[3] % factor == 0 && s[4] % factor == 0, ShapeError, call, ": latent h and w must be divisible by ",
              factor, " (2^(levels-1)), got h=", s[3], " w=", s[4]);
    FEC_CHECK(b.first.defined() && b.first.shape() == Shape({s[0], s[1], s[3], s[4]}), ShapeError, call,
              ": first-frame latent must be ", to_string(Shape({s[0], s[1], s[3], s[4]})), ", got ",
              b.first.defined() ? to_string(b.first.shape()) : std::string("none"));
    if (mo.use_branch) {
      FEC_CHECK(b.twin.defined() && b.twin.shape() == s, ShapeError, call, ": twin latent must be ", to_string(s),
                " (the target's shape), got ", b.twin.defined() ? to_string(b.twin.shape()) : std::string("none"));
    } else {
      FEC_CHECK(!b.twin.defined(), ValueError, call,
                ": got a twin latent but the model has no context branch (use_branch = false)");
    }
    FEC_CHECK(static_cast<index_t>(b.prompts.size()) == s[0], ValueError, call, ": ", b.prompts.size(),
              " prompts for a batch of ", s[0]);
  }

  /// One training step (header comment). Throws on bad shapes (nothing drawn) and, unless
  /// skip_non_finite, on a non-finite loss or gradient (everything restored).
  DiffusionStepResult step(const LatentBatch<T>& batch, Generator& gen) {
    check_batch(batch);
    const Generator saved_gen = gen;
    const Shape& s = batch.target.shape();
    const index_t n = s[0], per_item = batch.target.numel() / n;
    const index_t n_train = schedule_.num_train_timesteps();

    // 1-5: the draws, in the documented order.
    std::vector<index_t> t(static_cast<std::size_t>(n));
    for (auto& ti : t) ti = std::min<index_t>(static_cast<index_t>(gen.uniform01() * double(n_train)), n_train - 1);
    const Tensor<T> noise = randn<T>(s, gen);
    Tensor<T> first = batch.first.clone();
    const index_t first_item = first.numel() / n;
    if (o_.first_frame_noise) {
      for (index_t i = 0; i < n; ++i) {
        const T sigma = static_cast<T>(std::exp(gen.normal(o_.first_frame_noise_log_mean, o_.first_frame_noise_log_std)));
        T* f = first.data() + i * first_item;
        for (index_t j = 0; j < first_item; ++j) f[j] = f[j] + sigma * static_cast<T>(gen.normal());
      }
    }
    for (index_t i = 0; i < n; ++i)
      if (gen.uniform01() < o_.first_frame_dropout) std::fill_n(first.data() + i * first_item, first_item, T(0));
    const std::vector<bool> drop = prompt_dropout(n, o_.prompt_dropout, gen);

    const Tensor<T> x_t = schedule_.add_noise(batch.target, noise, t);
    Tensor<T> t_tensor = Tensor<T>::empty({n});
    for (index_t i = 0; i < n; ++i) t_tensor.data()[i] = static_cast<T>(t[static_cast<std::size_t>(i)]);

    opt_.zero_grad();
    const TextContext<T> text = model_->encode_text(batch.prompts, drop);
    const Var<T> out = model_->predict(Var<T>(x_t), t_tensor, Var<T>(first),
                                       batch.twin.defined() ? Var<T>(batch.twin) : Var<T>(), text);
    Var<T> loss;
    if (o_.loss == DiffusionLoss::target_mse) {
      loss = mse_loss(out, Var<T>(schedule_.target(o_.prediction_type, batch.target, noise, t)));
    } else {
      // x0_hat = a x_t + b out per item; loss = mean(w (x0_hat - x0)^2), w = 1 / (1 - ab).
      Tensor<T> coef_b = Tensor<T>::empty(s), offset = Tensor<T>::empty(s), weight = Tensor<T>::empty(s);
      for (index_t i = 0; i < n; ++i) {
        const double ab = schedule_.alphabar(t[static_cast<std::size_t>(i)]);
        double a = 0, b = 0;
        switch (o_.prediction_type) {
          case PredictionType::v_prediction: a = std::sqrt(ab), b = -std::sqrt(1 - ab); break;
          case PredictionType::epsilon: {
            const double r = 1 / std::sqrt(std::max(ab, epsilon_alphabar_floor));
            a = r, b = -std::sqrt(1 - ab) * r;
            break;
          }
          case PredictionType::sample: a = 0, b = 1; break;
        }
        const T tb = static_cast<T>(b), ta = static_cast<T>(a), w = static_cast<T>(1 / (1 - ab));
        const T* xt = x_t.data() + i * per_item;
        const T* x0 = batch.target.data() + i * per_item;
        for (index_t j = 0; j < per_item; ++j) {
          coef_b.data()[i * per_item + j] = tb;
          offset.data()[i * per_item + j] = ta * xt[j] - x0[j];  // x0_hat - x0 = b out + offset
          weight.data()[i * per_item + j] = w;
        }
      }
      const Var<T> diff = out * Var<T>(coef_b) + Var<T>(offset);
      loss = mean(diff * diff * Var<T>(weight));
    }
    loss.backward();
    DiffusionStepResult r;
    r.loss = static_cast<double>(loss.value().data()[0]);
    const index_t bad = optim::first_non_finite_grad(params_);
    if (!std::isfinite(r.loss) || bad >= 0) {
      const std::string what = concat_what(r.loss, bad);
      if (!o_.skip_non_finite) {
        opt_.zero_grad();
        gen = saved_gen;
        fail<ValueError>("DiffusionTrainer::step(): step ", step_ + 1, ": ", what,
                         " (set skip_non_finite to skip such batches)");
      }
      opt_.zero_grad();
      r.skipped = true;
      ++skipped_;
      ++step_;
      return r;
    }
    r.grad_norm = o_.grad_clip > 0 ? static_cast<double>(optim::clip_grad_norm_(params_, o_.grad_clip))
                                   : grad_norm();
    opt_.step();
    ema_.update();
    ++step_;
    return r;
  }

  /// Runs step() on source(step, gen) until step_count() == loop.steps, writing checkpoints
  /// (with `gen` as the generator "train") every checkpoint_every steps and at the end.
  DiffusionTrainResult train(const BatchSource& source, Generator& gen, const DiffusionLoopOptions& loop = {}) {
    constexpr const char* call = "DiffusionTrainer::train()";
    FEC_CHECK(static_cast<bool>(source), ValueError, call, ": no batch source");
    FEC_CHECK(loop.steps >= step_, ValueError, call, ": steps=", loop.steps, " is below the current step ", step_);
    FEC_CHECK(loop.checkpoint_every >= 0, ValueError, call, ": checkpoint_every must be >= 0, got ",
              loop.checkpoint_every);
    DiffusionTrainResult res;
    const std::int64_t start = step_, total = loop.steps - start;
    ProgressBar bar("diffusion", static_cast<long>(total), loop.progress_out, loop.progress);
    double sum = 0, ema_loss = std::numeric_limits<double>::quiet_NaN();
    std::int64_t counted = 0;
    auto status = [&] {
      const double secs = bar.seconds(), done = double(step_ - start);
      const double eta = done > 0 ? secs / done * double(loop.steps - step_) : 0.0;
      char buf[96];
      std::snprintf(buf, sizeof buf, "step %lld loss %.4g eta %.0fs", static_cast<long long>(step_), ema_loss, eta);
      return std::string(buf);
    };
    while (step_ < loop.steps) {
      const DiffusionStepResult r = step(source(step_, gen), gen);
      ++res.steps_taken;
      res.last_loss = r.loss;
      if (r.skipped) {
        ++res.skipped;
      } else {
        sum += r.loss;
        ++counted;
        ema_loss = std::isnan(ema_loss) ? r.loss : 0.95 * ema_loss + 0.05 * r.loss;
      }
      if (!loop.checkpoint.empty() && loop.checkpoint_every > 0 && step_ % loop.checkpoint_every == 0)
        save_checkpoint(loop.checkpoint, gen);
      bar.update(static_cast<long>(step_ - start), status());
    }
    if (!loop.checkpoint.empty()) save_checkpoint(loop.checkpoint, gen);
    bar.finish(status());
    res.mean_loss = counted ? sum / double(counted) : std::numeric_limits<double>::quiet_NaN();
    res.seconds = bar.seconds();
    return res;
  }

  /// Model, EMA, AdamW state, step, skipped count and `gen`, atomically.
  void save_checkpoint(const std::filesystem::path& path, const Generator& gen) const {
    std::vector<std::pair<std::string, Tensor<T>>> tensors;
    for (auto& [key, value] : ema_.state_dict())
      if (key != "num_updates") tensors.emplace_back("ema." + key, value);
    io::save_checkpoint<T>(path, {.module = *model_, .optimizer = &opt_, .tensors = tensors,
                                  .generators = {{"train", &gen}}, .step = step_,
                                  .metadata = {{"skipped", skipped_}, {"ema_updates", ema_.num_updates()},
                                               {"loss", to_string(o_.loss)}}});
  }

  /// Restores what save_checkpoint wrote (into this trainer's model, EMA, AdamW, step and
  /// `gen`). A checkpoint that does not fit changes nothing (io::load_checkpoint's rule; the
  /// EMA is checked before it is loaded).
  void load_checkpoint(const std::filesystem::path& path, Generator& gen) {
    const auto ema_state = ema_.state_dict();
    std::vector<Tensor<T>> shadow(ema_state.size() - 1);
    std::vector<std::pair<std::string, Tensor<T>*>> targets;
    for (std::size_t i = 0; i < shadow.size(); ++i)
      targets.emplace_back("ema.shadow." + std::to_string(i), &shadow[i]);
    // Into copies first: a model/optimizer/EMA mismatch must leave everything unchanged.
    const nn::StateDict<T> model_before = nn::state_dict<T>(*model_);
    const auto opt_before = opt_.state_dict();
    Generator g = gen;
    const io::CheckpointInfo info =
        io::load_checkpoint<T>(path, {.module = *model_, .optimizer = &opt_, .tensors = targets,
                                      .generators = {{"train", &g}}});
    optim::OptimizerState<T> ema_dict;
    for (std::size_t i = 0; i < shadow.size(); ++i) ema_dict.emplace("shadow." + std::to_string(i), shadow[i]);
    try {
      const auto updates = info.metadata.at("ema_updates").get<index_t>();
      ema_dict.emplace("num_updates", Tensor<T>::scalar(static_cast<T>(updates)));
      ema_.load_state_dict(ema_dict);
    } catch (...) {
      nn::load_state_dict(*model_, model_before, true);
      opt_.load_state_dict(opt_before);
      throw;
    }
    gen = g;
    step_ = info.step;
    skipped_ = info.metadata.value("skipped", std::int64_t{0});
  }

 private:
  static const Options& checked(const Options& o) {
    constexpr const char* call = "DiffusionTrainer()";
    FEC_CHECK(o.first_frame_dropout >= 0 && o.first_frame_dropout <= 1, ValueError, call,
              ": first_frame_dropout must be in [0, 1], got ", o.first_frame_dropout);
    FEC_CHECK(o.prompt_dropout >= 0 && o.prompt_dropout <= 1, ValueError, call,
              ": prompt_dropout must be in [0, 1], got ", o.prompt_dropout);
    FEC_CHECK(o.grad_clip >= 0 && std::isfinite(o.grad_clip), ValueError, call,
              ": grad_clip must be finite and >= 0, got ", o.grad_clip);
    FEC_CHECK(std::isfinite(o.first_frame_noise_log_mean) && o.first_frame_noise_log_std >= 0, ValueError, call,
              ": first-frame noise needs a finite log_mean and log_std >= 0, got ", o.first_frame_noise_log_mean,
              ", ", o.first_frame_noise_log_std);
    return o;
  }
  static std::vector<std::string> param_names(const VideoUNet<T>& m) {
    std::vector<std::string> out;
    for (auto& [name, var] : nn::named_parameters<T>(m)) out.push_back(name);
    return out;
  }
  std::string concat_what(double loss, index_t bad) const {
    std::string s = std::isfinite(loss) ? "loss is finite" : "non-finite loss " + std::to_string(loss);
    if (bad >= 0) s += ", non-finite gradient of parameter '" + names_[static_cast<std::size_t>(bad)] + "'";
    return s;
  }
  double grad_norm() const {
    double s = 0;
    for (const auto& p : params_)
      if (p.grad().defined())
        for (T g : p.grad().span()) s += double(g) * double(g);
    return std::sqrt(s);
  }

  Options o_;
  VideoUNet<T>* model_;
  NoiseSchedule schedule_;
  std::vector<std::string> names_;
  std::vector<Var<T>> params_;
  optim::AdamW<T> opt_;
  optim::ExponentialMovingAverage<T> ema_;
  std::int64_t step_ = 0;
  std::int64_t skipped_ = 0;
};

}  // namespace fec::diffusion

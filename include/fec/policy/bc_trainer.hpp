// fec/policy/bc_trainer.hpp: training a BCPolicy on demonstrations with a frozen encoder.
//
//   policy::BCDataset<float> data(policy);          // sizes from the policy
//   for (...) data.add(policy, demo);                // frames encoded once, here
//   auto result = policy::train_bc(policy, data, {.epochs = 80});
//
// A demonstration is one segment: frames [L+1, cameras, C, H, W] in [0, 1] (index 0 is the
// state after reset), proprioception [L+1, p] and actions [L, arm_dim + 1]. add() runs the
// policy's encoder over the frames once, without gradients, and keeps only the embeddings
// [L+1, cameras, d_e]: the encoder is frozen and no frame is encoded once per epoch. Each step
// t in [0, L) is one sample:
//   observation  frames and proprioception of steps t-K+1..t (clamped at 0: the first frame
//                repeats before the segment starts)
//   future       the first camera's frames rint(linspace(t+1, L, T)) (REFERENCES.md: the
//                window always ends at the segment end)
//   target       actions t..t+H-1 (the last action repeats past the segment end)
// train_bc() holds out a seeded `val_fraction` of the segments, sets the arm's z-score
// statistics from the training segments' actions, and trains every parameter but the
// encoder's with AdamW and gradient-norm clipping (the authors' wd 1e-4, clip 1.0, batch 64,
// 80 epochs), keeping the weights of the best validation epoch and stopping after `patience`
// epochs without improvement. A non-finite loss or gradient stops it with an error naming the
// epoch, the step and the parameter, or, with skip_non_finite, skips that batch and counts it.
#pragma once

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <limits>
#include <optional>
#include <string>
#include <vector>

#include "fec/core/progress.hpp"
#include "fec/io/tensor_file.hpp"
#include "fec/optim/adam.hpp"
#include "fec/optim/clip_grad.hpp"
#include "fec/optim/ema.hpp"
#include "fec/policy/bc.hpp"

namespace fec::policy {

/// One demonstration segment, as add() takes it.
template <std::floating_point T = float>
struct BCDemo {
  Tensor<T> frames;             ///< [L+1, cameras, C, H, W], values in [0, 1]
  Tensor<T> proprio;            ///< [L+1, proprio_dim]; undefined when the policy takes none
  Tensor<T> actions;            ///< [L, arm_dim + 1]
  index_t task = 0;
};

/// A batch of samples, allocated once by BCDataset::make_batch().
template <std::floating_point T = float>
struct BCBatch {
  Tensor<T> frames;    ///< [B, K, cameras, d_e]
  Tensor<T> proprio;   ///< [B, K, p] (undefined when p = 0)
  Tensor<T> future;    ///< [B, T, d_e] (undefined for a NoFuture policy)
  Tensor<T> actions;   ///< [B, H, arm_dim + 1]: a_t .. a_{t+H-1}
  Tensor<T> previous;  ///< [B, arm_dim + 1]: a_{t-1}, the rest action (zeros) at t = 0 (SFP's chunk start)
  std::vector<index_t> tasks;

  /// The policy's input: g = policy.future(future embeddings) when the policy uses one.
  template <class Policy>
  BCInput<T> input(const Policy& policy) const {
    return {Var<T>(frames), proprio.defined() ? Var<T>(proprio) : Var<T>(),
            future.defined() ? policy.future(Var<T>(future)) : Var<T>(), tasks};
  }
};

/// Where one sample comes from.
struct BCSample {
  index_t segment = 0;
  index_t step = 0;
};

template <std::floating_point T = float>
class BCDataset {
 public:
  struct Segment {
    Tensor<T> embeddings;  ///< [L+1, cameras, d_e]
    Tensor<T> proprio;     ///< [L+1, p] or undefined
    Tensor<T> actions;     ///< [L, arm_dim + 1]
    index_t task = 0;
    index_t steps() const { return actions.size(0); }
  };

  /// An empty dataset with the sizes of `policy` (cameras, d_e, proprioception, actions,
  /// history, chunk, future frames).
  template <class Policy>
  explicit BCDataset(const Policy& policy)
      : cameras_(policy.options().cameras),
        embedding_dim_(policy.embedding_dim()),
        proprio_dim_(policy.options().proprio_dim),
        action_dim_(policy.action_dim()),
        num_tasks_(policy.options().num_tasks),
        history_(policy.options().history),
        chunk_(policy.options().chunk),
        future_frames_(policy.options().use_future ? policy.options().future.frames : 0) {}

  /// Encodes `demo`'s frames with the policy's encoder (no gradients, `encode_batch` frames
  /// at a time) and keeps the embeddings. Refuses a demo whose sizes differ from the policy's.
  template <class Policy>
  void add(Policy& policy, const BCDemo<T>& demo, index_t encode_batch = 64) {
    constexpr const char* call = "BCDataset::add()";
    FEC_CHECK(demo.actions.defined() && demo.actions.dim() == 2 && demo.actions.size(1) == action_dim_, ShapeError,
              call, ": the policy acts in ", action_dim_, " dimensions, the demonstration's actions are ",
              demo.actions.defined() ? to_string(demo.actions.shape()) : std::string("missing"));
    const index_t l = demo.actions.size(0);
    FEC_CHECK(l >= 1, ValueError, call, ": a demonstration needs at least one action");
    FEC_CHECK(demo.frames.defined() && demo.frames.dim() == 5 && demo.frames.size(0) == l + 1 &&
                  demo.frames.size(1) == cameras_,
              ShapeError, call, ": expected frames [", l + 1, ", ", cameras_, ", C, H, W] for ", l, " actions, got ",
              demo.frames.defined() ? to_string(demo.frames.shape()) : std::string("none"));
    if (proprio_dim_ > 0) {
      FEC_CHECK(demo.proprio.defined() && demo.proprio.shape() == Shape({l + 1, proprio_dim_}), ShapeError, call,
                ": expected proprioception [", l + 1, ", ", proprio_dim_, "], got ",
                demo.proprio.defined() ? to_string(demo.proprio.shape()) : std::string("none"));
    }
    FEC_CHECK(demo.task >= 0 && demo.task < num_tasks_, ValueError, call, ": task id ", demo.task, " is outside 0..",
              num_tasks_ - 1);
    for (index_t i = 0; i < demo.actions.numel(); ++i)
      FEC_CHECK(std::isfinite(demo.actions.data()[i]), ValueError, call, ": action value ", i,
                " is not finite");
    FEC_CHECK(encode_batch >= 1, ValueError, call, ": encode_batch must be >= 1, got ", encode_batch);
    const Tensor<T> flat = demo.frames.reshape(
        {(l + 1) * cameras_, demo.frames.size(2), demo.frames.size(3), demo.frames.size(4)});
    Tensor<T> emb = Tensor<T>::empty({(l + 1) * cameras_, embedding_dim_});
    {
      NoGradGuard no_grad;
      const index_t m = flat.size(0);
      for (index_t s = 0; s < m; s += encode_batch) {
        const index_t e = std::min(m, s + encode_batch);
        const Tensor<T> out = policy.embed(Var<T>(flat.narrow0(s, e - s))).value();
        std::copy_n(out.data(), out.numel(), emb.data() + s * embedding_dim_);
      }
    }
    Segment seg{emb.reshape({l + 1, cameras_, embedding_dim_}), proprio_dim_ > 0 ? demo.proprio.clone() : Tensor<T>(),
                demo.actions.clone(), demo.task};
    segments_.push_back(std::move(seg));
    samples_ += l;
  }

  index_t num_segments() const { return static_cast<index_t>(segments_.size()); }
  index_t num_samples() const { return samples_; }
  const Segment& segment(index_t i) const { return segments_.at(static_cast<std::size_t>(i)); }

  /// Every (segment, step) of the given segments.
  std::vector<BCSample> samples(const std::vector<index_t>& segments) const {
    std::vector<BCSample> out;
    for (index_t s : segments)
      for (index_t t = 0; t < segment(s).steps(); ++t) out.push_back({s, t});
    return out;
  }

  /// Future frame indices for step t of a segment with L actions: rint(linspace(t+1, L, T)).
  static std::vector<index_t> future_indices(index_t t, index_t steps, index_t frames) {
    std::vector<index_t> idx(static_cast<std::size_t>(frames));
    const double a = double(std::min(t + 1, steps)), b = double(steps);
    for (index_t i = 0; i < frames; ++i)
      idx[i] = static_cast<index_t>(std::nearbyint(frames == 1 ? b : a + (b - a) * double(i) / double(frames - 1)));
    return idx;
  }

  BCBatch<T> make_batch(index_t batch) const {
    BCBatch<T> b;
    b.frames = Tensor<T>::empty({batch, history_, cameras_, embedding_dim_});
    if (proprio_dim_ > 0) b.proprio = Tensor<T>::empty({batch, history_, proprio_dim_});
    if (future_frames_ > 0) b.future = Tensor<T>::empty({batch, future_frames_, embedding_dim_});
    b.actions = Tensor<T>::empty({batch, chunk_, action_dim_});
    b.previous = Tensor<T>::empty({batch, action_dim_});
    b.tasks.assign(static_cast<std::size_t>(batch), 0);
    return b;
  }

  /// Fills `out` (from make_batch(samples.size())) with the samples.
  void fill(std::span<const BCSample> samples, BCBatch<T>& out) const {
    const index_t n = static_cast<index_t>(samples.size());
    FEC_CHECK(out.frames.defined() && out.frames.size(0) == n, ShapeError, "BCDataset::fill(): the batch holds ",
              out.frames.defined() ? out.frames.size(0) : 0, " samples, got ", n);
    const index_t row = cameras_ * embedding_dim_;
    for (index_t k = 0; k < n; ++k) {
      const Segment& s = segment(samples[k].segment);
      const index_t t = samples[k].step, l = s.steps();
      for (index_t j = 0; j < history_; ++j) {
        const index_t src = std::max<index_t>(0, t - history_ + 1 + j);
        std::copy_n(s.embeddings.data() + src * row, row, out.frames.data() + (k * history_ + j) * row);
        if (proprio_dim_ > 0)
          std::copy_n(s.proprio.data() + src * proprio_dim_, proprio_dim_,
                      out.proprio.data() + (k * history_ + j) * proprio_dim_);
      }
      if (future_frames_ > 0) {
        const auto idx = future_indices(t, l, future_frames_);
        for (index_t i = 0; i < future_frames_; ++i)
          std::copy_n(s.embeddings.data() + idx[i] * row, embedding_dim_,
                      out.future.data() + (k * future_frames_ + i) * embedding_dim_);
      }
      for (index_t h = 0; h < chunk_; ++h) {
        const index_t src = std::min(t + h, l - 1);
        std::copy_n(s.actions.data() + src * action_dim_, action_dim_, out.actions.data() + (k * chunk_ + h) * action_dim_);
      }
      T* prev = out.previous.data() + k * action_dim_;
      if (t == 0) std::fill_n(prev, action_dim_, T(0));
      else std::copy_n(s.actions.data() + (t - 1) * action_dim_, action_dim_, prev);
      out.tasks[k] = s.task;
    }
  }

 private:
  index_t cameras_, embedding_dim_, proprio_dim_, action_dim_, num_tasks_, history_, chunk_, future_frames_;
  std::vector<Segment> segments_;
  index_t samples_ = 0;
};

struct BCTrainOptions {
  index_t batch_size = 64;
  int epochs = 80;
  double lr = 1e-4;
  double weight_decay = 1e-4;    ///< AdamW's decoupled decay
  double grad_clip_norm = 1.0;   ///< 0 = off
  double val_fraction = 0.1;     ///< segments held out for validation (at least one when > 0)
  int patience = 10;             ///< stop after this many epochs without a better validation loss (0: never)
  std::uint64_t seed = 0;        ///< the split and the batch order
  std::filesystem::path checkpoint{};  ///< when set, the best weights are written here (safetensors)
  bool progress = true;          ///< a progress bar per epoch on stderr
  /// A non-finite loss or gradient: false (default) stops with a ValueError naming the epoch,
  /// the step and the parameter; true skips the batch (no optimizer step) and counts it.
  bool skip_non_finite = false;
  BCLossOptions loss{};
};

struct BCEpochLog {
  int epoch = 0;
  double train_loss = 0, val_loss = std::numeric_limits<double>::quiet_NaN();
  double seconds = 0;
};

struct BCTrainResult {
  std::vector<BCEpochLog> history;
  int best_epoch = 0;
  double best_val_loss = std::numeric_limits<double>::quiet_NaN();
  bool stopped_early = false;
  std::vector<index_t> train_segments, val_segments;
  std::int64_t skipped_batches = 0;  ///< batches skipped for a non-finite loss or gradient
  double seconds = 0;
};

namespace detail {
/// The fields BCTrainOptions and SfpTrainOptions share, checked for `call`.
template <class Options>
void check_policy_train_options(const Options& o, const char* call) {
  FEC_CHECK(o.batch_size >= 1, ValueError, call, ": batch_size must be >= 1, got ", o.batch_size);
  FEC_CHECK(o.epochs >= 1, ValueError, call, ": epochs must be >= 1, got ", o.epochs);
  FEC_CHECK(o.lr > 0 && std::isfinite(o.lr), ValueError, call, ": lr must be > 0, got ", o.lr);
  FEC_CHECK(o.weight_decay >= 0, ValueError, call, ": weight_decay must be >= 0, got ", o.weight_decay);
  FEC_CHECK(o.grad_clip_norm >= 0, ValueError, call, ": grad_clip_norm must be >= 0 (0 = off), got ", o.grad_clip_norm);
  FEC_CHECK(o.val_fraction >= 0 && o.val_fraction < 1, ValueError, call, ": val_fraction must be in [0, 1), got ",
            o.val_fraction);
  FEC_CHECK(o.patience >= 0, ValueError, call, ": patience must be >= 0, got ", o.patience);
}
}  // namespace detail

namespace detail {
/// The sample-weighted mean of `batch_loss(batch)` over `samples` in batches of `batch_size`,
/// without gradients (NaN for no samples).
template <std::floating_point T, class BatchLoss>
double mean_loss_over(const BCDataset<T>& data, const std::vector<BCSample>& samples, index_t batch_size,
                      BatchLoss&& batch_loss) {
  NoGradGuard no_grad;
  double total = 0;
  for (std::size_t s = 0; s < samples.size(); s += static_cast<std::size_t>(batch_size)) {
    const std::size_t e = std::min(samples.size(), s + static_cast<std::size_t>(batch_size));
    BCBatch<T> b = data.make_batch(static_cast<index_t>(e - s));
    data.fill(std::span(samples).subspan(s, e - s), b);
    total += batch_loss(b) * double(e - s);
  }
  return samples.empty() ? std::numeric_limits<double>::quiet_NaN() : total / double(samples.size());
}
}  // namespace detail

/// The mean loss of `policy` over `samples` (no gradients), in batches of `batch_size`.
template <class Policy, std::floating_point T>
double bc_loss_over(Policy& policy, const BCDataset<T>& data, const std::vector<BCSample>& samples,
                    index_t batch_size, const BCLossOptions& lo = {}) {
  return detail::mean_loss_over(data, samples, batch_size, [&](const BCBatch<T>& b) {
    return policy.loss(policy.forward(b.input(policy)), b.actions, lo).total.item();
  });
}

namespace detail {

/// The training loop train_bc() and train_sfp() share (see the file comment): the seeded
/// split, the arm statistics, AdamW over every parameter but the encoder's, clipping, the
/// non-finite guard, per-epoch validation, early stopping and checkpoints. `step_loss(batch,
/// gen)` returns the loss to minimise; `val_loss(samples)` the validation figure (lower is
/// better). With `ema`, an exponential moving average of the weights is kept after every step
/// and is what validation, checkpoints and the returned policy use.
template <class Policy, std::floating_point T, class Options, class StepLoss, class ValLoss>
BCTrainResult fit_policy(Policy& policy, const BCDataset<T>& data, const Options& opt, const char* call,
                         const char* producer, StepLoss&& step_loss, ValLoss&& val_loss,
                         const std::optional<optim::EmaOptions>& ema_options) {
  check_policy_train_options(opt, call);
  FEC_CHECK(data.num_segments() >= 1, ValueError, call, ": the dataset is empty");
  const auto t_start = std::chrono::steady_clock::now();
  Generator gen(opt.seed);
  BCTrainResult result;
  // The split: a seeded permutation of the segments, the first ceil(fraction n) held out.
  const index_t n_seg = data.num_segments();
  std::vector<index_t> order = gen.permutation(n_seg);
  index_t n_val = opt.val_fraction > 0 ? std::max<index_t>(1, static_cast<index_t>(std::ceil(opt.val_fraction * n_seg))) : 0;
  FEC_CHECK(n_val < n_seg, ValueError, call, ": holding out ", n_val, " of ", n_seg,
            " segments leaves none to train on (lower val_fraction or add demonstrations)");
  result.val_segments.assign(order.begin(), order.begin() + n_val);
  result.train_segments.assign(order.begin() + n_val, order.end());
  std::sort(result.val_segments.begin(), result.val_segments.end());
  std::sort(result.train_segments.begin(), result.train_segments.end());
  const std::vector<BCSample> train = data.samples(result.train_segments);
  const std::vector<BCSample> val = data.samples(result.val_segments);

  // z-score statistics of the arm values over the training segments' actions.
  const index_t a = policy.options().arm_dim;
  std::vector<double> sum(static_cast<std::size_t>(a), 0.0), sq(static_cast<std::size_t>(a), 0.0);
  index_t count = 0;
  for (index_t s : result.train_segments) {
    const auto& seg = data.segment(s);
    for (index_t t = 0; t < seg.steps(); ++t, ++count)
      for (index_t j = 0; j < a; ++j) {
        const double v = seg.actions.data()[t * (a + 1) + j];
        sum[j] += v;
        sq[j] += v * v;
      }
  }
  std::vector<T> mean_v(static_cast<std::size_t>(a)), std_v(static_cast<std::size_t>(a));
  for (index_t j = 0; j < a; ++j) {
    const double m = sum[j] / double(count);
    mean_v[j] = T(m);
    std_v[j] = T(std::sqrt(std::max(0.0, sq[j] / double(count) - m * m)));
  }
  policy.set_action_statistics(mean_v, std_v);

  // Every parameter but the (frozen) encoder's.
  std::vector<Var<T>> params;
  std::vector<std::string> names;
  for (auto& [name, p] : nn::named_parameters<T>(policy))
    if (name.rfind("encoder.", 0) != 0) {
      params.push_back(p);
      names.push_back(name);
    }
  // What is not finite after a backward: "" when all is, else the loss or the first parameter
  // whose gradient holds a NaN or an infinity.
  auto non_finite = [&](double loss) -> std::string {
    if (!std::isfinite(loss)) return "the loss is " + std::to_string(loss);
    const index_t i = optim::first_non_finite_grad(params);
    return i < 0 ? std::string() : "the gradient of '" + names[static_cast<std::size_t>(i)] + "' is not finite";
  };
  optim::AdamW<T> adamw(params, {.lr = opt.lr, .weight_decay = opt.weight_decay});
  std::optional<optim::ExponentialMovingAverage<T>> ema;
  if (ema_options) ema.emplace(params, *ema_options);
  nn::train<T>(policy);

  const index_t bs = std::min<index_t>(opt.batch_size, static_cast<index_t>(train.size()));
  BCBatch<T> batch = data.make_batch(bs);
  std::vector<BCSample> picked(static_cast<std::size_t>(bs));
  nn::StateDict<T> best;
  int since_best = 0;
  const long steps_per_epoch = static_cast<long>(train.size() / static_cast<std::size_t>(bs));
  for (int epoch = 1; epoch <= opt.epochs; ++epoch) {
    ProgressBar bar("epoch " + std::to_string(epoch) + "/" + std::to_string(opt.epochs), steps_per_epoch, stderr,
                    opt.progress);
    const std::vector<index_t> perm = gen.permutation(static_cast<index_t>(train.size()));
    double loss_sum = 0;
    long taken = 0;  // steps not skipped
    for (long step = 0; step < steps_per_epoch; ++step) {
      for (index_t k = 0; k < bs; ++k) picked[k] = train[perm[step * bs + k]];
      data.fill(picked, batch);
      adamw.zero_grad();
      const Var<T> total = step_loss(batch, gen);
      total.backward();
      const double loss_value = total.item();
      if (const std::string bad = non_finite(loss_value); !bad.empty()) {
        FEC_CHECK(opt.skip_non_finite, ValueError, call, ": epoch ", epoch, " step ", step + 1, ": ", bad,
                  " (set skip_non_finite to skip such batches)");
        ++result.skipped_batches;
        continue;
      }
      if (opt.grad_clip_norm > 0) optim::clip_grad_norm_(params, opt.grad_clip_norm);
      adamw.step();
      if (ema) ema->update();
      loss_sum += loss_value;
      ++taken;
      char status[64];
      std::snprintf(status, sizeof status, "loss %.4f", loss_sum / double(taken));
      bar.update(step + 1, status);
    }
    BCEpochLog log;
    log.epoch = epoch;
    log.train_loss = taken > 0 ? loss_sum / double(taken) : std::numeric_limits<double>::quiet_NaN();
    if (ema) ema->apply_to();  // validate and keep the averaged weights
    if (!val.empty()) {
      nn::eval<T>(policy);
      log.val_loss = val_loss(val);
      nn::train<T>(policy);
    }
    log.seconds = bar.seconds();
    char status[96];
    std::snprintf(status, sizeof status, "loss %.4f  val %.4f", log.train_loss, log.val_loss);
    bar.finish(status);
    result.history.push_back(log);
    const bool better = val.empty() || std::isnan(result.best_val_loss) || log.val_loss < result.best_val_loss;
    if (better) {
      result.best_epoch = epoch;
      result.best_val_loss = log.val_loss;
      best = nn::state_dict<T>(policy);
      since_best = 0;
      if (!opt.checkpoint.empty()) io::save_tensors(opt.checkpoint, best, {{"producer", producer}});
    }
    if (ema) ema->restore();
    if (!better && opt.patience > 0 && ++since_best >= opt.patience) {
      result.stopped_early = true;
      break;
    }
  }
  nn::load_state_dict(policy, best);
  nn::eval<T>(policy);
  result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
  return result;
}

}  // namespace detail

/// Trains `policy` on `data` (see the file comment). The policy ends with the best
/// validation epoch's weights (the last epoch's without a validation split).
template <class Policy, std::floating_point T>
BCTrainResult train_bc(Policy& policy, const BCDataset<T>& data, const BCTrainOptions& opt = {}) {
  return detail::fit_policy(
      policy, data, opt, "train_bc()", "fec::policy::train_bc",
      [&](const BCBatch<T>& batch, Generator&) {
        return policy.loss(policy.forward(batch.input(policy)), batch.actions, opt.loss).total;
      },
      [&](const std::vector<BCSample>& samples) { return bc_loss_over(policy, data, samples, opt.batch_size, opt.loss); },
      std::nullopt);
}

}  // namespace fec::policy

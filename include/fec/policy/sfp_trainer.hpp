// fec/policy/sfp_trainer.hpp: training a SfpPolicy on the same dataset, split, progress bars,
// guards and checkpoints as BC (policy/bc_trainer.hpp; one loop serves both).
//
//   policy::BCDataset<float> data(sfp);             // sizes from the policy, as for BC
//   for (...) data.add(sfp, demo);
//   auto result = policy::train_sfp(sfp, data, policy::sfp_fec_train_options());
//
// Each step draws (eps, lambda) for the stabilised flow-matching loss from the training
// generator. An exponential moving average of the weights (decay `ema_decay`, with the
// (1 + n) / (10 + n) warm-up) is kept after every optimizer step; validation, checkpoints and
// the returned policy use the averaged weights. The validation figure is the same loss over
// the held-out segments with (eps, lambda) drawn afresh from `val_seed` at every epoch, so
// epochs are compared on the same noise.
#pragma once

#include "fec/policy/bc_trainer.hpp"
#include "fec/policy/sfp.hpp"

namespace fec::policy {

struct SfpTrainOptions {
  index_t batch_size = 64;
  int epochs = 80;
  double lr = 5e-5;              ///< the paper's authors' AdamW lr
  double weight_decay = 1e-4;
  double grad_clip_norm = 1.0;   ///< 0 = off
  double val_fraction = 0.1;
  int patience = 10;             ///< epochs without a better validation loss (0: never stop)
  std::uint64_t seed = 0;        ///< the split, the batch order and the training noise
  std::uint64_t val_seed = 1;    ///< the validation noise, redrawn identically every epoch
  double ema_decay = 0.999;      ///< 0: no averaging (the last weights are used)
  std::filesystem::path checkpoint{};  ///< when set, the best (averaged) weights are written here
  bool progress = true;
  bool skip_non_finite = false;  ///< as BCTrainOptions
  SfpLossOptions loss{};
};

/// The paper's authors' training values (REFERENCES.md): AdamW lr 5e-5, batch 64.
inline SfpTrainOptions sfp_fec_train_options() {
  SfpTrainOptions o;
  o.lr = 5e-5;
  o.batch_size = 64;
  return o;
}

/// The mean SFP loss of `policy` over `samples` (no gradients), noise drawn from `gen`.
template <class Policy, std::floating_point T>
double sfp_loss_over(Policy& policy, const BCDataset<T>& data, const std::vector<BCSample>& samples,
                     index_t batch_size, Generator& gen, const SfpLossOptions& lo = {}) {
  return detail::mean_loss_over(data, samples, batch_size, [&](const BCBatch<T>& b) {
    return policy.loss(b.input(policy), b.previous, b.actions, gen, lo).total.item();
  });
}

/// Trains `policy` on `data` (see the file comment). The policy ends with the averaged weights
/// of the best validation epoch (the last epoch's without a validation split).
template <class Policy, std::floating_point T>
BCTrainResult train_sfp(Policy& policy, const BCDataset<T>& data, const SfpTrainOptions& opt = {}) {
  FEC_CHECK(opt.ema_decay >= 0 && opt.ema_decay < 1, ValueError, "train_sfp(): ema_decay must be in [0, 1), got ",
            opt.ema_decay);
  std::optional<optim::EmaOptions> ema;
  if (opt.ema_decay > 0) ema = optim::EmaOptions{.decay = opt.ema_decay, .warmup = true};
  return detail::fit_policy(
      policy, data, opt, "train_sfp()", "fec::policy::train_sfp",
      [&](const BCBatch<T>& batch, Generator& gen) {
        return policy.loss(batch.input(policy), batch.previous, batch.actions, gen, opt.loss).total;
      },
      [&](const std::vector<BCSample>& samples) {
        Generator val_gen(opt.val_seed);
        return sfp_loss_over(policy, data, samples, opt.batch_size, val_gen, opt.loss);
      },
      ema);
}

}  // namespace fec::policy

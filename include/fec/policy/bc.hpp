// fec/policy/bc.hpp: the paper's behaviour-cloning controller pi(o_{t-K:t}, g, c) with action
// chunks (Sec. III-D; REFERENCES.md section 2, "BC (authors' code)").
//
//   frames o_{t-K+1..t} --E--> e [N, K, cams, d_e] --+
//   proprioception      [N, K, p] -------------------+-- Linear, LayerNorm, ReLU --> h_obs
//   future clip --E--> [N, T, d_e] --FutureHead--> g [N, d_g]     (absent in a NoFuture model)
//   task id --Embedding--> c [N, d_c]
//   [h_obs, g, c] --(Linear, LayerNorm, ReLU) x hidden--> features [N, F]
//   features --> arm chunk [N, H, 6] (z-scored)  and  gripper logits [N, H]
//
// The first three rows are policy/observation_encoder.hpp, shared with the streaming flow
// policy. One encoder E serves the observation frames and the future clip, as in the paper. The
// policy takes embeddings, not pixels, so a frozen encoder's embeddings can be computed once
// per dataset (policy/bc_trainer.hpp) and a live frame is encoded once, not once per history
// slot. The arm's z-score statistics are buffers of the model ("action_mean", "action_std"),
// so they travel with its state dict. The loss is the authors': smooth-L1 on the z-scored arm
// chunk weighted linspace(1, 2) over the chunk, + 0.35 x smooth-L1 between the chunk sums,
// + 0.25 x BCE on the gripper (target 1 = open, the kitchen's and CALVIN's +1).
#pragma once

#include <algorithm>
#include <cmath>
#include <span>
#include <string>
#include <vector>

#include "fec/encoders/frame_encoder.hpp"
#include "fec/nn/linear.hpp"
#include "fec/nn/norm.hpp"
#include "fec/ops/arithmetic.hpp"
#include "fec/ops/loss.hpp"
#include "fec/ops/pointwise.hpp"
#include "fec/ops/reduce.hpp"
#include "fec/ops/shape.hpp"
#include "fec/policy/action_scaler.hpp"
#include "fec/policy/observation_encoder.hpp"

namespace fec::policy {

struct BCPolicyOptions {
  index_t history = 4;      ///< K observation steps (frames and proprioception)
  index_t cameras = 1;      ///< frames per observation step
  index_t proprio_dim = 0;  ///< proprioception values per step (0: none)
  bool use_future = true;   ///< false: a NoFuture model, with no g input at all
  conditioning::FutureConditionerOptions future{.frames = 16, .bins = 4, .cond_dim = 256, .layer_norm = true};
  index_t num_tasks = 1;    ///< task ids 0..num_tasks-1
  index_t task_dim = 32;    ///< d_c
  index_t obs_dim = 256;    ///< width of the observation-history encoding h_obs
  std::vector<index_t> hidden{512, 512};  ///< trunk widths; the last one is the feature size F
  index_t chunk = 8;        ///< H: actions predicted per step (the first is executed)
  index_t arm_dim = 6;      ///< z-scored arm values per action; one gripper value follows
};

template <std::floating_point T = float>
struct BCOutput {
  Var<T> features;  ///< [N, F]: what the residual actor reads (BC features)
  Var<T> arm;       ///< [N, H, arm_dim], z-scored
  Var<T> gripper;   ///< [N, H] logits (> 0: open)
};

struct BCLossOptions {
  double first_weight = 1.0;   ///< arm loss weight of the chunk's first step ...
  double last_weight = 2.0;    ///< ... rising linearly to this at its last
  double sum_weight = 0.35;    ///< smooth-L1 between chunk sums
  double gripper_weight = 0.25;  ///< BCE on the gripper
  double beta = 1.0;           ///< smooth-L1's beta
};

/// The loss and its parts as numbers.
template <std::floating_point T = float>
struct BCLoss {
  Var<T> total;
  double arm = 0, chunk_sum = 0, gripper = 0;
};

template <class Encoder, std::floating_point T = float>
  requires encoders::FrameEncoder<Encoder, T>
class BCPolicy : public nn::Module {
 public:
  using Options = BCPolicyOptions;

  BCPolicy(Encoder encoder, const Options& opt, Generator& gen) : options_(opt), encoder_(std::move(encoder)) {
    constexpr const char* call = "BCPolicy()";
    FEC_CHECK(!opt.hidden.empty(), ValueError, call, ": hidden must name at least one layer, got 0 hidden layers");
    for (index_t w : opt.hidden) FEC_CHECK(w >= 1, ValueError, call, ": hidden widths must be >= 1, got ", w);
    FEC_CHECK(opt.chunk >= 1 && opt.arm_dim >= 1, ValueError, call, ": chunk and arm_dim must be >= 1, got ",
              opt.chunk, " and ", opt.arm_dim);
    obs_ = ObservationEncoder<T>(encoder_.embedding_dim(), ObservationEncoderOptions::of(opt), gen, "BCPolicy");
    index_t in = obs_.context_dim();
    for (index_t w : opt.hidden) {
      trunk_.emplace_back(nn::LinearOptions{.in = in, .out = w}, gen);
      trunk_norms_.emplace_back(w);
      in = w;
    }
    arm_head_ = nn::Linear<T>({.in = in, .out = opt.chunk * opt.arm_dim}, gen);
    gripper_head_ = nn::Linear<T>({.in = in, .out = opt.chunk}, gen);
    scaler_ = ActionScaler<T>(opt.arm_dim, "BCPolicy");
  }

  const Options& options() const { return options_; }
  Encoder& encoder() { return encoder_; }
  const Encoder& encoder() const { return encoder_; }
  index_t embedding_dim() const { return encoder_.embedding_dim(); }
  /// d_g (0 for a NoFuture model).
  index_t cond_dim() const { return obs_.cond_dim(); }
  /// F, the size of features().
  index_t feature_dim() const { return options_.hidden.back(); }
  /// arm_dim + 1: the size of one executed action.
  index_t action_dim() const { return options_.arm_dim + 1; }

  /// Frame embeddings: frames [M, C, H, W] in [0, 1] -> [M, d_e].
  Var<T> embed(const Var<T>& frames) { return encoder_.forward(frames); }

  /// g from future-frame embeddings [N, T, d_e] (or a source sequence and a transform).
  Var<T> future(const Var<T>& embeddings) const { return obs_.future(embeddings); }
  Var<T> future(const Var<T>& source, const conditioning::FutureTransform& transform) const {
    return obs_.future(source, transform);
  }

  BCOutput<T> forward(const BCInput<T>& in) const {
    const index_t n = in.frames.defined() ? in.frames.size(0) : 0;
    Var<T> h = obs_.forward(in);
    for (std::size_t i = 0; i < trunk_.size(); ++i) h = relu(trunk_norms_[i](trunk_[i](h)));
    return {h, reshape(arm_head_(h), {n, options_.chunk, options_.arm_dim}), gripper_head_(h)};
  }
  BCOutput<T> operator()(const BCInput<T>& in) const { return forward(in); }

  /// Sets the arm's z-score statistics (std values below 1e-6 become 1e-6).
  void set_action_statistics(std::span<const T> mean, std::span<const T> std) { scaler_.set(mean, std); }
  const Tensor<T>& action_mean() const { return scaler_.mean(); }
  const Tensor<T>& action_std() const { return scaler_.std(); }

  /// Raw actions [N, H, arm_dim + 1] -> z-scored arm [N, H, arm_dim] and gripper targets
  /// [N, H] in {0, 1} (1 where the command is >= 0: open).
  std::pair<Tensor<T>, Tensor<T>> normalize_targets(const Tensor<T>& actions) const {
    FEC_CHECK(actions.dim() == 3 && actions.size(1) == options_.chunk && actions.size(2) == action_dim(), ShapeError,
              "BCPolicy::normalize_targets(): expected actions [N, ", options_.chunk, ", ", action_dim(), "], got ",
              to_string(actions.shape()));
    const index_t n = actions.size(0), h = options_.chunk, a = options_.arm_dim;
    Tensor<T> arm = Tensor<T>::empty({n, h, a}), grip = Tensor<T>::empty({n, h});
    scaler_.normalize_into(actions.data(), n * h, arm.data(), grip.data());
    return {std::move(arm), std::move(grip)};
  }

  /// The chunk as raw actions [N, H, arm_dim + 1]: arm de-normalised, gripper +1 (open) where
  /// its logit is >= 0, else -1.
  Tensor<T> chunk_actions(const BCOutput<T>& out) const {
    const Tensor<T> arm = out.arm.value(), grip = out.gripper.value();
    const index_t n = arm.size(0), h = arm.size(1), a = options_.arm_dim;
    Tensor<T> actions = Tensor<T>::empty({n, h, a + 1});
    scaler_.raw_into(arm.data(), grip.data(), n * h, actions.data());
    return actions;
  }

  /// The executed action of each row, [N, arm_dim + 1]: the chunk's first step.
  Tensor<T> act(const BCOutput<T>& out) const {
    const Tensor<T> arm = out.arm.value(), grip = out.gripper.value();
    const index_t n = arm.size(0), h = options_.chunk, a = options_.arm_dim;
    Tensor<T> actions = Tensor<T>::empty({n, a + 1});
    for (index_t r = 0; r < n; ++r) scaler_.raw_into(arm.data() + r * h * a, grip.data() + r * h, 1, actions.data() + r * (a + 1));
    return actions;
  }

  /// The authors' loss of `out` against raw target chunks [N, H, arm_dim + 1].
  BCLoss<T> loss(const BCOutput<T>& out, const Tensor<T>& target_actions, const BCLossOptions& lo = {}) const {
    auto [arm_t, grip_t] = normalize_targets(target_actions);
    FEC_CHECK(out.arm.size(0) == arm_t.size(0), ShapeError, "BCPolicy::loss(): ", out.arm.size(0),
              " predictions for ", arm_t.size(0), " targets");
    const index_t h = options_.chunk;
    Tensor<T> w = Tensor<T>::empty({1, h, 1});
    for (index_t i = 0; i < h; ++i)
      w.data()[i] = T(h == 1 ? lo.first_weight : lo.first_weight + (lo.last_weight - lo.first_weight) * double(i) / double(h - 1));
    double w_mean = 0;
    for (index_t i = 0; i < h; ++i) w_mean += w.data()[i];
    w_mean /= double(h);
    const Var<T> target(arm_t);
    // Weighted mean of the per-element smooth-L1, normalised by the mean weight so that the
    // weights only shift emphasis along the chunk.
    const Var<T> arm_l = mean(smooth_l1_loss(out.arm, target, Reduction::none, T(lo.beta)) * Var<T>(w)) / T(w_mean);
    const Var<T> sum_l = smooth_l1_loss(sum(out.arm, {1}), sum(target, {1}), Reduction::mean, T(lo.beta));
    const Var<T> grip_l = binary_cross_entropy_with_logits(out.gripper, Var<T>(grip_t));
    BCLoss<T> r;
    r.total = arm_l + sum_l * T(lo.sum_weight) + grip_l * T(lo.gripper_weight);
    r.arm = arm_l.item();
    r.chunk_sum = sum_l.item();
    r.gripper = grip_l.item();
    return r;
  }

  void visit(nn::Visitor<T>& v) {
    v.module("encoder", encoder_);
    obs_.visit(v);  // future, obs_in, obs_norm, task
    for (std::size_t i = 0; i < trunk_.size(); ++i) {
      v.module("trunk." + std::to_string(i) + ".linear", trunk_[i]);
      v.module("trunk." + std::to_string(i) + ".norm", trunk_norms_[i]);
    }
    v.module("arm_head", arm_head_);
    v.module("gripper_head", gripper_head_);
    scaler_.visit(v);  // action_mean, action_std
  }

 private:
  Options options_;
  Encoder encoder_;
  ObservationEncoder<T> obs_;
  std::vector<nn::Linear<T>> trunk_;
  std::vector<nn::LayerNorm<T>> trunk_norms_;
  nn::Linear<T> arm_head_, gripper_head_;
  ActionScaler<T> scaler_;
};

}  // namespace fec::policy

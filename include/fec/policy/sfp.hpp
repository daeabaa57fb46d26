// fec/policy/sfp.hpp: the paper's comparison baseline, a Streaming Flow Policy (Jiang et al.
// 2025) conditioned like BC on o_{t-K:t}, g and c (Sec. III-F/G; REFERENCES.md section 2,
// "Streaming Flow Policy baseline").
//
//   context = ObservationEncoder(frames, proprioception, g, task)        (shared with BC)
//   v_theta(a, lambda | context)  velocity of the z-scored arm action a    (FlowVelocityMLP, or
//                                 FlowVelocityUNet1D at length 1 with linear resampling as the
//                                 SFP authors use it: SfpPolicyOptions::velocity_net)
//   gripper logits [N, H - 1] = MLP(context)                             (a separate head)
//
// A chunk is H points sigma_0 .. sigma_{H-1} at times i / (H - 1), the first being where the
// flow starts. What the points are is `chunk_space`:
//   action        the z-scored arm actions themselves (the paper's "action chunk"): at step t
//                 sigma_0 = a_{t-1} (the rest action, all zeros, at t = 0), sigma_i = a_{t+i-1};
//                 the flow starts at the last executed action, and each streamed point is the
//                 action executed.
//   displacement  where the arm actions take the robot, for delta-action robots such as the
//                 kitchen's and CALVIN's: sigma_0 = 0 (the current pose), sigma_i = sum of
//                 a_{t+j} / std for j < i (scaled by the arm's std, not centred); the flow starts
//                 at the current pose and the action executed is the step between two streamed
//                 points, x_i - x_{i-1} (x_0 = the pose, not the noisy start). This is SFP's own
//                 setting, a flow over configurations whose start is the current one.
// Training (loss()) is the stabilised conditional flow-matching loss of
// policy/flow_matching.hpp on random (lambda, eps) plus BCE on the gripper of the H - 1
// actions. Control (next_action()) streams: at a re-plan it computes the context once, draws
// x(0) = the chunk's start + N(0, sigma0^2) and then integrates one chunk point per call,
// handing each action out as soon as it exists; after `execute` actions it re-plans from the
// newest observation. Under NoGradGuard a control step allocates nothing once warm
// (tests/alloc/alloc_test.cpp).
#pragma once

#include <algorithm>
#include <cmath>
#include <span>
#include <string>
#include <vector>

#include "fec/encoders/frame_encoder.hpp"
#include "fec/nn/linear.hpp"
#include "fec/ops/loss.hpp"
#include "fec/ops/pointwise.hpp"
#include "fec/policy/action_scaler.hpp"
#include "fec/policy/flow_matching.hpp"
#include "fec/policy/flow_stream.hpp"
#include "fec/policy/flow_unet.hpp"
#include "fec/policy/flow_velocity.hpp"
#include "fec/policy/observation_encoder.hpp"

namespace fec::policy {

/// Which network v_theta is (flow_velocity.hpp, flow_unet.hpp).
enum class SfpVelocityNet { mlp, unet };

/// What a chunk's points are (see the file comment).
enum class SfpChunkSpace { action, displacement };

struct SfpPolicyOptions {
  // What it sees: the same fields as BCPolicyOptions (ObservationEncoderOptions::of reads them).
  index_t history = 4;
  index_t cameras = 1;
  index_t proprio_dim = 0;
  bool use_future = true;
  conditioning::FutureConditionerOptions future{.frames = 16, .bins = 4, .cond_dim = 256, .layer_norm = true};
  index_t num_tasks = 1;
  index_t task_dim = 32;
  index_t obs_dim = 256;
  // The flow.
  index_t chunk = 8;       ///< H: points of a chunk, its start included (H - 1 actions streamed)
  index_t execute = 4;     ///< actions executed from a chunk before re-planning (1 .. H - 1)
  index_t arm_dim = 6;     ///< z-scored arm values per action; one gripper value follows
  SfpChunkSpace chunk_space = SfpChunkSpace::action;
  SfpFlowOptions flow{};   ///< sigma0, k (the paper's authors' 0.4, 10)
  SfpVelocityNet velocity_net = SfpVelocityNet::mlp;
  std::vector<index_t> velocity_hidden{256, 256, 256};  ///< mlp: FlowVelocityMLP widths
  std::vector<index_t> unet_down_dims{64, 128};         ///< unet: channels per level
  index_t unet_kernel_size = 5;                         ///< unet: odd conv kernel
  index_t unet_groups = 8;                              ///< unet: GroupNorm groups
  index_t time_dim = 32;        ///< sinusoidal embedding of lambda
  double time_scale = 100.0;    ///< lambda in [0, 1] is scaled by this before the sinusoid
  std::vector<index_t> gripper_hidden{256};  ///< the gripper head's hidden widths (ReLU)
  FlowIntegrator integrator = FlowIntegrator::euler;
  index_t steps_per_point = 1;  ///< integration steps between two chunk points
};

/// The paper's authors' SFP (REFERENCES.md): sigma0 = 0.4, k = 10, chunks of 8. The paper does
/// not say how much of a chunk runs before re-planning; 4 of its 7 actions is this library's
/// choice, about half as in the SFP authors' 8 of 16.
inline SfpPolicyOptions sfp_fec_options() {
  SfpPolicyOptions o;
  o.flow = {.sigma0 = 0.4, .k = 10.0};
  o.chunk = 8;
  o.execute = 4;
  return o;
}

/// The SFP authors' robot configuration (REFERENCES.md): sigma0 = 0.2, k = 0, horizon 16,
/// executing 8.
inline SfpPolicyOptions sfp_authors_options() {
  SfpPolicyOptions o;
  o.flow = {.sigma0 = 0.2, .k = 0.0};
  o.chunk = 16;
  o.execute = 8;
  return o;
}

struct SfpLossOptions {
  double gripper_weight = 0.25;  ///< BCE on the gripper, relative to the flow MSE (BC's weight)
};

template <std::floating_point T = float>
struct SfpLoss {
  Var<T> total;
  double flow = 0, gripper = 0;
};

template <class Encoder, std::floating_point T = float>
  requires encoders::FrameEncoder<Encoder, T>
class SfpPolicy : public nn::Module {
 public:
  using Options = SfpPolicyOptions;

  SfpPolicy(Encoder encoder, const Options& opt, Generator& gen) : options_(opt), encoder_(std::move(encoder)) {
    constexpr const char* call = "SfpPolicy()";
    detail::check_sfp_options(opt.flow, call);
    FEC_CHECK(opt.chunk >= 2, ValueError, call, ": a chunk needs at least 2 points (its start and one action), got ",
              opt.chunk);
    check_stream(opt.execute, opt.steps_per_point, call);
    FEC_CHECK(opt.arm_dim >= 1, ValueError, call, ": arm_dim must be >= 1, got ", opt.arm_dim);
    for (index_t w : opt.gripper_hidden)
      FEC_CHECK(w >= 1, ValueError, call, ": gripper_hidden widths must be >= 1, got ", w);
    obs_ = ObservationEncoder<T>(encoder_.embedding_dim(), ObservationEncoderOptions::of(opt), gen, "SfpPolicy");
    if (opt.velocity_net == SfpVelocityNet::mlp) {
      mlp_ = FlowVelocityMLP<T>({.dim = opt.arm_dim,
                                 .context_dim = obs_.context_dim(),
                                 .hidden = opt.velocity_hidden,
                                 .time_dim = opt.time_dim,
                                 .time_scale = opt.time_scale},
                                gen);
    } else {
      unet_ = FlowVelocityUNet1D<T>({.dim = opt.arm_dim,
                                     .length = 1,
                                     .context_dim = obs_.context_dim(),
                                     .down_dims = opt.unet_down_dims,
                                     .kernel_size = opt.unet_kernel_size,
                                     .groups = opt.unet_groups,
                                     .time_dim = opt.time_dim,
                                     .time_scale = opt.time_scale,
                                     .resample = FlowUNetResample::linear},
                                    gen);
    }
    index_t in = obs_.context_dim();
    for (index_t w : opt.gripper_hidden) {
      gripper_.emplace_back(nn::LinearOptions{.in = in, .out = w}, gen);
      in = w;
    }
    gripper_.emplace_back(nn::LinearOptions{.in = in, .out = opt.chunk - 1}, gen);
    scaler_ = ActionScaler<T>(opt.arm_dim, "SfpPolicy");
    stream_ = FlowStream<T>({.dim = opt.arm_dim, .chunk = opt.chunk, .steps_per_point = opt.steps_per_point,
                             .method = opt.integrator});
  }

  const Options& options() const { return options_; }
  Encoder& encoder() { return encoder_; }
  const Encoder& encoder() const { return encoder_; }
  index_t embedding_dim() const { return encoder_.embedding_dim(); }
  index_t cond_dim() const { return obs_.cond_dim(); }
  index_t context_dim() const { return obs_.context_dim(); }
  /// arm_dim + 1: the size of one executed action.
  index_t action_dim() const { return options_.arm_dim + 1; }

  /// Frame embeddings: frames [M, C, H, W] in [0, 1] -> [M, d_e].
  Var<T> embed(const Var<T>& frames) { return encoder_.forward(frames); }
  /// g from future-frame embeddings [N, T, d_e] (or a source sequence and a transform).
  Var<T> future(const Var<T>& embeddings) const { return obs_.future(embeddings); }
  Var<T> future(const Var<T>& source, const conditioning::FutureTransform& transform) const {
    return obs_.future(source, transform);
  }

  /// The conditioning context [N, context_dim()] (checks the input, NaNs included).
  Var<T> context(const BCInput<T>& in) const { return obs_.forward(in); }
  /// v_theta(a, lambda | context): a [N, arm_dim] z-scored, lambda [N, 1] -> [N, arm_dim].
  Var<T> velocity(const Var<T>& a, const Tensor<T>& lambda, const Var<T>& context) const {
    return options_.velocity_net == SfpVelocityNet::mlp ? mlp_.forward(a, lambda, context)
                                                         : unet_.forward(a, lambda, context);
  }
  /// Gripper logits [N, H - 1] of the chunk's actions (> 0: open).
  Var<T> gripper_logits(const Var<T>& context) const {
    Var<T> h = context;
    for (std::size_t i = 0; i + 1 < gripper_.size(); ++i) h = relu(gripper_[i](h));
    return gripper_.back()(h);
  }

  void set_action_statistics(std::span<const T> mean, std::span<const T> std) { scaler_.set(mean, std); }
  const Tensor<T>& action_mean() const { return scaler_.mean(); }
  const Tensor<T>& action_std() const { return scaler_.std(); }

  /// The flow chunks [N, H, arm_dim] (in `chunk_space`) and gripper targets [N, H - 1] of a batch:
  /// `previous` [N, arm_dim + 1] (a_{t-1}) and `actions` [N, >= H - 1, arm_dim + 1] (a_t ..).
  std::pair<Tensor<T>, Tensor<T>> chunk_targets(const Tensor<T>& previous, const Tensor<T>& actions) const {
    constexpr const char* call = "SfpPolicy::chunk_targets()";
    const index_t h = options_.chunk, a = options_.arm_dim;
    FEC_CHECK(actions.defined() && actions.dim() == 3 && actions.size(1) >= h - 1 && actions.size(2) == a + 1,
              ShapeError, call, ": expected actions [N, >= ", h - 1, ", ", a + 1, "], got ",
              actions.defined() ? to_string(actions.shape()) : std::string("none"));
    const index_t n = actions.size(0), stored = actions.size(1);
    FEC_CHECK(previous.defined() && previous.shape() == Shape({n, a + 1}), ShapeError, call,
              ": expected previous actions [", n, ", ", a + 1, "], got ",
              previous.defined() ? to_string(previous.shape()) : std::string("none"));
    Tensor<T> chunks = Tensor<T>::empty({n, h, a}), grip = Tensor<T>::empty({n, h - 1});
    const T* sd = scaler_.std().data();
    for (index_t r = 0; r < n; ++r) {
      T* c = chunks.data() + r * h * a;
      const T* act = actions.data() + r * stored * (a + 1);
      if (options_.chunk_space == SfpChunkSpace::action) {
        scaler_.normalize_into(previous.data() + r * (a + 1), 1, c, nullptr);
        scaler_.normalize_into(act, h - 1, c + a, grip.data() + r * (h - 1));
      } else {
        std::fill_n(c, a, T(0));
        for (index_t i = 1; i < h; ++i)
          for (index_t j = 0; j < a; ++j) c[i * a + j] = c[(i - 1) * a + j] + act[(i - 1) * (a + 1) + j] / sd[j];
        for (index_t i = 0; i + 1 < h; ++i) grip.data()[r * (h - 1) + i] = act[i * (a + 1) + a] >= 0 ? T(1) : T(0);
      }
    }
    return {std::move(chunks), std::move(grip)};
  }

  /// The training loss on one batch: the stabilised flow-matching MSE with (eps, lambda) drawn
  /// from `gen`, plus the weighted gripper BCE. Targets as chunk_targets() takes them.
  SfpLoss<T> loss(const BCInput<T>& in, const Tensor<T>& previous, const Tensor<T>& actions, Generator& gen,
                  const SfpLossOptions& lo = {}) const {
    auto [chunks, grip_t] = chunk_targets(previous, actions);
    const Var<T> ctx = context(in);
    FEC_CHECK(ctx.size(0) == chunks.size(0), ShapeError, "SfpPolicy::loss(): ", ctx.size(0), " inputs for ",
              chunks.size(0), " targets");
    const FlowTarget<T> target = sfp_flow_target(chunks, gen, options_.flow);
    const Var<T> flow_l = mse_loss(velocity(Var<T>(target.x), target.t, ctx), Var<T>(target.velocity));
    const Var<T> grip_l = binary_cross_entropy_with_logits(gripper_logits(ctx), Var<T>(grip_t));
    SfpLoss<T> r;
    r.total = flow_l + grip_l * T(lo.gripper_weight);
    r.flow = flow_l.item();
    r.gripper = grip_l.item();
    return r;
  }

  // ---- Streaming control ----

  /// Forgets the chunk in progress: the next next_action() plans, starting from the rest action
  /// (all zeros). Call at the start of every episode.
  void reset_stream() {
    ensure_stream_buffers();
    std::fill(last_.begin(), last_.end(), T(0));
    scaler_.normalize_into(last_.data(), 1, last_z_.data(), nullptr);
    planned_ = false;
  }
  /// As reset_stream(), starting from `action` (arm_dim + 1 raw values) instead of the rest.
  void reset_stream(std::span<const T> action) {
    FEC_CHECK(static_cast<index_t>(action.size()) == action_dim(), ShapeError, "SfpPolicy::reset_stream(): expected ",
              action_dim(), " values, got ", action.size());
    for (std::size_t i = 0; i < action.size(); ++i)
      FEC_CHECK(std::isfinite(action[i]), ValueError, "SfpPolicy::reset_stream(): value ", i, " is ", action[i]);
    ensure_stream_buffers();
    std::copy(action.begin(), action.end(), last_.begin());
    scaler_.normalize_into(last_.data(), 1, last_z_.data(), nullptr);
    planned_ = false;
  }
  /// Changes how the policy streams (none of it is learned): the actions executed per chunk,
  /// the integrator and its steps per chunk point. The chunk in progress is dropped.
  void set_streaming(index_t execute, FlowIntegrator method, index_t steps_per_point) {
    check_stream(execute, steps_per_point, "SfpPolicy::set_streaming()");
    options_.execute = execute;
    options_.integrator = method;
    options_.steps_per_point = steps_per_point;
    stream_ = FlowStream<T>({.dim = options_.arm_dim, .chunk = options_.chunk, .steps_per_point = steps_per_point,
                             .method = method});
    planned_ = false;
  }

  /// Whether the next next_action() re-plans (and so reads its observation).
  bool replans() const { return !planned_ || executed_ >= options_.execute; }

  /// The next action (arm_dim + 1 raw values, valid until the next call) for one observation
  /// (batch 1). The observation is checked at every call and read at a re-plan; `gen` draws the
  /// start noise of each chunk. Runs without gradients.
  std::span<const T> next_action(const BCInput<T>& in, Generator& gen) {
    NoGradGuard no_grad;
    FEC_CHECK(in.frames.defined() && in.frames.size(0) == 1, ShapeError,
              "SfpPolicy::next_action(): expects one observation (batch 1), got ",
              in.frames.defined() ? to_string(in.frames.shape()) : std::string("none"));
    if (last_.empty()) reset_stream();
    const index_t a = options_.arm_dim;
    if (!replans()) {
      obs_.check_input(in);  // read at re-plans only, checked at every call
    } else {
      const Var<T> ctx = context(in);  // checks the input
      ctx_.copy_(ctx.value());
      grip_.copy_(gripper_logits(Var<T>(ctx_)).value());
      const bool from_action = options_.chunk_space == SfpChunkSpace::action;
      for (index_t j = 0; j < a; ++j) {
        if (!from_action) point_[j] = T(0);  // the current pose
        start_[j] = static_cast<T>((from_action ? last_z_[j] : T(0)) + options_.flow.sigma0 * gen.normal());
      }
      stream_.begin(start_);
      executed_ = 0;
      planned_ = true;
    }
    auto v = [this](std::span<const T> x, double t, std::span<T> out) {
      std::copy(x.begin(), x.end(), x1_.data());
      t1_.data()[0] = static_cast<T>(t);
      const Tensor<T> r = velocity(Var<T>(x1_), t1_, Var<T>(ctx_)).value();
      std::copy_n(r.data(), out.size(), out.data());
    };
    const T* grip = grip_.data() + stream_.position();  // the logit of the point about to be streamed
    if (options_.chunk_space == SfpChunkSpace::action) {
      stream_.next(v, std::span<T>(last_z_));
      scaler_.raw_into(last_z_.data(), grip, 1, last_.data());
    } else {
      stream_.next(v, std::span<T>(start_));  // start_ now holds the new point
      const T* sd = scaler_.std().data();
      for (index_t j = 0; j < a; ++j) {
        last_[j] = (start_[j] - point_[j]) * sd[j];
        point_[j] = start_[j];
      }
      last_[a] = *grip >= 0 ? T(1) : T(-1);  // last_z_ is the action space's start; not needed here
    }
    ++executed_;
    return last_;
  }

  void visit(nn::Visitor<T>& v) {
    v.module("encoder", encoder_);
    obs_.visit(v);  // future, obs_in, obs_norm, task
    if (options_.velocity_net == SfpVelocityNet::mlp) v.module("velocity", mlp_);
    else v.module("velocity", unet_);
    for (std::size_t i = 0; i < gripper_.size(); ++i) v.module("gripper." + std::to_string(i), gripper_[i]);
    scaler_.visit(v);  // action_mean, action_std
  }

 private:
  void check_stream(index_t execute, index_t steps_per_point, const char* call) const {
    FEC_CHECK(execute >= 1 && execute <= options_.chunk - 1, ValueError, call, ": execute must be in 1 .. ",
              options_.chunk - 1, " (the chunk of ", options_.chunk, " points streams ", options_.chunk - 1,
              " actions), got ", execute);
    FEC_CHECK(steps_per_point >= 1, ValueError, call, ": steps_per_point must be >= 1, got ", steps_per_point);
  }

  void ensure_stream_buffers() {
    if (!last_.empty()) return;
    const index_t a = options_.arm_dim;
    last_.assign(static_cast<std::size_t>(a + 1), T(0));
    last_z_.assign(static_cast<std::size_t>(a), T(0));
    start_.assign(static_cast<std::size_t>(a), T(0));
    point_.assign(static_cast<std::size_t>(a), T(0));
    ctx_ = Tensor<T>::zeros({1, obs_.context_dim()});
    grip_ = Tensor<T>::zeros({1, options_.chunk - 1});
    x1_ = Tensor<T>::zeros({1, a});
    t1_ = Tensor<T>::zeros({1, 1});
  }

  Options options_;
  Encoder encoder_;
  ObservationEncoder<T> obs_;
  FlowVelocityMLP<T> mlp_;       // the one velocity_net names is built
  FlowVelocityUNet1D<T> unet_;
  std::vector<nn::Linear<T>> gripper_;
  ActionScaler<T> scaler_;
  // Streaming state (not part of the state dict).
  FlowStream<T> stream_{FlowStreamOptions{}};
  std::vector<T> last_, last_z_, start_;  // last action raw and z-scored; the chunk's start
  std::vector<T> point_;                  // displacement: the last streamed point (0 at a re-plan)
  Tensor<T> ctx_, grip_, x1_, t1_;
  index_t executed_ = 0;
  bool planned_ = false;
};

}  // namespace fec::policy

// kitchen/bc.hpp: the kitchen's side of behaviour cloning (fec/policy/bc.hpp): demonstrations
// as policy::BCDemo, the robot's proprioception, and closed-loop evaluation of a BCPolicy under
// the paper's future conditions.
//
// Proprioception (8 values): end-effector x, y, z, roll, pitch, yaw, gripper opening and the
// closed flag; the robot's own state, never the objects'.
//
// Evaluation of one episode on `seed` (run_bc_episode): the policy acts from the static camera
// (K frames, the first repeated before the episode starts) and its proprioception, with the
// future clip chosen by the condition:
//   gt_future     the expert's demonstration recorded from the same seed (an oracle, as in
//                 the paper's GTFuture), indexed as in training: at control step t the frames
//                 rint(linspace(t+1, L, T)) of the L-step demonstration (t clamped to L-1)
//   wrong_future  the same indexing into a demonstration of another task (`wrong_task`)
//   no_future     a NoFuture policy (use_future = false) takes no clip; a future-conditioned
//                 policy gets the null future, its current frame repeated T times
// A temporal perturbation (BCEvalOptions::transform, conditioning/future_transforms.hpp) reads
// transform_source_frames() frames the same way and maps them to the T the policy sees (the
// identity reads exactly the T frames above).
// The policy executes the first action of its chunk at every step. The episode ends at the
// first success, an invalid step or the 200-step timeout (KitchenEnv).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <string>
#include <vector>

#include "fec/conditioning/future_condition.hpp"
#include "fec/conditioning/future_transforms.hpp"
#include "fec/encoders/conv_encoder.hpp"
#include "fec/policy/bc_trainer.hpp"
#include "kitchen/dataset.hpp"

namespace fec::kitchen {

inline constexpr index_t kProprioDim = 8;

/// The robot's proprioception in `s` (see the file comment).
inline void proprio_into(const SceneState& s, float* out) {
  const EndEffector& e = s.ee;
  const double v[kProprioDim] = {e.position.x(), e.position.y(), e.position.z(), e.orientation.x(),
                                 e.orientation.y(), e.orientation.z(), e.opening, e.closed ? 1.0 : 0.0};
  for (index_t i = 0; i < kProprioDim; ++i) out[i] = static_cast<float>(v[i]);
}

/// An 8-bit RGB image as a [3, H, W] float tensor in [0, 1], written into `out` + offset.
inline void frame_into(const Image& img, float* out) {
  const std::size_t plane = static_cast<std::size_t>(img.width) * img.height;
  for (std::size_t p = 0; p < plane; ++p)
    for (std::size_t c = 0; c < 3; ++c) out[c * plane + p] = img.rgb[p * 3 + c] / 255.0f;
}

/// Frames [n, 1, 3, H, W] of a list of images (one camera).
inline Tensor<float> frames_tensor(const std::vector<Image>& frames) {
  FEC_CHECK(!frames.empty(), ValueError, "frames_tensor(): no frames");
  const index_t h = frames[0].height, w = frames[0].width, n = static_cast<index_t>(frames.size());
  Tensor<float> t = Tensor<float>::empty({n, 1, 3, h, w});
  for (index_t i = 0; i < n; ++i) {
    FEC_CHECK(frames[i].width == w && frames[i].height == h, ShapeError, "frames_tensor(): frame ", i, " is ",
              frames[i].width, "x", frames[i].height, ", frame 0 is ", w, "x", h);
    frame_into(frames[i], t.data() + i * 3 * h * w);
  }
  return t;
}

/// One recorded episode as a BC demonstration of task id `task_id` (static camera only).
inline policy::BCDemo<float> to_bc_demo(const Episode& ep, index_t task_id) {
  FEC_CHECK(ep.steps() >= 1 && ep.frames.size() == ep.states.size(), ValueError, "to_bc_demo(): the episode of task ",
            task_name(ep.task), " seed ", ep.seed, " has ", ep.steps(), " actions and ", ep.frames.size(), " frames for ",
            ep.states.size(), " states");
  policy::BCDemo<float> d;
  d.frames = frames_tensor(ep.frames);
  const index_t n = static_cast<index_t>(ep.states.size());
  d.proprio = Tensor<float>::empty({n, kProprioDim});
  for (index_t i = 0; i < n; ++i) proprio_into(ep.states[i], d.proprio.data() + i * kProprioDim);
  d.actions = Tensor<float>::empty({n - 1, kActionDim});
  for (index_t t = 0; t + 1 < n; ++t)
    for (index_t j = 0; j < kActionDim; ++j) d.actions.data()[t * kActionDim + j] = static_cast<float>(ep.actions[t][j]);
  d.task = task_id;
  return d;
}

/// The BC policy the kitchen programs train (kitchen_bc) and fine-tune (kitchen_bcrl): a frozen
/// ConvEncoder (16 -> 32 -> 64 -> 64 channels at 64x64, 4x4 pooling grid, d_e = 128) with its
/// random initial weights, K = 4 steps of the static camera and proprioception, T = 16, B = 4,
/// d_g = 256 with LayerNorm, 512-512 trunk, chunks of 8.
using KitchenBCPolicy = policy::BCPolicy<encoders::ConvEncoder<float>>;

inline KitchenBCPolicy make_kitchen_bc_policy(index_t num_tasks, bool use_future, std::uint64_t seed) {
  Generator gen(seed);
  encoders::ConvEncoder<float> encoder(
      {.in_channels = 3, .width = 16, .depth = 4, .max_width = 64, .embedding_dim = 128, .groups = 4, .pool_size = 4},
      gen);
  policy::BCPolicyOptions po;
  po.history = 4;
  po.proprio_dim = kProprioDim;
  po.use_future = use_future;
  po.future = {.frames = 16, .bins = 4, .cond_dim = 256, .layer_norm = true};
  po.num_tasks = num_tasks;
  KitchenBCPolicy policy(std::move(encoder), po, gen);
  nn::set_requires_grad<float>(policy.encoder(), false);
  return policy;
}

/// What one closed-loop episode did.
struct BCEpisodeResult {
  bool success = false;
  bool invalid = false;
  bool diverged = false;  ///< SFP: the flow produced a non-finite action (the episode ends, failed)
  int steps = 0;
};

struct BCEvalOptions {
  int max_steps = 200;
  RecordOptions record{};  ///< how the future's demonstration is recorded (frame size must match)
  /// The temporal perturbation of the future clip (the robustness protocol); not applied to
  /// no_future's null clip.
  conditioning::FutureTransform transform = conditioning::Identity{};
};

/// What the BC policy computed at one control step, for the executed action and for the
/// residual actor of BC+RL: the features, g (empty for a NoFuture model) and the base action.
struct BCDecision {
  Tensor<float> features;  ///< [1, F]
  Tensor<float> g;         ///< [1, d_g], undefined for a NoFuture model
  Tensor<float> action;    ///< [1, 7]: the chunk's first action
};

/// What a future-conditioned controller (policy::BCPolicy or policy::SfpPolicy: 1 camera, the
/// kitchen's proprioception, 7-D actions) is given in a kitchen episode: keeps its K-step
/// history, encodes each new frame once and reads the future clip for the condition (see the
/// file comment). `owner` names the controller in messages.
template <class Policy>
class KitchenObserver {
 public:
  KitchenObserver(Policy& policy, index_t task_id, const char* owner) : policy_(&policy), owner_(owner), task_ids_{task_id} {
    const auto& po = policy.options();
    FEC_CHECK(po.cameras == 1 && po.proprio_dim == kProprioDim && policy.action_dim() == kActionDim, ShapeError, owner,
              "(): the kitchen gives 1 camera, ", kProprioDim, " proprioception values and takes ", kActionDim,
              "-D actions; the policy has ", po.cameras, " cameras, ", po.proprio_dim, " and ", policy.action_dim());
    FEC_CHECK(task_id >= 0 && task_id < po.num_tasks, ValueError, owner, "(): task id ", task_id,
              " is outside the policy's 0..", po.num_tasks - 1);
  }

  Policy& policy() { return *policy_; }

  /// Starts an episode at its first observation. `future_source` is the demonstration the
  /// future is read from (not used for no_future); its frames must have the observation's size.
  /// `transform` perturbs the future clip (see the file comment).
  void begin(const KitchenObservation& first, conditioning::FutureCondition condition, const Episode* future_source,
             const conditioning::FutureTransform& transform = conditioning::Identity{}) {
    using conditioning::FutureCondition;
    const auto& po = policy_->options();
    condition_ = condition;
    if (po.use_future) {
      source_frames_ = conditioning::transform_source_frames(transform, po.future.frames);
      pick_ = conditioning::transform_indices(transform, source_frames_, po.future.frames);  // checks the transform
    }
    const bool reads_source = po.use_future && condition != FutureCondition::no_future;
    FEC_CHECK(!reads_source || future_source != nullptr, ValueError, owner_, "::begin(): ",
              conditioning::to_string(condition), " needs a demonstration to read the future from");
    NoGradGuard no_grad;
    const index_t k = po.history, d_e = policy_->embedding_dim(), h = first.rgb.height, w = first.rgb.width;
    if (!frame_.defined() || frame_.size(2) != h || frame_.size(3) != w) frame_ = Tensor<float>::empty({1, 3, h, w});
    hist_ = Tensor<float>::empty({1, k, 1, d_e});
    prop_ = Tensor<float>::empty({1, k, kProprioDim});
    if (po.use_future) clip_ = Tensor<float>::empty({1, po.future.frames, d_e});
    future_steps_ = 0;
    if (reads_source) {
      FEC_CHECK(!future_source->frames.empty() && future_source->frames[0].width == w && future_source->frames[0].height == h,
                ShapeError, owner_, "::begin(): the future's frames are ",
                future_source->frames.empty() ? 0 : future_source->frames[0].width, "x",
                future_source->frames.empty() ? 0 : future_source->frames[0].height, ", the camera's ", w, "x", h);
      const index_t n = static_cast<index_t>(future_source->frames.size());
      future_emb_ = policy_->embed(Var<float>(frames_tensor(future_source->frames).reshape({n, 3, h, w}))).value();
      future_steps_ = future_source->steps();
    }
    push(first, true);
  }

  /// Adds the observation after a step to the history.
  void observe(const KitchenObservation& o) { push(o, false); }

  /// The policy's input at control step `step` of the episode (computed without gradients).
  policy::BCInput<float> input(int step) {
    using conditioning::FutureCondition;
    NoGradGuard no_grad;
    const auto& po = policy_->options();
    Var<float> g;
    if (po.use_future) {
      const index_t frames_t = po.future.frames, d_e = policy_->embedding_dim();
      if (condition_ == FutureCondition::no_future) {
        for (index_t i = 0; i < frames_t; ++i) std::copy_n(current_.data(), d_e, clip_.data() + i * d_e);
      } else {
        const index_t t = std::min<index_t>(step, future_steps_ - 1);
        const auto idx = policy::BCDataset<float>::future_indices(t, future_steps_, source_frames_);
        for (index_t i = 0; i < frames_t; ++i)
          std::copy_n(future_emb_.data() + idx[pick_[i]] * d_e, d_e, clip_.data() + i * d_e);
      }
      g = policy_->future(Var<float>(clip_));
    }
    return {Var<float>(hist_), Var<float>(prop_), g, task_ids_};
  }

 private:
  void push(const KitchenObservation& o, bool first) {
    NoGradGuard no_grad;
    const index_t k = policy_->options().history, d_e = policy_->embedding_dim();
    frame_into(o.rgb, frame_.data());
    current_ = policy_->embed(Var<float>(frame_)).value();
    float p[kProprioDim];
    proprio_into(o.state, p);
    // Shift the history left by one step (or fill it with the first observation).
    for (index_t j = 0; j < k; ++j) {
      float* dst_e = hist_.data() + j * d_e;
      float* dst_p = prop_.data() + j * kProprioDim;
      if (first || j == k - 1) {
        std::copy_n(current_.data(), d_e, dst_e);
        std::copy_n(p, kProprioDim, dst_p);
      } else {
        std::copy_n(dst_e + d_e, d_e, dst_e);
        std::copy_n(dst_p + kProprioDim, kProprioDim, dst_p);
      }
    }
  }

  Policy* policy_;
  const char* owner_;
  std::vector<index_t> task_ids_;
  conditioning::FutureCondition condition_ = conditioning::FutureCondition::gt_future;
  index_t source_frames_ = 0;
  std::vector<index_t> pick_;  ///< transform_indices() of begin()'s transform
  Tensor<float> frame_, current_, hist_, prop_, clip_, future_emb_;
  index_t future_steps_ = 0;
};

/// Drives a policy::BCPolicy through a kitchen episode (KitchenObserver) and runs it without
/// gradients: the executed action is the first of its chunk.
template <class Policy>
class BCController {
 public:
  BCController(Policy& policy, index_t task_id) : observer_(policy, task_id, "BCController") {}

  /// Starts an episode (KitchenObserver::begin).
  void begin(const KitchenObservation& first, conditioning::FutureCondition condition, const Episode* future_source,
             const conditioning::FutureTransform& transform = conditioning::Identity{}) {
    observer_.begin(first, condition, future_source, transform);
  }
  /// Adds the observation after a step to the history.
  void observe(const KitchenObservation& o) { observer_.observe(o); }

  /// The policy's decision at control step `step` of the episode.
  const BCDecision& decide(int step) {
    NoGradGuard no_grad;
    const policy::BCInput<float> in = observer_.input(step);
    Policy& policy = observer_.policy();
    const auto out = policy.forward(in);
    decision_.features = out.features.value();
    decision_.g = in.g.defined() ? in.g.value() : Tensor<float>();
    decision_.action = policy.act(out);
    return decision_;
  }

  const BCDecision& last_decision() const { return decision_; }

 private:
  KitchenObserver<Policy> observer_;
  BCDecision decision_;
};

namespace detail {

/// The rendered environment an evaluation episode of `task` runs in.
inline KitchenEnv evaluation_env(TaskId task, const BCEvalOptions& opt) {
  return KitchenEnv({.task = std::string(task_name(task)), .max_steps = opt.max_steps, .render = true,
                     .width = opt.record.width, .height = opt.record.height});
}

/// Steps `env` (already reset) with the kActionDim values `act(step)` points to until the
/// episode ends, handing each new observation to `observe`. `act` returning nullptr ends the
/// episode as a failure flagged `diverged`.
template <class Act, class Observe>
BCEpisodeResult play_episode(KitchenEnv& env, Act&& act, Observe&& observe) {
  BCEpisodeResult result;
  while (true) {
    const float* a = act(env.steps());
    if (a == nullptr) {
      result.diverged = true;
      return result;
    }
    double action[kActionDim];
    for (index_t j = 0; j < kActionDim; ++j) action[j] = a[j];
    const auto& r = env.step(action);
    result.steps = env.steps();
    if (r.done()) {
      result.success = r.success;
      result.invalid = r.invalid;
      return result;
    }
    observe(r.observation);
  }
}

}  // namespace detail

/// Runs `policy` for one episode of `task` from `seed` under `condition` (see the file comment)
/// and reports how it ended.
template <class Policy>
BCEpisodeResult run_bc_episode(Policy& policy, TaskId task, index_t task_id, std::uint64_t seed,
                               conditioning::FutureCondition condition, const Episode* future_source,
                               const BCEvalOptions& opt = {}) {
  BCController<Policy> controller(policy, task_id);
  KitchenEnv env = detail::evaluation_env(task, opt);
  controller.begin(env.reset(seed), condition, future_source, opt.transform);
  return detail::play_episode(
      env, [&](int step) { return controller.decide(step).action.data(); },
      [&](const KitchenObservation& o) { controller.observe(o); });
}

/// A future video that is not a recorded demonstration (a generated GenFuture clip) as the
/// Episode KitchenObserver reads futures from: `clip` stretched to `steps` + 1 frames (frame j
/// is clip[rint(j (n - 1) / steps)]), so that it is indexed like a demonstration of `steps`
/// steps, with zero actions and no states.
inline Episode future_episode(const std::vector<Image>& clip, int steps, TaskId task = TaskId::open_drawer,
                              std::uint64_t seed = 0) {
  FEC_CHECK(!clip.empty() && steps >= 1, ValueError, "future_episode(): needs frames and steps >= 1, got ", clip.size(),
            " frames and ", steps, " steps");
  Episode ep;
  ep.task = task;
  ep.seed = seed;
  const double n = double(clip.size() - 1);
  for (int j = 0; j <= steps; ++j)
    ep.frames.push_back(clip[static_cast<std::size_t>(std::nearbyint(double(j) * n / double(steps)))]);
  ep.actions.assign(static_cast<std::size_t>(steps), Action{});
  return ep;
}

/// The non-empty items of a comma-separated list ("a,b,,c" -> a, b, c): the programs' flags.
inline std::vector<std::string> split_list(const std::string& list) {
  std::vector<std::string> out;
  std::size_t start = 0;
  while (start <= list.size()) {
    const std::size_t end = std::min(list.find(',', start), list.size());
    if (end > start) out.push_back(list.substr(start, end - start));
    start = end + 1;
  }
  return out;
}

/// Training seeds of kitchen_bc's demonstrations (task index t of its list, demonstration i)
/// and the held-out seeds it and kitchen_bcrl evaluate on; the two ranges never meet.
inline std::uint64_t bc_train_seed(index_t t, int i) { return 1000 * std::uint64_t(t) + std::uint64_t(i); }
inline std::uint64_t bc_eval_seed(index_t t, int i) { return 500000 + 1000 * std::uint64_t(t) + std::uint64_t(i); }

/// Records `demos` expert episodes of each task (seeds bc_train_seed) and adds the successful
/// ones to `data` as task ids 0..; returns how many the expert failed (not added).
template <class Policy>
int record_bc_demos(Policy& policy, policy::BCDataset<float>& data, const std::vector<TaskId>& tasks, int demos,
                    bool progress = true, const RecordOptions& rec = {}) {
  int failed = 0;
  for (std::size_t t = 0; t < tasks.size(); ++t) {
    ProgressBar bar("recording " + std::string(task_name(tasks[t])), demos, stderr, progress);
    for (int i = 0; i < demos; ++i) {
      const Episode ep = record_episode(tasks[t], bc_train_seed(static_cast<index_t>(t), i), rec);
      if (ep.succeeded()) data.add(policy, to_bc_demo(ep, static_cast<index_t>(t)));
      else ++failed;  // the expert's failures are not demonstrations
      bar.update(i + 1);
    }
    bar.finish();
  }
  return failed;
}

/// Successes on `episodes` held-out seeds (bc_eval_seed) per task (rows, in the order of
/// `tasks`, task id = index) and condition (columns) of the episodes `run(task, task_id, seed,
/// condition, future_source)` plays (a BCEpisodeResult). WrongFuture reads the next task's
/// demonstration from the same seed.
template <class RunEpisode>
std::vector<std::vector<int>> evaluate_episodes(const std::vector<TaskId>& tasks, int episodes,
                                                const std::vector<conditioning::FutureCondition>& conditions,
                                                bool progress, const RecordOptions& record, RunEpisode&& run) {
  using conditioning::FutureCondition;
  std::vector<std::vector<int>> wins(tasks.size(), std::vector<int>(conditions.size(), 0));
  for (std::size_t t = 0; t < tasks.size(); ++t) {
    ProgressBar bar("evaluating " + std::string(task_name(tasks[t])), episodes, stderr, progress);
    for (int i = 0; i < episodes; ++i) {
      const std::uint64_t s = bc_eval_seed(static_cast<index_t>(t), i);
      const Episode gt = record_episode(tasks[t], s, record);
      Episode wrong;
      for (FutureCondition c : conditions)
        if (c == FutureCondition::wrong_future && wrong.frames.empty())
          wrong = record_episode(tasks[(t + 1) % tasks.size()], s, record);
      for (std::size_t c = 0; c < conditions.size(); ++c) {
        const Episode* src = conditions[c] == FutureCondition::wrong_future ? &wrong : &gt;
        const BCEpisodeResult r = run(tasks[t], static_cast<index_t>(t), s, conditions[c], src);
        wins[t][c] += r.success;
      }
      bar.update(i + 1);
    }
    bar.finish();
  }
  return wins;
}

/// Successes of the BC `policy` (run_bc_episode) as evaluate_episodes() counts them.
template <class Policy>
std::vector<std::vector<int>> evaluate_bc(Policy& policy, const std::vector<TaskId>& tasks, int episodes,
                                         const std::vector<conditioning::FutureCondition>& conditions,
                                         bool progress = true, const BCEvalOptions& opt = {}) {
  return evaluate_episodes(tasks, episodes, conditions, progress, opt.record,
                           [&](TaskId task, index_t id, std::uint64_t seed, conditioning::FutureCondition c,
                               const Episode* src) { return run_bc_episode(policy, task, id, seed, c, src, opt); });
}

}  // namespace fec::kitchen

// fec/policy/observation_encoder.hpp: what the paper's controllers are conditioned on,
// written once for BC (policy/bc.hpp) and the streaming flow policy (policy/sfp.hpp):
//
//   frames o_{t-K+1..t} embeddings [N, K, cams, d_e] --+
//   proprioception      [N, K, p] ---------------------+-- Linear, LayerNorm, ReLU --> h_obs
//   g [N, d_g]  (from FutureHead over the future clip's embeddings; absent for NoFuture)
//   task id --Embedding--> c [N, d_c]
//   context = [h_obs, g, c]  [N, obs_dim + d_g + d_c]
//
// The policy that owns it visits its parts under its own names ("future", "obs_in",
// "obs_norm", "task": visit() adds no prefix), so a BC state dict reads as it always did.
#pragma once

#include <string>

#include "fec/conditioning/future_conditioner.hpp"
#include "fec/nn/embedding.hpp"
#include "fec/nn/linear.hpp"
#include "fec/nn/norm.hpp"
#include "fec/ops/pointwise.hpp"
#include "fec/ops/shape.hpp"

namespace fec::policy {

/// What a controller sees at one step: embeddings, not pixels. BC and SFP take the same.
template <std::floating_point T = float>
struct BCInput {
  Var<T> frames;              ///< [N, K, cameras, d_e] frame embeddings, oldest first
  Var<T> proprio;             ///< [N, K, proprio_dim]; undefined when proprio_dim = 0
  Var<T> g;                   ///< [N, d_g]; undefined for a NoFuture model
  std::vector<index_t> tasks; ///< N task ids
};

struct ObservationEncoderOptions {
  index_t history = 4;      ///< K observation steps (frames and proprioception)
  index_t cameras = 1;      ///< frames per observation step
  index_t proprio_dim = 0;  ///< proprioception values per step (0: none)
  bool use_future = true;   ///< false: a NoFuture model, with no g input at all
  conditioning::FutureConditionerOptions future{.frames = 16, .bins = 4, .cond_dim = 256, .layer_norm = true};
  index_t num_tasks = 1;    ///< task ids 0..num_tasks-1
  index_t task_dim = 32;    ///< d_c
  index_t obs_dim = 256;    ///< width of the observation-history encoding h_obs

  /// The observation fields of a policy's options (BCPolicyOptions, SfpPolicyOptions).
  template <class PolicyOptions>
  static ObservationEncoderOptions of(const PolicyOptions& o) {
    return {.history = o.history, .cameras = o.cameras, .proprio_dim = o.proprio_dim, .use_future = o.use_future,
            .future = o.future, .num_tasks = o.num_tasks, .task_dim = o.task_dim, .obs_dim = o.obs_dim};
  }
};

template <std::floating_point T = float>
class ObservationEncoder : public nn::Module {
 public:
  using Options = ObservationEncoderOptions;

  ObservationEncoder() = default;
  /// `embedding_dim` is d_e of the frame encoder; `owner` names the policy in messages.
  ObservationEncoder(index_t embedding_dim, const Options& opt, Generator& gen, const char* owner)
      : options_(opt), embedding_dim_(embedding_dim), owner_(owner) {
    FEC_CHECK(opt.history >= 1 && opt.cameras >= 1, ValueError, owner, "(): history and cameras must be >= 1, got ",
              opt.history, " and ", opt.cameras);
    FEC_CHECK(opt.proprio_dim >= 0, ValueError, owner, "(): proprio_dim must be >= 0, got ", opt.proprio_dim);
    FEC_CHECK(opt.num_tasks >= 1 && opt.task_dim >= 1, ValueError, owner,
              "(): num_tasks and task_dim must be >= 1, got ", opt.num_tasks, " and ", opt.task_dim);
    FEC_CHECK(opt.obs_dim >= 1, ValueError, owner, "(): obs_dim must be >= 1, got ", opt.obs_dim);
    if (opt.use_future) future_ = conditioning::FutureHead<T>(embedding_dim, opt.future, gen);
    obs_in_ = nn::Linear<T>({.in = opt.history * (opt.cameras * embedding_dim + opt.proprio_dim), .out = opt.obs_dim}, gen);
    obs_norm_ = nn::LayerNorm<T>(opt.obs_dim);
    task_ = nn::Embedding<T>({.num_embeddings = opt.num_tasks, .dim = opt.task_dim}, gen);
  }

  const Options& options() const { return options_; }
  /// d_g (0 for a NoFuture model).
  index_t cond_dim() const { return options_.use_future ? options_.future.cond_dim : 0; }
  /// The size of forward()'s context.
  index_t context_dim() const { return options_.obs_dim + cond_dim() + options_.task_dim; }

  /// g from future-frame embeddings [N, T, d_e] (or a source sequence and a transform).
  Var<T> future(const Var<T>& embeddings) const {
    FEC_CHECK(options_.use_future, Error, owner_, "::future(): this is a NoFuture model (use_future = false)");
    return future_(embeddings);
  }
  Var<T> future(const Var<T>& source, const conditioning::FutureTransform& transform) const {
    FEC_CHECK(options_.use_future, Error, owner_, "::future(): this is a NoFuture model (use_future = false)");
    return future_.forward(source, transform);
  }

  /// The context [N, context_dim()] of a checked input.
  Var<T> forward(const BCInput<T>& in) const {
    const index_t n = check_input(in);
    Var<T> obs = reshape(in.frames, {n, options_.history, options_.cameras * embedding_dim_});
    if (options_.proprio_dim > 0) obs = concat<T>({obs, in.proprio}, 2);
    const Var<T> h = relu(obs_norm_(obs_in_(flatten(obs, 1, 2))));
    const Var<T> c = task_.forward(in.tasks);
    return options_.use_future ? concat<T>({h, in.g, c}, 1) : concat<T>({h, c}, 1);
  }

  /// Checks `in` against the options (shapes, task ids, and that every value is finite) and
  /// returns N. Messages name the owning policy's forward(); nothing is allocated unless one fails.
  index_t check_input(const BCInput<T>& in) const {
    FEC_CHECK(in.frames.defined() && in.frames.dim() == 4 && in.frames.size(1) == options_.history &&
                  in.frames.size(2) == options_.cameras && in.frames.size(3) == embedding_dim_,
              ShapeError, owner_, "::forward(): expected frame embeddings [N, ", options_.history, ", ", options_.cameras, ", ",
              embedding_dim_, "], got ", in.frames.defined() ? to_string(in.frames.shape()) : std::string("none"));
    const index_t n = in.frames.size(0);
    if (options_.proprio_dim > 0) {
      FEC_CHECK(in.proprio.defined() && in.proprio.shape() == Shape({n, options_.history, options_.proprio_dim}),
                ShapeError, owner_, "::forward(): expected proprioception [", n, ", ", options_.history, ", ", options_.proprio_dim,
                "], got ", in.proprio.defined() ? to_string(in.proprio.shape()) : std::string("none"));
    } else {
      FEC_CHECK(!in.proprio.defined(), ShapeError, owner_, "::forward(): this policy takes no proprioception (proprio_dim = 0), got ",
                to_string(in.proprio.shape()));
    }
    if (options_.use_future) {
      FEC_CHECK(in.g.defined() && in.g.shape() == Shape({n, cond_dim()}), ShapeError, owner_, "::forward(): expected g [", n, ", ",
                cond_dim(), "], got ", in.g.defined() ? to_string(in.g.shape()) : std::string("none"));
    } else {
      FEC_CHECK(!in.g.defined(), ShapeError, owner_, "::forward(): this is a NoFuture model (use_future = false), got g ",
                to_string(in.g.shape()));
    }
    FEC_CHECK(static_cast<index_t>(in.tasks.size()) == n, ShapeError, owner_, "::forward(): expected ", n, " task ids, got ",
              in.tasks.size());
    for (index_t t : in.tasks)
      FEC_CHECK(t >= 0 && t < options_.num_tasks, ValueError, owner_, "::forward(): task id ", t, " is outside 0..",
                options_.num_tasks - 1);
    check_finite(in.frames, "frame embeddings");
    if (in.proprio.defined()) check_finite(in.proprio, "proprioception");
    if (in.g.defined()) check_finite(in.g, "g");
    return n;
  }

  /// Registers the parts under the owner's names, without a prefix of their own.
  void visit(nn::Visitor<T>& v) {
    if (options_.use_future) v.module("future", future_);
    v.module("obs_in", obs_in_);
    v.module("obs_norm", obs_norm_);
    v.module("task", task_);
  }

 private:
  void check_finite(const Var<T>& x, const char* what) const {
    const Tensor<T>& t = x.value();
    const T* p = t.data();
    for (index_t i = 0; i < t.numel(); ++i)
      FEC_CHECK(std::isfinite(p[i]), ValueError, owner_, "::forward(): ", what, " value ", i, " of ", to_string(t.shape()), " is ",
                p[i]);
  }

  Options options_;
  index_t embedding_dim_ = 0;
  const char* owner_ = "policy";
  conditioning::FutureHead<T> future_;
  nn::Linear<T> obs_in_;
  nn::LayerNorm<T> obs_norm_;
  nn::Embedding<T> task_;
};

}  // namespace fec::policy

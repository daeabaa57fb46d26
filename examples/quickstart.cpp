// fec_quickstart: Future-Experience Conditioning end to end on the CPU, in seconds.
//
// A point must move from where it is towards a goal it cannot see. Its observation is its
// position only, so without a future the best action is a guess. A short future clip — 16
// tiny frames of the point on its way — is encoded frame by frame (ConvEncoder), pooled into
// 4 temporal bins and projected to g (paper Sec. III-B); a policy MLP reads [observation, g].
// It trains with Adam on ground-truth futures and is then evaluated as in the paper's
// Table I: GTFuture (the true clip), NoFuture (a static clip of the first frame) and
// WrongFuture (the clip of another sample). The weights go to a safetensors file and come
// back bitwise.
//
//   fec_quickstart [--steps 300] [--seed 0] [--out quickstart.safetensors]
#include <CLI/CLI.hpp>
#include <chrono>
#include <cmath>
#include <cstdio>

#include "fec/conditioning/future_condition.hpp"
#include "fec/conditioning/future_conditioner.hpp"
#include "fec/encoders/conv_encoder.hpp"
#include "fec/fec.hpp"
#include "fec/io/tensor_file.hpp"
#include "fec/optim.hpp"

namespace {

using fec::Tensor;
using fec::Var;
using fec::index_t;
using Conditioner = fec::conditioning::FutureConditioner<fec::encoders::ConvEncoder<float>>;

constexpr index_t kFrames = 16, kSide = 12;

/// A batch: positions [N, 2], future clips [N, 16, 1, 12, 12] of the point moving to its
/// goal, and the target actions [N, 2] = half the way to the goal.
struct Batch {
  Tensor<float> obs, clips, actions;
};

Batch make_batch(index_t n, fec::Generator& gen) {
  Batch b{Tensor<float>::empty({n, 2}), Tensor<float>::zeros({n, kFrames, 1, kSide, kSide}),
          Tensor<float>::empty({n, 2})};
  for (index_t k = 0; k < n; ++k) {
    const double px = gen.uniform(-1, 1), py = gen.uniform(-1, 1), gx = gen.uniform(-1, 1), gy = gen.uniform(-1, 1);
    b.obs.at({k, 0}) = float(px);
    b.obs.at({k, 1}) = float(py);
    b.actions.at({k, 0}) = float(0.5 * (gx - px));
    b.actions.at({k, 1}) = float(0.5 * (gy - py));
    for (index_t i = 0; i < kFrames; ++i) {  // a Gaussian blob at the point's future position
      const double s = double(i + 1) / kFrames, x = px + s * (gx - px), y = py + s * (gy - py);
      const double cx = (x + 1) / 2 * (kSide - 1), cy = (y + 1) / 2 * (kSide - 1);
      for (index_t r = 0; r < kSide; ++r)
        for (index_t c = 0; c < kSide; ++c)
          b.clips.at({k, i, 0, r, c}) = float(std::exp(-((r - cy) * (r - cy) + (c - cx) * (c - cx)) / 2.0));
    }
  }
  return b;
}

/// pi(a | observation, g): an MLP on [observation, g].
class Policy : public fec::nn::Module {
 public:
  Policy(fec::Generator& gen)
      : conditioner_(fec::encoders::ConvEncoder<float>(
                         {.in_channels = 1, .width = 8, .depth = 2, .max_width = 16, .embedding_dim = 32, .groups = 4}, gen),
                     {.frames = kFrames, .bins = 4, .cond_dim = 32}, gen),
        fc1_({.in = 2 + 32, .out = 64}, gen),
        fc2_({.in = 64, .out = 64}, gen),
        out_({.in = 64, .out = 2}, gen) {}

  /// Actions for observations [N, 2] and per-frame future embeddings [N, 16, d_e].
  Var<float> act(const Var<float>& obs, const Var<float>& embeddings) {
    const Var<float> g = conditioner_.condition(embeddings);
    return out_(fec::relu(fc2_(fec::relu(fc1_(fec::concat<float>({obs, g}, 1))))));
  }
  Var<float> embed(const Tensor<float>& clips) { return conditioner_.embed(Var<float>(clips)); }

  void visit(fec::nn::Visitor<float>& v) {
    v.module("conditioner", conditioner_);
    v.module("fc1", fc1_);
    v.module("fc2", fc2_);
    v.module("out", out_);
  }

 private:
  Conditioner conditioner_;
  fec::nn::Linear<float> fc1_, fc2_, out_;
};

/// Mean squared action error of `policy` on `b` under a future condition.
double evaluate(Policy& policy, const Batch& b, fec::conditioning::FutureCondition condition) {
  fec::NoGradGuard no_grad;
  using fec::conditioning::FutureCondition;
  Var<float> e = policy.embed(b.clips);  // [N, 16, d_e]
  const index_t n = b.obs.size(0);
  if (condition == FutureCondition::no_future) {  // the null future: first frame, 16 times
    e = fec::index_select(e, 1, fec::conditioning::null_indices(kFrames, kFrames));
  } else if (condition == FutureCondition::wrong_future) {  // another sample's future
    std::vector<index_t> other(static_cast<std::size_t>(n));
    for (index_t k = 0; k < n; ++k) other[k] = (k + n / 2) % n;
    e = fec::index_select(e, 0, other);
  }
  return fec::mse_loss(policy.act(Var<float>(b.obs), e), Var<float>(b.actions)).item();
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"fec quickstart: train a future-conditioned policy end to end and evaluate it under three futures"};
  int steps = 300;
  std::uint64_t seed = 0;
  std::string out = "quickstart.safetensors";
  app.add_option("--steps", steps, "Adam steps (batch 32)")->check(CLI::Range(1, 100000));
  app.add_option("--seed", seed, "seed of the data and the initial weights");
  app.add_option("--out", out, "where the trained weights are written (safetensors)");
  CLI11_PARSE(app, argc, argv);
  try {
    using fec::conditioning::FutureCondition;
    fec::Generator gen(seed);
    Policy policy(gen);
    fec::optim::Adam<float> adam(fec::nn::parameters<float>(policy), {.lr = 3e-3});
    const Batch test = make_batch(256, gen);
    std::printf("fec quickstart: %ld parameters, %d steps of batch 32, seed %llu\n",
                static_cast<long>(fec::nn::num_parameters<float>(policy)), steps, static_cast<unsigned long long>(seed));
    const auto t0 = std::chrono::steady_clock::now();
    for (int step = 1; step <= steps; ++step) {
      const Batch b = make_batch(32, gen);
      adam.zero_grad();
      const Var<float> loss = fec::mse_loss(policy.act(Var<float>(b.obs), policy.embed(b.clips)), Var<float>(b.actions));
      loss.backward();
      fec::optim::clip_grad_norm_(adam.parameters(), 1.0);
      adam.step();
      if (step == 1 || step % 50 == 0 || step == steps)
        std::printf("  step %4d  train loss %.5f  test loss (GTFuture) %.5f\n", step, loss.item(),
                    evaluate(policy, test, FutureCondition::gt_future));
    }
    const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    std::printf("trained in %.1f s\n\nTest action MSE by future condition (lower is better):\n", secs);
    double results[3];
    int i = 0;
    for (FutureCondition c : {FutureCondition::gt_future, FutureCondition::no_future, FutureCondition::wrong_future}) {
      results[i] = evaluate(policy, test, c);
      std::printf("  %-12s %.5f\n", std::string(fec::conditioning::to_string(c)).c_str(), results[i++]);
    }

    fec::io::save_tensors(out, fec::nn::state_dict<float>(policy), {{"producer", "fec_quickstart"}});
    fec::Generator other(seed + 1);
    Policy reloaded(other);
    fec::nn::load_state_dict(reloaded, fec::io::load_tensors<float>(out));
    const bool same = evaluate(reloaded, test, FutureCondition::gt_future) == results[0];
    std::printf("\nweights written to %s and reloaded: %s\n", out.c_str(), same ? "identical predictions" : "MISMATCH");
    const bool future_helps = results[0] < 0.5 * results[1] && results[0] < 0.5 * results[2];
    std::printf("%s\n", future_helps ? "GTFuture beats NoFuture and WrongFuture: the policy uses the future."
                                     : "the future did not help (train longer: --steps)");
    return same && future_helps ? 0 : 1;
  } catch (const fec::Error& e) {
    std::fprintf(stderr, "fec_quickstart: %s\n", e.what());
    return 1;
  }
}

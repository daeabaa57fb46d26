// tests/io/checkpoint_test_model.hpp: the small model and training loop the state-dict and
// checkpoint tests share: Linear -> BatchNorm1d -> relu -> Dropout (own Generator) ->
// Linear, trained with AdamW (weight decay, amsgrad) + clip_grad_norm_ + a warm-up cosine
// lr schedule on batches drawn from a seeded data Generator.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "fec/core.hpp"
#include "fec/io/checkpoint.hpp"
#include "fec/nn/dropout.hpp"
#include "fec/nn/linear.hpp"
#include "fec/nn/module.hpp"
#include "fec/nn/norm.hpp"
#include "fec/optim.hpp"

namespace fec::io::test {

template <std::floating_point T>
struct Net : nn::Module {
  nn::Linear<T> fc1;
  nn::BatchNorm1d<T> bn;
  nn::Dropout<T> drop;
  nn::Linear<T> fc2;

  explicit Net(Generator& gen, index_t hidden = 24)
      : fc1({.in = 6, .out = hidden}, gen), bn({.num_features = hidden}), drop({.p = 0.2}, gen),
        fc2({.in = hidden, .out = 3}, gen) {}

  Var<T> forward(const Var<T>& x) { return fc2(drop(relu(bn(fc1(x))))); }

  void visit(nn::Visitor<T>& v) {
    v.module("fc1", fc1);
    v.module("bn", bn);
    v.module("drop", drop);
    v.module("fc2", fc2);
  }
};

/// Everything a training run owns; `seed` drives initialisation, dropout and data.
template <std::floating_point T>
struct Trainer {
  static constexpr index_t total_steps = 600;

  Generator init_gen;
  Net<T> net;
  optim::AdamW<T> opt;
  optim::WarmupCosineLR sched;
  Generator data;
  std::int64_t step = 0;

  explicit Trainer(std::uint64_t seed)
      : init_gen(seed),
        net(init_gen),
        opt(nn::parameters<T>(net), {.lr = 3e-3, .weight_decay = 0.05, .amsgrad = true}),
        sched(opt, {.warmup_steps = 40, .total_steps = total_steps, .min_lr = 1e-5}),
        data(seed + 1000) {}

  /// One optimisation step on a fresh batch. The batch takes 16 x 6 + 16 x 3 normals plus
  /// one more, an odd count, so Box-Muller's kept value is live at every other step.
  void train_step() {
    const Tensor<T> x = randn<T>({16, 6}, data);
    Tensor<T> y = randn<T>({16, 3}, data, 0.0, 0.1);
    const T shift = static_cast<T>(data.normal());
    for (index_t i = 0; i < 16; ++i)
      for (index_t j = 0; j < 3; ++j) y.at({i, j}) += std::sin(x.at({i, j}) + x.at({i, j + 3})) + shift;
    opt.zero_grad();
    Var<T> loss = mse_loss(net.forward(Var<T>(x)), Var<T>(y));
    loss.backward();
    optim::clip_grad_norm_(nn::parameters<T>(net), 0.5);
    opt.step();
    sched.step(opt);
    ++step;
  }
  void train(std::int64_t steps) {
    for (std::int64_t i = 0; i < steps; ++i) train_step();
  }

  Checkpoint<T> checkpoint(nlohmann::json metadata = nlohmann::json::object()) {
    return {.module = net,
            .optimizer = &opt,
            .scheduler = &sched,
            .generators = {{"data", &data}, {"dropout", &net.drop.generator()}},
            .step = step,
            .metadata = std::move(metadata)};
  }
  CheckpointTargets<T> targets() {
    return {.module = net, .optimizer = &opt, .scheduler = &sched,
            .generators = {{"data", &data}, {"dropout", &net.drop.generator()}}};
  }
  /// Loads a checkpoint of a run like this one, step included.
  void resume(const std::filesystem::path& path) { step = load_checkpoint<T>(path, targets()).step; }
};

}  // namespace fec::io::test

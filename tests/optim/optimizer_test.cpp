// Optimizer base: parameter groups, skipping parameters without gradients, construction
// errors, and the state dict: bitwise resume (also through a safetensors file, with a
// scheduler), and load_state_dict's errors leaving the state unchanged.
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>

#include "fec/core.hpp"
#include "fec/io/tensor_file.hpp"
#include "fec/nn/linear.hpp"
#include "optim_test_util.hpp"

namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)
using fec::Tensor;
using fec::Var;
using fec::optim::Adam;
using fec::optim::AdamW;
using fec::optim::OptimizerState;
using fec::optim::SGD;

template <class F>
std::string error_of(F&& f) {
  try {
    f();
  } catch (const fec::Error& e) {
    return e.what();
  }
  return "no error";
}

bool contains(const std::string& s, const std::string& part) { return s.find(part) != std::string::npos; }

bool same_state(const OptimizerState<float>& a, const OptimizerState<float>& b) {
  if (a.size() != b.size()) return false;
  for (const auto& [k, v] : a)
    if (!b.count(k) || !fec::bitwise_equal(v, b.at(k))) return false;
  return true;
}

TEST(Optimizer, GroupsTakeTheirOwnLrAndWeightDecayOrTheDefaults) {
  Var<float> a = fec::param(Tensor<float>::ones({2})), b = fec::param(Tensor<float>::ones({3})),
             c = fec::param(Tensor<float>::ones({1}));
  AdamW<float> opt({{.params = {a}, .lr = 2e-5}, {.params = {b, c}, .weight_decay = 0.0}},
                   {.lr = 1e-4, .weight_decay = 1e-4});
  ASSERT_EQ(opt.num_groups(), 2u);
  EXPECT_EQ(opt.lr(0), double(2e-5f));  // held at the optimizer's precision
  EXPECT_EQ(opt.lr(1), double(1e-4f));
  EXPECT_EQ(opt.weight_decay(0), double(1e-4f));
  EXPECT_EQ(opt.weight_decay(1), 0.0);
  EXPECT_EQ(opt.params(1).size(), 2u);
  EXPECT_EQ(opt.num_params(), 3u);
  EXPECT_EQ(opt.parameters()[2].node(), c.node());
  opt.set_lr(1, 0.5);
  EXPECT_EQ(opt.lr(1), 0.5);
  opt.set_lr(0.25);
  EXPECT_EQ(opt.lr(0), 0.25);
  EXPECT_EQ(opt.lr(1), 0.25);
  EXPECT_TRUE(contains(error_of([&] { opt.set_lr(2, 0.1); }), "AdamW::set_lr(): group 2 out of range"));
  EXPECT_TRUE(contains(error_of([&] { opt.set_lr(-1.0); }), "AdamW: invalid learning rate -1"));
  EXPECT_EQ(opt.lr(0), 0.25);  // a rejected set_lr changes nothing
}

TEST(Optimizer, GroupLrAppliesToItsParametersOnly) {
  Var<double> a = fec::param(Tensor<double>::zeros({1})), b = fec::param(Tensor<double>::zeros({1}));
  SGD<double> opt({{.params = {a}}, {.params = {b}, .lr = 0.01}}, {.lr = 1.0});
  a.mutable_grad() = Tensor<double>::ones({1});
  b.mutable_grad() = Tensor<double>::ones({1});
  opt.step();
  EXPECT_EQ(a.value()[0], -1.0);
  EXPECT_EQ(b.value()[0], -0.01);
}

TEST(Optimizer, ParametersWithoutGradientAreSkippedAndZeroGradDropsGradients) {
  Var<float> a = fec::param(Tensor<float>::ones({2})), b = fec::param(Tensor<float>::ones({2}));
  Adam<float> opt({a, b}, {.lr = 0.1});
  a.mutable_grad() = Tensor<float>::ones({2});
  opt.step();
  EXPECT_LT(a.value()[0], 1.0f);
  EXPECT_TRUE(fec::bitwise_equal(b.value(), Tensor<float>::ones({2})));
  EXPECT_EQ(opt.param_step(0), 1);
  EXPECT_EQ(opt.param_step(1), 0);
  EXPECT_FALSE(opt.state_dict().count("state.1.step"));
  opt.zero_grad();
  EXPECT_FALSE(a.grad().defined());
  const Tensor<float> before = a.value().clone();
  opt.step();  // nothing has a gradient: nothing moves
  EXPECT_TRUE(fec::bitwise_equal(a.value(), before));
  EXPECT_EQ(opt.param_step(0), 1);
}

TEST(Optimizer, TrainsModuleParametersThroughBackward) {
  fec::Generator gen(5);
  fec::nn::Linear<float> lin({.in = 3, .out = 2}, gen);
  SGD<float> opt(fec::nn::parameters<float>(lin), {.lr = 0.1});
  const Tensor<float> w0 = lin.weight().value().clone();
  fec::nn::Linear<float> moved = std::move(lin);  // Parameters keep their leaves when moved
  fec::sum(moved(Var<float>(Tensor<float>::ones({4, 3})))).backward();
  opt.step();
  // d sum / dW = 4 for every weight: W <- W - 0.1 * 4.
  for (fec::index_t i = 0; i < w0.numel(); ++i) EXPECT_FLOAT_EQ(moved.weight().value()[i], w0[i] - 0.4f);
}

TEST(Optimizer, RejectsBadParameterLists) {
  EXPECT_TRUE(contains(error_of([] { Adam<float>(std::vector<Var<float>>{}); }), "Adam: got an empty parameter list"));
  EXPECT_TRUE(contains(error_of([] { SGD<float>(std::vector<fec::optim::ParamGroup<float>>{{}, {}}); }),
                       "SGD: got an empty parameter list"));
  EXPECT_TRUE(contains(error_of([] { Adam<float>({Var<float>()}); }), "is an undefined Var"));
  Var<float> a = fec::param(Tensor<float>::ones({2}));
  EXPECT_TRUE(contains(error_of([&] { AdamW<float>({{.params = {a}}, {.params = {a}}}); }),
                       "parameter 0 of group 1 appears more than once"));
  Var<float> derived = a * 2.0f;
  EXPECT_TRUE(contains(error_of([&] { SGD<float>({derived}); }), "updates leaves (parameters) only"));
  EXPECT_TRUE(contains(error_of([&] { SGD<float>({{.params = {a}, .lr = -0.5}}); }),
                       "SGD: invalid learning rate -0.5 (group 0)"));
  EXPECT_TRUE(contains(error_of([&] { Adam<float>({{.params = {a}, .weight_decay = -2.0}}); }),
                       "Adam: invalid weight_decay -2 (group 0)"));
}

TEST(Optimizer, BadGradientShapeThrowsBeforeAnythingChanges) {
  Var<float> a = fec::param(Tensor<float>::ones({2})), b = fec::param(Tensor<float>::ones({3}));
  Adam<float> opt({a, b});
  a.mutable_grad() = Tensor<float>::ones({2});
  b.mutable_grad() = Tensor<float>::ones({2});
  EXPECT_THROW(opt.step(), fec::ShapeError);
  EXPECT_TRUE(fec::bitwise_equal(a.value(), Tensor<float>::ones({2})));
  EXPECT_EQ(opt.param_step(0), 0);
}

// Runs `steps` parity-problem steps (with a warm-up cosine schedule) from the problem's
// current values; returns nothing, mutates prob/opt/sched.
void run(fec::testing::ParityProblem<float>& prob, fec::optim::Optimizer<float>& opt,
         fec::optim::WarmupCosineLR& sched, int first_step, int steps) {
  for (int s = first_step; s < first_step + steps; ++s) {
    prob.set_grads(s);
    opt.step();
    sched.step(opt);
  }
}

TEST(Optimizer, ResumeFromStateDictIsBitwiseIdentical) {
  const std::filesystem::path file =
      std::filesystem::temp_directory_path() / ("fec_optim_resume_" + std::to_string(::getpid()) + ".safetensors");
  for (const char* name : {"sgd_nesterov", "sgd_weight_decay", "adam_amsgrad", "adam_l2", "adamw", "adamw_amsgrad"}) {
    SCOPED_TRACE(name);
    const fec::optim::WarmupCosineLROptions schedule{.warmup_steps = 2, .total_steps = 9, .min_lr = 1e-3};
    // Uninterrupted: 10 steps.
    fec::testing::ParityProblem<float> full;
    auto full_opt = fec::testing::make_parity_optimizer<float>(name, full.params);
    fec::optim::WarmupCosineLR full_sched(*full_opt, schedule);
    run(full, *full_opt, full_sched, 1, 10);

    // Interrupted after 4 steps (p1 skipped step 3): save parameters, optimizer and scheduler.
    fec::testing::ParityProblem<float> first;
    auto first_opt = fec::testing::make_parity_optimizer<float>(name, first.params);
    fec::optim::WarmupCosineLR first_sched(*first_opt, schedule);
    run(first, *first_opt, first_sched, 1, 4);
    OptimizerState<float> ckpt = first_opt->state_dict();
    for (const auto& [k, v] : first_sched.state_dict<float>()) ckpt.emplace("sched." + k, v);
    ckpt.emplace("param.0", first.params[0].value().clone());
    ckpt.emplace("param.1", first.params[1].value().clone());
    fec::io::save_tensors(file, ckpt);

    // A fresh process: new parameters, optimizer and scheduler, loaded from the file.
    const auto loaded = fec::io::load_tensors<float>(file);
    fec::testing::ParityProblem<float> resumed;
    resumed.params[0].mutable_value().copy_(loaded.at("param.0"));
    resumed.params[1].mutable_value().copy_(loaded.at("param.1"));
    auto resumed_opt = fec::testing::make_parity_optimizer<float>(name, resumed.params);
    fec::optim::WarmupCosineLR resumed_sched(*resumed_opt, schedule);
    OptimizerState<float> opt_part, sched_part;
    for (const auto& [k, v] : loaded) {
      if (k.starts_with("sched.")) sched_part.emplace(k.substr(6), v);
      else if (!k.starts_with("param.")) opt_part.emplace(k, v);
    }
    resumed_opt->load_state_dict(opt_part);
    resumed_sched.load_state_dict(sched_part);
    run(resumed, *resumed_opt, resumed_sched, 5, 6);

    for (int k = 0; k < 2; ++k)
      EXPECT_TRUE(fec::bitwise_equal(resumed.params[k].value(), full.params[k].value())) << "p" << k;
    EXPECT_TRUE(same_state(resumed_opt->state_dict(), full_opt->state_dict()));
    EXPECT_EQ(resumed_sched.last_lr(), full_sched.last_lr());
  }
  std::filesystem::remove(file);
}

TEST(Optimizer, LoadingAFreshStateResetsIt) {
  fec::testing::ParityProblem<float> prob;
  auto opt = fec::testing::make_parity_optimizer<float>("adam", prob.params);
  const OptimizerState<float> fresh = opt->state_dict();
  prob.set_grads(1);
  opt->step();
  EXPECT_EQ(opt->param_step(0), 1);
  opt->load_state_dict(fresh);
  EXPECT_EQ(opt->param_step(0), 0);
  EXPECT_TRUE(same_state(opt->state_dict(), fresh));
}

TEST(Optimizer, LoadStateDictListsEveryProblemAndChangesNothing) {
  fec::testing::ParityProblem<float> prob;
  auto opt = fec::testing::make_parity_optimizer<float>("adam_amsgrad", prob.params);
  prob.set_grads(1);
  opt->step();
  const OptimizerState<float> good = opt->state_dict();
  auto expect_rejected = [&](const OptimizerState<float>& bad, const std::vector<std::string>& parts) {
    const std::string msg = error_of([&] { opt->load_state_dict(bad); });
    EXPECT_TRUE(contains(msg, "Adam::load_state_dict(): the state does not fit this optimizer")) << msg;
    for (const auto& p : parts) EXPECT_TRUE(contains(msg, p)) << "want '" << p << "' in: " << msg;
    EXPECT_TRUE(same_state(opt->state_dict(), good));
  };
  auto without = [&](const std::string& key) {
    auto d = good;
    d.erase(key);
    return d;
  };
  auto with = [&](const std::string& key, Tensor<float> v) {
    auto d = good;
    d.insert_or_assign(key, std::move(v));
    return d;
  };
  expect_rejected(without("state.0.exp_avg"), {"state.0.exp_avg: missing"});
  expect_rejected(without("group.1.lr"), {"group.1.lr: missing"});
  expect_rejected(with("state.1.exp_avg_sq", Tensor<float>::zeros({5})),
                  {"state.1.exp_avg_sq: shape [5], the parameter has shape [4]"});
  expect_rejected(with("state.2.exp_avg", Tensor<float>::zeros({4})), {"state.2.exp_avg: the optimizer has 2 parameter(s)"});
  expect_rejected(with("group.2.lr", Tensor<float>::scalar(0.1f)), {"group.2.lr: the optimizer has 2 group(s)"});
  expect_rejected(with("group.0.num_params", Tensor<float>::scalar(3)),
                  {"group.0.num_params: the state's group has 3 parameter(s), this optimizer's has 1"});
  expect_rejected(with("state.0.momentum_buffer", Tensor<float>::zeros({3, 2})),
                  {"state.0.momentum_buffer: unexpected entry (Adam keeps exp_avg, exp_avg_sq, max_exp_avg_sq, step)"});
  expect_rejected(with("state.0.step", Tensor<float>::scalar(1.5f)), {"state.0.step: expected one non-negative integer"});
  expect_rejected(with("group.0.lr", Tensor<float>::scalar(-1)), {"group.0.lr: expected a finite value >= 0"});
  expect_rejected(with("epoch", Tensor<float>::scalar(3)), {"epoch: unexpected entry"});
  // Several problems at once are all listed.
  auto many = without("state.1.step");
  many.erase("state.0.max_exp_avg_sq");
  expect_rejected(many, {"state.1.step: missing", "state.0.max_exp_avg_sq: missing"});
  // SGD's state into Adam.
  fec::testing::ParityProblem<float> other;
  auto sgd = fec::testing::make_parity_optimizer<float>("sgd_momentum", other.params);
  other.set_grads(1);
  sgd->step();
  expect_rejected(sgd->state_dict(), {"state.0.momentum_buffer: unexpected entry", "state.0.exp_avg: missing"});
  // A state with one parameter fewer (a different model).
  Var<float> lone = fec::param(Tensor<float>::ones({3, 2}));
  Adam<float> small({lone});
  const std::string msg = error_of([&] { small.load_state_dict(good); });
  EXPECT_TRUE(contains(msg, "group.1.lr: the optimizer has 1 group(s)")) << msg;
  EXPECT_TRUE(contains(msg, "state.1.exp_avg: the optimizer has 1 parameter(s)")) << msg;
}
}  // namespace FEC_TEST_UNIT

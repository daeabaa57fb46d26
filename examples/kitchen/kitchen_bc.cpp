// kitchen_bc: behaviour cloning with Future-Experience Conditioning in the analytic kitchen, or
// (--controller sfp) the paper's streaming flow policy baseline on the same data.
//
// Records `--demos` scripted-expert demonstrations per task (training seeds 1000 t + i; or loads
// them from a kitchen_record dataset, --dataset), trains
// one BCPolicy (or SfpPolicy) over all the tasks (task embedding c) on GT futures with a frozen frame encoder,
// then rolls it out closed loop on held-out seeds (500000 + 1000 t + i) under GTFuture, NoFuture
// (the null future) and WrongFuture (the next task's demonstration), and prints the success
// rates per task. The encoder is a ConvEncoder with its random initial weights, frozen: no
// pretrained weights can be downloaded here, so its 4x4 pooling grid keeps where things are
// instead of ImageNet features (kitchen/README.md). Results go to --json as one JSON document.
//
//   kitchen_bc [--tasks open_drawer,close_drawer,turn_on_led] [--demos 50] [--eval 20]
//                  [--epochs 80] [--seed 0] [--out kitchen_bc.safetensors] [--json kitchen_bc.json]
//                  [--dataset DIR] [--no-future-model] [--quiet]
//                  [--controller bc|sfp] [--sfp-preset fec|authors] [--lr LR] [--load WEIGHTS]
//                  [--execute N] [--integrator euler|heun|rk4] [--steps-per-point N]
//                  [--chunk-space action|displacement]
// SFP trains with the paper's authors' values (sfp_fec_train_options: AdamW lr 5e-5, batch 64)
// unless --lr is given, keeps an exponential moving average of its weights for evaluation, and
// is evaluated by streaming (kitchen/sfp.hpp).
#include <CLI/CLI.hpp>
#include <chrono>
#include <cstdio>
#include <fstream>

#include "fec/io/tensor_file.hpp"
#include "kitchen/bc.hpp"
#include "kitchen/sfp.hpp"

namespace {

using fec::index_t;
using fec::conditioning::FutureCondition;

std::vector<fec::kitchen::TaskId> parse_tasks(const std::string& list) {
  std::vector<fec::kitchen::TaskId> out;
  for (const std::string& name : fec::kitchen::split_list(list)) out.push_back(fec::kitchen::task_from_name(name));
  FEC_CHECK(!out.empty(), fec::ValueError, "kitchen_bc: --tasks names no task");
  return out;
}

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

struct Args {
  std::string tasks_arg = "open_drawer,close_drawer,turn_on_led", out = "kitchen_bc.safetensors", json_path = "kitchen_bc.json";
  std::string dataset_dir, controller = "bc", sfp_preset = "fec";
  int demos = 50, eval = 20, epochs = 80, patience = 10;
  double lr = 0;  // 0: the controller's default
  std::string load;  // evaluate these weights instead of training
  int execute = 0;   // SFP: actions per chunk (0: the preset's)
  std::string integrator = "euler";
  std::string chunk_space = "displacement";
  int steps_per_point = 1;
  std::uint64_t seed = 0;
  bool no_future_model = false, quiet = false;
};

/// `defaults` (BCTrainOptions or SfpTrainOptions) with the command line's training flags.
template <class TrainOptions>
TrainOptions train_options(TrainOptions to, const Args& args) {
  to.epochs = args.epochs;
  to.patience = args.patience;
  to.seed = args.seed;
  to.checkpoint = args.out;
  to.progress = !args.quiet;
  if (args.lr > 0) to.lr = args.lr;
  return to;
}

template <class Policy, class Train, class Evaluate>
int run(Policy& policy, const Args& args, const std::vector<fec::kitchen::TaskId>& tasks, Train&& train_policy,
        Evaluate&& evaluate) {
  namespace kitchen = fec::kitchen;
  const int demos = args.demos, eval = args.eval;
  const bool no_future_model = args.no_future_model, quiet = args.quiet;
  const std::string& dataset_dir = args.dataset_dir;
  const index_t n_tasks = static_cast<index_t>(tasks.size());
  // Demonstrations, encoded as they are recorded or loaded (the frames are not kept).
  const auto t_rec = std::chrono::steady_clock::now();
  fec::policy::BCDataset<float> data(policy);
  int failed = 0;
  auto add = [&](const kitchen::Episode& ep, index_t t) {
    if (!ep.succeeded()) {
      ++failed;  // the expert's failures are not demonstrations
    } else {
      data.add(policy, kitchen::to_bc_demo(ep, t));
    }
  };
  if (!dataset_dir.empty()) {
    // A dataset written by kitchen_record: the episodes of the listed tasks, the first --demos of each.
    const std::vector<kitchen::Episode> episodes = kitchen::load_dataset(dataset_dir);
    std::vector<int> taken(static_cast<std::size_t>(n_tasks), 0);
    for (const kitchen::Episode& ep : episodes)
      for (index_t t = 0; t < n_tasks; ++t)
        if (ep.task == tasks[t] && taken[t] < demos) {
          FEC_CHECK(ep.frames[0].width == 64 && ep.frames[0].height == 64, fec::ValueError, "kitchen_bc: ",
                    dataset_dir, " holds ", ep.frames[0].width, "x", ep.frames[0].height,
                    " frames; the policy is evaluated on 64x64 (record with --size 64)");
          add(ep, t);
          ++taken[t];
        }
    for (index_t t = 0; t < n_tasks; ++t)
      FEC_CHECK(taken[t] > 0, fec::ValueError, "kitchen_bc: ", dataset_dir, " has no episode of ",
                kitchen::task_name(tasks[t]));
  } else {
    failed = kitchen::record_bc_demos(policy, data, tasks, demos, !quiet);
  }
  std::printf("fec kitchen BC: %ld demonstrations (%d expert failures dropped), %ld samples, recorded and encoded in %.1f s\n",
              static_cast<long>(data.num_segments()), failed, static_cast<long>(data.num_samples()), seconds_since(t_rec));

  fec::policy::BCTrainResult tr;
  if (args.load.empty()) {
    tr = train_policy(data);
    std::printf("trained %zu epochs in %.1f s (best epoch %d, validation loss %.4f%s); weights in %s\n", tr.history.size(),
                tr.seconds, tr.best_epoch, tr.best_val_loss, tr.stopped_early ? ", stopped early" : "", args.out.c_str());
  } else {
    fec::nn::load_state_dict(policy, fec::io::load_tensors<float>(args.load));  // statistics included
    fec::nn::eval<float>(policy);
    std::printf("evaluating the weights of %s\n", args.load.c_str());
  }

  // Closed-loop evaluation on held-out seeds.
  const std::vector<FutureCondition> conditions =
      no_future_model ? std::vector<FutureCondition>{FutureCondition::no_future}
                      : std::vector<FutureCondition>{FutureCondition::gt_future, FutureCondition::no_future,
                                                     FutureCondition::wrong_future};
  nlohmann::json results;
  results["tasks"] = nlohmann::json::array();
  const auto t_eval = std::chrono::steady_clock::now();
  std::printf("\nsuccess on %d held-out seeds per task:\n  %-22s", eval, "task");
  for (auto c : conditions) std::printf(" %12s", std::string(fec::conditioning::to_string(c)).c_str());
  std::printf("\n");
  const auto wins = evaluate(tasks, eval, conditions, !quiet);
  std::vector<int> total(conditions.size(), 0);
  for (index_t t = 0; t < n_tasks; ++t) {
    nlohmann::json row{{"task", std::string(kitchen::task_name(tasks[t]))}, {"episodes", eval}};
    std::printf("  %-22s", std::string(kitchen::task_name(tasks[t])).c_str());
    for (std::size_t c = 0; c < conditions.size(); ++c) {
      total[c] += wins[t][c];
      row[std::string(fec::conditioning::to_string(conditions[c]))] = double(wins[t][c]) / eval;
      std::printf(" %11.1f%%", 100.0 * wins[t][c] / eval);
    }
    std::printf("\n");
    results["tasks"].push_back(row);
  }
  std::printf("  %-22s", "mean");
  for (std::size_t c = 0; c < conditions.size(); ++c) {
    results["mean"][std::string(fec::conditioning::to_string(conditions[c]))] = double(total[c]) / (eval * n_tasks);
    std::printf(" %11.1f%%", 100.0 * total[c] / (eval * n_tasks));
  }
  std::printf("\nevaluated in %.1f s\n", seconds_since(t_eval));
  results["demos_per_task"] = demos;
  results["seed"] = args.seed;
  results["controller"] = args.controller;
  results["loaded"] = args.load;
  if constexpr (requires { policy.options().execute; }) {
    results["execute"] = policy.options().execute;
    results["integrator"] = args.integrator;
    results["steps_per_point"] = args.steps_per_point;
    results["chunk_space"] = args.chunk_space;
  }
  results["epochs"] = tr.history.size();
  results["best_epoch"] = tr.best_epoch;
  results["train_seconds"] = tr.seconds;
  results["no_future_model"] = no_future_model;
  std::ofstream(args.json_path) << results.dump(2) << "\n";
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"fec kitchen BC: train a future-conditioned BC (or streaming flow) policy on expert demonstrations, evaluate it closed loop"};
  Args args;
  app.add_option("--tasks", args.tasks_arg, "comma-separated task names (kitchen/tasks.hpp)");
  app.add_option("--demos", args.demos, "expert demonstrations per task")->check(CLI::Range(2, 100000));
  app.add_option("--dataset", args.dataset_dir, "train on a dataset written by kitchen_record instead of recording (kitchen::load_dataset)");
  app.add_option("--eval", args.eval, "held-out evaluation episodes per task and condition")->check(CLI::Range(1, 100000));
  app.add_option("--epochs", args.epochs, "at most this many epochs")->check(CLI::Range(1, 100000));
  app.add_option("--patience", args.patience, "early stopping patience in epochs (0: off)")->check(CLI::Range(0, 100000));
  app.add_option("--seed", args.seed, "seed of the weights, the split and the batch order");
  app.add_option("--out", args.out, "where the trained weights are written (safetensors)");
  app.add_option("--json", args.json_path, "where the results are written (JSON)");
  app.add_option("--controller", args.controller, "bc (the paper's BC) or sfp (the streaming flow policy baseline)")
      ->check(CLI::IsMember({"bc", "sfp"}));
  app.add_option("--sfp-preset", args.sfp_preset, "SFP flow values: fec (sigma0 0.4, k 10, chunk 8) or authors (0.2, 0, 16 executing 8)")
      ->check(CLI::IsMember({"fec", "authors"}));
  app.add_option("--lr", args.lr, "learning rate (default: BC 1e-4, SFP 5e-5)")->check(CLI::PositiveNumber);
  app.add_option("--load", args.load, "evaluate these weights (a --out file of an earlier run) instead of training");
  app.add_option("--execute", args.execute, "SFP: actions executed per chunk before re-planning (default: the preset's)")
      ->check(CLI::Range(1, 1000));
  app.add_option("--integrator", args.integrator, "SFP: euler, heun or rk4")->check(CLI::IsMember({"euler", "heun", "rk4"}));
  app.add_option("--chunk-space", args.chunk_space,
                 "SFP: displacement (the default: a flow over where the delta actions take the arm, from the current "
                 "pose) or action (over the action chunk itself; fails on the kitchen's noisy expert, docs/policy.md)")
      ->check(CLI::IsMember({"action", "displacement"}));
  app.add_option("--steps-per-point", args.steps_per_point, "SFP: integration steps per chunk point")
      ->check(CLI::Range(1, 1000));
  app.add_flag("--no-future-model", args.no_future_model, "train a NoFuture model (no g input) instead");
  app.add_flag("--quiet", args.quiet, "no progress bars");
  CLI11_PARSE(app, argc, argv);
  std::setvbuf(stdout, nullptr, _IOLBF, 0);  // a log file sees each line as it is printed
  try {
    namespace kitchen = fec::kitchen;
    const auto tasks = parse_tasks(args.tasks_arg);
    const index_t n_tasks = static_cast<index_t>(tasks.size());
    if (args.controller == "bc") {
      kitchen::KitchenBCPolicy policy = kitchen::make_kitchen_bc_policy(n_tasks, !args.no_future_model, args.seed);
      return run(
          policy, args, tasks,
          [&](const fec::policy::BCDataset<float>& data) {
            return fec::policy::train_bc(policy, data, train_options(fec::policy::BCTrainOptions{}, args));
          },
          [&](const auto&... a) { return kitchen::evaluate_bc(policy, a...); });
    }
    auto preset = args.sfp_preset == "fec" ? fec::policy::sfp_fec_options() : fec::policy::sfp_authors_options();
    preset.chunk_space = args.chunk_space == "displacement" ? fec::policy::SfpChunkSpace::displacement
                                                            : fec::policy::SfpChunkSpace::action;
    kitchen::KitchenSfpPolicy policy = kitchen::make_kitchen_sfp_policy(n_tasks, !args.no_future_model, args.seed, preset);
    const auto method = args.integrator == "heun"  ? fec::policy::FlowIntegrator::heun
                        : args.integrator == "rk4" ? fec::policy::FlowIntegrator::rk4
                                                   : fec::policy::FlowIntegrator::euler;
    policy.set_streaming(args.execute > 0 ? args.execute : preset.execute, method, args.steps_per_point);
    std::printf("fec kitchen SFP: sigma0 %.2f, k %.1f, chunk %ld executing %ld, %s x %d per point, %s chunks\n",
                preset.flow.sigma0, preset.flow.k, static_cast<long>(preset.chunk),
                static_cast<long>(policy.options().execute), args.integrator.c_str(), args.steps_per_point,
                args.chunk_space.c_str());
    return run(
        policy, args, tasks,
        [&](const fec::policy::BCDataset<float>& data) {
          return fec::policy::train_sfp(policy, data, train_options(fec::policy::sfp_fec_train_options(), args));
        },
        [&](const auto&... a) { return kitchen::evaluate_sfp(policy, a...); });
  } catch (const fec::Error& e) {
    std::fprintf(stderr, "kitchen_bc: %s\n", e.what());
    return 1;
  }
}

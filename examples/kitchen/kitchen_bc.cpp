// kitchen_bc: behaviour cloning with Future-Experience Conditioning in the analytic kitchen.
//
// Records `--demos` scripted-expert demonstrations per task (training seeds 1000 t + i; or loads
// them from a kitchen_record dataset, --dataset), trains
// one BCPolicy over all the tasks (task embedding c) on GT futures with a frozen frame encoder,
// then rolls it out closed loop on held-out seeds (500000 + 1000 t + i) under GTFuture, NoFuture
// (the null future) and WrongFuture (the next task's demonstration), and prints the success
// rates per task. The encoder is a ConvEncoder with its random initial weights, frozen: no
// pretrained weights can be downloaded here, so its 4x4 pooling grid keeps where things are
// instead of ImageNet features (kitchen/README.md). Results go to --json as one JSON document.
//
//   kitchen_bc [--tasks open_drawer,close_drawer,turn_on_led] [--demos 50] [--eval 20]
//                  [--epochs 80] [--seed 0] [--out kitchen_bc.safetensors] [--json kitchen_bc.json]
//                  [--dataset DIR] [--no-future-model] [--quiet]
#include <CLI/CLI.hpp>
#include <chrono>
#include <cstdio>
#include <fstream>

#include "fec/io/tensor_file.hpp"
#include "kitchen/bc.hpp"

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

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"fec kitchen BC: train a future-conditioned BC policy on expert demonstrations, evaluate it closed loop"};
  std::string tasks_arg = "open_drawer,close_drawer,turn_on_led", out = "kitchen_bc.safetensors", json_path = "kitchen_bc.json";
  std::string dataset_dir;
  int demos = 50, eval = 20, epochs = 80, patience = 10;
  std::uint64_t seed = 0;
  bool no_future_model = false, quiet = false;
  app.add_option("--tasks", tasks_arg, "comma-separated task names (kitchen/tasks.hpp)");
  app.add_option("--demos", demos, "expert demonstrations per task")->check(CLI::Range(2, 100000));
  app.add_option("--dataset", dataset_dir, "train on a dataset written by kitchen_record instead of recording (kitchen::load_dataset)");
  app.add_option("--eval", eval, "held-out evaluation episodes per task and condition")->check(CLI::Range(1, 100000));
  app.add_option("--epochs", epochs, "at most this many epochs")->check(CLI::Range(1, 100000));
  app.add_option("--patience", patience, "early stopping patience in epochs (0: off)")->check(CLI::Range(0, 100000));
  app.add_option("--seed", seed, "seed of the weights, the split and the batch order");
  app.add_option("--out", out, "where the trained weights are written (safetensors)");
  app.add_option("--json", json_path, "where the results are written (JSON)");
  app.add_flag("--no-future-model", no_future_model, "train a NoFuture model (no g input) instead");
  app.add_flag("--quiet", quiet, "no progress bars");
  CLI11_PARSE(app, argc, argv);
  std::setvbuf(stdout, nullptr, _IOLBF, 0);  // a log file sees each line as it is printed
  try {
    namespace kitchen = fec::kitchen;
    const auto tasks = parse_tasks(tasks_arg);
    const index_t n_tasks = static_cast<index_t>(tasks.size());
    kitchen::KitchenBCPolicy policy = kitchen::make_kitchen_bc_policy(n_tasks, !no_future_model, seed);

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

    fec::policy::BCTrainOptions to;
    to.epochs = epochs;
    to.patience = patience;
    to.seed = seed;
    to.checkpoint = out;
    to.progress = !quiet;
    const auto tr = fec::policy::train_bc(policy, data, to);
    std::printf("trained %zu epochs in %.1f s (best epoch %d, validation loss %.4f%s); weights in %s\n", tr.history.size(),
                tr.seconds, tr.best_epoch, tr.best_val_loss, tr.stopped_early ? ", stopped early" : "", out.c_str());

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
    const auto wins = kitchen::evaluate_bc(policy, tasks, eval, conditions, !quiet);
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
    results["seed"] = seed;
    results["epochs"] = tr.history.size();
    results["best_epoch"] = tr.best_epoch;
    results["train_seconds"] = tr.seconds;
    results["no_future_model"] = no_future_model;
    std::ofstream(json_path) << results.dump(2) << "\n";
    return 0;
  } catch (const fec::Error& e) {
    std::fprintf(stderr, "kitchen_bc: %s\n", e.what());
    return 1;
  }
}

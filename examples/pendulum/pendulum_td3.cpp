// fec_pendulum_td3: TD3 from scratch on Pendulum-v1; prints the evaluation curve (mean return
// of 10 deterministic episodes every --eval-every steps) and writes it as CSV.
//
//   fec_pendulum_td3 --seed 0 --steps 20000 [--csv pendulum_td3_seed0.csv]
//                    [--checkpoint run.ckpt --checkpoint-every 1000]
// With --checkpoint, a run resumes from the file when it exists (after a crash or a kill) and
// continues bitwise as the uninterrupted run would. The CSV is written (atomically) at the end
// with the whole curve, the points from before a resume included.
#include <CLI/CLI.hpp>
#include <cstdio>
#include <string>
#include <vector>

#include "fec/io/atomic_file.hpp"

#include "pendulum_td3.hpp"

int main(int argc, char** argv) {
  CLI::App app{"TD3 from scratch on Pendulum-v1 (gymnasium's dynamics)"};
  fec::examples::PendulumTd3Config cfg;
  std::string csv;
  app.add_option("--seed", cfg.seed, "seed of the weights, exploration, sampling and episodes");
  app.add_option("--steps", cfg.steps, "environment steps")->check(CLI::Range(1, 10000000));
  app.add_option("--eval-every", cfg.eval_every, "evaluate every this many steps")->check(CLI::Range(1, 10000000));
  app.add_option("--hidden", cfg.hidden, "hidden width of the actor and critics")->check(CLI::Range(1, 4096));
  app.add_option("--csv", csv, "CSV output (default pendulum_td3_seed<N>.csv)");
  app.add_option("--checkpoint", cfg.checkpoint, "checkpoint file: resume from it if it exists, write it while training");
  app.add_option("--checkpoint-every", cfg.checkpoint_every, "steps between checkpoints (0: only at the end)")
      ->check(CLI::Range(0, 10000000));
  CLI11_PARSE(app, argc, argv);
  if (csv.empty()) csv = "pendulum_td3_seed" + std::to_string(cfg.seed) + ".csv";
  try {
    std::printf("fec_pendulum_td3: seed %llu, %ld steps, hidden %ld\n%8s %12s %12s %12s %9s\n",
                static_cast<unsigned long long>(cfg.seed), static_cast<long>(cfg.steps), static_cast<long>(cfg.hidden),
                "step", "mean_return", "min", "max", "wall_s");
    auto write_csv = [&](const std::vector<fec::examples::PendulumEvalPoint>& all) {
      std::string text = "step,mean_return,min_return,max_return,wall_s\n";
      for (const auto& p : all) {
        char line[200];
        std::snprintf(line, sizeof line, "%ld,%.17g,%.17g,%.17g,%.3f\n", static_cast<long>(p.step), p.mean_return,
                      p.min_return, p.max_return, p.wall_s);
        text += line;
      }
      fec::io::atomic_write(csv, std::as_bytes(std::span<const char>(text.data(), text.size())));
    };
    const auto curve = fec::examples::train_pendulum_td3(cfg, [&](const fec::examples::PendulumEvalPoint& p) {
      std::printf("%8ld %12.3f %12.3f %12.3f %9.1f\n", static_cast<long>(p.step), p.mean_return, p.min_return,
                  p.max_return, p.wall_s);
      std::fflush(stdout);
    });
    write_csv(curve);
    if (!curve.empty())
      std::printf("final mean return %.3f after %ld steps, %.1f s; curve written to %s\n", curve.back().mean_return,
                  static_cast<long>(curve.back().step), curve.back().wall_s, csv.c_str());
    return 0;
  } catch (const fec::Error& e) {
    std::fprintf(stderr, "fec_pendulum_td3: %s\n", e.what());
    return 1;
  }
}

// kitchen_bcrl: BC+RL in the analytic kitchen: TD3 fine-tuning of a residual on a frozen BC
// policy trained by kitchen_bc (paper Sec. III-E).
//
// Loads the BC weights (--bc, written by kitchen_bc with the same --tasks), builds the paper's
// residual actor and twin critics on [BC features, g, base action] and runs
// policy::train_residual on one task under GTFuture: training episodes on seeds 2000000 + i,
// evaluations every --eval-every steps on the held-out seeds kitchen_bc evaluates on
// (500000 + 1000 t + i), so step 0's figure is BC alone. Hyperparameters are rl::fec_finetune()
// (the paper's) unless a flag changes them; the evaluation curve goes to CSV and JSON lines.
// At the end, BC alone and BC+RL run on --final-eval further held-out seeds, the same for both.
//
//   kitchen_bcrl --bc kitchen_bc.safetensors [--tasks open_drawer,close_drawer,turn_on_led]
//                [--task turn_on_led] [--steps 20000] [--warmup 4000] [--update-after 2000]
//                [--eval-every 2000] [--eval 50] [--final-eval 200] [--lr 5e-5] [--critic-lr 0]
//                [--critic-warmup 0] [--hidden 512,512,256] [--seed 0] [--out kitchen_bcrl.safetensors]
#include <CLI/CLI.hpp>
#include <cstdio>

#include "fec/io/tensor_file.hpp"
#include "kitchen/bcrl.hpp"

using fec::index_t;

int main(int argc, char** argv) {
  CLI::App app{"fec kitchen BC+RL: TD3 residual fine-tuning of a frozen BC policy"};
  std::string bc_path = "kitchen_bc.safetensors", tasks_arg = "open_drawer,close_drawer,turn_on_led", task_arg = "turn_on_led";
  std::string hidden_arg = "512,512,256", csv = "kitchen_bcrl.csv", jsonl = "kitchen_bcrl.jsonl";
  index_t steps = 20000, warmup = 4000, update_after = 2000, eval_every = 2000, buffer = 150000;
  int eval = 50, final_eval = 200;
  std::string out = "kitchen_bcrl.safetensors";
  double lr = 5e-5, critic_lr = 0;
  std::int64_t critic_warmup = 0;
  std::uint64_t seed = 0;
  bool quiet = false;
  app.add_option("--bc", bc_path, "BC weights written by kitchen_bc");
  app.add_option("--tasks", tasks_arg, "the task list kitchen_bc was trained with (gives the task ids)");
  app.add_option("--task", task_arg, "the task to fine-tune on (one of --tasks)");
  app.add_option("--steps", steps, "environment steps")->check(CLI::Range(index_t{1}, index_t{100000000}));
  app.add_option("--warmup", warmup, "steps with uniform random residuals (TD3 start_steps)");
  app.add_option("--update-after", update_after, "transitions before the first update");
  app.add_option("--buffer", buffer, "replay capacity");
  app.add_option("--eval-every", eval_every, "environment steps between evaluations");
  app.add_option("--eval", eval, "evaluation episodes (held-out seeds)")->check(CLI::Range(1, 100000));
  app.add_option("--final-eval", final_eval, "episodes of the closing paired comparison, BC alone vs BC+RL (0: none)")
      ->check(CLI::Range(0, 100000));
  app.add_option("--out", out, "where the fine-tuned residual actor is written (safetensors)");
  app.add_option("--lr", lr, "actor learning rate (and the critics', unless --critic-lr)");
  app.add_option("--critic-lr", critic_lr, "critic learning rate (0: --lr)");
  app.add_option("--critic-warmup", critic_warmup, "TD3 updates that train the critics only before the actor moves");
  app.add_option("--hidden", hidden_arg, "hidden widths of the actor and the critics");
  app.add_option("--seed", seed, "seed of the residual networks and the loop");
  app.add_option("--csv", csv, "evaluation log (CSV)");
  app.add_option("--jsonl", jsonl, "evaluation log (JSON lines)");
  app.add_flag("--quiet", quiet, "no progress bar");
  CLI11_PARSE(app, argc, argv);
  std::setvbuf(stdout, nullptr, _IOLBF, 0);
  try {
    namespace kitchen = fec::kitchen;
    const auto names = fec::kitchen::split_list(tasks_arg);
    index_t task_id = -1;
    for (std::size_t i = 0; i < names.size(); ++i)
      if (names[i] == task_arg) task_id = static_cast<index_t>(i);
    FEC_CHECK(task_id >= 0, fec::ValueError, "kitchen_bcrl: --task ", task_arg, " is not in --tasks ", tasks_arg);
    const kitchen::TaskId task = kitchen::task_from_name(task_arg);
    kitchen::KitchenBCPolicy bc = kitchen::make_kitchen_bc_policy(static_cast<index_t>(names.size()), true, 0);
    fec::nn::load_state_dict(bc, fec::io::load_tensors<float>(bc_path));
    fec::nn::eval<float>(bc);
    fec::nn::set_requires_grad<float>(bc, false);

    std::vector<index_t> hidden;
    for (const auto& h : fec::kitchen::split_list(hidden_arg)) hidden.push_back(std::stol(h));
    fec::Generator gen(seed);
    fec::policy::ResidualActorOptions ao;
    ao.feature_dim = bc.feature_dim();
    ao.cond_dim = bc.cond_dim();
    ao.hidden = hidden;
    fec::policy::ResidualCriticOptions co;
    co.feature_dim = ao.feature_dim;
    co.cond_dim = ao.cond_dim;
    co.hidden = hidden;
    fec::policy::ResidualActor<float> actor(ao, gen);
    fec::policy::ResidualCritic<float> c1(co, gen), c2(co, gen);
    fec::policy::ResidualTrainOptions to;
    to.td3 = fec::policy::residual_td3_options(ao);
    to.td3.actor_lr = lr;
    to.td3.critic_lr = critic_lr > 0 ? critic_lr : lr;
    to.td3.critic_warmup = critic_warmup;
    to.td3.start_steps = warmup;
    to.total_steps = steps;
    to.update_after = update_after;
    to.buffer_capacity = buffer;
    to.eval_every = eval_every;
    to.eval_episodes = eval;
    to.train_seed = 2000000;
    to.eval_seed = kitchen::bc_eval_seed(task_id, 0);
    to.seed = seed;
    to.csv = csv;
    to.jsonl = jsonl;
    to.progress = !quiet;
    fec::policy::ResidualTD3<float> agent(std::move(actor), std::move(c1), std::move(c2), to.td3);
    kitchen::ResidualKitchenTask<kitchen::KitchenBCPolicy> train_task(bc, task, task_id), eval_task(bc, task, task_id);
    std::printf("kitchen BC+RL on %s: %ld steps, warm-up %ld, updates after %ld, lr %g (critic %g), critic warm-up %ld, "
                "hidden %s, batch %ld\n",
                task_arg.c_str(), static_cast<long>(steps), static_cast<long>(warmup), static_cast<long>(update_after), lr,
                to.td3.critic_lr, static_cast<long>(critic_warmup), hidden_arg.c_str(), static_cast<long>(to.td3.batch_size));
    const auto r = fec::policy::train_residual<float>(agent, train_task, eval_task, to);
    std::printf("%10s %9s %10s %9s %8s %12s\n", "step", "success", "return", "length", "updates", "seconds");
    for (const auto& e : r.evaluations)
      std::printf("%10ld %8.1f%% %10.2f %9.1f %8ld %12.1f\n", static_cast<long>(e.step), 100 * e.success_rate,
                  e.mean_return, e.mean_length, static_cast<long>(e.updates), e.seconds);
    std::printf("BC alone %.1f%% -> BC+RL %.1f%% on %d held-out seeds, %ld training episodes in %.1f s\n",
                100 * r.evaluations.front().success_rate, 100 * r.evaluations.back().success_rate, eval,
                static_cast<long>(r.episodes), r.seconds);
    fec::io::save_tensors(out, fec::nn::state_dict<float>(agent.actor()), {{"producer", "kitchen_bcrl"}});
    if (final_eval > 0) {
      // Paired: the same fresh held-out seeds (none of the periodic evaluation's) for BC alone
      // (an untrained residual actor: delta = 0) and for the fine-tuned actor.
      const std::uint64_t first = kitchen::bc_eval_seed(task_id, eval);
      fec::Generator g0(seed);
      fec::policy::ResidualActor<float> zero(ao, g0);
      const auto before = fec::policy::evaluate_residual<float>(zero, eval_task, final_eval, first);
      const auto after = fec::policy::evaluate_residual<float>(agent.actor(), eval_task, final_eval, first);
      std::printf("final comparison on %d further held-out seeds: BC alone %.1f%%, BC+RL %.1f%% (mean return %.1f -> %.1f)\n",
                  final_eval, 100 * before.success_rate, 100 * after.success_rate, before.mean_return, after.mean_return);
    }
    return 0;
  } catch (const fec::Error& e) {
    std::fprintf(stderr, "kitchen_bcrl: %s\n", e.what());
    return 1;
  }
}

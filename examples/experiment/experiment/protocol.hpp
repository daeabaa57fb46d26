// experiment/protocol.hpp: every constant of an fec-experiment run (the paper's protocol,
// Sec. IV, scaled by a preset), its JSON fingerprint, the time estimate and sharding.
//
// Presets: `paper` is the paper's scale (seeds 42, 43, 44; 140k RL environment steps; 300
// evaluation episodes per task and seed; 20 DDIM steps), `smoke` runs every task, condition and
// controller with one seed and small budgets (a check of the whole pipeline, not of its numbers).
// Flags of fec-experiment override single fields; the fingerprint records what was used.
#pragma once

#include <algorithm>
#include <cstdint>
#include <cstdio>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "experiment/json_fields.hpp"
#include "fec/core/error.hpp"

namespace fec::experiment {

struct Protocol {
  std::string preset = "smoke";
  std::vector<std::string> tasks;      ///< kitchen task names; table order
  std::vector<std::uint64_t> seeds;    ///< training seeds (weights, splits, RL); one table column spread
  int size = 64;                       ///< frame width and height of every camera and clip
  int max_steps = 200;                 ///< control steps per episode (paper: 200)
  int demos = 50;                      ///< expert demonstrations per task (training seeds 1000 t + i)

  // Video diffusion (issue 12's model, trained once per run: the futures are shared by the seeds).
  int codec_steps = 4000, codec_episodes = 8, codec_batch = 8;
  int vdm_steps = 3000, vdm_episodes = 24, vdm_batch = 4;
  double vdm_lr = 3e-4;
  int sample_steps = 20;               ///< DDIM steps per generated clip (paper: 20)
  std::string nominal_length = "median_demo";  ///< how a 16-frame generated clip is spread over an episode
  std::string reasoner = "rule";       ///< task grounding: "rule", or "http <model> at <endpoint>"
  /// GenFuture's twin video: "grounding" (the TaskSpec's robot-free rollout, the paper's
  /// pipeline) or "expert" (the robot-free frames of the expert's demonstration from the same
  /// seed: an oracle of the twin's timing, for analysis).
  std::string gen_twin = "grounding";

  // Controllers.
  int bc_epochs = 80, bc_patience = 10;
  int sfp_epochs = 300, sfp_patience = 30;
  std::string nofuture = "model";      ///< NoFuture: "model" (trained without g) or "static" (null clip)

  // BC+RL (TD3 residual fine-tuning; rl::fec_finetune()'s values unless changed here).
  std::int64_t rl_steps = 140000, rl_warmup = 4000, rl_update_after = 2000, rl_eval_every = 5000;
  int rl_eval_episodes = 20;
  std::int64_t rl_batch = 256, rl_buffer = 150000;
  std::vector<std::int64_t> rl_hidden{512, 512, 256};
  double rl_lr = 5e-5, rl_critic_lr = 5e-5;
  std::int64_t rl_critic_warmup = 0;

  // Evaluation.
  int eval_episodes = 300;             ///< per task, condition, controller and seed
  int robustness_episodes = 50;        ///< per task, transform and condition (BC-only, each seed)
  std::vector<int> shifts{-6, -4, -2, 0, 2, 4, 6};
  std::vector<int> windows{-6, -4, -2, 0, 2, 4, 6};
  std::vector<double> rates{0.75, 1.25};

  nlohmann::json to_json() const {
    return {{"preset", preset}, {"tasks", tasks}, {"seeds", seeds}, {"size", size}, {"max_steps", max_steps},
            {"demos", demos}, {"codec_steps", codec_steps}, {"codec_episodes", codec_episodes},
            {"codec_batch", codec_batch}, {"vdm_steps", vdm_steps}, {"vdm_episodes", vdm_episodes},
            {"vdm_batch", vdm_batch}, {"vdm_lr", vdm_lr}, {"sample_steps", sample_steps},
            {"nominal_length", nominal_length}, {"reasoner", reasoner}, {"gen_twin", gen_twin}, {"bc_epochs", bc_epochs}, {"bc_patience", bc_patience},
            {"sfp_epochs", sfp_epochs}, {"sfp_patience", sfp_patience}, {"nofuture", nofuture},
            {"rl_steps", rl_steps}, {"rl_warmup", rl_warmup}, {"rl_update_after", rl_update_after},
            {"rl_eval_every", rl_eval_every}, {"rl_eval_episodes", rl_eval_episodes}, {"rl_batch", rl_batch},
            {"rl_buffer", rl_buffer}, {"rl_hidden", rl_hidden}, {"rl_lr", rl_lr}, {"rl_critic_lr", rl_critic_lr},
            {"rl_critic_warmup", rl_critic_warmup}, {"eval_episodes", eval_episodes},
            {"robustness_episodes", robustness_episodes}, {"shifts", shifts}, {"windows", windows},
            {"rates", rates}};
  }

  /// The inverse of to_json(); a missing or mistyped field is a ParseError naming it.
  static Protocol from_json(const nlohmann::json& j) {
    Protocol p;
    auto get = [&](const char* key, auto& field) { detail::read_field("Protocol::from_json()", j, key, field); };
    get("preset", p.preset), get("tasks", p.tasks), get("seeds", p.seeds), get("size", p.size);
    get("max_steps", p.max_steps), get("demos", p.demos), get("codec_steps", p.codec_steps);
    get("codec_episodes", p.codec_episodes), get("codec_batch", p.codec_batch), get("vdm_steps", p.vdm_steps);
    get("vdm_episodes", p.vdm_episodes), get("vdm_batch", p.vdm_batch), get("vdm_lr", p.vdm_lr);
    get("sample_steps", p.sample_steps), get("nominal_length", p.nominal_length), get("reasoner", p.reasoner), get("gen_twin", p.gen_twin);
    get("bc_epochs", p.bc_epochs);
    get("bc_patience", p.bc_patience), get("sfp_epochs", p.sfp_epochs), get("sfp_patience", p.sfp_patience);
    get("nofuture", p.nofuture), get("rl_steps", p.rl_steps), get("rl_warmup", p.rl_warmup);
    get("rl_update_after", p.rl_update_after), get("rl_eval_every", p.rl_eval_every);
    get("rl_eval_episodes", p.rl_eval_episodes), get("rl_batch", p.rl_batch), get("rl_buffer", p.rl_buffer);
    get("rl_hidden", p.rl_hidden), get("rl_lr", p.rl_lr), get("rl_critic_lr", p.rl_critic_lr);
    get("rl_critic_warmup", p.rl_critic_warmup), get("eval_episodes", p.eval_episodes);
    get("robustness_episodes", p.robustness_episodes), get("shifts", p.shifts), get("windows", p.windows);
    get("rates", p.rates);
    p.validate();
    return p;
  }

  /// Refuses values no run can use, naming the field and the value.
  void validate() const {
    constexpr const char* call = "Protocol";
    FEC_CHECK(!tasks.empty(), ValueError, call, ": no task");
    FEC_CHECK(!seeds.empty(), ValueError, call, ": no seed");
    FEC_CHECK(size >= 16 && size % 4 == 0, ValueError, call, ": size must be a multiple of 4 and >= 16, got ", size);
    FEC_CHECK(max_steps >= 1, ValueError, call, ": max_steps must be >= 1, got ", max_steps);
    FEC_CHECK(demos >= 2, ValueError, call, ": demos must be >= 2 (one is held out for validation), got ", demos);
    FEC_CHECK(codec_steps >= 1 && vdm_steps >= 1 && codec_episodes >= 1 && vdm_episodes >= 1, ValueError, call,
              ": codec/vdm steps and episodes must be >= 1, got ", codec_steps, ", ", vdm_steps, ", ", codec_episodes,
              ", ", vdm_episodes);
    FEC_CHECK(sample_steps >= 1, ValueError, call, ": sample_steps must be >= 1, got ", sample_steps);
    FEC_CHECK(bc_epochs >= 1 && sfp_epochs >= 1, ValueError, call, ": epochs must be >= 1, got ", bc_epochs, ", ",
              sfp_epochs);
    FEC_CHECK(nofuture == "model" || nofuture == "static", ValueError, call,
              ": nofuture must be 'model' or 'static', got '", nofuture, "'");
    FEC_CHECK(gen_twin == "grounding" || gen_twin == "expert", ValueError, call,
              ": gen_twin must be 'grounding' or 'expert', got '", gen_twin, "'");
    FEC_CHECK(nominal_length == "median_demo", ValueError, call, ": nominal_length must be 'median_demo', got '",
              nominal_length, "'");
    FEC_CHECK(rl_steps >= 1 && rl_eval_every >= 1 && rl_eval_episodes >= 1 && rl_batch >= 1, ValueError, call,
              ": RL steps, eval_every, eval episodes and batch must be >= 1, got ", rl_steps, ", ", rl_eval_every,
              ", ", rl_eval_episodes, ", ", rl_batch);
    FEC_CHECK(rl_buffer >= rl_batch, ValueError, call, ": rl_buffer ", rl_buffer, " is smaller than rl_batch ", rl_batch);
    FEC_CHECK(rl_update_after >= rl_batch, ValueError, call, ": rl_update_after ", rl_update_after,
              " is smaller than rl_batch ", rl_batch, " (the first update samples a whole batch)");
    FEC_CHECK(!rl_hidden.empty(), ValueError, call, ": rl_hidden lists no layer");
    for (auto h : rl_hidden) FEC_CHECK(h >= 1, ValueError, call, ": an rl_hidden width must be >= 1, got ", h);
    FEC_CHECK(eval_episodes >= 1, ValueError, call, ": eval_episodes must be >= 1, got ", eval_episodes);
    FEC_CHECK(robustness_episodes >= 0, ValueError, call, ": robustness_episodes must be >= 0, got ",
              robustness_episodes);
    for (int w : windows)
      FEC_CHECK(w >= -6 && w <= 6, ValueError, call, ": a distinct window's shift must be in -6..6 (offset 6 of a ",
                "28-frame source), got ", w);
    for (int s : shifts)
      FEC_CHECK(s > -16 && s < 16, ValueError, call, ": a shift must be in -15..15 for T = 16, got ", s);
    for (double r : rates) FEC_CHECK(r > 0 && r <= 4, ValueError, call, ": a rate must be in (0, 4], got ", r);
  }
};

/// The ten kitchen tasks (kitchen/tasks.hpp's order): the 8 CALVIN-style ones, then the 2
/// RoboCasa-style.
inline std::vector<std::string> all_kitchen_tasks() {
  return {"open_drawer", "close_drawer", "turn_on_lightbulb", "turn_off_lightbulb", "turn_on_led",
          "turn_off_led", "push_into_drawer", "move_slider_left", "CloseDrawer", "OpenSingleDoor"};
}

inline Protocol paper_protocol() {
  Protocol p;
  p.preset = "paper";
  p.tasks = all_kitchen_tasks();
  p.seeds = {42, 43, 44};
  return p;
}

/// Every task, condition and controller, one seed, small budgets: minutes on 2 cores.
inline Protocol smoke_protocol() {
  Protocol p;
  p.preset = "smoke";
  p.tasks = all_kitchen_tasks();
  p.seeds = {42};
  p.demos = 6;
  p.codec_steps = 40, p.codec_episodes = 1, p.codec_batch = 8;
  p.vdm_steps = 40, p.vdm_episodes = 2, p.vdm_batch = 2;
  p.sample_steps = 4;
  p.bc_epochs = 6, p.bc_patience = 0;
  p.sfp_epochs = 6, p.sfp_patience = 0;
  p.rl_steps = 100, p.rl_warmup = 32, p.rl_update_after = 32, p.rl_eval_every = 50;
  p.rl_eval_episodes = 1;
  p.rl_batch = 32, p.rl_buffer = 1000;
  p.rl_hidden = {64, 64};
  p.eval_episodes = 2;
  p.robustness_episodes = 1;
  p.shifts = {-6, 0, 6};
  p.windows = {-6, 0, 6};
  p.rates = {0.75, 1.25};
  p.max_steps = 80;
  return p;
}

inline Protocol preset_protocol(const std::string& name) {
  if (name == "paper") return paper_protocol();
  FEC_CHECK(name == "smoke", ValueError, "preset_protocol(): unknown preset '", name, "' (smoke, paper)");
  return smoke_protocol();
}

/// `--shard i/n`: this process runs the work units whose index k has k % n == i.
struct Shard {
  int index = 0, count = 1;
  bool owns(std::size_t unit) const { return static_cast<int>(unit % static_cast<std::size_t>(count)) == index; }
  std::string to_string() const { return std::to_string(index) + "/" + std::to_string(count); }
};

inline Shard parse_shard(const std::string& text) {
  int i = -1, n = 0;
  char tail = 0;
  const int got = std::sscanf(text.c_str(), "%d/%d%c", &i, &n, &tail);
  FEC_CHECK(got == 2 && n >= 1 && i >= 0 && i < n, ValueError, "parse_shard(): expected i/n with 0 <= i < n, got '",
            text, "'");
  return {i, n};
}

/// Seconds per unit of work, measured on the 2-core development VM with one thread
/// (docs/experiment.md: the smoke and medium runs' unit times); the estimate is their sum over
/// the protocol's counts, an upper bound on episodes (each is taken to last max_steps), a guide
/// and not a promise.
struct UnitCosts {
  double demo_steps = 35;            ///< mean steps of an expert demonstration
  double bc_sample_epoch = 0.00017;  ///< one BC training sample per epoch (frozen-encoder embeddings)
  double sfp_sample_epoch = 0.0003;
  double codec_step = 0.29;          ///< batch 8 at 64x64
  double vdm_clip_step = 0.16;       ///< one clip of a batch, one step
  double ddim_step = 0.11;           ///< one DDIM step of one generated clip, decoding included
  double env_step = 0.0015;          ///< one closed-loop control step (render, encode, policy)
  double td3_update = 0.08;          ///< one TD3 update at batch 256, 512-512-256 networks
};

struct Estimate {
  double seconds = 0;
  nlohmann::json phases;
};

/// The run's time estimate per phase.
inline Estimate estimate(const Protocol& p, const UnitCosts& c = {}) {
  const double tasks = double(p.tasks.size()), seeds = double(p.seeds.size()), steps = double(p.max_steps);
  const double samples = tasks * p.demos * c.demo_steps;
  double width = 0;  // the TD3 update's cost grows with the batch and the networks' widths
  for (auto h : p.rl_hidden) width += double(h);
  const double td3 = c.td3_update * double(p.rl_batch) / 256.0 * width / 1280.0;
  Estimate e;
  auto add = [&](const char* name, double s) {
    e.phases[name] = s;
    e.seconds += s;
  };
  add("video_diffusion", p.codec_steps * c.codec_step * p.codec_batch / 8.0 + p.vdm_steps * c.vdm_clip_step * p.vdm_batch);
  add("futures", tasks * std::max(p.eval_episodes, p.robustness_episodes) * p.sample_steps * c.ddim_step);
  add("training", seeds * 2 * samples * (p.bc_epochs * c.bc_sample_epoch + p.sfp_epochs * c.sfp_sample_epoch));
  const double rl_evals = double(p.rl_steps) / double(p.rl_eval_every) + 1;
  const double gen_clips = double(p.rl_steps) / c.demo_steps;  // GenFuture: one clip per training episode
  add("bc_rl", seeds * tasks *
                   (4 * (double(p.rl_steps) * (td3 + c.env_step) + rl_evals * p.rl_eval_episodes * steps * c.env_step) +
                    gen_clips * p.sample_steps * c.ddim_step));
  add("evaluation", seeds * tasks * 3 * 4 * p.eval_episodes * steps * c.env_step);
  const double transforms = double(p.shifts.size() + p.windows.size() + p.rates.size());
  add("robustness", seeds * tasks * transforms * 2 * p.robustness_episodes * steps * c.env_step);
  return e;
}

}  // namespace fec::experiment

// fec-experiment: the paper's study (Sec. IV, Table I, Fig. 5) on the analytic kitchen, from one
// command. Every number it writes is produced by the run itself.
//
//   1. demonstrations of the ten tasks by the scripted experts (with robot-free twin renders);
//   2. the video diffusion model (codec, then the twin-to-robot VDM with the mask-free branch)
//      trained on paired twin/robot clips;
//   3. grounding: each task's instruction through the rule-based reasoner to a TaskSpec, rolled
//      out robot-free (the digital twin); GenFuture clips are generated from the episode's first
//      frame, that twin video and the instruction;
//   4. per seed: BC on GT futures, a NoFuture BC without future input, the SFP baseline (both
//      kinds too), and BC+RL by TD3 residual fine-tuning under each of the four conditions;
//   5. evaluation under NoFuture, GTFuture, GenFuture and WrongFuture of BC, BC+RL and SFP;
//   6. temporal robustness of BC under GT and generated futures (shifts, distinct windows,
//      rate warps);
//   7. the results folder (docs/experiment.md): tables (Markdown, CSV), per-episode records
//      (JSONL), BC+RL curves (CSV, SVG), strips (PNG), fingerprint, phase times, index.html.
//
//   fec-experiment --preset smoke --out results/smoke          (minutes on 2 cores)
//   fec-experiment --preset paper --out results/paper [--shard 0/4]
//   fec-experiment merge --out results/paper results/shard0 results/shard1 ...
//
// A rerun with the same --out resumes: finished units are skipped, and the tables are rebuilt
// from the record files. The same seeds give the same tables.
#define STB_IMAGE_WRITE_IMPLEMENTATION
#include <CLI/CLI.hpp>
#include <charconv>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include <fec/core/parallel.hpp>
#include <fec/core/progress.hpp>
#include <fec/diffusion.hpp>
#include <fec/grounding.hpp>
#if defined(FEC_HAS_CURL) && FEC_HAS_CURL
#include <fec/grounding/http_reasoner.hpp>
#endif
#include <fec/io/state_dict.hpp>
#include <fec/io/tensor_file.hpp>
#include <kitchen/bcrl.hpp>
#include <kitchen/sfp.hpp>
#include <kitchen/video_clips.hpp>

#include "experiment/protocol.hpp"
#include "experiment/records.hpp"
#include "experiment/report.hpp"
#include "kitchen_codec.hpp"
#include "kitchen_vdm.hpp"

namespace {

using namespace fec;
using conditioning::FutureCondition;
using experiment::CurvePoint;
using experiment::EpisodeRecord;
using experiment::Protocol;
using kitchen::Episode;
using kitchen::Image;
using kitchen::TaskId;
namespace fs = std::filesystem;

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

std::string condition_name(FutureCondition c) { return std::string(conditioning::to_string(c)); }

constexpr FutureCondition kConditions[] = {FutureCondition::no_future, FutureCondition::gt_future,
                                           FutureCondition::gen_future, FutureCondition::wrong_future};

/// The whole run: the protocol, the results folder and the models, loaded or trained on demand.
class Experiment {
 public:
  Experiment(Protocol p, experiment::Store store, experiment::Shard shard, std::string ontology,
             std::unique_ptr<grounding::Reasoner> reasoner, bool progress)
      : p_(std::move(p)), store_(std::move(store)), shard_(shard), ontology_path_(std::move(ontology)),
        reasoner_(std::move(reasoner)), progress_(progress) {
    for (const auto& name : p_.tasks) tasks_.push_back(kitchen::task_from_name(name));
    eval_opt_.max_steps = p_.max_steps;
    eval_opt_.record = record_options();
  }

  kitchen::RecordOptions record_options() const {
    kitchen::RecordOptions r;
    r.width = r.height = p_.size;
    return r;
  }
  index_t n_tasks() const { return static_cast<index_t>(tasks_.size()); }
  std::string task_name(index_t t) const { return p_.tasks[static_cast<std::size_t>(t)]; }
  std::string benchmark(index_t t) const {
    return kitchen::task_info(tasks_[static_cast<std::size_t>(t)]).scene == kitchen::SceneKind::calvin ? "CALVIN"
                                                                                                      : "RoboCasa";
  }
  std::uint64_t eval_seed(index_t t, int i) const { return kitchen::bc_eval_seed(t, i); }

  // ------------------------------------------------------------------------------------------
  // Units: run `body` unless done, time it, mark it. A unit's seconds are its own: the time of
  // the units it started (a model it needed) and of recording demonstrations is left out.
  template <class Body>
  void unit(const std::string& name, Body&& body) {
    if (store_.done(name)) return;
    std::fprintf(stderr, "fec-experiment: %s\n", name.c_str());
    const double outer = nested_seconds_;
    nested_seconds_ = 0;
    const auto t0 = std::chrono::steady_clock::now();
    nlohmann::json info = body();
    const double total = seconds_since(t0);
    info["seconds"] = total - nested_seconds_;
    nested_seconds_ = outer + total;
    store_.finish(name, info);
  }

  // ------------------------------------------------------------------------------------------
  // 1. Demonstrations (in memory; recorded when a training unit first needs them).
  const std::vector<std::vector<Episode>>& demos() {
    if (!demos_.empty()) return demos_;
    const auto t0 = std::chrono::steady_clock::now();
    demos_.resize(tasks_.size());
    int failed = 0;
    for (index_t t = 0; t < n_tasks(); ++t) {
      ProgressBar bar("demonstrations " + task_name(t), p_.demos, stderr, progress_);
      for (int i = 0; i < p_.demos; ++i) {
        Episode ep = kitchen::record_episode(tasks_[t], kitchen::bc_train_seed(t, i), record_options());
        if (ep.succeeded()) {
          ep.robot_free_frames.clear();  // BC reads the camera, the states and the actions only
          demos_[t].push_back(std::move(ep));
        } else {
          ++failed;  // the expert's failures are not demonstrations
        }
        bar.update(i + 1);
      }
      bar.finish();
      FEC_CHECK(!demos_[t].empty(), ValueError, "the expert failed all ", p_.demos,
                " demonstrations of ", task_name(t));
    }
    const double seconds = seconds_since(t0);
    nested_seconds_ += seconds;
    if (!store_.done("demonstrations")) store_.finish("demonstrations", {{"seconds", seconds}, {"failed", failed}});
    std::fprintf(stderr, "fec-experiment: demonstrations recorded in %.1f s (%d expert failures dropped)\n", seconds,
                 failed);
    return demos_;
  }

  /// The length a generated clip is spread over for task t: the median length of its training
  /// demonstrations (the nominal duration, known at deployment from the training data).
  int nominal_length(index_t t) {
    if (!nominal_lengths_.empty()) return nominal_lengths_[static_cast<std::size_t>(t)];
    const std::string name = "demo_lengths";
    unit(name, [&] {
      nlohmann::json lengths;
      for (index_t k = 0; k < n_tasks(); ++k) {
        std::vector<int> l;
        for (const auto& ep : demos()[k]) l.push_back(ep.steps());
        std::sort(l.begin(), l.end());
        lengths[task_name(k)] = l[l.size() / 2];
      }
      return nlohmann::json{{"median_steps", lengths}};
    });
    const nlohmann::json lengths = store_.info(name)->at("median_steps");  // read once, not per episode
    for (index_t k = 0; k < n_tasks(); ++k) nominal_lengths_.push_back(lengths.at(task_name(k)).get<int>());
    return nominal_lengths_[static_cast<std::size_t>(t)];
  }

  // ------------------------------------------------------------------------------------------
  // 2. The video diffusion model.
  diffusion::LatentAutoencoderOptions codec_options() const {
    auto o = examples::kitchen_codec_options();
    examples::finish_codec_options(o);
    return o;
  }

  const diffusion::RobotInpaintingPipeline<float>& pipeline() {
    if (pipeline_) return *pipeline_;
    const fs::path codec_file = store_.path("models/codec.safetensors"), unet_file = store_.path("models/vdm.safetensors");
    unit("video_diffusion/codec", [&] {
      examples::FrameSet frames;
      examples::collect_codec_frames(frames, 0, p_.codec_episodes, 4, p_.size);
      const Tensor<float> x = kitchen::images_to_tensor(frames.images);
      Generator gen(0);
      diffusion::LatentAutoencoder<float> model(codec_options(), gen);
      diffusion::AutoencoderTrainOptions to{.steps = p_.codec_steps, .batch_size = p_.codec_batch};
      to.warmup_steps = std::min<index_t>(to.warmup_steps, to.steps);
      to.progress = progress_;
      const auto r = diffusion::train_autoencoder(model, x, to, gen);
      const float scale = diffusion::fit_scaling_factor(model, x);
      fs::create_directories(codec_file.parent_path());
      io::save_state_dict<float>(codec_file, model);
      const auto m = diffusion::reconstruction_metrics(model, x);
      return nlohmann::json{{"frames", x.size(0)}, {"steps", r.steps}, {"final_loss", r.final_loss},
                            {"scaling_factor", scale}, {"train_psnr", m.psnr}};
    });
    Generator codec_gen(0);
    codec_ = std::make_unique<diffusion::LatentAutoencoder<float>>(codec_options(), codec_gen);
    io::load_state_dict<float>(codec_file, *codec_);
    nn::eval<float>(*codec_);
    diffusion::VideoUNetOptions uo{};
    uo.latent_channels = codec_options().latent_channels;
    uo.use_branch = true;
    unit("video_diffusion/vdm", [&] {
      const auto clips = examples::record_clips(0, p_.vdm_episodes, 16, p_.size);
      const auto lat = examples::encode_clips(*codec_, clips, true);
      Generator gen(0);
      diffusion::VideoUNet<float> model(uo, gen);
      diffusion::DiffusionTrainerOptions to{};
      to.adamw.lr = p_.vdm_lr;
      diffusion::DiffusionTrainer<float> trainer(model, to);
      const fs::path ckpt = store_.path("models/vdm_checkpoint.safetensors");
      if (fs::exists(ckpt)) trainer.load_checkpoint(ckpt, gen);  // a killed run goes on from its checkpoint
      const auto source = examples::clip_batch_source(lat, clips, p_.vdm_batch, true);
      const auto r = trainer.train(source, gen, {.steps = p_.vdm_steps, .checkpoint = ckpt, .checkpoint_every = 250, .progress = progress_});
      trainer.ema().apply_to();
      io::save_state_dict<float>(unet_file, model);
      return nlohmann::json{{"clips", clips.size()}, {"steps", trainer.step_count()}, {"mean_loss", r.mean_loss},
                            {"last_loss", r.last_loss}, {"parameters", nn::num_parameters<float>(model)}};
    });
    Generator unet_gen(0);
    unet_ = std::make_unique<diffusion::VideoUNet<float>>(uo, unet_gen);
    io::load_state_dict<float>(unet_file, *unet_);
    nn::eval<float>(*unet_);
    pipeline_ = std::make_unique<diffusion::RobotInpaintingPipeline<float>>(*codec_, *unet_);
    return *pipeline_;
  }

  // ------------------------------------------------------------------------------------------
  // 3. Grounding and generated futures.

  /// The robot-free digital-twin video of task t from seed's initial state: the instruction
  /// grounded by the rule reasoner, the TaskSpec rolled out, every frame rendered without the arm.
  std::vector<Image> twin_video(index_t t, std::uint64_t seed, nlohmann::json* spec_out) {
    const auto& info = kitchen::task_info(tasks_[t]);
    const kitchen::SceneState start = kitchen::sample_initial_state(tasks_[t], seed);
    const grounding::SceneState g_start = grounding::SceneState::from_json(kitchen::to_json(start));
    const std::string scene(kitchen::scene_name(info.scene));
    if (!ontologies_.count(scene)) ontologies_.emplace(scene, grounding::load_ontology(ontology_path_, scene));
    const grounding::Ontology ontology = ontologies_.at(scene).initialise(g_start);
    const grounding::Grounding g = reasoner_->ground(info.instruction, ontology);
    const grounding::Rollout rollout = grounding::roll_out(g.spec, ontology);
    if (spec_out) *spec_out = {{"spec", g.spec.to_json()}, {"source", g.source}};
    const kitchen::Camera cam = kitchen::static_camera(info.scene, p_.size, p_.size);
    std::vector<Image> frames;
    for (const auto& s : rollout.frames)
      frames.push_back(renderer_.render(kitchen::scene_state_from_json(s.to_json()), cam, /*with_robot=*/false));
    return frames;
  }

  /// The generated future clip (16 frames) of an episode of task t from `seed`.
  std::vector<Image> generate_future(index_t t, std::uint64_t seed, nlohmann::json* spec_out = nullptr) {
    const auto& info = kitchen::task_info(tasks_[t]);
    std::vector<Image> twin;
    if (p_.gen_twin == "expert") {  // the oracle of the twin's timing (analysis): the expert's robot-free frames
      const Episode ep = kitchen::record_episode(tasks_[t], seed, record_options());
      for (int i : kitchen::clip_steps(ep.steps(), 16)) twin.push_back(ep.robot_free_frames[static_cast<std::size_t>(i)]);
      if (spec_out) *spec_out = {{"source", "expert_twin"}, {"steps", ep.steps()}};
    } else {
      twin = twin_video(t, seed, spec_out);
    }
    const kitchen::Camera cam = kitchen::static_camera(info.scene, p_.size, p_.size);
    const Image first = renderer_.render(kitchen::sample_initial_state(tasks_[t], seed), cam, /*with_robot=*/true);
    diffusion::SamplerOptions so{};
    so.steps = p_.sample_steps;
    Generator gen(seed * 7919 + static_cast<std::uint64_t>(t));
    const auto& model = pipeline();  // trained first if need be, outside the guard below
    NoGradGuard no_grad;
    const Tensor<float> video =
        model.generate(kitchen::images_to_tensor(std::vector<Image>{first}), examples::video_tensor(twin),
                            {std::string(info.instruction)}, gen, so);
    return examples::video_frames(video);
  }

  /// The evaluation seeds' generated futures of task t, made once and kept in
  /// models/futures/<task>.safetensors with the grounded specs in futures/<task>.json.
  const std::map<std::uint64_t, std::vector<Image>>& eval_futures(index_t t) {
    auto it = futures_.find(t);
    if (it != futures_.end()) return it->second;
    const std::string name = task_name(t);
    const fs::path file = store_.path("models/futures/" + name + ".safetensors");
    unit("futures/" + name, [&] {
      std::map<std::string, Tensor<float>> tensors;
      nlohmann::json specs;
      const int n = std::max(p_.eval_episodes, p_.robustness_episodes);
      ProgressBar bar("generating futures " + name, n, stderr, progress_);
      for (int i = 0; i < n; ++i) {
        const std::uint64_t s = eval_seed(t, i);
        nlohmann::json spec;
        const auto clip = generate_future(t, s, &spec);
        tensors["seed_" + std::to_string(s)] = kitchen::images_to_tensor(clip);
        specs[std::to_string(s)] = spec;
        bar.update(i + 1);
      }
      bar.finish();
      fs::create_directories(file.parent_path());
      io::save_tensors(file, tensors, {{"producer", "fec-experiment"}});
      experiment::write_text(store_.path("futures/" + name + ".json"), specs.dump(2) + "\n");
      return nlohmann::json{{"clips", n}};
    });
    std::map<std::uint64_t, std::vector<Image>> clips;
    for (const auto& [key, x] : io::load_tensors<float>(file)) {
      std::vector<Image> frames;
      for (index_t k = 0; k < x.size(0); ++k) frames.push_back(kitchen::tensor_to_image(x.select0(k)));
      clips[std::stoull(key.substr(5))] = std::move(frames);
    }
    return futures_.emplace(t, std::move(clips)).first->second;
  }

  /// The episode a future condition reads for task t from `seed` (nullopt for NoFuture);
  /// `generated` makes GenFuture clips of seeds that are not evaluation seeds (BC+RL training).
  Episode future_source(index_t t, std::uint64_t seed, FutureCondition c) {
    switch (c) {
      case FutureCondition::gt_future: return kitchen::record_episode(tasks_[t], seed, record_options());
      case FutureCondition::wrong_future:
        return kitchen::record_episode(tasks_[(t + 1) % n_tasks()], seed, record_options());
      case FutureCondition::gen_future: {
        const auto& cached = eval_futures(t);
        const auto it = cached.find(seed);
        const std::vector<Image> clip = it != cached.end() ? it->second : generate_future(t, seed);
        return kitchen::future_episode(clip, nominal_length(t), tasks_[t], seed);
      }
      case FutureCondition::no_future: break;
    }
    return Episode{};
  }

  // ------------------------------------------------------------------------------------------
  // 4. Policies.
  kitchen::KitchenSfpPolicy make_sfp(bool use_future, std::uint64_t seed) const {
    auto preset = policy::sfp_fec_options();
    preset.chunk_space = policy::SfpChunkSpace::displacement;
    kitchen::KitchenSfpPolicy sfp = kitchen::make_kitchen_sfp_policy(n_tasks(), use_future, seed, preset);
    sfp.set_streaming(preset.execute, policy::FlowIntegrator::euler, 1);
    return sfp;
  }

  /// BC ("bc") or SFP ("sfp"), with future input or without ("_nofuture"), trained for `seed`.
  template <class Policy, class Train>
  void train_policy(Policy& policy, const std::string& name, std::uint64_t seed, Train&& train) {
    const fs::path file = store_.path("models/" + name + "_" + std::to_string(seed) + ".safetensors");
    unit("train/" + std::to_string(seed) + "/" + name, [&] {
      policy::BCDataset<float> data(policy);
      for (index_t t = 0; t < n_tasks(); ++t)
        for (const auto& ep : demos()[t]) data.add(policy, kitchen::to_bc_demo(ep, t));
      const policy::BCTrainResult r = train(data);
      fs::create_directories(file.parent_path());
      io::save_tensors(file, nn::state_dict<float>(policy), {{"producer", "fec-experiment"}});
      return nlohmann::json{{"segments", data.num_segments()}, {"samples", data.num_samples()},
                            {"epochs", r.history.size()}, {"best_epoch", r.best_epoch},
                            {"best_val_loss", r.best_val_loss}, {"train_seconds", r.seconds}};
    });
    nn::load_state_dict(policy, io::load_tensors<float>(file));
    nn::eval<float>(policy);
    nn::set_requires_grad<float>(policy, false);
  }

  kitchen::KitchenBCPolicy& bc(std::uint64_t seed, bool use_future) {
    const auto key = std::make_pair(seed, use_future);
    if (auto it = bcs_.find(key); it != bcs_.end()) return *it->second;
    auto policy = std::make_unique<kitchen::KitchenBCPolicy>(kitchen::make_kitchen_bc_policy(n_tasks(), use_future, seed));
    policy::BCTrainOptions to;
    to.epochs = p_.bc_epochs, to.patience = p_.bc_patience, to.seed = seed, to.progress = progress_;
    train_policy(*policy, use_future ? "bc" : "bc_nofuture", seed,
                 [&](const policy::BCDataset<float>& d) { return policy::train_bc(*policy, d, to); });
    return *bcs_.emplace(key, std::move(policy)).first->second;
  }

  kitchen::KitchenSfpPolicy& sfp(std::uint64_t seed, bool use_future) {
    const auto key = std::make_pair(seed, use_future);
    if (auto it = sfps_.find(key); it != sfps_.end()) return *it->second;
    auto policy = std::make_unique<kitchen::KitchenSfpPolicy>(make_sfp(use_future, seed));
    policy::SfpTrainOptions to = policy::sfp_fec_train_options();
    to.epochs = p_.sfp_epochs, to.patience = p_.sfp_patience, to.seed = seed, to.progress = progress_;
    train_policy(*policy, use_future ? "sfp" : "sfp_nofuture", seed,
                 [&](const policy::BCDataset<float>& d) { return policy::train_sfp(*policy, d, to); });
    return *sfps_.emplace(key, std::move(policy)).first->second;
  }

  /// The model and the condition it runs under for a table column: NoFuture is the model
  /// trained without future input (protocol nofuture = "model") or the future model on the
  /// null clip ("static").
  bool uses_future_model(FutureCondition c) const { return c != FutureCondition::no_future || p_.nofuture == "static"; }

  // ------------------------------------------------------------------------------------------
  // 5. BC and SFP evaluation: unit eval/<controller>/<seed>/<task>.
  void evaluate_policy(const std::string& controller, std::uint64_t seed, index_t t) {
    const std::string unit_name = "eval/" + controller + "/" + std::to_string(seed) + "/" + task_name(t);
    unit(unit_name, [&] {
      std::vector<EpisodeRecord> records;
      ProgressBar bar(unit_name, p_.eval_episodes * 4, stderr, progress_);
      int done = 0;
      for (FutureCondition c : kConditions) {
        for (int i = 0; i < p_.eval_episodes; ++i) {
          const std::uint64_t s = eval_seed(t, i);
          const Episode src = future_source(t, s, c);
          const Episode* src_ptr = c == FutureCondition::no_future ? nullptr : &src;
          const kitchen::BCEpisodeResult r =
              controller == "BC" ? kitchen::run_bc_episode(bc(seed, uses_future_model(c)), tasks_[t], t, s, c, src_ptr, eval_opt_)
                                 : kitchen::run_sfp_episode(sfp(seed, uses_future_model(c)), tasks_[t], t, s, c, src_ptr,
                                                            eval_opt_);
          records.push_back(record(controller, t, c, seed, s, r.success, r.invalid, r.steps));
          bar.update(++done);
        }
      }
      bar.finish();
      store_.write_records(unit_name, records);
      return nlohmann::json{{"episodes", records.size()}};
    });
  }

  EpisodeRecord record(const std::string& controller, index_t t, FutureCondition c, std::uint64_t seed,
                       std::uint64_t episode, bool success, bool invalid, int steps,
                       const std::string& transform = "identity") const {
    return {controller, benchmark(t), task_name(t), condition_name(c), transform, seed, episode, success, invalid, steps};
  }

  // ------------------------------------------------------------------------------------------
  // BC+RL: unit rl/<seed>/<task>/<condition>: fine-tuning under the condition (curve records),
  // then the evaluation under the same condition (episode records).
  struct ResidualParts {
    policy::ResidualActorOptions ao;
    policy::ResidualCriticOptions co;
  };
  ResidualParts residual_parts(const kitchen::KitchenBCPolicy& base) const {
    ResidualParts r;
    r.ao.feature_dim = base.feature_dim();
    r.ao.cond_dim = base.cond_dim();
    r.ao.hidden.assign(p_.rl_hidden.begin(), p_.rl_hidden.end());
    r.co.feature_dim = r.ao.feature_dim;
    r.co.cond_dim = r.ao.cond_dim;
    r.co.hidden = r.ao.hidden;
    return r;
  }

  kitchen::FutureProvider provider(index_t t, FutureCondition c) {
    if (c == FutureCondition::no_future) return {};
    return [this, t, c](std::uint64_t seed) { return future_source(t, seed, c); };
  }

  fs::path residual_file(std::uint64_t seed, index_t t, FutureCondition c) const {
    return store_.path("models/bcrl/" + std::to_string(seed) + "/" + task_name(t) + "_" + condition_name(c) +
                       ".safetensors");
  }

  void bcrl(std::uint64_t seed, index_t t, FutureCondition c) {
    const std::string unit_name = "rl/" + std::to_string(seed) + "/" + task_name(t) + "/" + condition_name(c);
    unit(unit_name, [&] {
      kitchen::KitchenBCPolicy& base = bc(seed, uses_future_model(c));
      const ResidualParts parts = residual_parts(base);
      Generator gen(seed);
      policy::ResidualActor<float> actor(parts.ao, gen);
      policy::ResidualCritic<float> c1(parts.co, gen), c2(parts.co, gen);
      policy::ResidualTrainOptions to;
      to.td3 = policy::residual_td3_options(parts.ao);
      to.td3.actor_lr = p_.rl_lr;
      to.td3.critic_lr = p_.rl_critic_lr;
      to.td3.critic_warmup = p_.rl_critic_warmup;
      to.td3.start_steps = p_.rl_warmup;
      to.td3.batch_size = p_.rl_batch;
      to.total_steps = p_.rl_steps;
      to.update_after = p_.rl_update_after;
      to.buffer_capacity = p_.rl_buffer;
      to.eval_every = p_.rl_eval_every;
      to.eval_episodes = p_.rl_eval_episodes;
      to.train_seed = 2000000 + 100000 * static_cast<std::uint64_t>(t);
      to.eval_seed = eval_seed(t, 0);
      to.seed = seed;
      to.progress = progress_;
      policy::ResidualTD3<float> agent(std::move(actor), std::move(c1), std::move(c2), to.td3);
      kitchen::ResidualKitchenTask<kitchen::KitchenBCPolicy> train_task(base, tasks_[t], t, c, eval_opt_, provider(t, c)),
          eval_task(base, tasks_[t], t, c, eval_opt_, provider(t, c));
      const auto r = policy::train_residual<float>(agent, train_task, eval_task, to);
      std::vector<CurvePoint> curve;
      for (const auto& e : r.evaluations)
        curve.push_back({benchmark(t), task_name(t), condition_name(c), seed, e.step, e.success_rate});
      const fs::path file = residual_file(seed, t, c);
      fs::create_directories(file.parent_path());
      io::save_tensors(file, nn::state_dict<float>(agent.actor()), {{"producer", "fec-experiment"}});
      // The evaluation under the same condition, on the evaluation seeds.
      std::vector<EpisodeRecord> records;
      ProgressBar bar(unit_name + " evaluation", p_.eval_episodes, stderr, progress_);
      for (int i = 0; i < p_.eval_episodes; ++i) {
        const std::uint64_t s = eval_seed(t, i);
        const auto ep = residual_episode(agent.actor(), eval_task, s, nullptr);
        records.push_back(record("BC+RL", t, c, seed, s, ep.success, ep.invalid, ep.steps));
        bar.update(i + 1);
      }
      bar.finish();
      store_.write_records("curve/" + std::to_string(seed) + "/" + task_name(t) + "/" + condition_name(c), curve);
      store_.write_records("eval/BC+RL/" + std::to_string(seed) + "/" + task_name(t) + "/" + condition_name(c), records);
      return nlohmann::json{{"training_episodes", r.episodes}, {"train_seconds", r.seconds},
                            {"final_success", r.evaluations.empty() ? 0.0 : r.evaluations.back().success_rate}};
    });
  }

  /// One BC+RL episode with the deterministic residual; `frames` (when given) collects the
  /// camera frames of the episode.
  template <class Task>
  kitchen::BCEpisodeResult residual_episode(policy::ResidualActor<float>& actor, Task& task, std::uint64_t seed,
                                            std::vector<Image>* frames) {
    const std::size_t a = static_cast<std::size_t>(actor.options().action_dim);
    std::vector<float> action(a), delta(a);
    kitchen::BCEpisodeResult out;
    task.reset(seed);
    if (frames) frames->push_back(task.env().observation().rgb);
    while (!task.done()) {
      const auto o = task.observation();
      actor.act_into(o.features, o.g, o.base, action, delta);
      const rl::FecRewardEvents ev = task.step(std::span<const float>(action));
      ++out.steps;
      out.success = out.success || ev.success;
      out.invalid = out.invalid || ev.broken;
      if (frames) frames->push_back(task.env().observation().rgb);
    }
    return out;
  }

  // ------------------------------------------------------------------------------------------
  // 6. Temporal robustness: unit robustness/<seed>/<task>: BC under GT and generated futures.
  std::vector<conditioning::FutureTransform> transforms() const {
    std::vector<conditioning::FutureTransform> out;
    for (int s : p_.shifts) out.push_back(conditioning::Shift{s});
    for (int s : p_.windows) out.push_back(conditioning::DistinctWindow{s, 6});
    for (double r : p_.rates) out.push_back(conditioning::RateWarp{r});
    return out;
  }

  void robustness(std::uint64_t seed, index_t t) {
    if (p_.robustness_episodes == 0) return;
    const std::string unit_name = "robustness/" + std::to_string(seed) + "/" + task_name(t);
    unit(unit_name, [&] {
      std::vector<EpisodeRecord> records;
      const auto grid = transforms();
      constexpr FutureCondition conditions[] = {FutureCondition::gt_future, FutureCondition::gen_future};
      // Each episode's future, read once for all the transforms.
      std::vector<Episode> sources;
      for (FutureCondition c : conditions)
        for (int i = 0; i < p_.robustness_episodes; ++i) sources.push_back(future_source(t, eval_seed(t, i), c));
      ProgressBar bar(unit_name, static_cast<long>(grid.size()) * 2 * p_.robustness_episodes, stderr, progress_);
      int done = 0;
      for (const auto& tr : grid) {
        kitchen::BCEvalOptions opt = eval_opt_;
        opt.transform = tr;
        for (std::size_t ci = 0; ci < 2; ++ci)
          for (int i = 0; i < p_.robustness_episodes; ++i) {
            const FutureCondition c = conditions[ci];
            const std::uint64_t s = eval_seed(t, i);
            const Episode& src = sources[ci * static_cast<std::size_t>(p_.robustness_episodes) + static_cast<std::size_t>(i)];
            const auto r = kitchen::run_bc_episode(bc(seed, true), tasks_[t], t, s, c, &src, opt);
            records.push_back(record("BC", t, c, seed, s, r.success, r.invalid, r.steps, conditioning::to_string(tr)));
            bar.update(++done);
          }
      }
      bar.finish();
      store_.write_records(unit_name, records);
      return nlohmann::json{{"episodes", records.size()}};
    });
  }

  // ------------------------------------------------------------------------------------------
  // The sharded grid of units, in a fixed order.
  void run_grid() {
    std::size_t k = 0;
    for (std::uint64_t seed : p_.seeds)
      for (index_t t = 0; t < n_tasks(); ++t) {
        if (shard_.owns(k++)) evaluate_policy("BC", seed, t);
        if (shard_.owns(k++)) evaluate_policy("SFP", seed, t);
        for (FutureCondition c : kConditions)
          if (shard_.owns(k++)) bcrl(seed, t, c);
        if (shard_.owns(k++)) robustness(seed, t);
      }
  }

  // ------------------------------------------------------------------------------------------
  // 7. The report: rebuilt from the record files every time.

  /// Task t's strip: the generated future (first evaluation seed) above the rollout of BC+RL
  /// fine-tuned under GenFuture (the first seed's; BC alone until it exists), both 16 frames.
  std::string strip_png(index_t t) {
    const std::uint64_t seed = p_.seeds.front(), s = eval_seed(t, 0);
    const std::vector<Image>& gen = eval_futures(t).at(s);
    kitchen::KitchenBCPolicy& base = bc(seed, true);
    const ResidualParts parts = residual_parts(base);
    Generator g(seed);
    policy::ResidualActor<float> actor(parts.ao, g);  // delta = 0: BC alone
    const fs::path file = residual_file(seed, t, FutureCondition::gen_future);
    if (fs::exists(file)) nn::load_state_dict(actor, io::load_tensors<float>(file));
    kitchen::ResidualKitchenTask<kitchen::KitchenBCPolicy> task(base, tasks_[t], t, FutureCondition::gen_future, eval_opt_,
                                                                provider(t, FutureCondition::gen_future));
    std::vector<Image> frames;
    residual_episode(actor, task, s, &frames);
    std::vector<Image> rollout;
    for (int i : kitchen::clip_steps(static_cast<int>(frames.size()) - 1, static_cast<int>(gen.size())))
      rollout.push_back(frames[static_cast<std::size_t>(i)]);
    const fs::path png = store_.path("strips/" + task_name(t) + ".png");
    fs::create_directories(png.parent_path());
    kitchen::write_png_strip(png.string(), {gen, rollout});
    return experiment::read_text(png);
  }

  void report(bool with_strips, double wall_seconds) {
    const auto t0 = std::chrono::steady_clock::now();
    const auto episodes = store_.read_records<EpisodeRecord>("eval");
    auto robustness_records = store_.read_records<EpisodeRecord>("robustness");
    std::vector<EpisodeRecord> all = episodes;
    all.insert(all.end(), robustness_records.begin(), robustness_records.end());
    std::string jsonl;
    for (const auto& r : all) jsonl += r.to_json().dump() + "\n";
    experiment::write_text(store_.path("episodes.jsonl"), jsonl);

    const auto table = experiment::success_table(episodes, p_.tasks);
    experiment::write_text(store_.path("tables/success.md"),
                           "# Success rate (%), mean ± sample std over seeds\n\n" + experiment::success_markdown(table));
    experiment::write_text(store_.path("tables/success.csv"), experiment::success_csv(table));
    std::vector<std::string> transform_names;
    for (const auto& tr : transforms()) transform_names.push_back(conditioning::to_string(tr));
    const auto rob = experiment::robustness_table(robustness_records, "BC", transform_names);
    experiment::write_text(store_.path("tables/robustness.md"),
                           "# Temporal robustness of BC (success %, all tasks, mean ± sample std over seeds)\n\n" +
                               experiment::robustness_markdown(rob));
    experiment::write_text(store_.path("tables/robustness.csv"), experiment::robustness_csv(rob));
    const auto points = store_.read_records<CurvePoint>("curve");
    const auto curves = experiment::learning_curves(points, "CALVIN");
    experiment::write_text(store_.path("curves/bcrl_calvin.csv"), experiment::curves_csv(curves));
    const std::string svg =
        curves.by_condition.empty() ? std::string()
                                    : experiment::curves_svg(curves, "BC+RL on the CALVIN-style tasks (mean over tasks; band: std over seeds)");
    if (!svg.empty()) experiment::write_text(store_.path("curves/bcrl_calvin.svg"), svg);

    experiment::ReportInputs in;
    in.success = table;
    in.robustness = rob;
    in.curves_svg = svg;
    if (with_strips)
      for (index_t t = 0; t < n_tasks(); ++t) in.strips.emplace_back(task_name(t), strip_png(t));
    in.fingerprint = p_.to_json();
    in.phases = phase_times(wall_seconds);
    in.phases["report"] = seconds_since(t0);
    in.title = "fec-experiment: " + p_.preset + " preset";
    in.notes = "Future-Experience Conditioning on the analytic kitchen. Every number on this page was produced by "
               "this run (" + std::to_string(all.size()) + " evaluation episodes). NoFuture uses " +
               (p_.nofuture == "model" ? std::string("a model trained without future input")
                                       : std::string("the future model on the null (static) clip")) +
               ".";
    experiment::write_text(store_.path("phases.json"), in.phases.dump(2) + "\n");
    experiment::write_text(store_.path("index.html"), experiment::results_html(in));
  }

  /// Seconds per phase: the sum of the finished units' times, by the unit name's first part.
  nlohmann::json phase_times(double wall_seconds) const {
    nlohmann::json out = nlohmann::json::object();
    const fs::path dir = store_.path("units");
    if (fs::exists(dir))
      for (const auto& e : fs::recursive_directory_iterator(dir)) {
        if (!e.is_regular_file() || e.path().extension() != ".json") continue;
        const auto j = nlohmann::json::parse(experiment::read_text(e.path()));
        const std::string unit = j.value("unit", std::string());
        const std::string phase = unit.substr(0, unit.find('/'));
        out[phase] = out.value(phase, 0.0) + j.value("seconds", 0.0);
      }
    out["wall_of_this_process"] = wall_seconds;
    return out;
  }

  const Protocol& protocol() const { return p_; }

 private:
  Protocol p_;
  experiment::Store store_;
  experiment::Shard shard_;
  std::string ontology_path_;
  std::unique_ptr<grounding::Reasoner> reasoner_;
  bool progress_;
  std::vector<TaskId> tasks_;
  kitchen::BCEvalOptions eval_opt_;
  std::vector<std::vector<Episode>> demos_;
  std::vector<int> nominal_lengths_;  ///< per task, from the demo_lengths unit
  double nested_seconds_ = 0;
  std::unique_ptr<diffusion::LatentAutoencoder<float>> codec_;
  std::unique_ptr<diffusion::VideoUNet<float>> unet_;
  std::unique_ptr<diffusion::RobotInpaintingPipeline<float>> pipeline_;
  std::map<std::string, grounding::Ontology> ontologies_;
  kitchen::Renderer renderer_;
  std::map<index_t, std::map<std::uint64_t, std::vector<Image>>> futures_;
  std::map<std::pair<std::uint64_t, bool>, std::unique_ptr<kitchen::KitchenBCPolicy>> bcs_;
  std::map<std::pair<std::uint64_t, bool>, std::unique_ptr<kitchen::KitchenSfpPolicy>> sfps_;
};

/// A comma-separated list of non-negative integers (--seeds, --rl-hidden); a bad item is a
/// ValueError naming the flag and the item.
std::vector<std::uint64_t> parse_uint_list(const char* flag, const std::string& text) {
  std::vector<std::uint64_t> out;
  for (const std::string& item : kitchen::split_list(text)) {
    std::uint64_t v = 0;
    const auto [end, ec] = std::from_chars(item.data(), item.data() + item.size(), v);
    FEC_CHECK(ec == std::errc() && end == item.data() + item.size(), ValueError, flag,
              " takes comma-separated non-negative integers, got '", item, "' in '", text, "'");
    out.push_back(v);
  }
  FEC_CHECK(!out.empty(), ValueError, flag, " lists nothing");
  return out;
}

/// The first field where two fingerprints differ, for the message that refuses to mix runs.
std::string first_difference(const nlohmann::json& a, const nlohmann::json& b) {
  for (const auto& [k, v] : a.items())
    if (!b.contains(k) || b.at(k) != v)
      return k + " (" + v.dump() + " here, " + (b.contains(k) ? b.at(k).dump() : std::string("missing")) + " there)";
  return "";
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"fec-experiment: the paper's study on the analytic kitchen (tables, curves, strips, index.html)"};
  app.option_defaults()->multi_option_policy(CLI::MultiOptionPolicy::TakeLast);  // fec.sh run's defaults, then the user's
  std::string preset = "smoke", out = "results", shard_text = "0/1", tasks_arg, seeds_arg;
  std::string ontology = FEC_KITCHEN_ONTOLOGY;
  int threads = 1;
  bool quiet = false, estimate_only = false, report_only = false, no_strips = false;
  // Overrides of single protocol fields (-1: the preset's).
  int demos = -1, eval_episodes = -1, robustness_episodes = -1, bc_epochs = -1, sfp_epochs = -1, max_steps = -1;
  int codec_steps = -1, vdm_steps = -1, sample_steps = -1, rl_eval_episodes = -1, codec_episodes = -1, vdm_episodes = -1;
  std::int64_t rl_steps = -1, rl_eval_every = -1, rl_warmup = -1, rl_update_after = -1, rl_batch = -1;
  std::int64_t rl_critic_warmup = -1;
  double rl_lr = -1, rl_critic_lr = -1;
  std::string nofuture, rl_hidden, reasoner_name = "rule", gen_twin;
#if defined(FEC_HAS_CURL) && FEC_HAS_CURL
  grounding::HttpReasonerOptions http;
#endif
  app.add_option("--preset", preset, "smoke (minutes) or paper (the paper's scale)")->check(CLI::IsMember({"smoke", "paper"}));
  app.add_option("--out", out, "results folder (a rerun resumes in it)");
  app.add_option("--shard", shard_text, "i/n: run the i-th of n interleaved parts of the evaluation grid");
  app.add_option("--tasks", tasks_arg, "comma-separated task names (default: all ten)");
  app.add_option("--seeds", seeds_arg, "comma-separated training seeds (default: the preset's)");
  app.add_option("--ontology", ontology, "the kitchen ontology (JSON) the reasoner grounds instructions in");
  app.add_option("--threads", threads, "worker threads")->check(CLI::Range(1, 64));
  app.add_option("--demos", demos, "expert demonstrations per task");
  app.add_option("--eval-episodes", eval_episodes, "evaluation episodes per task, condition, controller and seed");
  app.add_option("--robustness-episodes", robustness_episodes, "robustness episodes per task, transform and condition");
  app.add_option("--bc-epochs", bc_epochs, "BC epochs");
  app.add_option("--sfp-epochs", sfp_epochs, "SFP epochs");
  app.add_option("--max-steps", max_steps, "control steps per episode");
  app.add_option("--codec-steps", codec_steps, "codec training steps");
  app.add_option("--vdm-steps", vdm_steps, "video diffusion training steps");
  app.add_option("--sample-steps", sample_steps, "DDIM steps per generated clip");
  app.add_option("--rl-steps", rl_steps, "BC+RL environment steps per task and condition");
  app.add_option("--rl-eval-every", rl_eval_every, "environment steps between BC+RL evaluations");
  app.add_option("--rl-eval-episodes", rl_eval_episodes, "episodes per BC+RL evaluation");
  app.add_option("--rl-warmup", rl_warmup, "BC+RL steps with uniform random residuals");
  app.add_option("--rl-update-after", rl_update_after, "BC+RL transitions before the first update");
  app.add_option("--rl-batch", rl_batch, "TD3 batch size");
  app.add_option("--rl-lr", rl_lr, "BC+RL actor learning rate");
  app.add_option("--rl-critic-lr", rl_critic_lr, "BC+RL critic learning rate");
  app.add_option("--rl-critic-warmup", rl_critic_warmup, "TD3 updates that train the critics only before the actor moves");
  app.add_option("--rl-hidden", rl_hidden, "comma-separated hidden widths of the residual actor and critics");
  app.add_option("--codec-episodes", codec_episodes, "expert episodes per task the codec trains on");
  app.add_option("--vdm-episodes", vdm_episodes, "paired clips per task the video diffusion model trains on");
  app.add_option("--nofuture", nofuture, "NoFuture column: model (trained without g) or static (null clip)")
      ->check(CLI::IsMember({"model", "static"}));
  app.add_option("--gen-twin", gen_twin, "GenFuture's twin video: grounding (the paper's) or expert (an oracle of its timing)")
      ->check(CLI::IsMember({"grounding", "expert"}));
  app.add_option("--reasoner", reasoner_name, "task grounding: rule (embedded) or http (an OpenAI-compatible server)")
      ->check(CLI::IsMember({"rule", "http"}));
#if defined(FEC_HAS_CURL) && FEC_HAS_CURL
  app.add_option("--endpoint", http.endpoint, "http reasoner: chat-completions URL");
  app.add_option("--model", http.model, "http reasoner: model name");
  app.add_option("--api-key-env", http.api_key_env, "http reasoner: environment variable holding the API key");
#endif
  app.add_flag("--estimate", estimate_only, "print the time estimate and stop");
  app.add_flag("--report-only", report_only, "only rebuild the tables and index.html from the records");
  app.add_flag("--no-strips", no_strips, "leave the strips out of the report");
  app.add_flag("--quiet", quiet, "no progress bars");
  std::vector<std::string> merge_dirs;
  CLI::App* merge = app.add_subcommand("merge", "merge the record files of shard folders into --out and report");
  merge->add_option("folders", merge_dirs, "results folders of the shards")->required();
  CLI11_PARSE(app, argc, argv);
  std::setvbuf(stdout, nullptr, _IOLBF, 0);
  const auto t_start = std::chrono::steady_clock::now();
  try {
    set_num_threads(threads);
    Protocol p = experiment::preset_protocol(preset);
    if (!tasks_arg.empty()) p.tasks = kitchen::split_list(tasks_arg);
    if (!seeds_arg.empty()) p.seeds = parse_uint_list("--seeds", seeds_arg);
    auto set = [](auto& field, auto value) {
      if (value >= 0) field = value;
    };
    set(p.demos, demos), set(p.eval_episodes, eval_episodes), set(p.robustness_episodes, robustness_episodes);
    set(p.bc_epochs, bc_epochs), set(p.sfp_epochs, sfp_epochs), set(p.max_steps, max_steps);
    set(p.codec_steps, codec_steps), set(p.vdm_steps, vdm_steps), set(p.sample_steps, sample_steps);
    set(p.rl_steps, rl_steps), set(p.rl_eval_every, rl_eval_every), set(p.rl_eval_episodes, rl_eval_episodes);
    set(p.rl_warmup, rl_warmup), set(p.rl_update_after, rl_update_after), set(p.rl_batch, rl_batch);
    set(p.codec_episodes, codec_episodes), set(p.vdm_episodes, vdm_episodes);
    set(p.rl_lr, rl_lr), set(p.rl_critic_lr, rl_critic_lr), set(p.rl_critic_warmup, rl_critic_warmup);
    if (!rl_hidden.empty()) {
      p.rl_hidden.clear();
      for (auto h : parse_uint_list("--rl-hidden", rl_hidden)) p.rl_hidden.push_back(static_cast<std::int64_t>(h));
    }
    if (!nofuture.empty()) p.nofuture = nofuture;
    if (!gen_twin.empty()) p.gen_twin = gen_twin;
    std::unique_ptr<grounding::Reasoner> reasoner;
    if (reasoner_name == "rule") {
      reasoner = std::make_unique<grounding::RuleReasoner>();
    } else {
#if defined(FEC_HAS_CURL) && FEC_HAS_CURL
      reasoner = std::make_unique<grounding::HttpReasoner>(http);
      p.reasoner = "http " + http.model + " at " + http.endpoint;
#else
      FEC_CHECK(false, ValueError, "built without libcurl; --reasoner http is not available");
#endif
    }
    for (const auto& t : p.tasks) kitchen::task_from_name(t);  // names every unknown task
    p.validate();

    experiment::Store store(out);
    const fs::path fp = store.path("protocol.json");
    if (*merge) {
      for (const auto& d : merge_dirs) {
        const auto other = nlohmann::json::parse(experiment::read_text(fs::path(d) / "protocol.json"));
        if (!fs::exists(fp)) experiment::write_text(fp, other.dump(2) + "\n");
        const auto mine = nlohmann::json::parse(experiment::read_text(fp));
        const std::string diff = first_difference(mine, other);
        FEC_CHECK(diff.empty(), ValueError, "merge: ", d, " was run with another protocol: ", diff);
        store.merge_from(d);
      }
      p = Protocol::from_json(nlohmann::json::parse(experiment::read_text(fp)));
    } else if (fs::exists(fp)) {
      const auto old = nlohmann::json::parse(experiment::read_text(fp));
      const std::string diff = first_difference(p.to_json(), old);
      FEC_CHECK(diff.empty(), ValueError, out, " holds a run with another protocol, field ", diff,
                "; use another --out or the same flags");
    } else {
      experiment::write_text(fp, p.to_json().dump(2) + "\n");
    }

    const auto est = experiment::estimate(p);
    std::printf("fec-experiment: preset %s, %zu tasks, %zu seeds, shard %s; estimated %.0f s (%.1f h) on one core:",
                p.preset.c_str(), p.tasks.size(), p.seeds.size(), shard_text.c_str(), est.seconds, est.seconds / 3600);
    for (const auto& [k, v] : est.phases.items()) std::printf(" %s %.0f s,", k.c_str(), v.get<double>());
    std::printf("\n");
    if (estimate_only) return 0;

    Experiment run(p, store, experiment::parse_shard(shard_text), ontology, std::move(reasoner), !quiet);
    if (!report_only && !*merge) run.run_grid();
    run.report(!no_strips, seconds_since(t_start));
    std::printf("fec-experiment: wrote %s/index.html, tables/, curves/, strips/, episodes.jsonl in %.1f s\n",
                out.c_str(), seconds_since(t_start));
    std::printf("%s", experiment::read_text(store.path("tables/success.md")).c_str());
  } catch (const std::exception& e) {
    std::fprintf(stderr, "fec-experiment: %s\n", e.what());
    return 1;
  }
  return 0;
}

// tests/crash/crash_runs.hpp: the two small training runs the kill tests interrupt, shared by
// the worker program (fec_crash_worker, which trains) and the test (which loads what each
// killed worker left):
//   td3        TD3 on Pendulum-v1 (examples/pendulum): agent, replay buffer (small enough to
//              wrap), generators and the environment mid-episode in one checkpoint;
//   diffusion  DiffusionTrainer on the tests' tiny video U-Net with random latent batches:
//              model, EMA, AdamW, step and the training generator.
// Each resumes from <dir>/run.ckpt when it exists and writes it every few steps and at the end.
#pragma once

#include <filesystem>
#include <string>

#include "diffusion/tiny_video_unet.hpp"
#include "fec/diffusion/trainer.hpp"
#include "pendulum_td3.hpp"

namespace fec::testing::crash {

inline std::filesystem::path checkpoint_in(const std::filesystem::path& dir) { return dir / "run.ckpt"; }

inline examples::PendulumTd3Config td3_config(const std::filesystem::path& dir, index_t steps) {
  examples::PendulumTd3Config cfg;
  cfg.seed = 3;
  cfg.steps = steps;
  cfg.eval_every = 400;
  cfg.eval_episodes = 2;
  cfg.hidden = 32;
  cfg.replay_capacity = 1500;  // below the step count: the ring wraps before the end
  cfg.td3.start_steps = 200;
  cfg.td3.batch_size = 64;
  cfg.checkpoint = checkpoint_in(dir);
  cfg.checkpoint_every = 25;
  return cfg;
}

inline void run_td3(const std::filesystem::path& dir, index_t steps) {
  examples::train_pendulum_td3(td3_config(dir, steps));
}

inline diffusion::DiffusionTrainerOptions diffusion_options() {
  return {.adamw = {.lr = 1e-3}, .ema = {.decay = 0.9}};
}

inline diffusion::LatentBatch<float> diffusion_batch(std::int64_t, Generator& g) {
  diffusion::LatentBatch<float> b;
  b.target = randn<float>({2, 2, 3, 4, 4}, g);
  b.first = randn<float>({2, 2, 4, 4}, g);
  b.twin = randn<float>({2, 2, 3, 4, 4}, g);
  b.prompts = {"open the drawer", "close the drawer"};
  return b;
}

inline void run_diffusion(const std::filesystem::path& dir, index_t steps) {
  Generator init(1), gen(7);
  diffusion::VideoUNet<float> net(tiny_video_unet(), init);
  diffusion::DiffusionTrainer<float> trainer(net, diffusion_options());
  const std::filesystem::path ckpt = checkpoint_in(dir);
  if (std::filesystem::exists(ckpt)) trainer.load_checkpoint(ckpt, gen);
  trainer.train(diffusion_batch, gen, {.steps = steps, .checkpoint = ckpt, .checkpoint_every = 2, .progress = false});
}

/// Loads a checkpoint the way a resumed run does, into fresh objects, and returns its step
/// (TD3: environment steps; diffusion: trainer steps). Throws what the loader throws.
inline std::int64_t load_step(const std::string& mode, const std::filesystem::path& ckpt,
                              const std::filesystem::path& scratch_dir) {
  if (mode == "td3") {
    const io::CheckpointInfo info = io::read_checkpoint_info(ckpt);
    const index_t steps = info.metadata.at("pendulum_td3").at("env_steps").get<index_t>();
    // A run of exactly that many steps resumes from the copy and has nothing left to do: the
    // whole load (agent, replay buffer, generators, environment, curve) and no write.
    std::filesystem::create_directories(scratch_dir);
    std::filesystem::copy_file(ckpt, checkpoint_in(scratch_dir), std::filesystem::copy_options::overwrite_existing);
    examples::train_pendulum_td3(td3_config(scratch_dir, steps));
    return steps;
  }
  Generator init(2), gen(0);
  diffusion::VideoUNet<float> net(tiny_video_unet(), init);
  diffusion::DiffusionTrainer<float> trainer(net, diffusion_options());
  trainer.load_checkpoint(ckpt, gen);
  return trainer.step_count();
}

}  // namespace fec::testing::crash

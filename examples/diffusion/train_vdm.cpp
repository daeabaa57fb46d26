// fec_train_vdm: trains the twin-to-robot video diffusion model of paper Sec. III-C
// (diffusion::VideoUNet with the mask-free context branch; --no-branch: the backbone alone, the
// ablation) on paired kitchen clips, and measures the clips it generates on held-out episodes.
//
// Data (kitchen/video_clips.hpp): the scripted expert of each of the ten tasks is rolled out on
// seeds 0..--episodes-1 (training) and 1000..1000+--heldout-1 (held out); each episode gives one
// 16-frame 64x64 clip with the arm, the robot-free twin clip of the same rollout and the robot
// masks. The codec of fec_train_codec (--codec) turns frames into scaled latents once.
// Training: DiffusionTrainer (v-prediction, zero-terminal SNR, first-frame noise and dropout,
// prompt dropout, EMA), batches drawn uniformly from the training clips.
// Evaluation with the EMA weights: per held-out clip, RobotInpaintingPipeline::generate (its
// first frame, twin video and instruction; 20 DDIM steps), and PSNR against the true clip with the arm over
// the whole frames and over the robot pixels (the renderer's mask of the true frames), next to
// the twin video itself, the first frame repeated, and the codec's reconstruction of the true
// clip (the ceiling the latent model can reach). All 16 frames count, frame 0 included.
// Writes to --out: unet.safetensors (EMA weights), checkpoint.safetensors, eval.csv (per task),
// summary.json and strips/<task>.png (rows: twin, generated, true).
//
//   fec_train_vdm --codec codec_run/codec.safetensors --out vdm_run
//   fec_train_vdm --codec codec_run/codec.safetensors --out vdm_ablation --no-branch
#define STB_IMAGE_WRITE_IMPLEMENTATION
#include <CLI/CLI.hpp>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>

#include <fec/core/parallel.hpp>
#include <fec/diffusion.hpp>
#include <fec/io/state_dict.hpp>
#include <kitchen/video_clips.hpp>
#include <nlohmann/json.hpp>

#include "kitchen_codec.hpp"
#include "kitchen_vdm.hpp"

namespace {

using namespace fec;
using kitchen::Image;
using kitchen::PairedClip;

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

using examples::ClipLatents;
using examples::video_frames;
using examples::video_tensor;

struct Scores {
  kitchen::ClipError model, twin, first, codec;
  int clips = 0;
  Scores& operator+=(const Scores& o) {
    model += o.model;
    twin += o.twin;
    first += o.first;
    codec += o.codec;
    clips += o.clips;
    return *this;
  }
};

nlohmann::json scores_json(const Scores& s) {
  auto pair = [](const kitchen::ClipError& e) {
    return nlohmann::json{{"whole", e.whole.psnr()}, {"robot", e.masked.psnr()}};
  };
  return {{"clips", s.clips}, {"model", pair(s.model)}, {"twin", pair(s.twin)}, {"first_frame", pair(s.first)},
          {"codec", pair(s.codec)}, {"robot_pixel_fraction", double(s.model.masked.count) / double(s.model.whole.count)}};
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"Train the twin-to-robot video diffusion model (issue 12) on kitchen clips; measure it on held-out clips"};
  std::string out = "vdm_run", codec_path;
  int size = 64, frames = 16, episodes = 24, heldout = 2, threads = 1, strips_per_task = 1;
  std::uint64_t seed = 0;
  bool no_branch = false, resume = false, eval_only = false;
  diffusion::LatentAutoencoderOptions co = examples::kitchen_codec_options();
  diffusion::VideoUNetOptions uo{};
  diffusion::DiffusionTrainerOptions to{};
  to.adamw.lr = 3e-4;
  diffusion::SamplerOptions so{};
  std::int64_t steps = 3000, checkpoint_every = 250;
  index_t batch = 4;
  app.add_option("--codec", codec_path, "codec weights (fec_train_codec's codec.safetensors)")->required();
  app.add_option("--out", out, "output directory");
  app.add_option("--size", size, "frame width and height")->check(CLI::Range(8, 256));
  app.add_option("--frames", frames, "frames per clip")->check(CLI::Range(2, 64));
  app.add_option("--episodes", episodes, "training episodes (clips) per task, seeds 0..")->check(CLI::Range(1, 1000));
  app.add_option("--heldout", heldout, "held-out episodes per task, seeds 1000..")->check(CLI::Range(1, 100));
  app.add_option("--threads", threads, "worker threads")->check(CLI::Range(1, 64));
  app.add_option("--seed", seed, "initialisation, batch and sampling seed");
  app.add_flag("--no-branch", no_branch, "the ablation: no context branch, the backbone alone (no twin input)");
  app.add_option("--widths", uo.channels, "U-Net width per level");
  app.add_option("--branch-levels", uo.branch_levels, "encoder levels the branch copies");
  app.add_option("--steps", steps, "optimizer steps");
  app.add_option("--batch", batch, "clips per batch");
  app.add_option("--lr", to.adamw.lr, "AdamW learning rate (constant)");
  app.add_option("--ema", to.ema.decay, "EMA decay of the weights");
  app.add_option("--checkpoint-every", checkpoint_every, "steps between checkpoints");
  app.add_option("--sample-steps", so.steps, "DDIM steps when sampling");
  app.add_option("--guidance", so.guidance_scale, "classifier-free guidance scale (1: none)");
  app.add_option("--strips", strips_per_task, "held-out clips per task drawn in strips/<task>.png");
  app.add_flag("--resume", resume, "continue from <out>/checkpoint.safetensors");
  app.add_flag("--eval-only", eval_only, "no training: evaluate the checkpoint's EMA weights");
  examples::add_codec_options(app, co);
  CLI11_PARSE(app, argc, argv);
  try {
    examples::finish_codec_options(co);
    set_num_threads(threads);
    const std::filesystem::path dir(out);
    std::filesystem::create_directories(dir / "strips");

    Generator codec_gen(0);
    diffusion::LatentAutoencoder<float> codec(co, codec_gen);
    io::load_state_dict<float>(codec_path, codec);
    nn::eval<float>(codec);
    FEC_CHECK(size % codec.factor() == 0, ValueError, "fec_train_vdm: --size ", size, " is not a multiple of the codec's ",
              codec.factor());

    auto t0 = std::chrono::steady_clock::now();
    const std::vector<PairedClip> train_clips = examples::record_clips(0, episodes, frames, size);
    const std::vector<PairedClip> test_clips = examples::record_clips(1000, heldout, frames, size);
    const double render_s = seconds_since(t0);
    t0 = std::chrono::steady_clock::now();
    const std::vector<ClipLatents> train_lat = examples::encode_clips(codec, train_clips, !no_branch);
    const std::vector<ClipLatents> test_lat = examples::encode_clips(codec, test_clips, false);  // for the codec's ceiling
    const double encode_s = seconds_since(t0);
    std::printf("clips: %zu train (%d x 10 tasks), %zu held out (%d x 10), %d frames of %dx%d; rendered in %.1f s, "
                "encoded in %.1f s; latents %s\n",
                train_clips.size(), episodes, test_clips.size(), heldout, frames, size, size, render_s, encode_s,
                to_string(train_lat.front().robot.shape()).c_str());
    std::fflush(stdout);

    uo.latent_channels = co.latent_channels;
    uo.use_branch = !no_branch;
    Generator gen(seed);
    diffusion::VideoUNet<float> unet(uo, gen);
    diffusion::DiffusionTrainer<float> trainer(unet, to);
    const auto ckpt = dir / "checkpoint.safetensors";
    if (resume || eval_only) trainer.load_checkpoint(ckpt, gen);
    std::printf("video U-Net: %lld parameters (text encoder included), %s; step %lld of %lld\n",
                static_cast<long long>(nn::num_parameters<float>(unet)),
                no_branch ? "backbone alone (ablation)" : "with the context branch",
                static_cast<long long>(trainer.step_count()), static_cast<long long>(steps));
    std::fflush(stdout);

    const auto source = examples::clip_batch_source(train_lat, train_clips, batch, !no_branch);
    diffusion::DiffusionTrainResult tr;
    if (!eval_only) {
      tr = trainer.train(source, gen, {.steps = steps, .checkpoint = ckpt, .checkpoint_every = checkpoint_every});
      std::printf("trained %lld steps in %.1f s (%.3f s/step), mean loss %.4f, last %.4f, %lld skipped\n",
                  static_cast<long long>(tr.steps_taken), tr.seconds,
                  tr.steps_taken ? tr.seconds / double(tr.steps_taken) : 0.0, tr.mean_loss, tr.last_loss,
                  static_cast<long long>(tr.skipped));
      std::fflush(stdout);
    }

    trainer.ema().apply_to();
    io::save_state_dict<float>(dir / "unet.safetensors", unet);
    const diffusion::RobotInpaintingPipeline<float> pipeline(codec, unet);
    std::map<std::string, Scores> per_task;
    Scores all;
    double gen_seconds = 0;
    std::map<std::string, std::vector<std::vector<Image>>> strips;
    std::map<std::string, int> drawn;
    for (std::size_t i = 0; i < test_clips.size(); ++i) {
      const PairedClip& c = test_clips[i];
      const ClipLatents& l = test_lat[i];
      const std::string task(kitchen::task_name(c.task));
      Generator sample_gen(seed * 1000003 + 17 + i);
      const auto ts = std::chrono::steady_clock::now();
      // Frames in, frames out: the pipeline encodes the first frame and the twin itself.
      diffusion::SamplerOptions s = so;
      if (no_branch) s.frames = frames;
      const Tensor<float> video = pipeline.generate(
          kitchen::images_to_tensor(std::vector<Image>{c.robot.front()}),
          no_branch ? Tensor<float>() : video_tensor(c.twin), {c.instruction}, sample_gen, s);
      const std::vector<Image> generated = video_frames(video);
      gen_seconds += seconds_since(ts);
      const std::vector<Image> reconstructed = video_frames(pipeline.decode(
          l.robot.reshape({1, l.robot.size(0), l.robot.size(1), l.robot.size(2), l.robot.size(3)})));
      const std::vector<Image> repeated(c.robot.size(), c.robot.front());
      Scores sc;
      sc.model = kitchen::clip_error(generated, c.robot, c.robot_mask);
      sc.twin = kitchen::clip_error(c.twin, c.robot, c.robot_mask);
      sc.first = kitchen::clip_error(repeated, c.robot, c.robot_mask);
      sc.codec = kitchen::clip_error(reconstructed, c.robot, c.robot_mask);
      sc.clips = 1;
      per_task[task] += sc;
      all += sc;
      if (drawn[task]++ < strips_per_task) {
        auto& rows = strips[task];
        rows.push_back(c.twin);
        rows.push_back(generated);
        rows.push_back(c.robot);
      }
    }
    std::printf("\nheld-out PSNR (dB) over %d clips, %s, %lld DDIM steps, guidance %.2g; robot pixels are %.1f%% of "
                "the frames\n",
                all.clips, no_branch ? "backbone alone" : "with the branch", static_cast<long long>(so.steps),
                so.guidance_scale, 100.0 * double(all.model.masked.count) / double(all.model.whole.count));
    std::printf("%-26s %7s %7s %7s %7s | %7s %7s %7s %7s\n", "task", "model", "twin", "first", "codec", "model",
                "twin", "first", "codec");
    std::printf("%-26s %31s | %31s\n", "", "whole frame", "robot pixels");
    std::ofstream csv(dir / "eval.csv");
    csv << "task,clips,model_whole,twin_whole,first_whole,codec_whole,model_robot,twin_robot,first_robot,codec_robot\n";
    auto row = [&](const std::string& name, const Scores& s) {
      std::printf("%-26s %7.2f %7.2f %7.2f %7.2f | %7.2f %7.2f %7.2f %7.2f\n", name.c_str(), s.model.whole.psnr(),
                  s.twin.whole.psnr(), s.first.whole.psnr(), s.codec.whole.psnr(), s.model.masked.psnr(),
                  s.twin.masked.psnr(), s.first.masked.psnr(), s.codec.masked.psnr());
      csv << name << "," << s.clips << "," << s.model.whole.psnr() << "," << s.twin.whole.psnr() << ","
          << s.first.whole.psnr() << "," << s.codec.whole.psnr() << "," << s.model.masked.psnr() << ","
          << s.twin.masked.psnr() << "," << s.first.masked.psnr() << "," << s.codec.masked.psnr() << "\n";
    };
    nlohmann::json tasks_json;
    for (const auto& [name, s] : per_task) {
      row(name, s);
      tasks_json[name] = scores_json(s);
    }
    row("all", all);
    for (const auto& [name, rows] : strips) kitchen::write_png_strip((dir / "strips" / (name + ".png")).string(), rows);
    const double per_clip = gen_seconds / double(test_clips.size());
    std::printf("generation: %.2f s per clip (%lld DDIM steps, decoding included), %d threads\n", per_clip,
                static_cast<long long>(so.steps), threads);

    nlohmann::json summary = {
        {"branch", !no_branch}, {"train_clips", train_clips.size()}, {"heldout_clips", test_clips.size()},
        {"frames", frames}, {"size", size}, {"steps", trainer.step_count()}, {"batch", batch},
        {"lr", to.adamw.lr}, {"train_seconds", tr.seconds}, {"mean_loss", tr.mean_loss}, {"last_loss", tr.last_loss},
        {"parameters", nn::num_parameters<float>(unet)}, {"widths", uo.channels}, {"sample_steps", so.steps},
        {"guidance", so.guidance_scale}, {"generation_seconds_per_clip", per_clip}, {"threads", threads},
        {"seed", seed}, {"eval_only", eval_only}, {"all", scores_json(all)}, {"tasks", tasks_json}};
    std::ofstream(dir / "summary.json") << summary.dump(2) << "\n";
    std::printf("wrote %s/unet.safetensors, eval.csv, summary.json, strips/<task>.png\n", out.c_str());
  } catch (const fec::Error& e) {
    std::fprintf(stderr, "fec_train_vdm: %s\n", e.what());
    return 1;
  }
  return 0;
}

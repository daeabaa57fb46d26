// fec_train_codec: trains the latent codec of the video diffusion model (issue 12,
// diffusion/autoencoder.hpp) on kitchen frames and reports its reconstruction PSNR on
// held-out episodes.
//
// Frames: the scripted expert of each of the ten tasks is rolled out for --episodes seeds
// (0, 1, ...; held out: --heldout seeds from 1000), every --stride-th step kept, each step
// rendered twice at --size (with the arm and robot-free, the digital-twin view). PSNR is over
// the whole frame, reconstructions clamped to [0, 1]. Writes <out>/codec.safetensors (the state
// dict, scaling_factor included), <out>/reconstructions.png (pairs of rows: held-out originals,
// their reconstructions) and <out>/summary.json.
//
//   fec_train_codec --out codec_run          (the defaults are the run docs/diffusion.md reports)
#define STB_IMAGE_WRITE_IMPLEMENTATION
#include <CLI/CLI.hpp>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>

#include <fec/core/parallel.hpp>
#include <fec/diffusion/autoencoder.hpp>
#include <fec/diffusion/autoencoder_trainer.hpp>
#include <fec/io/checkpoint.hpp>
#include <fec/io/state_dict.hpp>
#include <kitchen/dataset.hpp>

#include "kitchen_codec.hpp"
#include "kitchen_vdm.hpp"
#include <nlohmann/json.hpp>

namespace {

using namespace fec;
using fec::kitchen::Image;

using examples::FrameSet;

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"Train the latent codec (video diffusion, issue 12) on kitchen frames; report held-out PSNR"};
  std::string out = "codec_run", loss = "l1", checkpoint;
  int size = 64, episodes = 8, heldout = 1, stride = 4, threads = 1;
  std::uint64_t seed = 0;
  diffusion::LatentAutoencoderOptions mo = examples::kitchen_codec_options();
  diffusion::AutoencoderTrainOptions to{.steps = 4000, .batch_size = 8};
  bool resume = false, eval_only = false;
  app.add_option("--out", out, "output directory");
  app.add_option("--size", size, "frame width and height (a multiple of 4)")->check(CLI::Range(8, 256));
  app.add_option("--episodes", episodes, "training episodes per task (seeds 0..)")->check(CLI::Range(1, 100));
  app.add_option("--heldout", heldout, "held-out episodes per task (seeds 1000..)")->check(CLI::Range(1, 100));
  app.add_option("--stride", stride, "keep every stride-th step of an episode")->check(CLI::Range(1, 100));
  app.add_option("--threads", threads, "worker threads")->check(CLI::Range(1, 64));
  app.add_option("--seed", seed, "initialisation and batch seed");
  examples::add_codec_options(app, mo);
  app.add_option("--steps", to.steps, "optimizer steps");
  app.add_option("--batch", to.batch_size, "frames per batch");
  app.add_option("--lr", to.lr, "peak learning rate (AdamW, warm-up + cosine)");
  app.add_option("--beta-kl", to.beta_kl, "weight of the KL term");
  app.add_option("--ema", to.ema_decay, "EMA decay of the weights (0: none)");
  app.add_option("--loss", loss, "reconstruction loss")->check(CLI::IsMember({"l1", "mse"}));
  app.add_flag("--resume", resume, "continue from <out>/checkpoint.safetensors");
  app.add_option("--checkpoint", checkpoint, "checkpoint file (default <out>/checkpoint.safetensors)");
  app.add_flag("--eval-only", eval_only, "no training: evaluate the model of the checkpoint");
  CLI11_PARSE(app, argc, argv);
  try {
    examples::finish_codec_options(mo);
    to.loss = loss == "l1" ? diffusion::ReconstructionLoss::l1 : diffusion::ReconstructionLoss::mse;
    to.checkpoint = checkpoint.empty() ? std::filesystem::path(out) / "checkpoint.safetensors" : std::filesystem::path(checkpoint);
    to.checkpoint_every = 500;
    to.resume = resume;
    to.warmup_steps = std::min<index_t>(to.warmup_steps, to.steps);
    set_num_threads(threads);
    std::filesystem::create_directories(out);

    const auto t0 = std::chrono::steady_clock::now();
    FrameSet train, test;
    examples::collect_codec_frames(train, 0, episodes, stride, size);
    examples::collect_codec_frames(test, 1000, heldout, stride, size);
    const Tensor<float> train_x = kitchen::images_to_tensor(train.images), test_x = kitchen::images_to_tensor(test.images);
    const double render_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    std::printf("frames: %lld train (%d episodes x 10 tasks), %lld held out (%d x 10), %dx%d, rendered in %.1f s\n",
                static_cast<long long>(train_x.size(0)), episodes, static_cast<long long>(test_x.size(0)), heldout, size,
                size, render_s);

    Generator gen(seed);
    diffusion::LatentAutoencoder<float> model(mo, gen);
    std::printf("codec: %lld parameters, latents %lld x %d x %d%s\n", static_cast<long long>(nn::num_parameters<float>(model)),
                static_cast<long long>(mo.latent_channels), size / static_cast<int>(model.factor()),
                size / static_cast<int>(model.factor()), mo.kl ? ", KL" : "");
    diffusion::AutoencoderTrainResult r;
    if (eval_only) {
      const io::CheckpointInfo info = io::load_checkpoint<float>(to.checkpoint, {.module = model, .strict = false});
      r.steps = r.start_step = info.step;
      nn::eval<float>(model);
    } else {
      r = diffusion::train_autoencoder(model, train_x, to, gen);
    }
    const float scale = diffusion::fit_scaling_factor(model, train_x);
    const auto m_test = diffusion::reconstruction_metrics(model, test_x);
    const auto m_train = diffusion::reconstruction_metrics(model, train_x);
    // Frames alternate robot / robot-free (collect_codec_frames()): the two views apart.
    std::vector<Image> test_robot, test_free;
    for (std::size_t i = 0; i < test.images.size(); ++i) (i % 2 == 0 ? test_robot : test_free).push_back(test.images[i]);
    const auto m_robot = diffusion::reconstruction_metrics(model, kitchen::images_to_tensor(test_robot));
    const auto m_free = diffusion::reconstruction_metrics(model, kitchen::images_to_tensor(test_free));
    std::printf("trained %lld steps (from %lld) in %.1f s, loss %.5f; scaling_factor %.4f\n",
                static_cast<long long>(r.steps), static_cast<long long>(r.start_step), r.seconds, r.final_loss, scale);
    std::printf("held-out PSNR %.2f dB (pooled MSE), %.2f dB (mean over frames); with the arm %.2f, robot-free %.2f; "
                "train %.2f dB\n",
                m_test.psnr, m_test.mean_psnr, m_robot.psnr, m_free.psnr, m_train.psnr);

    io::save_state_dict<float>(std::filesystem::path(out) / "codec.safetensors", model);
    // Originals and reconstructions of held-out frames spread over all tasks and both views.
    const int cols = 10, rows = 4;
    std::vector<std::vector<Image>> grid;
    {
      NoGradGuard no_grad;
      const index_t n = test_x.size(0), picks = cols * rows / 2 * 2;
      std::vector<index_t> idx;
      for (index_t k = 0; k < picks / 2; ++k) {
        const index_t i = (k * n / (picks / 2)) & ~index_t{1};
        idx.push_back(i);      // with the arm
        idx.push_back(i + 1);  // robot-free
      }
      for (int r0 = 0; r0 < rows; ++r0) {
        std::vector<Image> orig, rec;
        for (int c = 0; c < cols; ++c) {
          const index_t i = idx[static_cast<std::size_t>(r0 * cols + c)];
          const Tensor<float> x = test_x.narrow0(i, 1);
          const Tensor<float> y = model.reconstruct(Var<float>(x)).value();
          orig.push_back(kitchen::tensor_to_image(x.select0(0)));
          rec.push_back(kitchen::tensor_to_image(y.select0(0)));
        }
        grid.push_back(orig);
        grid.push_back(rec);
      }
    }
    kitchen::write_png_strip((std::filesystem::path(out) / "reconstructions.png").string(), grid);
    nlohmann::json summary = {{"train_frames", train_x.size(0)}, {"heldout_frames", test_x.size(0)},
                              {"size", size}, {"steps", r.steps}, {"train_seconds", r.seconds},
                              {"final_loss", r.final_loss}, {"scaling_factor", scale},
                              {"heldout_psnr", m_test.psnr}, {"heldout_mean_psnr", m_test.mean_psnr},
                              {"heldout_psnr_robot", m_robot.psnr}, {"heldout_psnr_robot_free", m_free.psnr},
                              {"train_psnr", m_train.psnr}, {"parameters", nn::num_parameters<float>(model)},
                              {"base_channels", mo.base_channels}, {"channel_mult", mo.channel_mult},
                              {"latent_channels", mo.latent_channels}, {"kl", mo.kl}, {"threads", threads},
                              {"eval_only", eval_only}};
    std::ofstream(std::filesystem::path(out) / "summary.json") << summary.dump(2) << "\n";
    std::printf("wrote %s/codec.safetensors, reconstructions.png, summary.json\n", out.c_str());
  } catch (const fec::Error& e) {
    std::fprintf(stderr, "fec_train_codec: %s\n", e.what());
    return 1;
  }
  return 0;
}

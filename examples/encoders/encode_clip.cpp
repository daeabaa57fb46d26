// fec_encode_clip: the FEC interface on a real clip. An expert episode of a kitchen task is
// recorded, a T = 16 frame future clip is taken from it (evenly spaced, rint(linspace)), each
// frame is encoded by ResNet-18 (random init, or torchvision's weights with --weights), the
// embeddings are pooled into B = 4 temporal bins and projected to g (d_g = 256). Prints g's
// shape and norm, and how far each temporal shift (paper Eq. 4) moves g — computed on the
// kept per-frame embeddings, without encoding again.
//
//   fec_encode_clip [--task open_drawer] [--size 96] [--weights resnet18.safetensors] [--png clip.png]
#define STB_IMAGE_WRITE_IMPLEMENTATION
#include <CLI/CLI.hpp>
#include <chrono>
#include <cmath>
#include <cstdio>

#include <kitchen/dataset.hpp>

#include "fec/conditioning/future_conditioner.hpp"
#include "fec/encoders/resnet.hpp"

namespace {

double norm(const fec::Tensor<float>& t) {
  double s = 0;
  for (float v : t.span()) s += double(v) * v;
  return std::sqrt(s);
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"Encode a 16-frame kitchen clip into the future-conditioning vector g"};
  std::string task = "open_drawer", weights, png;
  int size = 96;
  std::uint64_t seed = 0;
  app.add_option("--task", task, "kitchen task whose expert episode gives the clip");
  app.add_option("--size", size, "frame side in pixels (>= 32)")->check(CLI::Range(32, 512));
  app.add_option("--seed", seed, "episode and weight seed");
  app.add_option("--weights", weights, "torchvision resnet18 weights as safetensors (default: random init)");
  app.add_option("--png", png, "also write the clip as a PNG strip");
  CLI11_PARSE(app, argc, argv);
  try {
    using namespace fec::kitchen;
    const Episode ep = record_episode(task_from_name(task), seed, {.width = size, .height = size});
    constexpr fec::index_t T = 16;
    std::vector<Image> clip;
    const int last = static_cast<int>(ep.frames.size()) - 1;
    for (fec::index_t i = 0; i < T; ++i)
      clip.push_back(ep.frames[static_cast<std::size_t>(std::nearbyint(double(last) * double(i) / double(T - 1)))]);
    if (!png.empty()) write_png_strip(png, {clip});

    fec::Generator gen(seed);
    fec::encoders::ResNet18<float> resnet({}, gen);
    if (!weights.empty()) resnet.load_weights(std::filesystem::path(weights));
    resnet.freeze();
    fec::conditioning::FutureConditioner<fec::encoders::ResNet18<float>> conditioner(std::move(resnet), {}, gen);
    fec::NoGradGuard no_grad;
    const auto t0 = std::chrono::steady_clock::now();
    const fec::Var<float> e = conditioner.embed(fec::Var<float>(images_to_tensor(clip)));
    const fec::Var<float> g = conditioner.condition(e);
    const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    std::printf("task %s (%d expert steps, success %d), clip [%ld, 3, %d, %d], weights: %s\n", task.c_str(), ep.steps(),
                ep.succeeded(), static_cast<long>(T), size, size, weights.empty() ? "random init" : weights.c_str());
    std::printf("embeddings e: %s   g: %s   |g| = %.4f   (%.3f s)\n", fec::to_string(e.shape()).c_str(),
                fec::to_string(g.shape()).c_str(), norm(g.value()), secs);
    std::printf("temporal shift s:  |g(s) - g(0)| / |g(0)|\n");
    for (fec::index_t s : {-6, -4, -2, 0, 2, 4, 6}) {
      const fec::Var<float> gs = conditioner.condition(e, fec::conditioning::Shift{s});
      fec::Tensor<float> d = gs.value().clone();
      for (fec::index_t k = 0; k < d.numel(); ++k) d[k] -= g.value()[k];
      std::printf("  %+3ld  %.4f\n", static_cast<long>(s), norm(d) / norm(g.value()));
    }
  } catch (const fec::Error& err) {
    std::fprintf(stderr, "fec_encode_clip: %s\n", err.what());
    return 1;
  }
  return 0;
}

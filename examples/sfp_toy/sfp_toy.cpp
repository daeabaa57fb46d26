// sfp_toy: the 2-D flow-policy toy of issue 11 (sfp_toy.hpp), drawn. Trains the SFP flow and
// the MSE-regression baseline on the same demonstrations, prints the split of the flow's
// streamed rollouts and the regression's mid-course x, and writes DIR/sfp_toy.png (640 x 320):
//
//   left   the demonstrations (right mode blue, left mode orange) and the obstacle (grey disc)
//   right  the flow's rollouts (coloured by the side classify() reads: blue right, orange
//          left, grey between) and the regression policy's one trajectory (thick black)
//   bars   under each panel, the left / between / right shares of what the panel shows
//
//   sfp_toy [--seed 0] [--steps 3000] [--regression-steps 1500] [--rollouts 500] [--out .]
//
// The defaults are the test's (tests/policy/sfp_toy_test.cpp): seed 0 draws the figures it
// asserts. The drawing is a small rasteriser of its own: anti-aliased polylines (coverage from
// the distance to each segment, kept as a per-pixel maximum over the polyline so joints are
// not blended twice), discs and rectangles, alpha-blended.
#define STB_IMAGE_WRITE_IMPLEMENTATION
#include "sfp_toy.hpp"

#include <stb/stb_image_write.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <string>
#include <vector>

namespace {

namespace toy = fec::examples::sfp_toy;
using Rgb = std::array<float, 3>;

constexpr Rgb kRight{31, 119, 180}, kLeft{255, 127, 14}, kBetween{140, 140, 140}, kBlack{0, 0, 0},
    kObstacle{200, 200, 200};

// An RGB canvas in floats (0..255), with a scratch coverage plane for polylines.
class Canvas {
 public:
  Canvas(int w, int h) : w_(w), h_(h), rgb_(static_cast<std::size_t>(w) * h * 3, 255.0f), cov_(std::size_t(w) * h) {}

  // Blends colour c with opacity alpha * coverage into pixel (x, y).
  void blend(int x, int y, const Rgb& c, float a) {
    if (x < 0 || y < 0 || x >= w_ || y >= h_ || a <= 0) return;
    float* p = &rgb_[3 * (std::size_t(y) * w_ + x)];
    for (int k = 0; k < 3; ++k) p[k] += a * (c[k] - p[k]);
  }

  void fill_rect(double x0, double y0, double x1, double y1, const Rgb& c) {
    for (int y = std::max(0, int(std::floor(y0))); y < std::min(h_, int(std::ceil(y1))); ++y)
      for (int x = std::max(0, int(std::floor(x0))); x < std::min(w_, int(std::ceil(x1))); ++x) blend(x, y, c, 1);
  }

  void fill_disc(double cx, double cy, double r, const Rgb& c, float alpha = 1) {
    for (int y = std::max(0, int(cy - r - 1)); y <= std::min(h_ - 1, int(cy + r + 1)); ++y)
      for (int x = std::max(0, int(cx - r - 1)); x <= std::min(w_ - 1, int(cx + r + 1)); ++x) {
        const double d = std::hypot(x + 0.5 - cx, y + 0.5 - cy);
        blend(x, y, c, alpha * float(std::clamp(r + 0.5 - d, 0.0, 1.0)));
      }
  }

  // An anti-aliased polyline through pixel points, `width` pixels wide.
  void polyline(const std::vector<std::array<double, 2>>& pts, double width, const Rgb& c, float alpha) {
    const double half = 0.5 * width;
    for (std::size_t s = 0; s + 1 < pts.size(); ++s) {
      const auto [ax, ay] = pts[s];
      const auto [bx, by] = pts[s + 1];
      const double dx = bx - ax, dy = by - ay, len2 = dx * dx + dy * dy;
      const int x0 = std::max(0, int(std::floor(std::min(ax, bx) - half - 1)));
      const int x1 = std::min(w_ - 1, int(std::ceil(std::max(ax, bx) + half + 1)));
      const int y0 = std::max(0, int(std::floor(std::min(ay, by) - half - 1)));
      const int y1 = std::min(h_ - 1, int(std::ceil(std::max(ay, by) + half + 1)));
      for (int y = y0; y <= y1; ++y)
        for (int x = x0; x <= x1; ++x) {
          const double px = x + 0.5 - ax, py = y + 0.5 - ay;
          const double u = len2 > 0 ? std::clamp((px * dx + py * dy) / len2, 0.0, 1.0) : 0.0;
          const double d = std::hypot(px - u * dx, py - u * dy);
          const float cov = float(std::clamp(half + 0.5 - d, 0.0, 1.0));
          if (cov <= 0) continue;
          float& m = cov_[std::size_t(y) * w_ + x];
          if (m == 0) touched_.push_back(std::size_t(y) * w_ + x);
          m = std::max(m, cov);
        }
    }
    for (std::size_t i : touched_) {
      blend(int(i % w_), int(i / w_), c, alpha * cov_[i]);
      cov_[i] = 0;
    }
    touched_.clear();
  }

  void write_png(const std::string& path) const {
    std::vector<std::uint8_t> bytes(rgb_.size());
    for (std::size_t i = 0; i < rgb_.size(); ++i)
      bytes[i] = std::uint8_t(std::lround(std::clamp(rgb_[i], 0.0f, 255.0f)));
    FEC_CHECK(stbi_write_png(path.c_str(), w_, h_, 3, bytes.data(), w_ * 3) != 0, fec::IoError,
              "sfp_toy: cannot write '", path, "'");
  }

 private:
  int w_, h_;
  std::vector<float> rgb_, cov_;
  std::vector<std::size_t> touched_;
};

// One 320 x 320 panel at horizontal offset ox: the world window x in [-0.75, 0.75],
// y in [-0.1, 1.1] (y up) on the top 288 rows, a share bar below.
struct Panel {
  double ox;
  static constexpr double kScale = 320.0 / 1.5, kTop = 12;
  std::array<double, 2> px(double x, double y) const { return {ox + (x + 0.75) * kScale, kTop + (1.1 - y) * kScale}; }
  std::vector<std::array<double, 2>> px(const toy::Trajectory& t) const {
    std::vector<std::array<double, 2>> out;
    for (const auto& p : t) out.push_back(px(p[0], p[1]));
    return out;
  }
  void obstacle(Canvas& c) const {
    const auto [cx, cy] = px(0, 0.5);
    c.fill_disc(cx, cy, 0.25 * kScale, kObstacle);  // the |x| < 0.25 band classify() calls between
  }
  void ends(Canvas& c) const {
    for (double y : {0.0, 1.0}) {
      const auto [sx, sy] = px(0, y);
      c.fill_disc(sx, sy, 3, kBlack);  // start and goal
    }
  }
  // Left / between / right shares as one bar, 20 px from the panel's edges.
  void bar(Canvas& c, const toy::Split& s) const {
    const double x0 = ox + 20, w = 280, y0 = 296, y1 = 308;
    c.fill_rect(x0, y0, x0 + w * s.left, y1, kLeft);
    c.fill_rect(x0 + w * s.left, y0, x0 + w * (s.left + s.between), y1, kBetween);
    c.fill_rect(x0 + w * (s.left + s.between), y0, x0 + w, y1, kRight);
  }
};

const Rgb& colour(toy::Side s) { return s == toy::Side::right ? kRight : s == toy::Side::left ? kLeft : kBetween; }

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"The SFP 2-D toy: a flow policy keeps both modes, MSE regression collapses; writes DIR/sfp_toy.png"};
  toy::SfpToyOptions o;
  std::uint64_t seed = 0;
  std::string out = ".";
  app.add_option("--seed", seed, "seed of the demonstrations, the flow and its rollouts (the regression: seed + 1)");
  app.add_option("--steps", o.flow_steps, "Adam steps of the flow")->check(CLI::Range(0, 10000000));
  app.add_option("--regression-steps", o.regression_steps, "Adam steps of the regression baseline")
      ->check(CLI::Range(0, 10000000));
  app.add_option("--rollouts", o.rollouts, "streamed rollouts of the flow")->check(CLI::Range(1, 1000000));
  app.add_option("--demos", o.demos, "demonstrations")->check(CLI::Range(1, 10000000));
  app.add_option("--out", out, "output directory (created if missing)");
  CLI11_PARSE(app, argc, argv);
  try {
    std::filesystem::create_directories(out);  // before training: a bad --out costs no minutes
    const auto t0 = std::chrono::steady_clock::now();
    fec::Generator gen(seed), g2(seed + 1);
    const fec::Tensor<float> demos = toy::demonstrations(o, gen);
    std::vector<toy::Trajectory> demo_ts;
    for (fec::index_t n = 0; n < demos.size(0); ++n) demo_ts.push_back(toy::demonstration(demos, n));
    const toy::FlowNet v = toy::train_flow(demos, o, gen);
    const auto rollouts = toy::flow_rollouts(v, o, gen);
    const toy::ChunkRegressor reg = toy::train_regression(demos, o, g2);
    const toy::Trajectory reg_t = toy::regression_trajectory(reg, o.chunk);
    const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();

    const toy::Split d = toy::classify(demo_ts), f = toy::classify(rollouts);
    std::printf("sfp_toy: seed %llu, %ld demonstrations, %d + %d Adam steps, %d rollouts, %.1f s\n",
                static_cast<unsigned long long>(seed), static_cast<long>(o.demos), o.flow_steps, o.regression_steps,
                o.rollouts, wall);
    std::printf("demonstrations: right %.3f, left %.3f\n", d.right, d.left);
    std::printf("SFP rollouts:   right %.3f, left %.3f, between %.3f\n", f.right, f.left, f.between);
    std::printf("MSE regression: mid-course x %.3f (demonstrations: +-0.487)\n", toy::mid_x(reg_t));

    Canvas c(640, 320);
    const Panel left{0}, right{320};
    left.obstacle(c);
    right.obstacle(c);
    for (const auto& t : demo_ts) c.polyline(left.px(t), 1.6, colour(toy::side(t)), 0.05f);
    for (const auto& t : rollouts) c.polyline(right.px(t), 1.0, colour(toy::side(t)), 0.25f);
    c.polyline(right.px(reg_t), 4.0, kBlack, 1.0f);
    left.ends(c);
    right.ends(c);
    c.fill_rect(319, 0, 320, 320, kBetween);  // panel divider
    left.bar(c, d);
    right.bar(c, f);
    const std::string path = out + "/sfp_toy.png";
    c.write_png(path);
    std::printf("wrote %s\n", path.c_str());
    return 0;
  } catch (const fec::Error& e) {
    std::fprintf(stderr, "sfp_toy: %s\n", e.what());
    return 1;
  } catch (const std::filesystem::filesystem_error& e) {
    std::fprintf(stderr, "sfp_toy: --out: %s\n", e.what());
    return 1;
  }
}

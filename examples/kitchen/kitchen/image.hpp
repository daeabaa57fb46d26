// kitchen/image.hpp: an RGB frame, per-pixel label planes (robot masks, object ids) and PNG
// output of frame strips (stb_image_write).
//
// stb is header-only: exactly one .cpp of a program defines STB_IMAGE_WRITE_IMPLEMENTATION
// before including this header (the kitchen programs and the kitchen tests do).
#pragma once

#include <algorithm>
#include <cstdint>
#include <string>
#include <vector>

#include <stb/stb_image_write.h>

#include "fec/core/error.hpp"
#include "fec/core/tensor.hpp"

namespace fec::kitchen {

/// A row-major RGB image, 3 bytes per pixel.
struct Image {
  int width = 0;
  int height = 0;
  std::vector<std::uint8_t> rgb;

  std::uint8_t* pixel(int x, int y) { return rgb.data() + 3 * (static_cast<std::size_t>(y) * width + x); }
  const std::uint8_t* pixel(int x, int y) const {
    return rgb.data() + 3 * (static_cast<std::size_t>(y) * width + x);
  }
  bool operator==(const Image&) const = default;
};

/// A row-major plane of one label per pixel: a robot mask (LabelImage<std::uint8_t>, 1 = robot)
/// or the renderer's object ids (LabelImage<ObjectId>).
template <class T>
struct LabelImage {
  int width = 0;
  int height = 0;
  std::vector<T> data;

  T& at(int x, int y) { return data[index(x, y)]; }
  const T& at(int x, int y) const { return data[index(x, y)]; }
  bool operator==(const LabelImage&) const = default;

 private:
  std::size_t index(int x, int y) const {
    FEC_CHECK(x >= 0 && y >= 0 && x < width && y < height, ValueError, "LabelImage::at(): pixel (", x, ", ", y,
              ") outside the ", width, " x ", height, " image");
    return static_cast<std::size_t>(y) * static_cast<std::size_t>(width) + static_cast<std::size_t>(x);
  }
};

/// 1 where a pixel shows the robot (arm, base or gripper), 0 elsewhere.
using Mask = LabelImage<std::uint8_t>;

/// Tiles rows of equally sized frames into one image (row r, column c), 2-pixel white gutters.
/// Shorter rows leave their tail white.
inline Image tile_strip(const std::vector<std::vector<Image>>& rows) {
  FEC_CHECK(!rows.empty() && !rows.front().empty(), ValueError, "tile_strip(): no frames");
  const int w = rows.front().front().width;
  const int h = rows.front().front().height;
  std::size_t cols = 0;
  for (const auto& r : rows) cols = std::max(cols, r.size());
  constexpr int gutter = 2;
  Image out{static_cast<int>(cols) * (w + gutter) - gutter, static_cast<int>(rows.size()) * (h + gutter) - gutter, {}};
  out.rgb.assign(static_cast<std::size_t>(out.width) * out.height * 3, 255);
  for (std::size_t r = 0; r < rows.size(); ++r)
    for (std::size_t c = 0; c < rows[r].size(); ++c) {
      const Image& f = rows[r][c];
      FEC_CHECK(f.width == w && f.height == h && f.rgb.size() == static_cast<std::size_t>(w) * h * 3, ValueError,
                "tile_strip(): frame [", r, "][", c, "] is ", f.width, "x", f.height, ", expected ", w, "x", h);
      for (int y = 0; y < h; ++y)
        std::copy_n(f.pixel(0, y), 3 * w, out.pixel(static_cast<int>(c) * (w + gutter), static_cast<int>(r) * (h + gutter) + y));
    }
  return out;
}

/// Writes an image as PNG; IoError when the file cannot be written.
inline void write_png(const std::string& path, const Image& img) {
  FEC_CHECK(img.width > 0 && img.height > 0 && img.rgb.size() == static_cast<std::size_t>(img.width) * img.height * 3,
            ValueError, "write_png(): malformed image ", img.width, "x", img.height, " with ", img.rgb.size(), " bytes");
  const int ok = stbi_write_png(path.c_str(), img.width, img.height, 3, img.rgb.data(), img.width * 3);
  FEC_CHECK(ok != 0, IoError, "write_png(): cannot write '", path, "'");
}

/// Writes rows of frames (e.g. row 0 with the robot, row 1 robot-free) as one PNG strip.
inline void write_png_strip(const std::string& path, const std::vector<std::vector<Image>>& rows) {
  write_png(path, tile_strip(rows));
}

/// Frames of one size -> a tensor [N, 3, H, W] with values in [0, 1] (what the frame
/// encoders take).
template <std::floating_point T = float>
Tensor<T> images_to_tensor(const std::vector<Image>& images) {
  FEC_CHECK(!images.empty(), ValueError, "images_to_tensor(): no images");
  const int h = images.front().height, w = images.front().width;
  Tensor<T> t = Tensor<T>::empty({static_cast<index_t>(images.size()), 3, h, w});
  T* p = t.data();
  for (const Image& im : images) {
    FEC_CHECK(im.width == w && im.height == h, ShapeError, "images_to_tensor(): a ", im.width, "x", im.height,
              " image among ", w, "x", h, " ones");
    for (int c = 0; c < 3; ++c)
      for (int i = 0; i < h * w; ++i) *p++ = static_cast<T>(im.rgb[3 * i + c]) / T(255);
  }
  return t;
}

/// The inverse of images_to_tensor() for one frame: [3, H, W] (or [1, 3, H, W]) in [0, 1]
/// -> an image, values clamped to [0, 1] and rounded to 8 bits.
template <std::floating_point T = float>
Image tensor_to_image(const Tensor<T>& chw) {
  const bool batched = chw.dim() == 4 && chw.size(0) == 1;
  FEC_CHECK((chw.dim() == 3 || batched) && chw.size(batched ? 1 : 0) == 3, ShapeError,
            "tensor_to_image(): expected [3, H, W] or [1, 3, H, W], got ", to_string(chw.shape()));
  const Tensor<T>& x = chw;  // storage is always contiguous
  const int h = static_cast<int>(x.size(x.dim() - 2)), w = static_cast<int>(x.size(x.dim() - 1));
  Image img{w, h, std::vector<std::uint8_t>(static_cast<std::size_t>(3) * w * h)};
  for (int c = 0; c < 3; ++c)
    for (int i = 0; i < w * h; ++i) {
      const double v = std::clamp(static_cast<double>(x.data()[c * w * h + i]), 0.0, 1.0);
      img.rgb[static_cast<std::size_t>(3 * i + c)] = static_cast<std::uint8_t>(std::lround(v * 255.0));
    }
  return img;
}

}  // namespace fec::kitchen

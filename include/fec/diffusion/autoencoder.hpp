// fec/diffusion/autoencoder.hpp: the latent codec of the video diffusion model (issue 12):
// a small convolutional autoencoder with the layout of diffusers' AutoencoderKL (the Stable
// Diffusion VAE), optionally KL-regularised, that maps frames [N, 3, H, W] in [0, 1] to latents
// [N, latent_channels, H / 2^L, W / 2^L] (L = downsample_levels, 2 by default: 4x).
//
// Encoder (frames are centred to [-1, 1] first, as the SD VAE sees them):
//   conv_in 3x3 (in_channels -> c_0);
//   level l = 0..L: layers_per_block residual blocks at c_l = base_channels * channel_mult[l],
//     then (l < L) a downsampler: Conv2d 3x3 stride 2 padding 1, c_l -> c_{l+1};
//   mid_block (optional): two residual blocks at c_L (diffusers also has an attention layer
//     here; left out, the latents are 16x16 at 64x64 frames);
//   conv_norm_out GroupNorm, SiLU, conv_out 3x3 -> latent_channels (2 * latent_channels with
//   `kl`: the mean and the log-variance, in that order, as diffusers' DiagonalGaussian).
// Decoder (the mirror image):
//   conv_in 3x3 (latent_channels -> c_L); mid_block; up levels i = 0..L (level l = L - i):
//   layers_per_block residual blocks at c_l, then (i < L) an upsampler: nearest 2x and
//   Conv2d 3x3, c_l -> c_{l-1}; conv_norm_out, SiLU, conv_out 3x3 -> in_channels; the output is mapped back
//   from [-1, 1] to [0, 1] (not clamped: the training loss sees the raw value).
// Residual block (ResnetBlock2D): h = conv1(silu(norm1(x))); h = conv2(silu(norm2(h)));
//   out = h + x. GroupNorm eps 1e-6 as the SD VAE.
// Deviations from diffusers, for CPU cost: the channel count changes in the resamplers, not
// in the first residual block of a level (so no block needs a 1x1 shortcut, and an upsampler's
// conv at the higher resolution runs at the smaller width: half the multiply-adds of
// diffusers' c_l -> c_l); the decoder has layers_per_block blocks per level, not
// layers_per_block + 1; no attention in the mid block; no quant_conv / post_quant_conv; the
// downsampler pads 1 on every side instead of (0, 1, 0, 1) (same output size, other taps).
//
// Latent scaling: `scaling_factor` (a 0-dim buffer, 1 until set) is 1 / std of the latents,
// fitted from data as Stable Diffusion's was (fit_scaling_factor), so that the diffusion model
// sees latents of about unit variance. encode()/encode_mean()/decode() work on unscaled
// latents; encode_video()/decode_video() on scaled ones (what the diffusion model uses).
//
// State names (l a level, j a block, m in {0, 1}):
//   encoder.conv_in.*, encoder.down_blocks.{l}.resnets.{j}.{norm1,conv1,norm2,conv2}.*,
//   encoder.down_blocks.{l}.downsamplers.0.conv.* (l < L), encoder.mid_block.resnets.{m}.*,
//   encoder.conv_norm_out.*, encoder.conv_out.*,
//   decoder.conv_in.*, decoder.mid_block.resnets.{m}.*, decoder.up_blocks.{i}.resnets.{j}.*,
//   decoder.up_blocks.{i}.upsamplers.0.conv.* (i < L), decoder.conv_norm_out.*, decoder.conv_out.*,
//   scaling_factor (buffer).
#pragma once

#include <cmath>
#include <string>
#include <vector>

#include "fec/core/random.hpp"
#include "fec/nn/conv.hpp"
#include "fec/nn/norm.hpp"
#include "fec/ops/arithmetic.hpp"
#include "fec/ops/pointwise.hpp"
#include "fec/ops/reduce.hpp"
#include "fec/ops/shape.hpp"
#include "fec/ops/upsample.hpp"

namespace fec::diffusion {

struct LatentAutoencoderOptions {
  index_t in_channels = 3;
  index_t base_channels = 32;
  index_t downsample_levels = 2;          ///< spatial compression 2^levels (2: 4x)
  std::vector<index_t> channel_mult{1, 2, 2};  ///< c_l = base_channels * channel_mult[l]; levels + 1 entries
  index_t layers_per_block = 1;           ///< residual blocks per level (encoder and decoder)
  bool mid_block = true;                  ///< two residual blocks at the lowest resolution
  index_t latent_channels = 4;
  index_t groups = 8;                     ///< GroupNorm groups; must divide every c_l
  bool kl = false;                        ///< predict mean and log-variance (AutoencoderKL)
};

namespace detail {

/// ResnetBlock2D of diffusers without the time embedding and dropout, at one width.
template <std::floating_point T>
class AutoencoderResBlock : public nn::Module {
 public:
  AutoencoderResBlock() = default;
  AutoencoderResBlock(index_t channels, index_t groups, Generator& gen) {
    norm1_ = nn::GroupNorm<T>({.num_groups = groups, .num_channels = channels, .eps = 1e-6});
    conv1_ = nn::Conv2d<T>({.in = channels, .out = channels, .kernel = 3, .padding = 1}, gen);
    norm2_ = nn::GroupNorm<T>({.num_groups = groups, .num_channels = channels, .eps = 1e-6});
    conv2_ = nn::Conv2d<T>({.in = channels, .out = channels, .kernel = 3, .padding = 1}, gen);
  }
  Var<T> forward(const Var<T>& x) const {
    Var<T> h = conv1_(silu(norm1_(x)));
    h = conv2_(silu(norm2_(h)));
    return h + x;
  }
  void visit(nn::Visitor<T>& v) {
    v.module("norm1", norm1_);
    v.module("conv1", conv1_);
    v.module("norm2", norm2_);
    v.module("conv2", conv2_);
  }

 private:
  nn::GroupNorm<T> norm1_, norm2_;
  nn::Conv2d<T> conv1_, conv2_;
};

}  // namespace detail

/// What encode() returns: the posterior mean, and with `kl` its log-variance (clamped to
/// [-30, 20] as diffusers' DiagonalGaussianDistribution does).
template <std::floating_point T>
struct LatentDistribution {
  Var<T> mean;
  Var<T> logvar;  ///< undefined without kl

  bool has_variance() const { return logvar.defined(); }
  /// mean + exp(logvar / 2) * eps, eps ~ N(0, 1) drawn from `gen`; the mean without kl.
  Var<T> sample(Generator& gen) const {
    if (!logvar.defined()) return mean;
    const Var<T> eps(randn<T>(mean.shape(), gen));
    return mean + exp(logvar * T(0.5)) * eps;
  }
  /// KL(q || N(0, I)) per sample, summed over C, H, W and averaged over the batch:
  /// 0.5 * sum(mean^2 + exp(logvar) - 1 - logvar) / N (diffusers' kl() is the per-sample
  /// sum; SD's training loss divides it by the batch, as here). 0 without kl.
  Var<T> kl() const {
    FEC_CHECK(mean.defined() && mean.dim() >= 1 && mean.size(0) > 0, ShapeError,
              "LatentDistribution::kl(): no latents");
    const T n = static_cast<T>(mean.size(0));
    if (!logvar.defined()) return Var<T>(Tensor<T>::scalar(T(0)));
    return sum(square(mean) + exp(logvar) - T(1) - logvar) * (T(0.5) / n);
  }
};

template <std::floating_point T = float>
class LatentAutoencoder : public nn::Module {
 public:
  using Options = LatentAutoencoderOptions;

  LatentAutoencoder() = default;
  LatentAutoencoder(const Options& o, Generator& gen) : o_(o) {
    constexpr const char* call = "LatentAutoencoder()";
    FEC_CHECK(o.in_channels >= 1 && o.base_channels >= 1 && o.latent_channels >= 1 && o.layers_per_block >= 0,
              ValueError, call, ": in_channels, base_channels and latent_channels must be >= 1 and layers_per_block >= 0, got ",
              o.in_channels, ", ", o.base_channels, ", ", o.latent_channels, ", ", o.layers_per_block);
    FEC_CHECK(o.downsample_levels >= 0 && o.downsample_levels <= 6, ValueError, call,
              ": downsample_levels must be in [0, 6], got ", o.downsample_levels);
    FEC_CHECK(static_cast<index_t>(o.channel_mult.size()) == o.downsample_levels + 1, ValueError, call,
              ": channel_mult needs downsample_levels + 1 = ", o.downsample_levels + 1, " entries, got ",
              o.channel_mult.size());
    FEC_CHECK(o.groups >= 1, ValueError, call, ": groups must be >= 1, got ", o.groups);
    std::vector<index_t> ch;
    for (index_t m : o.channel_mult) {
      FEC_CHECK(m >= 1, ValueError, call, ": channel_mult entries must be >= 1, got ", m);
      const index_t c = o.base_channels * m;
      FEC_CHECK(c % o.groups == 0, ValueError, call, ": groups=", o.groups, " must divide every level's channels, got ",
                c, " (base_channels ", o.base_channels, " x ", m, ")");
      ch.push_back(c);
    }
    const index_t L = o.downsample_levels, c_top = ch.back();
    const index_t enc_out = o.kl ? 2 * o.latent_channels : o.latent_channels;
    // Encoder.
    enc_in_ = nn::Conv2d<T>({.in = o.in_channels, .out = ch[0], .kernel = 3, .padding = 1}, gen);
    for (index_t l = 0; l <= L; ++l) {
      Level lv;
      for (index_t j = 0; j < o.layers_per_block; ++j) lv.blocks.emplace_back(ch[l], o.groups, gen);
      if (l < L)
        lv.resample = nn::Conv2d<T>({.in = ch[l], .out = ch[l + 1], .kernel = 3, .stride = 2, .padding = 1}, gen);
      down_.push_back(std::move(lv));
    }
    index_t c = c_top;
    if (o.mid_block)
      for (int m = 0; m < 2; ++m) enc_mid_.emplace_back(c, o.groups, gen);
    enc_norm_ = nn::GroupNorm<T>({.num_groups = o.groups, .num_channels = c, .eps = 1e-6});
    enc_out_ = nn::Conv2d<T>({.in = c, .out = enc_out, .kernel = 3, .padding = 1}, gen);
    // Decoder.
    c = c_top;
    dec_in_ = nn::Conv2d<T>({.in = o.latent_channels, .out = c, .kernel = 3, .padding = 1}, gen);
    if (o.mid_block)
      for (int m = 0; m < 2; ++m) dec_mid_.emplace_back(c, o.groups, gen);
    for (index_t i = 0; i <= L; ++i) {
      const index_t l = L - i;
      Level lv;
      for (index_t j = 0; j < o.layers_per_block; ++j) lv.blocks.emplace_back(ch[l], o.groups, gen);
      if (i < L) lv.resample = nn::Conv2d<T>({.in = ch[l], .out = ch[l - 1], .kernel = 3, .padding = 1}, gen);
      up_.push_back(std::move(lv));
    }
    c = ch[0];
    dec_norm_ = nn::GroupNorm<T>({.num_groups = o.groups, .num_channels = c, .eps = 1e-6});
    dec_out_ = nn::Conv2d<T>({.in = c, .out = o.in_channels, .kernel = 3, .padding = 1}, gen);
    scaling_factor_ = nn::Buffer<T>(Tensor<T>::scalar(T(1)));
  }

  const Options& options() const { return o_; }
  /// Spatial compression factor 2^downsample_levels.
  index_t factor() const { return index_t{1} << o_.downsample_levels; }
  T scaling_factor() const { return scaling_factor_.value().item(); }
  void set_scaling_factor(T s) {
    FEC_CHECK(std::isfinite(s) && s > 0, ValueError, "LatentAutoencoder::set_scaling_factor(): must be finite and > 0, got ",
              s);
    scaling_factor_.mutable_value().data()[0] = s;
  }

  /// frames [N, in_channels, H, W] in [0, 1] -> the posterior over unscaled latents.
  LatentDistribution<T> encode(const Var<T>& x) const {
    check_frames(x, "LatentAutoencoder::encode()");
    Var<T> h = enc_in_(x * T(2) - T(1));
    for (const Level& lv : down_) {
      for (const Block& b : lv.blocks) h = b.forward(h);
      if (lv.resample.weight().defined()) h = lv.resample(h);
    }
    for (const Block& b : enc_mid_) h = b.forward(h);
    h = enc_out_(silu(enc_norm_(h)));
    if (!o_.kl) return {h, {}};
    const index_t z = o_.latent_channels;
    return {slice(h, 1, 0, z), clamp(slice(h, 1, z, 2 * z), T(-30), T(20))};
  }
  /// The posterior mean (deterministic), unscaled.
  Var<T> encode_mean(const Var<T>& x) const { return encode(x).mean; }

  /// unscaled latents [N, latent_channels, h, w] -> frames [N, in_channels, h * f, w * f]
  /// (about [0, 1]; not clamped).
  Var<T> decode(const Var<T>& z) const {
    FEC_CHECK(z.defined() && z.dim() == 4 && z.size(1) == o_.latent_channels && z.size(2) >= 1 && z.size(3) >= 1,
              ShapeError, "LatentAutoencoder::decode(): expected latents [N, ", o_.latent_channels, ", h, w], got ",
              z.defined() ? to_string(z.shape()) : std::string("none"));
    Var<T> h = dec_in_(z);
    for (const Block& b : dec_mid_) h = b.forward(h);
    for (const Level& lv : up_) {
      for (const Block& b : lv.blocks) h = b.forward(h);
      if (lv.resample.weight().defined()) h = lv.resample(upsample_nearest(h, {.scale_factor = {2.0, 2.0}}));
    }
    return dec_out_(silu(dec_norm_(h))) * T(0.5) + T(0.5);
  }

  /// decode(encode_mean(x)).
  Var<T> reconstruct(const Var<T>& x) const { return decode(encode_mean(x)); }
  Var<T> operator()(const Var<T>& x) const { return reconstruct(x); }

  /// video [N, in_channels, T, H, W] -> scaled latents [N, latent_channels, T, H/f, W/f]
  /// (posterior mean * scaling_factor, frame by frame).
  Var<T> encode_video(const Var<T>& video) const {
    constexpr const char* call = "LatentAutoencoder::encode_video()";
    FEC_CHECK(video.defined() && video.dim() == 5 && video.size(1) == o_.in_channels, ShapeError, call,
              ": expected video [N, ", o_.in_channels, ", T, H, W], got ",
              video.defined() ? to_string(video.shape()) : std::string("none"));
    const Shape s = video.shape();
    const Var<T> frames = reshape(permute(video, {0, 2, 1, 3, 4}), {s[0] * s[2], s[1], s[3], s[4]});
    const Var<T> z = encode_mean(frames) * scaling_factor();
    const Shape zs = z.shape();
    return permute(reshape(z, {s[0], s[2], zs[1], zs[2], zs[3]}), {0, 2, 1, 3, 4});
  }
  /// scaled latents [N, latent_channels, T, h, w] -> video [N, in_channels, T, h f, w f].
  Var<T> decode_video(const Var<T>& latents) const {
    FEC_CHECK(latents.defined() && latents.dim() == 5 && latents.size(1) == o_.latent_channels, ShapeError,
              "LatentAutoencoder::decode_video(): expected latents [N, ", o_.latent_channels, ", T, h, w], got ",
              latents.defined() ? to_string(latents.shape()) : std::string("none"));
    const Shape s = latents.shape();
    const Var<T> z = reshape(permute(latents, {0, 2, 1, 3, 4}), {s[0] * s[2], s[1], s[3], s[4]});
    const Var<T> x = decode(z * (T(1) / scaling_factor()));
    const Shape xs = x.shape();
    return permute(reshape(x, {s[0], s[2], xs[1], xs[2], xs[3]}), {0, 2, 1, 3, 4});
  }

  void visit(nn::Visitor<T>& v) {
    v.module("encoder.conv_in", enc_in_);
    for (std::size_t l = 0; l < down_.size(); ++l) {
      const std::string p = "encoder.down_blocks." + std::to_string(l);
      for (std::size_t j = 0; j < down_[l].blocks.size(); ++j)
        v.module(p + ".resnets." + std::to_string(j), down_[l].blocks[j]);
      if (down_[l].resample.weight().defined()) v.module(p + ".downsamplers.0.conv", down_[l].resample);
    }
    for (std::size_t m = 0; m < enc_mid_.size(); ++m) v.module("encoder.mid_block.resnets." + std::to_string(m), enc_mid_[m]);
    v.module("encoder.conv_norm_out", enc_norm_);
    v.module("encoder.conv_out", enc_out_);
    v.module("decoder.conv_in", dec_in_);
    for (std::size_t m = 0; m < dec_mid_.size(); ++m) v.module("decoder.mid_block.resnets." + std::to_string(m), dec_mid_[m]);
    for (std::size_t i = 0; i < up_.size(); ++i) {
      const std::string p = "decoder.up_blocks." + std::to_string(i);
      for (std::size_t j = 0; j < up_[i].blocks.size(); ++j) v.module(p + ".resnets." + std::to_string(j), up_[i].blocks[j]);
      if (up_[i].resample.weight().defined()) v.module(p + ".upsamplers.0.conv", up_[i].resample);
    }
    v.module("decoder.conv_norm_out", dec_norm_);
    v.module("decoder.conv_out", dec_out_);
    v.buffer("scaling_factor", scaling_factor_);
  }

 private:
  using Block = detail::AutoencoderResBlock<T>;
  struct Level {
    std::vector<Block> blocks;
    nn::Conv2d<T> resample;  ///< undefined at the last level
  };

  void check_frames(const Var<T>& x, const char* call) const {
    FEC_CHECK(x.defined() && x.dim() == 4 && x.size(1) == o_.in_channels, ShapeError, call, ": expected frames [N, ",
              o_.in_channels, ", H, W], got ", x.defined() ? to_string(x.shape()) : std::string("none"));
    const index_t f = factor();
    FEC_CHECK(x.size(0) >= 1 && x.size(2) >= f && x.size(3) >= f && x.size(2) % f == 0 && x.size(3) % f == 0,
              ShapeError, call, ": H and W must be positive multiples of ", f, " (", o_.downsample_levels,
              " downsample levels), got ", to_string(x.shape()));
  }

  Options o_;
  nn::Conv2d<T> enc_in_, enc_out_, dec_in_, dec_out_;
  std::vector<Level> down_, up_;
  std::vector<Block> enc_mid_, dec_mid_;
  nn::GroupNorm<T> enc_norm_, dec_norm_;
  nn::Buffer<T> scaling_factor_;
};

/// Sets model's scaling_factor to 1 / std of the posterior-mean latents of `frames`
/// [N, C, H, W] (all values pooled, std about their mean with N - 1, as torch's std()),
/// encoded `batch` frames at a time without gradients; returns the factor.
template <std::floating_point T>
T fit_scaling_factor(LatentAutoencoder<T>& model, const Tensor<T>& frames, index_t batch = 32) {
  FEC_CHECK(frames.defined() && frames.dim() == 4 && frames.size(0) >= 1, ShapeError,
            "fit_scaling_factor(): expected frames [N, C, H, W], got ",
            frames.defined() ? to_string(frames.shape()) : std::string("none"));
  FEC_CHECK(batch >= 1, ValueError, "fit_scaling_factor(): batch must be >= 1, got ", batch);
  NoGradGuard no_grad;
  double s = 0, s2 = 0;
  index_t count = 0;
  for (index_t i = 0; i < frames.size(0); i += batch) {
    const index_t b = std::min(batch, frames.size(0) - i);
    const Tensor<T> z = model.encode_mean(Var<T>(frames.narrow0(i, b))).value();
    for (index_t k = 0; k < z.numel(); ++k) {
      const double v = z.data()[k];
      s += v;
      s2 += v * v;
    }
    count += z.numel();
  }
  FEC_CHECK(count >= 2, ValueError, "fit_scaling_factor(): need at least 2 latent values, got ", count);
  const double mean = s / double(count);
  const double var = (s2 - double(count) * mean * mean) / double(count - 1);
  FEC_CHECK(var > 0 && std::isfinite(var), ValueError, "fit_scaling_factor(): the latents have variance ", var);
  const T factor = static_cast<T>(1.0 / std::sqrt(var));
  model.set_scaling_factor(factor);
  return factor;
}

}  // namespace fec::diffusion

// fec/diffusion/video_unet.hpp: the video U-Net over latents [N, C, T, H, W] behind GenFuture
// (issue 12, "Model"; paper Sec. III-C; REFERENCES.md section 3; docs/diffusion.md), with the
// image-to-video input arrangement, the mask-free context branch and text cross-attention.
//
// Inputs (C = latent_channels):
//   backbone  [N, 2C, T, H, W] = [noisy latent, first-frame latent padded over time with zeros
//             after latent frame 0] (CogVideoX-I2V's arrangement; image_to_video_input()).
//   branch    [N, 2C, T, H, W] = [noisy latent, robot-free twin-video latent], no mask channel
//             (the mask-free VideoPainter variant; context_branch_input()). Optional.
//   t         [N] diffusion timesteps (may be fractional).
//   text      TextContext from text_encoder() (tokens [N, L, d] + key padding mask).
// Output [N, C, T, H, W]: the model output (v-prediction in the training).
//
// Computation (levels l = 0..D-1, D = channels.size(), widths c_l = channels[l]):
//   temb = Linear(4 c_0 -> 4 c_0)(SiLU(Linear(c_0 -> 4 c_0)(sinusoid(t)))), the sinusoid
//          diffusers' with flip_sin_to_cos (cos first) and freq_shift 0, as UNet3DConditionModel;
//          blocks use SiLU(temb).
//   h = conv_in(x), a 1x3x3 Conv3d (2C -> c_0).
//   down level l: h = Stage_l(h); if the branch runs and l < branch_levels:
//          h += branch.proj.{l}(b_l) (a zero-initialised 1x1x1 conv); skip_l = h;
//          h = downsample (Conv3d (1,3,3), stride (1,2,2), padding (0,1,1)) unless l = D-1.
//   mid:   h = Stage(c_{D-1} -> c_{D-1}, with attention).
//   up level l = D-1..0: h = Stage(concat[h, skip_l] (2 c_l) -> c_l); for l > 0: nearest
//          upsampling over H and W ({1, 2, 2}) then a 1x3x3 conv c_l -> c_{l-1}, so that the
//          next level's input matches its skip (diffusers keeps c_l through the upsampler and
//          widens the next ResBlock instead; narrowing first halves that full-resolution conv).
//   out = conv_out(SiLU(GroupNorm(h))), 1x3x3 (c_0 -> C).
//   branch: b = branch.conv_in(branch input); b_l = branch Stage_l(b) for l < branch_levels,
//          with the backbone's downsampling between levels. Its modules start as copies of
//          the backbone's conv_in, stages and downsamplers (VideoPainter / ControlNet copy the
//          backbone; the weights then train apart); it shares the backbone's temb and text.
//          The zero projections make it add exactly nothing at initialisation.
// Stage(in -> out): ResBlock(in -> out) -> TemporalConv(out) -> (at attention levels and
//   in the mid block) AttentionBlock(out).
//   ResBlock: h = conv1(SiLU(norm1(x))) + temb_proj(SiLU(temb)) (broadcast over T, H, W);
//          h = conv2(SiLU(norm2(h))); out = shortcut(x) + h; convs 1x3x3, shortcut a 1x1x1
//          conv when in != out (else x). Ho et al.'s "3x3 conv becomes 1x3x3".
//   TemporalConv: h = conv1(SiLU(norm1(x))); h = conv2(SiLU(norm2(h))); out = x + h; convs
//          (3,1,1) with one zero frame of padding at each end (or causal: two at the front),
//          conv2's weight and bias zero at initialisation, so the block starts as the
//          identity (diffusers' TemporalConvLayer). With causal_temporal the convs are
//          causal, but GroupNorm's statistics span all frames, so the block is not.
//   AttentionBlock (pre-LN residual sublayers, heads = c / head_dim):
//          spatial self-attention, frames as batch: [N T, H W, c];
//          cross-attention to the text tokens (keys masked by the padding) [N, T H W, c];
//          feed-forward Linear(c -> ff_mult c), GELU, Linear;
//          temporal self-attention, space as batch: [N H W, T, c]; feed-forward.
//          Temporal attention has no position embedding: the frame order reaches it through
//          the temporal convolutions before it.
// GroupNorm everywhere with `norm_groups` groups, eps 1e-5. T is never downsampled (any T
// >= 1 works); H and W must be divisible by 2^(D-1).
//
// State names (l a level):
//   time.linear_1.*, time.linear_2.*                   the timestep MLP
//   conv_in.*, conv_out.*, norm_out.*
//   down.{l}.res.{norm1, conv1, temb_proj, norm2, conv2, shortcut}.*   (shortcut if in != out)
//   down.{l}.temporal.{norm1, conv1, norm2, conv2}.*
//   down.{l}.attn.{norm1, attn1, norm2, attn2, norm3, ff, norm4, attn_t, norm5, ff_t}.*
//          (at attention levels; attn1 / attn_t self-attention, attn2 cross-attention with
//          kdim = vdim = text dim, ff / ff_t with fc1, fc2)
//   down.{l}.downsample.*                              (l < D-1)
//   mid.{res, temporal, attn}.*
//   up.{l}.{res, temporal, attn}.*, up.{l}.upsample.*  (l > 0; the conv after the upsampling)
//   branch.conv_in.*, branch.down.{l}.*, branch.downsample.{l}.*, branch.proj.{l}.*
//          (only when use_branch; downsample for l < branch_levels - 1)
//   text.*                                             the TextEncoder (text_encoder.hpp)
#pragma once

#include <algorithm>
#include <string>
#include <vector>

#include "fec/diffusion/text_encoder.hpp"
#include "fec/nn/conv.hpp"
#include "fec/nn/embedding.hpp"
#include "fec/nn/linear.hpp"
#include "fec/nn/norm.hpp"
#include "fec/ops/pointwise.hpp"
#include "fec/ops/shape.hpp"
#include "fec/ops/upsample.hpp"

namespace fec::diffusion {

struct VideoUNetOptions {
  index_t latent_channels = 4;             ///< C: channels of the latent (the output has C)
  std::vector<index_t> channels{16, 32, 64};  ///< width per level; its size is the level count D
  std::vector<index_t> attention_levels{1, 2};  ///< levels whose stages have attention (mid always)
  index_t norm_groups = 8;                 ///< GroupNorm groups; divides every width
  index_t head_dim = 16;                   ///< attention head width; divides every attended width
  index_t ff_mult = 2;                     ///< attention feed-forward hidden width / c
  bool causal_temporal = false;            ///< causal (front-only) padding in the temporal convs
  bool use_branch = true;                  ///< build the context branch (false: backbone alone)
  index_t branch_levels = 1;               ///< encoder levels the branch copies (1..D)
  TextEncoderOptions text{};               ///< the prompt encoder
};

namespace detail {

template <std::floating_point T>
nn::Conv3d<T> conv133(index_t in, index_t out, Generator& gen) {
  return nn::Conv3d<T>({.in = in, .out = out, .kernel = {1, 3, 3}, .padding = {0, 1, 1}}, gen);
}

/// ResnetBlock2D applied per frame (1x3x3 convs), with the timestep embedding added.
template <std::floating_point T>
class VideoResBlock : public nn::Module {
 public:
  VideoResBlock() = default;
  VideoResBlock(index_t in, index_t out, index_t temb_dim, index_t groups, Generator& gen)
      : out_(out), has_shortcut_(in != out) {
    norm1_ = nn::GroupNorm<T>({.num_groups = groups, .num_channels = in});
    conv1_ = conv133<T>(in, out, gen);
    temb_proj_ = nn::Linear<T>({.in = temb_dim, .out = out}, gen);
    norm2_ = nn::GroupNorm<T>({.num_groups = groups, .num_channels = out});
    conv2_ = conv133<T>(out, out, gen);
    if (has_shortcut_) shortcut_ = nn::Conv3d<T>({.in = in, .out = out, .kernel = 1}, gen);
  }
  Var<T> forward(const Var<T>& x, const Var<T>& silu_temb) const {
    const index_t n = x.size(0);
    Var<T> h = conv1_(silu(norm1_(x)));
    h = h + reshape(temb_proj_(silu_temb), {n, out_, 1, 1, 1});
    h = conv2_(silu(norm2_(h)));
    return (has_shortcut_ ? shortcut_(x) : x) + h;
  }
  void visit(nn::Visitor<T>& v) {
    v.module("norm1", norm1_);
    v.module("conv1", conv1_);
    v.module("temb_proj", temb_proj_);
    v.module("norm2", norm2_);
    v.module("conv2", conv2_);
    if (has_shortcut_) v.module("shortcut", shortcut_);
  }

 private:
  index_t out_ = 0;
  bool has_shortcut_ = false;
  nn::GroupNorm<T> norm1_, norm2_;
  nn::Conv3d<T> conv1_, conv2_, shortcut_;
  nn::Linear<T> temb_proj_;
};

/// Two (3,1,1) convs over time, the last zero-initialised: the identity at initialisation.
template <std::floating_point T>
class TemporalConvBlock : public nn::Module {
 public:
  TemporalConvBlock() = default;
  TemporalConvBlock(index_t c, index_t groups, bool causal, Generator& gen) {
    const nn::ConvOptions<3> o{.in = c,
                               .out = c,
                               .kernel = {3, 1, 1},
                               .padding = causal ? ConvPadding<3>(0) : ConvPadding<3>({1, 0, 0}),
                               .temporal_padding = causal ? TemporalPadding::causal : TemporalPadding::as_padding};
    norm1_ = nn::GroupNorm<T>({.num_groups = groups, .num_channels = c});
    conv1_ = nn::Conv3d<T>(o, gen);
    norm2_ = nn::GroupNorm<T>({.num_groups = groups, .num_channels = c});
    conv2_ = nn::Conv3d<T>(o, gen);
    conv2_.weight().mutable_value().zero_();
    conv2_.bias().mutable_value().zero_();
  }
  Var<T> forward(const Var<T>& x) const { return x + conv2_(silu(norm2_(conv1_(silu(norm1_(x)))))); }
  void visit(nn::Visitor<T>& v) {
    v.module("norm1", norm1_);
    v.module("conv1", conv1_);
    v.module("norm2", norm2_);
    v.module("conv2", conv2_);
  }

 private:
  nn::GroupNorm<T> norm1_, norm2_;
  nn::Conv3d<T> conv1_, conv2_;
};

/// Spatial self-attention, text cross-attention, feed-forward, temporal self-attention,
/// feed-forward; each a pre-LN residual sublayer (see the file comment).
template <std::floating_point T>
class VideoAttentionBlock : public nn::Module {
 public:
  VideoAttentionBlock() = default;
  VideoAttentionBlock(index_t c, index_t heads, index_t text_dim, index_t ff_mult, Generator& gen) {
    norm1_ = nn::LayerNorm<T>(c);
    attn1_ = nn::MultiheadAttention<T>({.embed_dim = c, .num_heads = heads, .batch_first = true}, gen);
    norm2_ = nn::LayerNorm<T>(c);
    attn2_ = nn::MultiheadAttention<T>(
        {.embed_dim = c, .num_heads = heads, .batch_first = true, .kdim = text_dim, .vdim = text_dim}, gen);
    norm3_ = nn::LayerNorm<T>(c);
    ff_ = FeedForward<T>(c, ff_mult * c, gen);
    norm4_ = nn::LayerNorm<T>(c);
    attn_t_ = nn::MultiheadAttention<T>({.embed_dim = c, .num_heads = heads, .batch_first = true}, gen);
    norm5_ = nn::LayerNorm<T>(c);
    ff_t_ = FeedForward<T>(c, ff_mult * c, gen);
  }
  /// x [N, c, T, H, W] -> same shape.
  Var<T> forward(const Var<T>& x, const TextContext<T>& text) const {
    const index_t n = x.size(0), c = x.size(1), t = x.size(2), hh = x.size(3), ww = x.size(4);
    Var<T> s = reshape(permute(x, {0, 2, 3, 4, 1}), {n * t, hh * ww, c});  // frames as batch
    Var<T> a = norm1_(s);
    s = s + attn1_.forward(a, a, a);
    s = reshape(s, {n, t * hh * ww, c});  // cross-attention: every position of a clip sees its prompt
    s = s + attn2_.forward(norm2_(s), text.tokens, text.tokens, nullptr, &text.padding);
    s = s + ff_.forward(norm3_(s));
    // [N, T, H, W, c] -> [N, H, W, T, c]: space as batch
    Var<T> u = reshape(permute(reshape(s, {n, t, hh, ww, c}), {0, 2, 3, 1, 4}), {n * hh * ww, t, c});
    a = norm4_(u);
    u = u + attn_t_.forward(a, a, a);
    u = u + ff_t_.forward(norm5_(u));
    return permute(reshape(u, {n, hh, ww, t, c}), {0, 4, 3, 1, 2});
  }
  void visit(nn::Visitor<T>& v) {
    v.module("norm1", norm1_);
    v.module("attn1", attn1_);
    v.module("norm2", norm2_);
    v.module("attn2", attn2_);
    v.module("norm3", norm3_);
    v.module("ff", ff_);
    v.module("norm4", norm4_);
    v.module("attn_t", attn_t_);
    v.module("norm5", norm5_);
    v.module("ff_t", ff_t_);
  }

 private:
  nn::LayerNorm<T> norm1_, norm2_, norm3_, norm4_, norm5_;
  nn::MultiheadAttention<T> attn1_, attn2_, attn_t_;
  FeedForward<T> ff_, ff_t_;
};

/// ResBlock -> TemporalConv -> (optional) AttentionBlock.
template <std::floating_point T>
class VideoStage : public nn::Module {
 public:
  VideoStage() = default;
  VideoStage(index_t in, index_t out, bool attention, const VideoUNetOptions& o, index_t temb_dim, Generator& gen)
      : has_attn_(attention) {
    res_ = VideoResBlock<T>(in, out, temb_dim, o.norm_groups, gen);
    temporal_ = TemporalConvBlock<T>(out, o.norm_groups, o.causal_temporal, gen);
    if (attention) attn_ = VideoAttentionBlock<T>(out, out / o.head_dim, o.text.dim, o.ff_mult, gen);
  }
  Var<T> forward(const Var<T>& x, const Var<T>& silu_temb, const TextContext<T>& text) const {
    Var<T> h = temporal_.forward(res_.forward(x, silu_temb));
    return has_attn_ ? attn_.forward(h, text) : h;
  }
  void visit(nn::Visitor<T>& v) {
    v.module("res", res_);
    v.module("temporal", temporal_);
    if (has_attn_) v.module("attn", attn_);
  }
  TemporalConvBlock<T>& temporal() { return temporal_; }

 private:
  bool has_attn_ = false;
  VideoResBlock<T> res_;
  TemporalConvBlock<T> temporal_;
  VideoAttentionBlock<T> attn_;
};

template <std::floating_point T>
std::string shape_or_none(const Var<T>& v) {
  return v.defined() ? to_string(v.shape()) : std::string("none");
}

}  // namespace detail

/// [noisy latent, first-frame latent padded over time with zeros after frame 0] on channels:
/// noisy [N, C, T, h, w], first_frame [N, C, h, w] -> [N, 2C, T, h, w].
template <std::floating_point T>
Var<T> image_to_video_input(const Var<T>& noisy, const Var<T>& first_frame) {
  constexpr const char* call = "image_to_video_input()";
  FEC_CHECK(noisy.defined() && noisy.dim() == 5, ShapeError, call, ": noisy latent must be [N, C, T, h, w], got ",
            detail::shape_or_none(noisy));
  const Shape& s = noisy.shape();
  FEC_CHECK(first_frame.defined() && first_frame.shape() == Shape({s[0], s[1], s[3], s[4]}), ShapeError, call,
            ": first-frame latent must be [", s[0], ", ", s[1], ", ", s[3], ", ", s[4], "] to match noisy ",
            to_string(s), ", got ", detail::shape_or_none(first_frame));
  Var<T> padded = unsqueeze(first_frame, 2);  // [N, C, 1, h, w]
  if (s[2] > 1) padded = concat<T>({padded, Var<T>(Tensor<T>::zeros({s[0], s[1], s[2] - 1, s[3], s[4]}))}, 2);
  return concat<T>({noisy, padded}, 1);
}

/// [noisy latent, robot-free twin-video latent] on channels (no mask channel):
/// noisy and twin [N, C, T, h, w] -> [N, 2C, T, h, w].
template <std::floating_point T>
Var<T> context_branch_input(const Var<T>& noisy, const Var<T>& twin) {
  constexpr const char* call = "context_branch_input()";
  FEC_CHECK(noisy.defined() && noisy.dim() == 5, ShapeError, call, ": noisy latent must be [N, C, T, h, w], got ",
            detail::shape_or_none(noisy));
  FEC_CHECK(twin.defined() && twin.dim() == 5, ShapeError, call, ": twin latent must be [N, C, T, h, w], got ",
            detail::shape_or_none(twin));
  FEC_CHECK(twin.size(2) == noisy.size(2), ShapeError, call, ": frame count mismatch: noisy latent has T=",
            noisy.size(2), ", twin latent T=", twin.size(2), " (", to_string(noisy.shape()), " vs ",
            to_string(twin.shape()), ")");
  FEC_CHECK(twin.shape() == noisy.shape(), ShapeError, call, ": twin latent ", to_string(twin.shape()),
            " must match the noisy latent ", to_string(noisy.shape()));
  return concat<T>({noisy, twin}, 1);
}

/// The video U-Net (see the file comment).
template <std::floating_point T = float>
class VideoUNet : public nn::Module {
 public:
  using Options = VideoUNetOptions;

  VideoUNet() = default;
  VideoUNet(const Options& o, Generator& gen) : o_(o) {
    constexpr const char* call = "VideoUNet()";
    const index_t levels = static_cast<index_t>(o.channels.size());
    FEC_CHECK(o.latent_channels >= 1, ValueError, call, ": latent_channels must be >= 1, got ", o.latent_channels);
    FEC_CHECK(levels >= 1, ValueError, call, ": channels must name at least one level");
    FEC_CHECK(o.norm_groups >= 1 && o.head_dim >= 1 && o.ff_mult >= 1, ValueError, call,
              ": norm_groups, head_dim and ff_mult must be >= 1, got norm_groups=", o.norm_groups,
              " head_dim=", o.head_dim, " ff_mult=", o.ff_mult);
    for (index_t c : o.channels)
      FEC_CHECK(c >= 1 && c % o.norm_groups == 0, ValueError, call, ": norm_groups=", o.norm_groups,
                " must divide every width of channels, got ", to_string(Shape(o.channels)));
    for (index_t l : o.attention_levels)
      FEC_CHECK(l >= 0 && l < levels, ValueError, call, ": attention level ", l, " out of range for ", levels,
                " levels");
    for (index_t l = 0; l < levels; ++l)
      if (has_attention(l) || l == levels - 1)  // the mid block attends at the last width
        FEC_CHECK(o.channels[l] % o.head_dim == 0, ValueError, call, ": head_dim=", o.head_dim,
                  " must divide the width ", o.channels[l], " of attended level ", l);
    FEC_CHECK(!o.use_branch || (o.branch_levels >= 1 && o.branch_levels <= levels), ValueError, call,
              ": branch_levels must be in [1, ", levels, "], got ", o.branch_levels);
    const index_t c0 = o.channels[0], temb = 4 * c0, in = 2 * o.latent_channels;
    text_ = TextEncoder<T>(o.text, gen);
    time1_ = nn::Linear<T>({.in = c0, .out = temb}, gen);
    time2_ = nn::Linear<T>({.in = temb, .out = temb}, gen);
    conv_in_ = detail::conv133<T>(in, c0, gen);
    index_t prev = c0;
    for (index_t l = 0; l < levels; ++l) {
      const index_t c = o.channels[l];
      down_.emplace_back(prev, c, has_attention(l), o, temb, gen);
      if (l + 1 < levels)
        downsample_.emplace_back(nn::Conv3d<T>(
            {.in = c, .out = c, .kernel = {1, 3, 3}, .stride = {1, 2, 2}, .padding = {0, 1, 1}}, gen));
      prev = c;
    }
    mid_ = detail::VideoStage<T>(prev, prev, true, o, temb, gen);
    up_.resize(static_cast<std::size_t>(levels));
    upsample_.resize(static_cast<std::size_t>(levels));
    for (index_t l = levels - 1; l >= 0; --l) {
      const index_t c = o.channels[l];
      up_[l] = detail::VideoStage<T>(2 * c, c, has_attention(l), o, temb, gen);
      if (l > 0) upsample_[l] = detail::conv133<T>(c, o.channels[l - 1], gen);
    }
    norm_out_ = nn::GroupNorm<T>({.num_groups = o.norm_groups, .num_channels = c0});
    conv_out_ = detail::conv133<T>(c0, o.latent_channels, gen);
    if (o.use_branch) {
      // Copies of the backbone's first levels (modules copy deeply), then the zero projections.
      branch_conv_in_ = conv_in_;
      for (index_t l = 0; l < o.branch_levels; ++l) {
        branch_down_.push_back(down_[l]);
        if (l + 1 < o.branch_levels) branch_downsample_.push_back(downsample_[l]);
        const index_t c = o.channels[l];
        nn::Conv3d<T> proj({.in = c, .out = c, .kernel = 1}, gen);
        proj.weight().mutable_value().zero_();
        proj.bias().mutable_value().zero_();
        branch_proj_.push_back(std::move(proj));
      }
    }
  }

  const Options& options() const { return o_; }
  index_t levels() const { return static_cast<index_t>(o_.channels.size()); }
  bool has_attention(index_t l) const {
    return std::find(o_.attention_levels.begin(), o_.attention_levels.end(), l) != o_.attention_levels.end();
  }
  TextEncoder<T>& text_encoder() { return text_; }
  const TextEncoder<T>& text_encoder() const { return text_; }

  /// Prompts -> text context (drop[i] true: prompt i is the null prompt).
  TextContext<T> encode_text(const std::vector<std::string>& prompts, const std::vector<bool>& drop = {}) const {
    return text_.encode(prompts, drop);
  }

  /// x [N, 2C, T, H, W] (image_to_video_input), t [N], text of batch N, branch_x undefined
  /// (backbone alone) or [N, 2C, T, H, W] (context_branch_input) -> [N, C, T, H, W].
  Var<T> forward(const Var<T>& x, const Tensor<T>& t, const TextContext<T>& text, const Var<T>& branch_x = {}) const {
    constexpr const char* call = "VideoUNet::forward()";
    const index_t in = 2 * o_.latent_channels, factor = index_t{1} << (levels() - 1);
    FEC_CHECK(x.defined() && x.dim() == 5 && x.size(1) == in, ShapeError, call, ": expected input [N, ", in,
              ", T, H, W] (2 x latent_channels=", o_.latent_channels, "), got ", detail::shape_or_none(x));
    const index_t n = x.size(0);
    FEC_CHECK(x.size(3) % factor == 0 && x.size(4) % factor == 0, ShapeError, call, ": H and W must be divisible by ",
              factor, " (2^(levels-1), levels=", levels(), "), got H=", x.size(3), " W=", x.size(4));
    FEC_CHECK(t.defined() && t.shape() == Shape({n}), ShapeError, call, ": expected timesteps [", n, "], got ",
              t.defined() ? to_string(t.shape()) : std::string("none"));
    FEC_CHECK(text.tokens.defined() && text.tokens.dim() == 3 && text.tokens.size(0) == n &&
                  text.tokens.size(2) == o_.text.dim,
              ShapeError, call, ": expected text tokens [", n, ", L, ", o_.text.dim, "], got ",
              detail::shape_or_none(text.tokens));
    if (branch_x.defined()) {
      FEC_CHECK(o_.use_branch, ValueError, call,
                ": got a context-branch input but this model has no branch (use_branch = false)");
      FEC_CHECK(branch_x.dim() == 5 && branch_x.size(2) == x.size(2), ShapeError, call,
                ": frame count mismatch: backbone input has T=", x.size(2), ", branch input ",
                to_string(branch_x.shape()));
      FEC_CHECK(branch_x.shape() == x.shape(), ShapeError, call, ": branch input ", to_string(branch_x.shape()),
                " must match the backbone input ", to_string(x.shape()));
    }
    const Var<T> temb = silu(time_embedding(t));

    std::vector<Var<T>> branch_out;
    if (branch_x.defined()) {
      Var<T> b = branch_conv_in_(branch_x);
      for (std::size_t l = 0; l < branch_down_.size(); ++l) {
        b = branch_down_[l].forward(b, temb, text);
        branch_out.push_back(branch_proj_[l](b));
        if (l < branch_downsample_.size()) b = branch_downsample_[l](b);
      }
    }
    Var<T> h = conv_in_(x);
    std::vector<Var<T>> skips;
    for (std::size_t l = 0; l < down_.size(); ++l) {
      h = down_[l].forward(h, temb, text);
      if (l < branch_out.size()) h = h + branch_out[l];
      skips.push_back(h);
      if (l < downsample_.size()) h = downsample_[l](h);
    }
    h = mid_.forward(h, temb, text);
    for (index_t l = levels() - 1; l >= 0; --l) {
      h = up_[l].forward(concat<T>({h, skips[static_cast<std::size_t>(l)]}, 1), temb, text);
      if (l > 0) h = upsample_[l](upsample_nearest(h, {.scale_factor = {1.0, 2.0, 2.0}}));
    }
    return conv_out_(silu(norm_out_(h)));
  }

  /// forward() from the latents: noisy [N, C, T, h, w], first_frame [N, C, h, w], twin
  /// [N, C, T, h, w] or undefined (no branch).
  Var<T> predict(const Var<T>& noisy, const Tensor<T>& t, const Var<T>& first_frame, const Var<T>& twin,
                 const TextContext<T>& text) const {
    return forward(image_to_video_input(noisy, first_frame), t, text,
                   twin.defined() ? context_branch_input(noisy, twin) : Var<T>());
  }

  /// SiLU is applied by forward(); this is Linear -> SiLU -> Linear of the sinusoid, [N, 4 c_0].
  Var<T> time_embedding(const Tensor<T>& t) const {
    const Var<T> e(timestep_embedding(t, o_.channels[0], {.flip_sin_to_cos = true, .downscale_freq_shift = 0.0}));
    return time2_(silu(time1_(e)));
  }

  void visit(nn::Visitor<T>& v) {
    v.module("time.linear_1", time1_);
    v.module("time.linear_2", time2_);
    v.module("conv_in", conv_in_);
    for (std::size_t l = 0; l < down_.size(); ++l) {
      v.module("down." + std::to_string(l), down_[l]);
      if (l < downsample_.size()) v.module("down." + std::to_string(l) + ".downsample", downsample_[l]);
    }
    v.module("mid", mid_);
    for (std::size_t l = 0; l < up_.size(); ++l) {
      v.module("up." + std::to_string(l), up_[l]);
      if (l > 0) v.module("up." + std::to_string(l) + ".upsample", upsample_[l]);
    }
    v.module("norm_out", norm_out_);
    v.module("conv_out", conv_out_);
    if (o_.use_branch) {
      v.module("branch.conv_in", branch_conv_in_);
      for (std::size_t l = 0; l < branch_down_.size(); ++l) v.module("branch.down." + std::to_string(l), branch_down_[l]);
      for (std::size_t l = 0; l < branch_downsample_.size(); ++l)
        v.module("branch.downsample." + std::to_string(l), branch_downsample_[l]);
      for (std::size_t l = 0; l < branch_proj_.size(); ++l) v.module("branch.proj." + std::to_string(l), branch_proj_[l]);
    }
    v.module("text", text_);
  }

 private:
  Options o_;
  TextEncoder<T> text_;
  nn::Linear<T> time1_, time2_;
  nn::Conv3d<T> conv_in_;
  std::vector<detail::VideoStage<T>> down_;
  std::vector<nn::Conv3d<T>> downsample_;
  detail::VideoStage<T> mid_;
  std::vector<detail::VideoStage<T>> up_;
  std::vector<nn::Conv3d<T>> upsample_;
  nn::GroupNorm<T> norm_out_;
  nn::Conv3d<T> conv_out_;
  nn::Conv3d<T> branch_conv_in_;
  std::vector<detail::VideoStage<T>> branch_down_;
  std::vector<nn::Conv3d<T>> branch_downsample_;
  std::vector<nn::Conv3d<T>> branch_proj_;
};

}  // namespace fec::diffusion

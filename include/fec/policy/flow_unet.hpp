// fec/policy/flow_unet.hpp: a 1-D temporal U-Net velocity network v_theta(x, t | c) for
// flow-matching policies, with the semantics of Diffusion Policy's ConditionalUnet1D
// (Chi et al. 2023) as the Streaming Flow Policy authors use it, including SFP's Linear1d
// resampling for a horizon of one point. The interface is FlowVelocityMLP's.
//
//   e_t  = sinusoid(time_scale * t) [N, time_dim]   (nn::timestep_embedding's defaults: sin
//          first, then cos, frequencies exp(-ln(10000) i / (half - 1)): torch's SinusoidalPosEmb)
//   f_t  = Linear(4 time_dim -> time_dim)(mish(Linear(time_dim -> 4 time_dim)(e_t)))
//   cond = [f_t, c]                                  (time feature first, as Diffusion Policy)
//   x [N, L, dim] is moved to channels-first [N, dim, L], then
//   down levels l = 0..D-1 (D = down_dims.size()): two residual blocks to down_dims[l], keep
//     the result as a skip, resample down (not after the last level);
//   two mid residual blocks at down_dims[D-1];
//   up levels l = D-2..0: concat [h, skip of level l+1] on channels, two residual blocks to
//     down_dims[l], resample up (every up level; the skip of level 0 is unused, as in the
//     reference);
//   final: mish(GroupNorm(Conv1d_k(h))), Conv1d_1(down_dims[0] -> dim), back to x's layout.
// A residual block (ConditionalResidualBlock1D) from c_in to c_out channels:
//   h = mish(GroupNorm(Conv1d_k(x))); [scale, bias] = Linear(mish(cond)); h = scale h + bias;
//   h = mish(GroupNorm(Conv1d_k(h))); out = h + (c_in != c_out ? Conv1d_1(x) : x),
// Conv1d_k with padding k / 2 (k odd keeps the length). FiLM here is scale * h, not
// (1 + scale) * h as in FlowVelocityMLP: the reference's form, kept for parity.
// Resampling (`resample`):
//   conv:   Conv1d(C, C, 3, stride 2, pad 1) down, ConvTranspose1d(C, C, 4, stride 2, pad 1)
//           up (Diffusion Policy); L must be divisible by 2^(D-1).
//   linear: a Linear over the flattened [C * L] (SFP's Linear1d), length unchanged; what a
//           horizon of one point needs, since conv resampling cannot halve a length of 1.
// One difference from the reference code: its final Conv1dBlock keeps GroupNorm's default
// of 8 groups whatever n_groups is; here every GroupNorm uses `groups` (the same at 8).
// Speed: at length 1 (and batches of 16 or more) the stride-1 convs run as a Linear through
// their centre tap, the only one that meets data (detail::same_conv1d); same values.
//
// State names (l a level, b in {0, 1} a block of that level, m in {0, 1} a mid block):
//   time.fc1.*, time.fc2.*                             the time encoder's two Linears
//   down.{l}.block{b}.{conv1,norm1,film,conv2,norm2}.* a residual block; film is the Linear
//   down.{l}.block{b}.residual.*                       (only where c_in != c_out)
//   down.{l}.resample.*                                (l < D-1) Conv1d or Linear
//   mid.{m}.*                                          residual blocks as above
//   up.{i}.block{b}.*, up.{i}.resample.*               i = 0.. counts up levels from the
//                                                      bottom (level D-2-i); ConvTranspose1d
//                                                      or Linear
//   final.conv.*, final.norm.*, out.*                  the last block and the 1x1 conv
// tests/fixtures/gen_flow_unet.py maps Diffusion Policy's state-dict names onto these.
#pragma once

#include <cmath>
#include <string>
#include <vector>

#include "fec/nn/conv.hpp"
#include "fec/nn/embedding.hpp"
#include "fec/nn/film.hpp"
#include "fec/nn/linear.hpp"
#include "fec/nn/norm.hpp"
#include "fec/ops/pointwise.hpp"
#include "fec/ops/shape.hpp"
#include "fec/policy/flow_velocity.hpp"  // detail::check_time_and_context, time_embedding

namespace fec::policy {

/// How the U-Net halves and doubles its length between levels.
enum class FlowUNetResample { conv, linear };

struct FlowVelocityUNet1DOptions {
  index_t dim = 6;            ///< action values per point (channels of x and v)
  index_t length = 1;         ///< points per sample L (1: one streamed action point)
  index_t context_dim = 0;    ///< size of c (0: unconditional)
  std::vector<index_t> down_dims{64, 128};  ///< channels per level; its size is the level count
  index_t kernel_size = 5;    ///< odd, so that padding k / 2 keeps the length
  index_t groups = 8;         ///< GroupNorm groups; must divide every entry of down_dims
  index_t time_dim = 32;      ///< sinusoidal embedding and time feature of t (even, >= 4)
  double time_scale = 100.0;  ///< t in [0, 1] is scaled by this before the sinusoid
  FlowUNetResample resample = FlowUNetResample::linear;
};

namespace detail {

/// Batches from which same_conv1d takes the Linear form at length 1. Below it, copying the
/// centre taps out of the weight costs more than the conv's k-fold multiply-adds: measured at
/// SFP's setting (benchmarks/policy/flow_unet_bench.cpp), a batch-1 query took 571 us in the
/// Linear form against 284 us as a conv, and a batch-256 training step 54 ms against 200 ms.
/// 16 lies between the two measured batches; the crossover itself was not measured.
inline constexpr index_t kSameConvLinearMinBatch = 16;

/// A stride-1 Conv1d with padding k / 2 (every conv of the U-Net but the resampling ones).
/// At length 1 every tap but the centre one sees only zero padding, so the conv is exactly
/// a Linear through the centre tap; computed so for batches of kSameConvLinearMinBatch or
/// more (the other taps get zero gradient, as from the full conv).
template <std::floating_point T>
Var<T> same_conv1d(const nn::Conv1d<T>& conv, const Var<T>& x) {
  if (x.size(2) != 1 || x.size(0) < kSameConvLinearMinBatch) return conv(x);
  const index_t n = x.size(0), out = conv.options().out;
  const Var<T> w = select(conv.weight().var(), 2, conv.options().kernel[0] / 2);  // [out, in]
  const Var<T> x2 = reshape(x, {n, x.size(1)});
  const Var<T> y = conv.bias().defined() ? linear(x2, w, &conv.bias().var()) : linear(x2, w);
  return reshape(y, {n, out, 1});
}

/// ConditionalResidualBlock1D; `mish_cond` is mish(cond), computed once per forward for all
/// blocks (the reference applies the Mish inside every block: the same values).
template <std::floating_point T>
class UNetResidualBlock1D : public nn::Module {
 public:
  UNetResidualBlock1D() = default;
  UNetResidualBlock1D(index_t in, index_t out, index_t cond_dim, index_t kernel, index_t groups, Generator& gen)
      : out_(out) {
    conv1_ = nn::Conv1d<T>({.in = in, .out = out, .kernel = kernel, .padding = kernel / 2}, gen);
    norm1_ = nn::GroupNorm<T>({.num_groups = groups, .num_channels = out});
    film_ = nn::Linear<T>({.in = cond_dim, .out = 2 * out}, gen);
    conv2_ = nn::Conv1d<T>({.in = out, .out = out, .kernel = kernel, .padding = kernel / 2}, gen);
    norm2_ = nn::GroupNorm<T>({.num_groups = groups, .num_channels = out});
    if (in != out) residual_ = nn::Conv1d<T>({.in = in, .out = out, .kernel = 1}, gen);
    has_residual_ = in != out;
  }

  Var<T> forward(const Var<T>& x, const Var<T>& mish_cond) const {
    const Var<T> gb = film_(mish_cond);
    Var<T> h = mish(norm1_(same_conv1d(conv1_, x)));
    h = film(h, slice(gb, 1, 0, out_), slice(gb, 1, out_, 2 * out_));
    h = mish(norm2_(same_conv1d(conv2_, h)));
    return h + (has_residual_ ? same_conv1d(residual_, x) : x);
  }

  void visit(nn::Visitor<T>& v) {
    v.module("conv1", conv1_);
    v.module("norm1", norm1_);
    v.module("film", film_);
    v.module("conv2", conv2_);
    v.module("norm2", norm2_);
    if (has_residual_) v.module("residual", residual_);
  }

 private:
  index_t out_ = 0;
  bool has_residual_ = false;
  nn::Conv1d<T> conv1_, conv2_, residual_;
  nn::GroupNorm<T> norm1_, norm2_;
  nn::Linear<T> film_;
};

/// One resampling step: a strided Conv1d (down), a ConvTranspose1d (up) or a Linear over
/// the flattened [C * L] (either direction; the length is unchanged).
template <std::floating_point T>
class UNetResample1D : public nn::Module {
 public:
  UNetResample1D() = default;
  UNetResample1D(FlowUNetResample mode, bool up, index_t channels, index_t length, Generator& gen)
      : mode_(mode), up_(up) {
    if (mode == FlowUNetResample::linear)
      linear_ = nn::Linear<T>({.in = channels * length, .out = channels * length}, gen);
    else if (up)
      deconv_ = nn::ConvTranspose1d<T>({.in = channels, .out = channels, .kernel = 4, .stride = 2, .padding = 1}, gen);
    else
      conv_ = nn::Conv1d<T>({.in = channels, .out = channels, .kernel = 3, .stride = 2, .padding = 1}, gen);
  }

  Var<T> forward(const Var<T>& x) const {
    if (mode_ == FlowUNetResample::linear) {
      const Shape s = x.shape();
      return reshape(linear_(reshape(x, {s[0], s[1] * s[2]})), s);
    }
    return up_ ? deconv_(x) : conv_(x);
  }

  void visit(nn::Visitor<T>& v) {
    // The wrapped layer's weight and bias sit directly under this module's prefix.
    if (mode_ == FlowUNetResample::linear)
      linear_.visit(v);
    else if (up_)
      deconv_.visit(v);
    else
      conv_.visit(v);
  }

 private:
  FlowUNetResample mode_ = FlowUNetResample::linear;
  bool up_ = false;
  nn::Linear<T> linear_;
  nn::Conv1d<T> conv_;
  nn::ConvTranspose1d<T> deconv_;
};

}  // namespace detail

template <std::floating_point T = float>
class FlowVelocityUNet1D : public nn::Module {
 public:
  using Options = FlowVelocityUNet1DOptions;

  FlowVelocityUNet1D() = default;
  FlowVelocityUNet1D(const Options& o, Generator& gen) : o_(o) {
    constexpr const char* call = "FlowVelocityUNet1D()";
    FEC_CHECK(o.dim >= 1 && o.length >= 1 && o.context_dim >= 0, ValueError, call,
              ": dim and length must be >= 1 and context_dim >= 0, got dim=", o.dim, " length=", o.length,
              " context_dim=", o.context_dim);
    FEC_CHECK(!o.down_dims.empty(), ValueError, call, ": down_dims must name at least one level");
    FEC_CHECK(o.groups >= 1, ValueError, call, ": groups must be >= 1, got ", o.groups);
    for (index_t w : o.down_dims)
      FEC_CHECK(w >= 1 && w % o.groups == 0, ValueError, call, ": groups=", o.groups,
                " must divide every width of down_dims, got ", to_string(Shape(o.down_dims)));
    FEC_CHECK(o.kernel_size >= 1 && o.kernel_size % 2 == 1, ValueError, call,
              ": kernel_size must be odd and >= 1 (padding k / 2 keeps the length), got ", o.kernel_size);
    FEC_CHECK(o.time_dim >= 4 && o.time_dim % 2 == 0, ValueError, call, ": time_dim must be even and >= 4, got ",
              o.time_dim);
    FEC_CHECK(o.time_scale > 0 && std::isfinite(o.time_scale), ValueError, call,
              ": time_scale must be finite and > 0, got ", o.time_scale);
    const index_t levels = static_cast<index_t>(o.down_dims.size());
    if (o.resample == FlowUNetResample::conv) {
      const index_t factor = index_t{1} << (levels - 1);
      FEC_CHECK(o.length % factor == 0, ValueError, call, ": conv resampling over ", levels,
                " levels needs length divisible by ", factor, ", got length=", o.length,
                " (use resample = linear for a length of 1)");
    }
    const index_t td = o.time_dim, cond_dim = td + o.context_dim, k = o.kernel_size, g = o.groups;
    fc1_ = nn::Linear<T>({.in = td, .out = 4 * td}, gen);
    fc2_ = nn::Linear<T>({.in = 4 * td, .out = td}, gen);
    index_t in = o.dim;
    for (index_t l = 0; l < levels; ++l) {
      const index_t w = o.down_dims[l];
      Level lv;
      lv.block0 = Block(in, w, cond_dim, k, g, gen);
      lv.block1 = Block(w, w, cond_dim, k, g, gen);
      if (l + 1 < levels) lv.resample = Resample(o.resample, false, w, length_at(l), gen);
      down_.push_back(std::move(lv));
      in = w;
    }
    for (int m = 0; m < 2; ++m) mid_.emplace_back(in, in, cond_dim, k, g, gen);
    for (index_t l = levels - 2; l >= 0; --l) {
      const index_t w = o.down_dims[l];
      Level lv;
      lv.block0 = Block(2 * o.down_dims[l + 1], w, cond_dim, k, g, gen);
      lv.block1 = Block(w, w, cond_dim, k, g, gen);
      lv.resample = Resample(o.resample, true, w, length_at(l + 1), gen);
      up_.push_back(std::move(lv));
    }
    const index_t w0 = o.down_dims[0];
    final_conv_ = nn::Conv1d<T>({.in = w0, .out = w0, .kernel = k, .padding = k / 2}, gen);
    final_norm_ = nn::GroupNorm<T>({.num_groups = g, .num_channels = w0});
    out_ = nn::Conv1d<T>({.in = w0, .out = o.dim, .kernel = 1}, gen);
  }

  const Options& options() const { return o_; }

  /// x [N, dim] (length 1) or [N, length, dim], t [N, 1] in [0, 1], context [N, context_dim]
  /// (undefined when 0) -> v of x's shape.
  Var<T> forward(const Var<T>& x, const Tensor<T>& t, const Var<T>& context = {}) const {
    constexpr const char* call = "FlowVelocityUNet1D::forward()";
    const index_t L = o_.length;
    const bool flat = x.defined() && x.dim() == 2;
    FEC_CHECK(x.defined() && ((flat && L == 1 && x.size(1) == o_.dim) ||
                              (x.dim() == 3 && x.size(1) == L && x.size(2) == o_.dim)),
              ShapeError, call, ": expected x [N, ", L, ", ", o_.dim, "]", L == 1 ? " or [N, " : "",
              L == 1 ? std::to_string(o_.dim) + "]" : std::string(), ", got ",
              x.defined() ? to_string(x.shape()) : std::string("none"));
    const index_t n = x.size(0);
    detail::check_time_and_context(t, context, n, o_.context_dim, call);
    const Var<T> e_t(detail::time_embedding(t, o_.time_scale, o_.time_dim));
    const Var<T> f_t = fc2_(mish(fc1_(e_t)));
    const Var<T> cond = o_.context_dim > 0 ? concat<T>({f_t, context}, 1) : f_t;
    const Var<T> mc = mish(cond);

    // [N, L, dim] -> channels-first [N, dim, L]
    Var<T> h = transpose(flat ? reshape(x, {n, 1, o_.dim}) : x, 1, 2);
    std::vector<Var<T>> skips;
    for (const Level& lv : down_) {
      h = lv.block1.forward(lv.block0.forward(h, mc), mc);
      skips.push_back(h);
      if (&lv != &down_.back()) h = lv.resample.forward(h);
    }
    for (const Block& b : mid_) h = b.forward(h, mc);
    for (const Level& lv : up_) {
      // Last in, first out: the first up level takes the bottom level's skip.
      h = concat<T>({h, skips.back()}, 1);
      skips.pop_back();
      h = lv.resample.forward(lv.block1.forward(lv.block0.forward(h, mc), mc));
    }
    h = detail::same_conv1d(out_, mish(final_norm_(detail::same_conv1d(final_conv_, h))));
    const Var<T> v = transpose(h, 1, 2);  // [N, L, dim]
    return flat ? reshape(v, {n, o_.dim}) : v;
  }

  void visit(nn::Visitor<T>& v) {
    v.module("time.fc1", fc1_);
    v.module("time.fc2", fc2_);
    for (std::size_t l = 0; l < down_.size(); ++l) visit_level(v, "down." + std::to_string(l), down_[l],
                                                               l + 1 < down_.size());
    for (std::size_t m = 0; m < mid_.size(); ++m) v.module("mid." + std::to_string(m), mid_[m]);
    for (std::size_t i = 0; i < up_.size(); ++i) visit_level(v, "up." + std::to_string(i), up_[i], true);
    v.module("final.conv", final_conv_);
    v.module("final.norm", final_norm_);
    v.module("out", out_);
  }

 private:
  using Block = detail::UNetResidualBlock1D<T>;
  using Resample = detail::UNetResample1D<T>;
  struct Level {
    Block block0, block1;
    Resample resample;
  };

  /// The length at level l: halved per conv downsample, constant with linear resampling.
  index_t length_at(index_t l) const {
    return o_.resample == FlowUNetResample::conv ? o_.length >> l : o_.length;
  }

  static void visit_level(nn::Visitor<T>& v, const std::string& prefix, Level& lv, bool has_resample) {
    v.module(prefix + ".block0", lv.block0);
    v.module(prefix + ".block1", lv.block1);
    if (has_resample) v.module(prefix + ".resample", lv.resample);
  }

  Options o_;
  nn::Linear<T> fc1_, fc2_;
  std::vector<Level> down_;
  std::vector<Block> mid_;
  std::vector<Level> up_;
  nn::Conv1d<T> final_conv_, out_;
  nn::GroupNorm<T> final_norm_;
};

}  // namespace fec::policy

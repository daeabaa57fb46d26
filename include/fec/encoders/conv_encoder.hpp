// fec/encoders/conv_encoder.hpp: a small convolutional frame encoder for fast CPU runs
// (the kitchen experiments at 64x64). `depth` stages of [3x3 conv stride 2, GroupNorm,
// ReLU] with the channel count doubling from `width` (capped at `max_width`), then adaptive
// average pooling to a `pool_size` x `pool_size` grid (1: global average pooling) and a Linear
// to `embedding_dim`. A grid above 1 keeps where things are in the frame, which a frozen,
// untrained encoder otherwise averages away. Same FrameEncoder concept as ResNet18.
// Inputs in [0, 1] are centred to [-1, 1] first.
#pragma once

#include <algorithm>
#include <string>
#include <vector>

#include "fec/nn/conv.hpp"
#include "fec/nn/linear.hpp"
#include "fec/nn/norm.hpp"
#include "fec/ops/pointwise.hpp"
#include "fec/ops/pooling.hpp"
#include "fec/ops/shape.hpp"

namespace fec::encoders {

struct ConvEncoderOptions {
  index_t in_channels = 3;
  index_t width = 16;          ///< channels of the first stage
  index_t depth = 4;           ///< stride-2 stages (input side must be >= 2^depth)
  index_t max_width = 128;
  index_t embedding_dim = 128;  ///< d_e
  index_t groups = 4;          ///< GroupNorm groups (0: no normalisation)
  index_t pool_size = 1;       ///< the last stage is average-pooled to pool_size x pool_size cells
};

template <std::floating_point T = float>
class ConvEncoder : public nn::Module {
 public:
  using Options = ConvEncoderOptions;

  ConvEncoder() = default;
  ConvEncoder(const Options& opt, Generator& gen) : options_(opt) {
    FEC_CHECK(opt.in_channels > 0 && opt.width > 0 && opt.depth > 0 && opt.embedding_dim > 0, ValueError,
              "ConvEncoder: in_channels, width, depth and embedding_dim must be positive, got ", opt.in_channels, ", ",
              opt.width, ", ", opt.depth, ", ", opt.embedding_dim);
    FEC_CHECK(opt.pool_size >= 1, ValueError, "ConvEncoder: pool_size must be >= 1, got ", opt.pool_size);
    index_t in = opt.in_channels, ch = opt.width;
    for (index_t s = 0; s < opt.depth; ++s) {
      FEC_CHECK(opt.groups == 0 || ch % opt.groups == 0, ValueError, "ConvEncoder: ", opt.groups,
                " groups do not divide stage ", s, "'s ", ch, " channels");
      convs_.emplace_back(nn::ConvOptions<2>{.in = in, .out = ch, .kernel = 3, .stride = 2, .padding = 1}, gen);
      if (opt.groups > 0) norms_.emplace_back(nn::GroupNormOptions{.num_groups = opt.groups, .num_channels = ch});
      in = ch;
      ch = std::min(ch * 2, opt.max_width);
    }
    head_ = nn::Linear<T>({.in = in * opt.pool_size * opt.pool_size, .out = opt.embedding_dim}, gen);
  }

  /// frames [N, C, H, W] in [0, 1] -> [N, embedding_dim]
  Var<T> forward(const Var<T>& x) const {
    FEC_CHECK(x.dim() == 4 && x.size(1) == options_.in_channels, ShapeError, "ConvEncoder::forward(): expected input (N,",
              options_.in_channels, ",H,W), got ", to_string(x.shape()));
    const index_t min_side = index_t{1} << options_.depth;
    FEC_CHECK(x.size(2) >= min_side && x.size(3) >= min_side, ShapeError, "ConvEncoder::forward(): ", options_.depth,
              " stride-2 stages need frames of at least ", min_side, "x", min_side, ", got ", to_string(x.shape()));
    Var<T> y = x * T(2) - T(1);
    for (std::size_t s = 0; s < convs_.size(); ++s) {
      y = convs_[s](y);
      if (!norms_.empty()) y = norms_[s](y);
      y = relu(y);
    }
    return head_(flatten(adaptive_avg_pool2d(y, {options_.pool_size, options_.pool_size}), 1));
  }
  Var<T> operator()(const Var<T>& x) const { return forward(x); }

  void visit(nn::Visitor<T>& v) {
    for (std::size_t s = 0; s < convs_.size(); ++s) {
      v.module("stages." + std::to_string(s) + ".conv", convs_[s]);
      if (!norms_.empty()) v.module("stages." + std::to_string(s) + ".norm", norms_[s]);
    }
    v.module("head", head_);
  }

  index_t embedding_dim() const { return options_.embedding_dim; }
  index_t in_channels() const { return options_.in_channels; }
  const Options& options() const { return options_; }

 private:
  Options options_;
  std::vector<nn::Conv2d<T>> convs_;
  std::vector<nn::GroupNorm<T>> norms_;
  nn::Linear<T> head_;
};

}  // namespace fec::encoders

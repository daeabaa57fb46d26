// fec/encoders/resnet.hpp: ResNet-18 with torchvision's exact topology and state-dict names
// (conv1, bn1, layer1.0.conv1, ..., layer2.0.downsample.0/1, fc), the paper's frame encoder
// (Sec. III-B / IV: ImageNet-pretrained, fc removed, global average pool -> d_e = 512).
//
// forward() takes frames in [0, 1] and applies ImageNet normalisation (mean 0.485, 0.456,
// 0.406; std 0.229, 0.224, 0.225) unless `normalize_input` is false. Any input of at least
// 32x32 works (the stem and four stages divide the size by 32). `width` scales every stage
// (64 -> torchvision's; smaller for fast tests with the same topology). Initialisation is
// torchvision's: convs kaiming_normal_(fan_out, relu), batch norm weight 1 and bias 0.
//
// Pretrained weights: export torchvision's in PyTorch with
//   import torchvision, torch; from safetensors.torch import save_file   # or tests/fixtures/fixture_io.py
//   m = torchvision.models.resnet18(weights="IMAGENET1K_V1")
//   save_file(m.state_dict(), "resnet18.safetensors")
// and load with load_weights() (strict: every key must match, fc included unless fc is off,
// in which case the file's fc.* keys are ignored; a missing num_batches_tracked is filled in
// as 0, as torch's BatchNorm does, see io/state_dict.hpp). load_weights(..., false) loads
// what fits and returns the report of the rest (missing, unexpected, mis-shaped keys).
#pragma once

#include <array>
#include <filesystem>
#include <string>

#include "fec/io/state_dict.hpp"
#include "fec/nn/conv.hpp"
#include "fec/nn/init.hpp"
#include "fec/nn/linear.hpp"
#include "fec/nn/norm.hpp"
#include "fec/ops/arithmetic.hpp"
#include "fec/ops/pointwise.hpp"
#include "fec/ops/pooling.hpp"
#include "fec/ops/shape.hpp"

namespace fec::encoders {

namespace detail {

template <std::floating_point T>
nn::Conv2d<T> kaiming_conv(index_t in, index_t out, index_t kernel, index_t stride, index_t padding, Generator& gen) {
  nn::Conv2d<T> conv({.in = in, .out = out, .kernel = kernel, .stride = stride, .padding = padding, .bias = false}, gen);
  nn::init::kaiming_normal_(conv.weight().mutable_value(), gen, 0.0, nn::init::FanMode::fan_out,
                            nn::init::Nonlinearity::relu);
  return conv;
}

}  // namespace detail

/// torchvision.models.resnet.BasicBlock (expansion 1).
template <std::floating_point T = float>
class BasicBlock : public nn::Module {
 public:
  BasicBlock() = default;
  BasicBlock(index_t in, index_t out, index_t stride, Generator& gen)
      : conv1_(detail::kaiming_conv<T>(in, out, 3, stride, 1, gen)),
        bn1_({.num_features = out}),
        conv2_(detail::kaiming_conv<T>(out, out, 3, 1, 1, gen)),
        bn2_({.num_features = out}),
        has_downsample_(stride != 1 || in != out) {
    if (has_downsample_) {
      down_conv_ = detail::kaiming_conv<T>(in, out, 1, stride, 0, gen);
      down_bn_ = nn::BatchNorm2d<T>({.num_features = out});
    }
  }

  /// Non-const in training mode (batch norm updates its running statistics); the const
  /// forward is evaluation mode's and may run on several threads at once.
  Var<T> forward(const Var<T>& x) { return run(*this, x); }
  Var<T> forward(const Var<T>& x) const { return run(*this, x); }

  void visit(nn::Visitor<T>& v) {
    v.module("conv1", conv1_);
    v.module("bn1", bn1_);
    v.module("conv2", conv2_);
    v.module("bn2", bn2_);
    if (has_downsample_) {
      v.module("downsample.0", down_conv_);  // torchvision: downsample = Sequential(conv1x1, bn)
      v.module("downsample.1", down_bn_);
    }
  }

 private:
  // The one body of both forwards: Self is BasicBlock or const BasicBlock.
  template <class Self>
  static Var<T> run(Self& self, const Var<T>& x) {
    Var<T> y = relu(self.bn1_(self.conv1_(x)));
    y = self.bn2_(self.conv2_(y));
    const Var<T> identity = self.has_downsample_ ? self.down_bn_(self.down_conv_(x)) : x;
    return relu(y + identity);
  }
  nn::Conv2d<T> conv1_;
  nn::BatchNorm2d<T> bn1_;
  nn::Conv2d<T> conv2_;
  nn::BatchNorm2d<T> bn2_;
  bool has_downsample_ = false;
  nn::Conv2d<T> down_conv_;
  nn::BatchNorm2d<T> down_bn_;
};

struct ResNet18Options {
  index_t width = 64;            ///< channels of the first stage (torchvision: 64; d_e = 8 * width)
  index_t in_channels = 3;
  bool fc = false;               ///< keep the classifier head (the paper removes it)
  index_t num_classes = 1000;
  bool normalize_input = true;   ///< apply ImageNet mean/std to inputs in [0, 1]
};

template <std::floating_point T = float>
class ResNet18 : public nn::Module {
 public:
  using Options = ResNet18Options;
  static constexpr std::array<double, 3> kImageNetMean{0.485, 0.456, 0.406};
  static constexpr std::array<double, 3> kImageNetStd{0.229, 0.224, 0.225};

  ResNet18() = default;
  ResNet18(const Options& opt, Generator& gen) : options_(opt) {
    FEC_CHECK(opt.width > 0 && opt.in_channels > 0, ValueError, "ResNet18: width and in_channels must be positive, got ",
              opt.width, " and ", opt.in_channels);
    FEC_CHECK(!opt.normalize_input || opt.in_channels == 3, ValueError,
              "ResNet18: ImageNet normalisation needs 3 input channels, got ", opt.in_channels);
    const index_t w = opt.width;
    conv1_ = detail::kaiming_conv<T>(opt.in_channels, w, 7, 2, 3, gen);
    bn1_ = nn::BatchNorm2d<T>({.num_features = w});
    const std::array<index_t, 4> widths{w, 2 * w, 4 * w, 8 * w};
    index_t in = w;
    for (std::size_t s = 0; s < 4; ++s) {
      const index_t stride = s == 0 ? 1 : 2;
      blocks_[s][0] = BasicBlock<T>(in, widths[s], stride, gen);
      blocks_[s][1] = BasicBlock<T>(widths[s], widths[s], 1, gen);
      in = widths[s];
    }
    if (opt.fc) fc_ = nn::Linear<T>({.in = 8 * w, .out = opt.num_classes}, gen);
    if (opt.normalize_input) {
      Tensor<T> scale = Tensor<T>::empty({1, 3, 1, 1}), shift = Tensor<T>::empty({1, 3, 1, 1});
      for (int c = 0; c < 3; ++c) {  // (x - mean) / std = x * (1/std) + (-mean/std)
        scale[c] = static_cast<T>(1.0 / kImageNetStd[c]);
        shift[c] = static_cast<T>(-kImageNetMean[c] / kImageNetStd[c]);
      }
      input_scale_ = Var<T>(std::move(scale));
      input_shift_ = Var<T>(std::move(shift));
    }
  }

  /// frames [N, C, H, W] (H, W >= 32) -> embeddings [N, 8 * width] (or logits [N, num_classes] with fc).
  /// Non-const in training mode (batch norm updates its running statistics); the const
  /// forward is evaluation mode's and may run on several threads at once.
  Var<T> forward(const Var<T>& x) { return run(*this, x); }
  Var<T> forward(const Var<T>& x) const { return run(*this, x); }
  Var<T> operator()(const Var<T>& x) { return forward(x); }
  Var<T> operator()(const Var<T>& x) const { return forward(x); }

  void visit(nn::Visitor<T>& v) {
    v.module("conv1", conv1_);
    v.module("bn1", bn1_);
    for (std::size_t s = 0; s < 4; ++s)
      for (std::size_t b = 0; b < 2; ++b)
        v.module("layer" + std::to_string(s + 1) + "." + std::to_string(b), blocks_[s][b]);
    if (options_.fc) v.module("fc", fc_);
  }

  /// Loads torchvision-named weights (a state dict). Strict (the default): missing,
  /// unexpected or mis-shaped keys throw one ValueError listing them and nothing is loaded.
  /// strict = false: loads every key that fits and returns the report of the others.
  /// Without fc, fc.* keys in the dict are dropped; a missing BatchNorm num_batches_tracked
  /// is filled in as 0, as torch does (io::fill_missing_num_batches_tracked).
  nn::LoadReport load_weights(nn::StateDict<T> dict, bool strict = true) {
    if (!options_.fc) std::erase_if(dict, [](const auto& kv) { return kv.first.rfind("fc.", 0) == 0; });
    io::fill_missing_num_batches_tracked<T>(*this, dict);
    return nn::load_state_dict(*this, dict, strict);
  }
  /// The same from a safetensors file (IoError / ParseError naming it when it cannot be read).
  nn::LoadReport load_weights(const std::filesystem::path& safetensors_file, bool strict = true) {
    return load_weights(io::load_tensors<T>(safetensors_file), strict);
  }

  /// Frozen use (the SFP baseline): evaluation-mode batch norm and no parameter gradients.
  void freeze() {
    nn::eval<T>(*this);
    nn::set_requires_grad<T>(*this, false);
  }
  /// Fine-tuned use (BC, paper's authors: lr 2e-5): training mode, gradients on.
  void unfreeze() {
    nn::train<T>(*this, true);
    nn::set_requires_grad<T>(*this, true);
  }

  index_t embedding_dim() const { return options_.fc ? options_.num_classes : 8 * options_.width; }
  index_t in_channels() const { return options_.in_channels; }
  const Options& options() const { return options_; }

 private:
  // The one body of both forwards: Self is ResNet18 or const ResNet18.
  template <class Self>
  static Var<T> run(Self& self, const Var<T>& x) {
    const Options& o = self.options_;
    FEC_CHECK(x.dim() == 4, ShapeError, "ResNet18::forward(): expected rank-4 input (N,C,H,W), got ", to_string(x.shape()));
    FEC_CHECK(x.size(1) == o.in_channels, ShapeError, "ResNet18::forward(): expected ", o.in_channels,
              " channels, got input ", to_string(x.shape()));
    FEC_CHECK(x.size(2) >= 32 && x.size(3) >= 32, ShapeError, "ResNet18::forward(): frames must be at least 32x32, got ",
              to_string(x.shape()));
    Var<T> y = o.normalize_input ? x * self.input_scale_ + self.input_shift_ : x;
    y = relu(self.bn1_(self.conv1_(y)));
    y = max_pool2d(y, {.kernel = 3, .stride = 2, .padding = 1});
    for (auto& stage : self.blocks_)
      for (auto& block : stage) y = block.forward(y);
    y = flatten(adaptive_avg_pool2d(y, {1, 1}), 1);
    if (o.fc) y = self.fc_(y);
    return y;
  }
  Options options_;
  nn::Conv2d<T> conv1_;
  nn::BatchNorm2d<T> bn1_;
  std::array<std::array<BasicBlock<T>, 2>, 4> blocks_;
  nn::Linear<T> fc_;
  Var<T> input_scale_, input_shift_;
};

}  // namespace fec::encoders

// fec/nn/embedding.hpp: lookup tables and the sinusoidal timestep embedding.
//
// embedding() / nn::Embedding follow torch.nn.Embedding: weight [num_embeddings, dim],
// default init N(0, 1), the padding_idx row zeroed at construction and excluded from the
// gradient. Indices are a std::vector<index_t> plus the shape they form; the output has
// shape index_shape + [dim].
//
// timestep_embedding() / nn::Timesteps follow diffusers' get_timestep_embedding
// (src/diffusers/models/embeddings.py):
//   half = dim / 2, freq_i = exp(-ln(max_period) * i / (half - downscale_freq_shift)),
//   arg = scale * t * freq_i, emb = [sin(arg), cos(arg)] (flip_sin_to_cos: [cos, sin]),
//   zero-padded by one column when dim is odd.
// It is computed in T with diffusers' operation order, so float results match its float32.
#pragma once

#include <cmath>
#include <optional>
#include <vector>

#include "fec/core/random.hpp"
#include "fec/nn/init.hpp"
#include "fec/nn/module.hpp"
#include "fec/ops/detail.hpp"

namespace fec {

/// Rows of `weight` [num_embeddings, dim] picked by `indices` (arranged as index_shape);
/// result index_shape + [dim]. Rows equal to padding_idx receive no gradient.
template <std::floating_point T>
Var<T> embedding(const std::vector<index_t>& indices, const Shape& index_shape, const Var<T>& weight,
                 std::optional<index_t> padding_idx = std::nullopt) {
  FEC_CHECK(weight.dim() == 2, ShapeError, "embedding(): weight must be [num_embeddings, dim], got ",
            to_string(weight.shape()));
  FEC_CHECK(fec::numel(index_shape) == static_cast<index_t>(indices.size()), ShapeError, "embedding(): ",
            indices.size(), " indices do not fill the index shape ", to_string(index_shape));
  const index_t rows = weight.shape()[0], dim = weight.shape()[1];
  for (index_t i : indices)
    FEC_CHECK(i >= 0 && i < rows, ValueError, "embedding(): index ", i, " out of range for ", rows, " embeddings");
  Shape out_shape = index_shape;
  out_shape.push_back(dim);
  Tensor<T> y = Tensor<T>::empty(out_shape);
  const T* pw = weight.value().data();
  T* py = y.data();
  const index_t count = static_cast<index_t>(indices.size());
  parallel_for(0, count, std::max<index_t>(1, 16384 / std::max<index_t>(dim, 1)), [&](index_t lo, index_t hi) {
    for (index_t k = lo; k < hi; ++k) std::copy_n(pw + indices[k] * dim, dim, py + k * dim);
  });
  // The rule keeps a copy of the indices: make it only when a graph is recorded, so that
  // inference allocates nothing here.
  if (!autograd::is_grad_enabled() || !weight.requires_grad()) return Var<T>(std::move(y));
  return autograd::record(std::move(y), "embedding", {&weight},
                          [indices, dim, padding_idx](autograd::Node<T>& n) {
                            Tensor<T> gw = Tensor<T>::zeros(n.input_shape(0));
                            const T* g = n.grad.data();
                            T* pg = gw.data();
                            // Serial in index order: repeated indices add up in a fixed order.
                            for (std::size_t k = 0; k < indices.size(); ++k) {
                              if (padding_idx && indices[k] == *padding_idx) continue;
                              T* row = pg + indices[k] * dim;
                              const T* src = g + static_cast<index_t>(k) * dim;
                              for (index_t j = 0; j < dim; ++j) row[j] += src[j];
                            }
                            ops::detail::send(n, 0, std::move(gw));
                          });
}

struct TimestepEmbeddingOptions {
  bool flip_sin_to_cos = false;
  double downscale_freq_shift = 1.0;
  double scale = 1.0;
  double max_period = 10000.0;
};

/// diffusers' get_timestep_embedding: timesteps [N] (may be fractional) -> [N, dim].
template <std::floating_point T>
Tensor<T> timestep_embedding(const Tensor<T>& timesteps, index_t dim, const TimestepEmbeddingOptions& opt = {}) {
  FEC_CHECK(timesteps.dim() == 1, ShapeError, "timestep_embedding(): timesteps must be 1-D [N], got ",
            to_string(timesteps.shape()));
  FEC_CHECK(dim >= 2, ValueError, "timestep_embedding(): embedding_dim must be >= 2, got ", dim);
  const index_t half = dim / 2;
  FEC_CHECK(static_cast<double>(half) != opt.downscale_freq_shift, ValueError,
            "timestep_embedding(): half the embedding dim (", half, ") equals downscale_freq_shift (",
            opt.downscale_freq_shift, "), which divides by zero");
  FEC_CHECK(opt.max_period > 0, ValueError, "timestep_embedding(): max_period must be positive, got ",
            opt.max_period);
  // Same order of operations as diffusers, each step rounded to T.
  const T neg_log_period = static_cast<T>(-std::log(opt.max_period));
  const T denom = static_cast<T>(static_cast<double>(half) - opt.downscale_freq_shift);
  const index_t n = timesteps.shape()[0];
  Tensor<T> out = Tensor<T>::zeros({n, dim});
  const T scale = static_cast<T>(opt.scale);
  const index_t sin_at = opt.flip_sin_to_cos ? half : 0, cos_at = opt.flip_sin_to_cos ? 0 : half;
  for (index_t r = 0; r < n; ++r) {
    T* row = out.data() + r * dim;
    for (index_t i = 0; i < half; ++i) {
      const T freq = std::exp(neg_log_period * static_cast<T>(i) / denom);  // per element: no buffer to allocate
      const T arg = scale * (timesteps[r] * freq);
      row[sin_at + i] = std::sin(arg);
      row[cos_at + i] = std::cos(arg);
    }
  }
  return out;
}

namespace nn {

struct EmbeddingOptions {
  index_t num_embeddings = 0;
  index_t dim = 0;
  std::optional<index_t> padding_idx = std::nullopt;  // negative counts from the end, as in torch
};

/// torch.nn.Embedding; state name "weight".
template <std::floating_point T = float>
class Embedding : public Module {
 public:
  using Options = EmbeddingOptions;

  Embedding() = default;
  Embedding(const Options& opt, Generator& gen) : options_(opt) {
    FEC_CHECK(opt.num_embeddings > 0 && opt.dim > 0, ValueError,
              "Embedding: num_embeddings and dim must be positive, got num_embeddings=", opt.num_embeddings,
              " dim=", opt.dim);
    if (opt.padding_idx) {
      const index_t p = *opt.padding_idx;
      FEC_CHECK(p >= -opt.num_embeddings && p < opt.num_embeddings, ValueError, "Embedding: padding_idx ", p,
                " out of range for ", opt.num_embeddings, " embeddings");
      options_.padding_idx = p < 0 ? p + opt.num_embeddings : p;
    }
    Tensor<T> w = Tensor<T>::empty({opt.num_embeddings, opt.dim});
    init::normal_(w, gen, 0.0, 1.0);
    if (options_.padding_idx) std::fill_n(w.data() + *options_.padding_idx * opt.dim, opt.dim, T(0));
    weight_ = Parameter<T>(std::move(w));
  }

  /// indices arranged as index_shape -> index_shape + [dim]
  Var<T> forward(const std::vector<index_t>& indices, const Shape& index_shape) const {
    for (index_t i : indices)
      FEC_CHECK(i >= 0 && i < options_.num_embeddings, ValueError, "Embedding::forward(): index ", i,
                " out of range for ", options_.num_embeddings, " embeddings");
    return embedding(indices, index_shape, weight_.var(), options_.padding_idx);
  }
  /// A flat list of indices -> [indices.size(), dim]
  Var<T> forward(const std::vector<index_t>& indices) const {
    return forward(indices, {static_cast<index_t>(indices.size())});
  }
  Var<T> operator()(const std::vector<index_t>& indices, const Shape& index_shape) const {
    return forward(indices, index_shape);
  }

  void visit(Visitor<T>& v) { v.parameter("weight", weight_); }

  const Options& options() const { return options_; }
  Parameter<T>& weight() { return weight_; }
  const Parameter<T>& weight() const { return weight_; }

 private:
  Options options_;
  Parameter<T> weight_;
};

struct TimestepsOptions {
  index_t num_channels = 0;
  bool flip_sin_to_cos = false;
  double downscale_freq_shift = 1.0;
  double scale = 1.0;
  double max_period = 10000.0;
};

/// diffusers' Timesteps module: timesteps [N] -> [N, num_channels]; no parameters.
template <std::floating_point T = float>
class Timesteps : public Module {
 public:
  using Options = TimestepsOptions;

  Timesteps() = default;
  explicit Timesteps(const Options& opt) : options_(opt) {
    FEC_CHECK(opt.num_channels >= 2, ValueError, "Timesteps: num_channels must be >= 2, got ", opt.num_channels);
  }

  Var<T> forward(const Tensor<T>& timesteps) const {
    return Var<T>(timestep_embedding(timesteps, options_.num_channels,
                                     {.flip_sin_to_cos = options_.flip_sin_to_cos,
                                      .downscale_freq_shift = options_.downscale_freq_shift,
                                      .scale = options_.scale,
                                      .max_period = options_.max_period}));
  }
  Var<T> operator()(const Tensor<T>& timesteps) const { return forward(timesteps); }

  void visit(Visitor<T>&) {}
  const Options& options() const { return options_; }

 private:
  Options options_;
};

}  // namespace nn

}  // namespace fec

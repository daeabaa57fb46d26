// fec/rl/normalizer.hpp: running per-dimension mean / variance normalisation of observations
// or actions, y = clip((x - mean) / sqrt(var + eps), -clip, clip), and its inverse.
//
// The statistics follow Stable-Baselines3's RunningMeanStd: they start at mean 0, var 1 and a
// pseudo count of count_init (1e-4), and update(batch [N, dim]) merges the batch's population
// mean and variance with the parallel rule of Chan et al.:
//   delta = m_b - m;  n' = n + N;  m' = m + delta N / n'
//   M2' = var n + var_b N + delta^2 n N / n';  var' = M2' / n'
// computed in double. It is an nn::Module whose buffers "mean", "var" [dim] and "count" []
// are its state dict (so it checkpoints with io::save_checkpoint's modules and loads with
// nn::load_state_dict); count is stored in T, exact in float up to 2^24 samples.
// update() refuses non-finite values before changing anything; normalize_() works in place
// and allocates nothing. freeze the statistics for evaluation by not calling update().
#pragma once

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include "fec/core/error.hpp"
#include "fec/core/tensor.hpp"
#include "fec/nn/module.hpp"

namespace fec::rl {

struct RunningNormalizerOptions {
  index_t dim = 0;
  double eps = 1e-8;                                      ///< added to var under the root
  double clip = std::numeric_limits<double>::infinity();  ///< |y| <= clip after normalising
  double count_init = 1e-4;                               ///< SB3's epsilon pseudo count
};

template <std::floating_point T = float>
class RunningNormalizer : public nn::Module {
 public:
  using Options = RunningNormalizerOptions;

  explicit RunningNormalizer(const Options& o) : o_(o) {
    constexpr const char* call = "RunningNormalizer::RunningNormalizer()";
    FEC_CHECK(o.dim >= 1, ValueError, call, ": dim must be >= 1, got ", o.dim);
    FEC_CHECK(o.eps >= 0 && o.clip > 0 && o.count_init > 0, ValueError, call,
              ": needs eps >= 0, clip > 0, count_init > 0, got eps ", o.eps, ", clip ", o.clip, ", count_init ",
              o.count_init);
    mean_ = nn::Buffer<T>(Tensor<T>::zeros({o.dim}));
    var_ = nn::Buffer<T>(Tensor<T>::ones({o.dim}));
    count_ = nn::Buffer<T>(Tensor<T>::scalar(static_cast<T>(o.count_init)));
  }

  const Options& options() const { return o_; }
  index_t dim() const { return o_.dim; }
  const Tensor<T>& mean() const { return mean_.value(); }
  const Tensor<T>& var() const { return var_.value(); }
  double count() const { return static_cast<double>(count_.value().item()); }

  /// Merges a batch [N, dim] (or one sample [dim]) into the statistics.
  void update(const Tensor<T>& x) {
    const index_t n = check(x, "RunningNormalizer::update()");
    FEC_CHECK(n >= 1, ValueError, "RunningNormalizer::update(): an empty batch");
    for (index_t i = 0; i < x.numel(); ++i)
      FEC_CHECK(std::isfinite(x[i]), ValueError, "RunningNormalizer::update(): value ", i, " (sample ", i / o_.dim,
                ", dimension ", i % o_.dim, ") is ", x[i]);
    const double c = count(), nb = static_cast<double>(n), total = c + nb;
    Tensor<T>& mean = mean_.mutable_value();
    Tensor<T>& var = var_.mutable_value();
    for (index_t d = 0; d < o_.dim; ++d) {
      double mb = 0;
      for (index_t k = 0; k < n; ++k) mb += static_cast<double>(x[k * o_.dim + d]);
      mb /= nb;
      double vb = 0;
      for (index_t k = 0; k < n; ++k) {
        const double e = static_cast<double>(x[k * o_.dim + d]) - mb;
        vb += e * e;
      }
      vb /= nb;
      const double m = static_cast<double>(mean[d]), v = static_cast<double>(var[d]), delta = mb - m;
      mean[d] = static_cast<T>(m + delta * nb / total);
      var[d] = static_cast<T>((v * c + vb * nb + delta * delta * c * nb / total) / total);
    }
    count_.mutable_value()[0] = static_cast<T>(total);
  }

  /// Normalises x ([N, dim] or [dim]) in place.
  void normalize_(Tensor<T>& x) const {
    const index_t n = check(x, "RunningNormalizer::normalize_()");
    const T* m = mean_.value().data();
    const T* v = var_.value().data();
    T* d = x.data();
    for (index_t k = 0; k < n; ++k)
      for (index_t j = 0; j < o_.dim; ++j) {
        const double y = (static_cast<double>(d[k * o_.dim + j]) - m[j]) / std::sqrt(static_cast<double>(v[j]) + o_.eps);
        d[k * o_.dim + j] = static_cast<T>(std::clamp(y, -o_.clip, o_.clip));
      }
    x.mark_modified();
  }
  Tensor<T> normalize(const Tensor<T>& x) const {
    Tensor<T> y = x.clone();
    normalize_(y);
    return y;
  }
  /// The inverse (without the clip): x = y sqrt(var + eps) + mean, in place.
  void denormalize_(Tensor<T>& y) const {
    const index_t n = check(y, "RunningNormalizer::denormalize_()");
    const T* m = mean_.value().data();
    const T* v = var_.value().data();
    T* d = y.data();
    for (index_t k = 0; k < n; ++k)
      for (index_t j = 0; j < o_.dim; ++j)
        d[k * o_.dim + j] = static_cast<T>(static_cast<double>(d[k * o_.dim + j]) *
                                               std::sqrt(static_cast<double>(v[j]) + o_.eps) + m[j]);
    y.mark_modified();
  }
  Tensor<T> denormalize(const Tensor<T>& y) const {
    Tensor<T> x = y.clone();
    denormalize_(x);
    return x;
  }

  void visit(nn::Visitor<T>& v) {
    v.buffer("mean", mean_);
    v.buffer("var", var_);
    v.buffer("count", count_);
  }

 private:
  /// Number of samples in x ([N, dim] or [dim]); ShapeError otherwise.
  index_t check(const Tensor<T>& x, const char* call) const {
    FEC_CHECK(x.defined() && ((x.dim() == 2 && x.size(1) == o_.dim) || (x.dim() == 1 && x.size(0) == o_.dim)),
              ShapeError, call, ": expected [N, ", o_.dim, "] or [", o_.dim, "], got ",
              x.defined() ? to_string(x.shape()) : std::string("an undefined tensor"));
    return x.dim() == 2 ? x.size(0) : 1;
  }

  Options o_;
  nn::Buffer<T> mean_, var_, count_;
};

}  // namespace fec::rl

// fec/nn/film.hpp: feature-wise linear modulation (Perez et al., "FiLM: Visual Reasoning
// with a General Conditioning Layer", 2018): y = gamma(c) * x + beta(c), with gamma and beta
// per sample and channel, broadcast over the spatial dims of x [N, C, *].
//
// film(x, gamma, beta) is one fused op on raw buffers (dx = g gamma, dgamma = sum_s g x,
// dbeta = sum_s g). nn::FiLM computes [gamma, beta] = Linear(cond_dim -> 2C)(c) — state
// "proj.weight", "proj.bias"; the first C outputs are gamma, the last C beta.
#pragma once

#include "fec/nn/linear.hpp"
#include "fec/nn/module.hpp"
#include "fec/ops/detail.hpp"
#include "fec/ops/shape.hpp"

namespace fec {

/// y[n, c, s] = gamma[n, c] * x[n, c, s] + beta[n, c]; x [N, C, *], gamma and beta [N, C].
template <std::floating_point T>
Var<T> film(const Var<T>& x, const Var<T>& gamma, const Var<T>& beta) {
  FEC_CHECK(x.dim() >= 2, ShapeError, "film(): expected input (N, C, *) of rank >= 2, got ", to_string(x.shape()));
  const index_t n = x.shape()[0], c = x.shape()[1];
  const Shape nc{n, c};
  FEC_CHECK(gamma.shape() == nc && beta.shape() == nc, ShapeError, "film(): gamma and beta must be ", to_string(nc),
            " for input ", to_string(x.shape()), ", got gamma ", to_string(gamma.shape()), ", beta ",
            to_string(beta.shape()));
  const index_t s = n * c > 0 ? x.numel() / (n * c) : 0;
  Tensor<T> y = Tensor<T>::empty(x.shape());
  const T* px = x.value().data();
  const T* pg = gamma.value().data();
  const T* pb = beta.value().data();
  T* py = y.data();
  parallel_for(0, n * c, std::max<index_t>(1, 16384 / std::max<index_t>(s, 1)), [&](index_t lo, index_t hi) {
    for (index_t r = lo; r < hi; ++r) {
      const T a = pg[r], b = pb[r];
      for (index_t i = 0; i < s; ++i) py[r * s + i] = a * px[r * s + i] + b;
    }
  });
  return autograd::record(std::move(y), "film", {&x, &gamma, &beta}, [s](autograd::Node<T>& node) {
    const T* g = node.grad.data();
    const T* px = node.input_value(0).data();
    const T* pg = node.input_value(1).data();
    const index_t rows = node.input_value(1).numel();
    const bool need_x = node.input_needs_grad(0), need_g = node.input_needs_grad(1), need_b = node.input_needs_grad(2);
    Tensor<T> dx, dg, db;
    if (need_x) dx = Tensor<T>::empty(node.input_shape(0));
    if (need_g) dg = Tensor<T>::empty(node.input_shape(1));
    if (need_b) db = Tensor<T>::empty(node.input_shape(2));
    parallel_for(0, rows, std::max<index_t>(1, 8192 / std::max<index_t>(s, 1)), [&](index_t lo, index_t hi) {
      for (index_t r = lo; r < hi; ++r) {
        const T* gr = g + r * s;
        if (need_x) {
          const T a = pg[r];
          for (index_t i = 0; i < s; ++i) dx[r * s + i] = a * gr[i];
        }
        if (need_g) {
          T acc = 0;
          for (index_t i = 0; i < s; ++i) acc += gr[i] * px[r * s + i];
          dg[r] = acc;
        }
        if (need_b) {
          T acc = 0;
          for (index_t i = 0; i < s; ++i) acc += gr[i];
          db[r] = acc;
        }
      }
    });
    if (need_x) ops::detail::send(node, 0, std::move(dx));
    if (need_g) ops::detail::send(node, 1, std::move(dg));
    if (need_b) ops::detail::send(node, 2, std::move(db));
  });
}

namespace nn {

struct FiLMOptions {
  index_t cond_dim = 0;  // size of the conditioning vector c
  index_t channels = 0;  // C of the modulated input
};

template <std::floating_point T = float>
class FiLM : public Module {
 public:
  using Options = FiLMOptions;

  FiLM() = default;
  FiLM(const Options& opt, Generator& gen) : options_(opt) {
    FEC_CHECK(opt.cond_dim > 0 && opt.channels > 0, ValueError,
              "FiLM: cond_dim and channels must be positive, got cond_dim=", opt.cond_dim, " channels=", opt.channels);
    proj_ = Linear<T>({.in = opt.cond_dim, .out = 2 * opt.channels}, gen);
  }

  /// x [N, C, *], cond [N, cond_dim] -> [N, C, *]
  Var<T> forward(const Var<T>& x, const Var<T>& cond) const {
    FEC_CHECK(x.dim() >= 2 && x.shape()[1] == options_.channels, ShapeError, "FiLM::forward(): expected input (N, ",
              options_.channels, ", *), got ", to_string(x.shape()));
    FEC_CHECK(cond.dim() == 2 && cond.shape()[0] == x.shape()[0] && cond.shape()[1] == options_.cond_dim, ShapeError,
              "FiLM::forward(): expected condition [", x.shape()[0], ", ", options_.cond_dim, "] for input ",
              to_string(x.shape()), ", got ", to_string(cond.shape()));
    const Var<T> gb = proj_(cond);
    const index_t c = options_.channels;
    return film(x, slice(gb, 1, 0, c), slice(gb, 1, c, 2 * c));
  }
  Var<T> operator()(const Var<T>& x, const Var<T>& cond) const { return forward(x, cond); }

  void visit(Visitor<T>& v) { v.module("proj", proj_); }

  const Options& options() const { return options_; }
  Linear<T>& proj() { return proj_; }
  const Linear<T>& proj() const { return proj_; }

 private:
  Options options_;
  Linear<T> proj_;
};

}  // namespace nn

}  // namespace fec

// fec/nn/dropout.hpp: dropout (torch.nn.Dropout / F.dropout) with inverted scaling:
// in training each element is zeroed with probability p and the survivors are scaled by
// 1 / (1 - p), so evaluation is the identity. The mask comes from an explicit Generator:
// the same generator state gives the same mask (torch's RNG stream is not reproduced).
#pragma once

#include "fec/core/random.hpp"
#include "fec/nn/module.hpp"
#include "fec/ops/detail.hpp"

namespace fec {

/// Zeroes elements with probability p and scales the rest by 1 / (1 - p) when training;
/// returns x unchanged otherwise (and when p = 0). p = 1 gives zeros.
template <std::floating_point T>
Var<T> dropout(const Var<T>& x, double p, bool training, Generator& gen) {
  FEC_CHECK(p >= 0 && p <= 1, ValueError, "dropout(): p must be in [0, 1], got ", p);
  if (!training || p == 0) return x;
  Tensor<T> mask = Tensor<T>::empty(x.shape());
  const T keep_scale = p < 1 ? static_cast<T>(1.0 / (1.0 - p)) : T(0);
  for (T& m : mask.span()) m = gen.uniform01() < p ? T(0) : keep_scale;
  Tensor<T> y = Tensor<T>::empty(x.shape());
  const T* px = x.value().data();
  const T* pm = mask.data();
  T* py = y.data();
  parallel_for(0, y.numel(), 32768, [&](index_t lo, index_t hi) {
    for (index_t i = lo; i < hi; ++i) py[i] = pm[i] != T(0) ? px[i] * pm[i] : T(0);  // +0, not x * 0
  });
  return autograd::record(std::move(y), "dropout", {&x}, [mask](autograd::Node<T>& n) {
    Tensor<T> dx = Tensor<T>::empty(n.grad.shape());
    const T* g = n.grad.data();
    const T* pm = mask.data();
    T* pd = dx.data();
    parallel_for(0, dx.numel(), 32768, [&](index_t lo, index_t hi) {
      for (index_t i = lo; i < hi; ++i) pd[i] = g[i] * pm[i];
    });
    ops::detail::send(n, 0, std::move(dx));
  });
}

namespace nn {

struct DropoutOptions {
  double p = 0.5;
};

/// torch.nn.Dropout. The module owns a random stream split from the Generator given at
/// construction (copies of the module copy its state), so it fits in a Sequential;
/// forward(x, gen) draws from a caller's generator instead.
template <std::floating_point T = float>
class Dropout : public Module {
 public:
  using Options = DropoutOptions;

  Dropout() : Dropout(Options{}, std::uint64_t{0}) {}
  Dropout(const Options& opt, Generator& gen) : Dropout(opt, gen()) {}
  /// A module whose stream is seeded with `seed`.
  Dropout(const Options& opt, std::uint64_t seed) : options_(opt), gen_(seed) {
    FEC_CHECK(opt.p >= 0 && opt.p <= 1, ValueError, "Dropout: p must be in [0, 1], got ", opt.p);
  }

  Var<T> forward(const Var<T>& x) { return dropout(x, options_.p, is_training(), gen_); }
  Var<T> forward(const Var<T>& x, Generator& gen) const { return dropout(x, options_.p, is_training(), gen); }
  Var<T> operator()(const Var<T>& x) { return forward(x); }

  void visit(Visitor<T>&) {}

  const Options& options() const { return options_; }
  Generator& generator() { return gen_; }

 private:
  Options options_;
  Generator gen_;
};

}  // namespace nn

}  // namespace fec

// fec/nn/linear.hpp: nn::Linear, y = x W^T + b (torch.nn.Linear: weight [out, in],
// default init U(-1/sqrt(in), 1/sqrt(in)) for weight and bias).
#pragma once

#include <cmath>

#include "fec/nn/init.hpp"
#include "fec/nn/module.hpp"
#include "fec/ops/linalg.hpp"

namespace fec::nn {

struct LinearOptions {
  index_t in = 0;
  index_t out = 0;
  bool bias = true;
};

template <std::floating_point T = float>
class Linear : public Module {
 public:
  using Options = LinearOptions;

  Linear() = default;
  /// PyTorch's default initialisation from `gen`.
  Linear(const Options& opt, Generator& gen) : options_(opt) {
    FEC_CHECK(opt.in > 0 && opt.out > 0, ValueError, "Linear: in and out must be positive, got in=", opt.in,
              " out=", opt.out);
    Tensor<T> w = Tensor<T>::empty({opt.out, opt.in});
    init::kaiming_uniform_(w, gen, std::sqrt(5.0));
    weight_ = Parameter<T>(std::move(w));
    if (opt.bias) {
      const double bound = 1.0 / std::sqrt(static_cast<double>(opt.in));
      Tensor<T> b = Tensor<T>::empty({opt.out});
      init::uniform_(b, gen, -bound, bound);
      bias_ = Parameter<T>(std::move(b));
    }
  }

  /// x [..., in] -> [..., out]
  Var<T> forward(const Var<T>& x) const {
    FEC_CHECK(x.dim() >= 1 && x.shape().back() == options_.in, ShapeError, "Linear::forward(): expected input [..., ",
              options_.in, "], got ", to_string(x.shape()));
    return bias_.defined() ? fec::linear(x, weight_.var(), &bias_.var()) : fec::linear(x, weight_.var());
  }
  Var<T> operator()(const Var<T>& x) const { return forward(x); }

  void visit(Visitor<T>& v) {
    v.parameter("weight", weight_);
    v.parameter("bias", bias_);
  }

  const Options& options() const { return options_; }
  Parameter<T>& weight() { return weight_; }
  Parameter<T>& bias() { return bias_; }
  const Parameter<T>& weight() const { return weight_; }
  const Parameter<T>& bias() const { return bias_; }

 private:
  Options options_;
  Parameter<T> weight_;
  Parameter<T> bias_;
};

}  // namespace fec::nn

// fec/optim/sgd.hpp: stochastic gradient descent with momentum and Nesterov momentum,
// exactly torch.optim.SGD (torch 1.13 _single_tensor_sgd). Per parameter p with gradient g,
// learning rate lr and weight decay wd of its group:
//
//   d = maximize ? -g : g
//   d = d + wd * p                                  (when wd != 0; L2 added to the gradient)
//   if momentum != 0:
//     b = d                                         (first step: the buffer starts as d)
//     b = momentum * b + (1 - dampening) * d        (later steps)
//     d = nesterov ? d + momentum * b : b
//   p = p - lr * d
//
// State: state.<i>.momentum_buffer when momentum != 0; nothing otherwise.
// torch's checks: lr, momentum, weight_decay >= 0; Nesterov needs momentum > 0 and zero
// dampening.
#pragma once

#include <cmath>

#include "fec/optim/optimizer.hpp"

namespace fec::optim {

struct SGDOptions {
  double lr = 1e-3;
  double momentum = 0;
  double dampening = 0;
  double weight_decay = 0;
  bool nesterov = false;
  bool maximize = false;
};

template <std::floating_point T = float>
class SGD : public Optimizer<T> {
 public:
  using Options = SGDOptions;
  using typename Optimizer<T>::Group;
  using typename Optimizer<T>::ParamState;

  SGD(std::vector<Var<T>> params, const Options& options = {})
      : SGD(std::vector<ParamGroup<T>>{{.params = std::move(params)}}, options) {}
  SGD(std::vector<ParamGroup<T>> groups, const Options& options = {})
      : Optimizer<T>("SGD", std::move(groups), options.lr, options.weight_decay,
                     options.momentum != 0 ? std::vector<std::string>{"momentum_buffer"} : std::vector<std::string>{},
                     /*counts_steps=*/false),
        options_(checked(options)) {}

  const Options& options() const { return options_; }

 protected:
  void update(const Group& group, Var<T>& p, ParamState& s) override {
    const bool first = !s.initialized;
    if (first) {
      s.initialized = true;
      if (options_.momentum != 0) s.slots.push_back(Tensor<T>::empty(p.value().shape()));
    }
    T* w = p.mutable_value().data();
    const T* g = p.grad().data();
    T* buf = options_.momentum != 0 ? s.slots[0].data() : nullptr;
    const T wd = group.weight_decay, neg_lr = -group.lr;
    const T momentum = static_cast<T>(options_.momentum);
    const T one_minus_dampening = static_cast<T>(1 - options_.dampening);
    const bool maximize = options_.maximize, nesterov = options_.nesterov;
    detail::for_each_chunk(p.numel(), [=](index_t lo, index_t hi) {
      for (index_t i = lo; i < hi; ++i) {
        T d = maximize ? -g[i] : g[i];
        if (wd != 0) d = d + wd * w[i];
        if (buf) {
          buf[i] = first ? d : buf[i] * momentum + one_minus_dampening * d;
          d = nesterov ? d + momentum * buf[i] : buf[i];
        }
        w[i] = w[i] + neg_lr * d;
      }
    });
  }

 private:
  static const Options& checked(const Options& o) {
    FEC_CHECK(std::isfinite(o.momentum) && o.momentum >= 0, ValueError, "SGD: invalid momentum ", o.momentum,
              "; expected a finite value >= 0");
    FEC_CHECK(std::isfinite(o.dampening), ValueError, "SGD: invalid dampening ", o.dampening);
    FEC_CHECK(!o.nesterov || (o.momentum > 0 && o.dampening == 0), ValueError,
              "SGD: Nesterov momentum requires a momentum > 0 and zero dampening, got momentum ", o.momentum,
              " and dampening ", o.dampening);
    return o;
  }

  Options options_;
};

}  // namespace fec::optim

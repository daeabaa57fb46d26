// fec/nn/activation.hpp: the parameter-free layers as modules (torch.nn.ReLU, SiLU, GELU,
// Tanh, Mish, LeakyReLU, Sigmoid, Identity, Flatten), so they can sit in a Sequential.
// Each forwards to the op of the same name in fec/ops (one implementation).
#pragma once

#include "fec/nn/module.hpp"
#include "fec/ops/pointwise.hpp"
#include "fec/ops/shape.hpp"

namespace fec::nn {

namespace detail {

/// A stateless module y = F(x); F names the op.
template <std::floating_point T, class Derived>
class Activation : public Module {
 public:
  Var<T> operator()(const Var<T>& x) const { return static_cast<const Derived&>(*this).forward(x); }
  void visit(Visitor<T>&) {}
};

}  // namespace detail

template <std::floating_point T = float>
class ReLU : public detail::Activation<T, ReLU<T>> {
 public:
  Var<T> forward(const Var<T>& x) const { return relu(x); }
};

template <std::floating_point T = float>
class SiLU : public detail::Activation<T, SiLU<T>> {
 public:
  Var<T> forward(const Var<T>& x) const { return silu(x); }
};

template <std::floating_point T = float>
class Tanh : public detail::Activation<T, Tanh<T>> {
 public:
  Var<T> forward(const Var<T>& x) const { return tanh(x); }
};

template <std::floating_point T = float>
class Sigmoid : public detail::Activation<T, Sigmoid<T>> {
 public:
  Var<T> forward(const Var<T>& x) const { return sigmoid(x); }
};

template <std::floating_point T = float>
class Mish : public detail::Activation<T, Mish<T>> {
 public:
  Var<T> forward(const Var<T>& x) const { return mish(x); }
};

template <std::floating_point T = float>
class Identity : public detail::Activation<T, Identity<T>> {
 public:
  Var<T> forward(const Var<T>& x) const { return x; }
};

struct GELUOptions {
  GeluApproximation approximate = GeluApproximation::none;
};

template <std::floating_point T = float>
class GELU : public detail::Activation<T, GELU<T>> {
 public:
  using Options = GELUOptions;
  GELU() = default;
  explicit GELU(const Options& opt) : options_(opt) {}
  Var<T> forward(const Var<T>& x) const { return gelu(x, options_.approximate); }
  const Options& options() const { return options_; }

 private:
  Options options_;
};

struct LeakyReLUOptions {
  double negative_slope = 0.01;
};

template <std::floating_point T = float>
class LeakyReLU : public detail::Activation<T, LeakyReLU<T>> {
 public:
  using Options = LeakyReLUOptions;
  LeakyReLU() = default;
  explicit LeakyReLU(const Options& opt) : options_(opt) {}
  Var<T> forward(const Var<T>& x) const { return leaky_relu(x, static_cast<T>(options_.negative_slope)); }
  const Options& options() const { return options_; }

 private:
  Options options_;
};

struct FlattenOptions {
  index_t start_dim = 1;
  index_t end_dim = -1;
};

/// torch.nn.Flatten: dims start_dim..end_dim merged (default: all but the batch dim).
template <std::floating_point T = float>
class Flatten : public detail::Activation<T, Flatten<T>> {
 public:
  using Options = FlattenOptions;
  Flatten() = default;
  explicit Flatten(const Options& opt) : options_(opt) {}
  Var<T> forward(const Var<T>& x) const { return flatten(x, options_.start_dim, options_.end_dim); }
  const Options& options() const { return options_; }

 private:
  Options options_;
};

}  // namespace fec::nn

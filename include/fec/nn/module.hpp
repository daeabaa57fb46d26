// fec/nn/module.hpp: what every module is made of, and the functions that walk modules.
//
// A module is a value type: it owns its parameters (Parameter<T>) and buffers (Buffer<T>),
// copying it copies them deeply (so `auto target = actor;` is a real TD3 target network)
// and moving it moves them. Each module lists its state once, in a visit() member:
//
//   void visit(nn::Visitor<T>& v) {
//     v.parameter("weight", weight_);
//     v.parameter("bias", bias_);          // skipped when undefined (bias = false)
//     v.module("bn1", bn1_);               // a child: names become "bn1.weight", ...
//     v.buffer("running_mean", running_mean_);
//   }
//
// and everything else — named_parameters(), named_buffers(), state_dict(),
// load_state_dict(), train()/eval(), zero_grad(), clone() — is written once, here, on top
// of visit(). Visit order is declaration order, so names and order match PyTorch's
// state_dict() when the module declares its children in the same order.
#pragma once

#include <algorithm>
#include <concepts>
#include <map>
#include <sstream>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "fec/autograd/var.hpp"
#include "fec/core/tensor.hpp"

namespace fec::nn {

/// A trainable tensor owned by a module: always a graph leaf, so optimizers can hold it.
/// Copy construction is deep (new storage, new leaf: `auto target = actor;` is a real target
/// network). Copy assignment writes the values into the existing leaf (shapes must match),
/// so an optimizer already holding this parameter keeps training the live values; the
/// leaf keeps its own requires_grad. Moves keep the same leaf.
template <std::floating_point T>
class Parameter {
 public:
  Parameter() = default;
  explicit Parameter(Tensor<T> value, bool requires_grad = true) : var_(Var<T>::leaf(std::move(value), requires_grad)) {}
  Parameter(const Parameter& other)
      : var_(other.defined() ? Var<T>::leaf(other.value().clone(), other.var_.requires_grad()) : Var<T>()) {}
  Parameter& operator=(const Parameter& other) {
    if (this == &other) return *this;
    if (!defined() || !other.defined()) {
      *this = Parameter(other);  // nothing to write into (or nothing to write): take a new leaf
      return *this;
    }
    FEC_CHECK(other.shape() == shape(), ShapeError, "Parameter::operator=(): cannot copy values of shape ",
              to_string(other.shape()), " into a parameter of shape ", to_string(shape()));
    var_.mutable_value().copy_(other.value());
    return *this;
  }
  Parameter(Parameter&&) noexcept = default;
  Parameter& operator=(Parameter&&) noexcept = default;

  bool defined() const { return var_.defined(); }
  /// Gives the held Var a leaf node if it has none (a value-only Var assigned through var()),
  /// so the handles that parameters() returns share it.
  void ensure_leaf() {
    if (var_.defined() && var_.node() == nullptr) var_ = Var<T>::leaf(var_.value(), var_.requires_grad());
  }
  /// The graph leaf; use it in ops (`linear(x, weight_.var())`) and in optimizers.
  const Var<T>& var() const { return var_; }
  Var<T>& var() { return var_; }
  operator const Var<T>&() const { return var_; }  // NOLINT: lets a Parameter stand where a Var is expected
  const Tensor<T>& value() const { return var_.value(); }
  Tensor<T>& mutable_value() { return var_.mutable_value(); }
  const Tensor<T>& grad() const { return var_.grad(); }
  const Shape& shape() const { return var_.shape(); }

 private:
  Var<T> var_;
};

/// A non-trainable tensor that belongs to a module's state (BatchNorm running statistics).
/// Copies are deep.
template <std::floating_point T>
class Buffer {
 public:
  Buffer() = default;
  explicit Buffer(Tensor<T> value) : value_(std::move(value)) {}
  Buffer(const Buffer& other) : value_(other.value_.clone()) {}
  Buffer& operator=(const Buffer& other) {
    if (this != &other) value_ = other.value_.clone();
    return *this;
  }
  Buffer(Buffer&&) noexcept = default;
  Buffer& operator=(Buffer&&) noexcept = default;

  bool defined() const { return value_.defined(); }
  const Tensor<T>& value() const { return value_; }
  /// Mutable access; counts as an in-place write (bumps the value's version).
  Tensor<T>& mutable_value() {
    value_.mark_modified();
    return value_;
  }
  const Shape& shape() const { return value_.shape(); }

 private:
  Tensor<T> value_;
};

/// Base of every module: the training/evaluation flag (BatchNorm, Dropout read it).
class Module {
 public:
  bool is_training() const { return training_; }
  /// Sets this module's flag only; nn::train(m, on) sets it on the whole tree.
  void set_training_flag(bool on) { training_ = on; }

 private:
  bool training_ = true;
};

/// Walks a module tree. Subclasses override the on_* hooks; modules call parameter(),
/// buffer() and module() from their visit().
template <std::floating_point T>
class Visitor {
 public:
  virtual ~Visitor() = default;

  void parameter(std::string_view name, Parameter<T>& p) {
    if (p.defined()) on_parameter(full_name(name), p);
  }
  void buffer(std::string_view name, Buffer<T>& b) {
    if (b.defined()) on_buffer(full_name(name), b);
  }
  template <class M>
  void module(std::string_view name, M& child) {
    const std::size_t len = prefix_.size();
    prefix_.append(name);
    prefix_.push_back('.');
    on_module(prefix_, child);
    child.visit(*this);
    prefix_.resize(len);
  }
  /// Visits the root module itself (prefix empty).
  template <class M>
  void root(M& m) {
    on_module(prefix_, m);
    m.visit(*this);
  }

 protected:
  virtual void on_parameter(const std::string& /*name*/, Parameter<T>& /*p*/) {}
  virtual void on_buffer(const std::string& /*name*/, Buffer<T>& /*b*/) {}
  virtual void on_module(const std::string& /*prefix*/, Module& /*m*/) {}

 private:
  std::string full_name(std::string_view leaf) const { return prefix_ + std::string(leaf); }
  std::string prefix_;
};

/// What a module type must provide.
template <class M, class T>
concept ModuleOf = std::derived_from<M, Module> && requires(M& m, Visitor<T>& v) { m.visit(v); };

namespace detail {

template <std::floating_point T, class OnParam, class OnBuffer, class OnModule>
class LambdaVisitor final : public Visitor<T> {
 public:
  LambdaVisitor(OnParam p, OnBuffer b, OnModule m) : p_(std::move(p)), b_(std::move(b)), m_(std::move(m)) {}

 protected:
  void on_parameter(const std::string& name, Parameter<T>& p) override { p_(name, p); }
  void on_buffer(const std::string& name, Buffer<T>& b) override { b_(name, b); }
  void on_module(const std::string& prefix, Module& m) override { m_(prefix, m); }

 private:
  OnParam p_;
  OnBuffer b_;
  OnModule m_;
};

/// Visits `m` (const-ness is cast away: visiting never changes a module by itself).
template <std::floating_point T, class M, class OnParam, class OnBuffer, class OnModule>
void walk(const M& m, OnParam p, OnBuffer b, OnModule mod) {
  LambdaVisitor<T, OnParam, OnBuffer, OnModule> v(std::move(p), std::move(b), std::move(mod));
  v.root(const_cast<M&>(m));
}

struct Ignore {
  template <class... A>
  void operator()(A&&...) const {}
};

}  // namespace detail

/// (name, Var) for every parameter, in visit order; the Vars share the module's leaves.
template <std::floating_point T, class M>
std::vector<std::pair<std::string, Var<T>>> named_parameters(const M& m) {
  std::vector<std::pair<std::string, Var<T>>> out;
  detail::walk<T>(m,
                  [&](const std::string& n, Parameter<T>& p) {
                    p.ensure_leaf();
                    if (p.var().node()->name.empty()) p.var().node()->name = n;  // for backward's error messages
                    out.emplace_back(n, p.var());
                  },
                  detail::Ignore{}, detail::Ignore{});
  return out;
}

/// Every parameter's Var (what optimizers take).
template <std::floating_point T, class M>
std::vector<Var<T>> parameters(const M& m) {
  std::vector<Var<T>> out;
  detail::walk<T>(m,
                  [&](const std::string& n, Parameter<T>& p) {
                    p.ensure_leaf();
                    if (p.var().node()->name.empty()) p.var().node()->name = n;
                    out.push_back(p.var());
                  },
                  detail::Ignore{}, detail::Ignore{});
  return out;
}

/// (name, tensor) for every buffer; the tensors share the module's storage.
template <std::floating_point T, class M>
std::vector<std::pair<std::string, Tensor<T>>> named_buffers(const M& m) {
  std::vector<std::pair<std::string, Tensor<T>>> out;
  detail::walk<T>(m, detail::Ignore{}, [&](const std::string& n, Buffer<T>& b) { out.emplace_back(n, b.value()); },
                  detail::Ignore{});
  return out;
}

/// Total number of parameter elements.
template <std::floating_point T, class M>
index_t num_parameters(const M& m) {
  index_t n = 0;
  for (const auto& p : parameters<T>(m)) n += p.numel();
  return n;
}

/// Sets training mode (on = true) or evaluation mode on the whole tree.
template <std::floating_point T, class M>
void train(M& m, bool on = true) {
  detail::walk<T>(m, detail::Ignore{}, detail::Ignore{}, [on](const std::string&, Module& mod) {
    mod.set_training_flag(on);
  });
}
template <std::floating_point T, class M>
void eval(M& m) {
  train<T>(m, false);
}

/// Drops every parameter's accumulated gradient.
template <std::floating_point T, class M>
void zero_grad(M& m) {
  for (auto& p : parameters<T>(m)) p.zero_grad();
}

/// Freezes (requires_grad = false) or unfreezes every parameter.
template <std::floating_point T, class M>
void set_requires_grad(M& m, bool on) {
  for (auto& p : parameters<T>(m)) p.set_requires_grad(on);
}

/// A module's state: parameters and buffers by their PyTorch names (values copied).
template <std::floating_point T>
using StateDict = std::map<std::string, Tensor<T>>;

template <std::floating_point T, class M>
StateDict<T> state_dict(const M& m) {
  StateDict<T> out;
  detail::walk<T>(m, [&](const std::string& n, Parameter<T>& p) { out.emplace(n, p.value().clone()); },
                  [&](const std::string& n, Buffer<T>& b) { out.emplace(n, b.value().clone()); },
                  detail::Ignore{});
  return out;
}

/// What load_state_dict() found: keys the module has but the dict lacks, keys the dict
/// has but the module lacks, and keys whose shapes differ.
struct LoadReport {
  struct Mismatch {
    std::string name;
    Shape expected, got;
  };
  std::vector<std::string> missing, unexpected;
  std::vector<Mismatch> mismatched;
  std::vector<std::string> loaded;

  bool ok() const { return missing.empty() && unexpected.empty() && mismatched.empty(); }
  std::string to_string() const {
    std::ostringstream os;
    auto list = [&](const char* what, const std::vector<std::string>& v) {
      if (v.empty()) return;
      os << "\n  " << what << " (" << v.size() << "):";
      for (const auto& s : v) os << ' ' << s;
    };
    list("missing keys", missing);
    list("unexpected keys", unexpected);
    if (!mismatched.empty()) {
      os << "\n  mis-shaped keys (" << mismatched.size() << "):";
      for (const auto& mm : mismatched)
        os << ' ' << mm.name << " (module " << fec::to_string(mm.expected) << ", file " << fec::to_string(mm.got)
           << ')';
    }
    return os.str();
  }
};

/// Copies the dict's tensors into the module's parameters and buffers by name.
/// strict: any missing, unexpected or mis-shaped key throws one ValueError listing all of
/// them, and nothing is loaded. Non-strict: loads what matches and returns the report.
template <std::floating_point T, class M>
LoadReport load_state_dict(M& m, const StateDict<T>& dict, bool strict = true) {
  LoadReport report;
  std::vector<std::pair<Tensor<T>*, const Tensor<T>*>> copies;
  std::vector<std::string> seen;
  auto consider = [&](const std::string& n, Tensor<T>& dst) {
    seen.push_back(n);
    auto it = dict.find(n);
    if (it == dict.end()) {
      report.missing.push_back(n);
    } else if (it->second.shape() != dst.shape()) {
      report.mismatched.push_back({n, dst.shape(), it->second.shape()});
    } else {
      copies.emplace_back(&dst, &it->second);
      report.loaded.push_back(n);
    }
  };
  detail::walk<T>(m, [&](const std::string& n, Parameter<T>& p) { consider(n, p.mutable_value()); },
                  [&](const std::string& n, Buffer<T>& b) { consider(n, b.mutable_value()); }, detail::Ignore{});
  std::sort(seen.begin(), seen.end());
  for (const auto& [name, t] : dict)
    if (!std::binary_search(seen.begin(), seen.end(), name)) report.unexpected.push_back(name);
  if (strict && !report.ok())
    fail<ValueError>("load_state_dict(): the state dict does not fit the module:", report.to_string());
  for (auto& [dst, src] : copies) dst->copy_(*src);
  return report;
}

/// Copies every parameter and buffer value of `src` into `dst` in place (same names and
/// shapes, checked first: on a mismatch nothing is copied). The leaves of `dst` stay the
/// same, so optimizers holding them keep working: loading a BC policy into an actor that is
/// already being optimized. In-place writes bump the versions (a pending backward through
/// the old values refuses to run).
template <std::floating_point T, class M, class N>
void copy_from(M& dst, const N& src) {
  std::vector<std::pair<std::string, Tensor<T>*>> to;
  std::vector<std::pair<std::string, const Tensor<T>*>> from;
  detail::walk<T>(dst, [&](const std::string& n, Parameter<T>& p) { to.emplace_back(n, &p.var().mutable_value()); },
                  [&](const std::string& n, Buffer<T>& b) { to.emplace_back(n, &b.mutable_value()); },
                  detail::Ignore{});
  detail::walk<T>(src, [&](const std::string& n, Parameter<T>& p) { from.emplace_back(n, &p.value()); },
                  [&](const std::string& n, Buffer<T>& b) { from.emplace_back(n, &b.value()); }, detail::Ignore{});
  FEC_CHECK(to.size() == from.size(), ValueError, "nn::copy_from(): the destination has ", to.size(),
            " parameters and buffers, the source ", from.size());
  for (std::size_t i = 0; i < to.size(); ++i)
    FEC_CHECK(to[i].first == from[i].first && to[i].second->shape() == from[i].second->shape(), ShapeError,
              "nn::copy_from(): entry ", i, " differs: destination '", to[i].first, "' ",
              to_string(to[i].second->shape()), ", source '", from[i].first, "' ",
              to_string(from[i].second->shape()));
  for (std::size_t i = 0; i < to.size(); ++i) to[i].second->copy_(*from[i].second);
}

/// A deep copy whose parameters do not require gradients: a target network (TD3, EMA).
/// Update it with optim::polyak_update() or nn::copy_from(); it never enters a graph
/// that backward() differentiates through its weights.
template <std::floating_point T, class M>
M frozen_copy(const M& m) {
  M copy(m);
  for (auto& p : parameters<T>(copy)) p.set_requires_grad(false);
  return copy;
}

/// A deep copy (the same as copying; spelled out for readability at call sites).
template <class M>
M clone(const M& m) {
  return M(m);
}

}  // namespace fec::nn

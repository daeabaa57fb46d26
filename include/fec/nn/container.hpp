// fec/nn/container.hpp: containers of modules with torch.nn's naming.
//
// AnyModule<T>: a type-erased module with forward(Var) -> Var, held by value (copies are
// deep, moves keep the parameter leaves). Sequential<T>: AnyModules applied in order,
// state named by position as torch.nn.Sequential does ("0.weight", "1.running_mean",
// ...; a parameter-free layer still takes its index). ModuleList<M>: an indexed list of
// modules of one type M (AnyModule<T> for mixed types), named "0.", "1.", ... like
// torch.nn.ModuleList; it has no forward.
#pragma once

#include <concepts>
#include <memory>
#include <string>
#include <type_traits>
#include <typeinfo>
#include <utility>
#include <vector>

#include "fec/nn/module.hpp"

namespace fec::nn {

/// A module that maps one Var to one Var (what a Sequential can hold).
template <class M, class T>
concept ForwardModule = ModuleOf<M, T> && requires(M& m, const Var<T>& x) {
  { m.forward(x) } -> std::convertible_to<Var<T>>;
};

template <std::floating_point T = float>
class AnyModule : public Module {
 public:
  AnyModule() = default;
  /// Wraps (copies or moves) any module with forward(Var<T>) -> Var<T>.
  template <class M>
    requires(!std::same_as<std::remove_cvref_t<M>, AnyModule> && ForwardModule<std::remove_cvref_t<M>, T>)
  AnyModule(M&& m)  // NOLINT: implicit, so Sequential(Linear(...), ReLU(), ...) reads naturally
      : impl_(std::make_unique<Model<std::remove_cvref_t<M>>>(std::forward<M>(m))) {}
  AnyModule(const AnyModule& other) : Module(other), impl_(other.impl_ ? other.impl_->clone() : nullptr) {}
  /// Holding the same module type: copy-assigns the held module (its parameters keep their
  /// leaves, as Parameter's assignment does); otherwise takes a deep copy.
  AnyModule& operator=(const AnyModule& other) {
    if (this == &other) return *this;
    Module::operator=(other);
    if (impl_ && other.impl_ && impl_->type() == other.impl_->type())
      impl_->assign(*other.impl_);
    else
      impl_ = other.impl_ ? other.impl_->clone() : nullptr;
    return *this;
  }
  AnyModule(AnyModule&&) noexcept = default;
  AnyModule& operator=(AnyModule&&) noexcept = default;

  bool defined() const { return impl_ != nullptr; }
  Var<T> forward(const Var<T>& x) { return checked("AnyModule::forward()").forward(x); }
  Var<T> operator()(const Var<T>& x) { return forward(x); }

  /// The held module's state, at this module's own prefix (the wrapper adds no name).
  void visit(Visitor<T>& v) {
    if (impl_) impl_->visit(v);
  }

  /// The held module as M; throws ValueError when it holds another type.
  template <class M>
  M& get() {
    M* m = try_get<M>();
    FEC_CHECK(m != nullptr, ValueError, "AnyModule::get(): holds a ", impl_ ? impl_->type().name() : "nothing",
              ", not a ", typeid(M).name());
    return *m;
  }
  template <class M>
  const M& get() const {
    return const_cast<AnyModule*>(this)->get<M>();
  }
  /// The held module as M, or nullptr.
  template <class M>
  M* try_get() {
    auto* model = dynamic_cast<Model<M>*>(impl_.get());
    return model ? &model->module : nullptr;
  }
  /// The held module's type.
  const std::type_info& type() const { return checked("AnyModule::type()").type(); }

 private:
  struct Concept {
    virtual ~Concept() = default;
    virtual std::unique_ptr<Concept> clone() const = 0;
    virtual void assign(const Concept& other) = 0;  // same type (checked by the caller)
    virtual Var<T> forward(const Var<T>& x) = 0;
    virtual void visit(Visitor<T>& v) = 0;
    virtual const std::type_info& type() const = 0;
  };
  template <class M>
  struct Model final : Concept {
    explicit Model(M m) : module(std::move(m)) {}
    std::unique_ptr<Concept> clone() const override { return std::make_unique<Model>(module); }
    void assign(const Concept& other) override { module = static_cast<const Model&>(other).module; }
    Var<T> forward(const Var<T>& x) override { return module.forward(x); }
    // root() reports the held module to the visitor at the current prefix (so train/eval
    // reach its flag) and walks its state, adding no name of its own.
    void visit(Visitor<T>& v) override { v.root(module); }
    const std::type_info& type() const override { return typeid(M); }
    M module;
  };
  Concept& checked(const char* call) const {
    FEC_CHECK(impl_ != nullptr, ValueError, call, ": the AnyModule holds no module");
    return *impl_;
  }

  std::unique_ptr<Concept> impl_;
};

/// torch.nn.Sequential: forward applies the modules in order.
template <std::floating_point T = float>
class Sequential : public Module {
 public:
  Sequential() = default;
  template <class... Ms>
    requires(sizeof...(Ms) > 0 && !(sizeof...(Ms) == 1 && (std::same_as<std::remove_cvref_t<Ms>, Sequential> && ...)) &&
             ((ForwardModule<std::remove_cvref_t<Ms>, T> || std::same_as<std::remove_cvref_t<Ms>, AnyModule<T>>) && ...))
  explicit Sequential(Ms&&... modules) {
    modules_.reserve(sizeof...(Ms));
    (modules_.emplace_back(std::forward<Ms>(modules)), ...);
  }
  explicit Sequential(std::vector<AnyModule<T>> modules) : modules_(std::move(modules)) {
    for (const auto& m : modules_)
      FEC_CHECK(m.defined(), ValueError, "Sequential: every AnyModule must hold a module");
  }

  /// Appends a module (it takes the next index as its name).
  template <class M>
  Sequential& push_back(M&& m) {
    AnyModule<T> any(std::forward<M>(m));
    FEC_CHECK(any.defined(), ValueError, "Sequential::push_back(): the AnyModule holds no module");
    modules_.push_back(std::move(any));
    return *this;
  }

  Var<T> forward(const Var<T>& x) {
    Var<T> y = x;
    for (auto& m : modules_) y = m.forward(y);
    return y;
  }
  Var<T> operator()(const Var<T>& x) { return forward(x); }

  void visit(Visitor<T>& v) {
    for (std::size_t i = 0; i < modules_.size(); ++i) v.module(std::to_string(i), modules_[i]);
  }

  index_t size() const { return static_cast<index_t>(modules_.size()); }
  bool empty() const { return modules_.empty(); }
  AnyModule<T>& operator[](index_t i) { return at(i); }
  const AnyModule<T>& operator[](index_t i) const { return const_cast<Sequential*>(this)->at(i); }
  AnyModule<T>& at(index_t i) {
    FEC_CHECK(i >= 0 && i < size(), ValueError, "Sequential: index ", i, " out of range for ", size(), " modules");
    return modules_[static_cast<std::size_t>(i)];
  }
  /// Module i as type M.
  template <class M>
  M& get(index_t i) {
    return at(i).template get<M>();
  }
  auto begin() { return modules_.begin(); }
  auto end() { return modules_.end(); }

 private:
  std::vector<AnyModule<T>> modules_;
};

/// torch.nn.ModuleList over modules of type M.
template <class M>
class ModuleList : public Module {
 public:
  ModuleList() = default;
  explicit ModuleList(std::vector<M> modules) : modules_(std::move(modules)) {}

  ModuleList& push_back(M m) {
    modules_.push_back(std::move(m));
    return *this;
  }

  template <std::floating_point T>
  void visit(Visitor<T>& v) {
    for (std::size_t i = 0; i < modules_.size(); ++i) v.module(std::to_string(i), modules_[i]);
  }

  index_t size() const { return static_cast<index_t>(modules_.size()); }
  bool empty() const { return modules_.empty(); }
  M& operator[](index_t i) { return at(i); }
  const M& operator[](index_t i) const { return const_cast<ModuleList*>(this)->at(i); }
  M& at(index_t i) {
    FEC_CHECK(i >= 0 && i < size(), ValueError, "ModuleList: index ", i, " out of range for ", size(), " modules");
    return modules_[static_cast<std::size_t>(i)];
  }
  auto begin() { return modules_.begin(); }
  auto end() { return modules_.end(); }
  auto begin() const { return modules_.begin(); }
  auto end() const { return modules_.end(); }

 private:
  std::vector<M> modules_;
};

}  // namespace fec::nn

// fec/autograd/var.hpp: reverse-mode automatic differentiation, define-by-run.
//
// A Var<T> is a handle to a graph node: its value, its gradient, and — for results of
// ops recorded while gradients are on — the input nodes and the vector-Jacobian product
// that sends the output gradient back to them. backward() orders the graph topologically
// from the output and runs each node's rule once. Gradients of leaves accumulate (like
// PyTorch's .grad); gradients of intermediate nodes are freed after use unless
// retain_grad() was called. grad() returns gradients with respect to chosen Vars (inputs
// or parameters) without touching any .grad, which is what TD3's dQ/da needs.
//
// With NoGradGuard active (or no input requiring a gradient) an op records nothing: it
// allocates one node for its value and reads one thread-local flag.
#pragma once

#include <functional>
#include <memory>
#include <unordered_map>
#include <unordered_set>
#include <utility>
#include <vector>

#include "fec/core/tensor.hpp"
#include "fec/kernels/elementwise.hpp"

namespace fec {

namespace autograd {

namespace detail {
inline thread_local bool grad_mode_enabled = true;
}  // namespace detail

/// Whether ops record the graph on this thread.
inline bool is_grad_enabled() { return detail::grad_mode_enabled; }

/// RAII: ops record nothing while it lives (the inference path). Nests.
class NoGradGuard {
 public:
  NoGradGuard() : previous_(detail::grad_mode_enabled) { detail::grad_mode_enabled = false; }
  ~NoGradGuard() { detail::grad_mode_enabled = previous_; }
  NoGradGuard(const NoGradGuard&) = delete;
  NoGradGuard& operator=(const NoGradGuard&) = delete;

 private:
  bool previous_;
};

/// RAII: turns recording back on inside a NoGradGuard scope.
class EnableGradGuard {
 public:
  EnableGradGuard() : previous_(detail::grad_mode_enabled) { detail::grad_mode_enabled = true; }
  ~EnableGradGuard() { detail::grad_mode_enabled = previous_; }
  EnableGradGuard(const EnableGradGuard&) = delete;
  EnableGradGuard& operator=(const EnableGradGuard&) = delete;

 private:
  bool previous_;
};

/// One node of the graph. Users see it through Var.
template <std::floating_point T>
struct Node {
  Tensor<T> value;
  Tensor<T> grad;            // undefined until a gradient arrives
  bool requires_grad = false;
  bool retain_grad = false;  // keep an intermediate node's gradient after backward
  const char* op = "leaf";
  std::vector<std::shared_ptr<Node>> inputs;
  std::function<void(Node&)> backward;  // reads `grad`, accumulates into inputs

  bool is_leaf() const { return inputs.empty(); }
  std::size_t num_inputs() const { return inputs.size(); }
  /// The value of input i, as a backward rule reads it.
  const Tensor<T>& input_value(std::size_t i) const { return inputs[i]->value; }
  /// This node's own value (the op's output), as a backward rule reads it.
  const Tensor<T>& output_value() const { return value; }
  /// Whether input i wants a gradient (skip computing the ones nobody needs).
  bool input_needs_grad(std::size_t i) const { return inputs[i] && inputs[i]->requires_grad; }
};

namespace detail {

/// Set while grad() runs: where gradients of the requested nodes go instead of .grad.
template <std::floating_point T>
struct Capture {
  std::unordered_map<const Node<T>*, Tensor<T>> grads;
};

template <std::floating_point T>
inline thread_local Capture<T>* active_capture = nullptr;

template <std::floating_point T>
void add_into(Tensor<T>& slot, Tensor<T>&& g) {
  if (!slot.defined())
    slot = g.is_sole_owner() ? std::move(g) : g.clone();
  else
    kernels::add_inplace(slot, g);
}

}  // namespace detail

/// Adds gradient `g` into node `n` (no-op when n does not require a gradient).
template <std::floating_point T>
void accumulate(Node<T>& n, Tensor<T> g) {
  if (!n.requires_grad) return;
  FEC_CHECK(g.shape() == n.value.shape(), ShapeError, "backward(): gradient of shape ",
            to_string(g.shape()), " for a ", n.op, " value of shape ", to_string(n.value.shape()));
  if (auto* cap = detail::active_capture<T>) {
    if (auto it = cap->grads.find(&n); it != cap->grads.end()) {
      if (n.is_leaf()) {
        detail::add_into(it->second, std::move(g));
        return;
      }
      detail::add_into(it->second, Tensor<T>(g));
    } else if (n.is_leaf()) {
      return;  // grad() leaves other leaves' .grad alone
    }
  }
  detail::add_into(n.grad, std::move(g));
}

/// Nodes reachable from `root` that take part in backward, inputs before users.
template <std::floating_point T>
std::vector<Node<T>*> topological_order(Node<T>* root) {
  std::vector<Node<T>*> order;
  std::unordered_set<Node<T>*> seen;
  std::vector<std::pair<Node<T>*, std::size_t>> stack{{root, 0}};
  seen.insert(root);
  while (!stack.empty()) {
    auto& [node, next] = stack.back();
    if (next < node->inputs.size()) {
      Node<T>* child = node->inputs[next++].get();
      if (child && child->requires_grad && !seen.count(child)) {
        seen.insert(child);
        stack.emplace_back(child, 0);
      }
    } else {
      order.push_back(node);
      stack.pop_back();
    }
  }
  return order;
}

/// Runs the backward pass from `root` with output gradient `seed`.
template <std::floating_point T>
void run_backward(Node<T>& root, Tensor<T> seed) {
  FEC_CHECK(root.requires_grad, ValueError,
            "backward(): the output does not require a gradient (no input requires one, or it "
            "was computed under NoGradGuard)");
  FEC_CHECK(seed.shape() == root.value.shape(), ShapeError, "backward(): gradient of shape ",
            to_string(seed.shape()), " for an output of shape ", to_string(root.value.shape()));
  const std::vector<Node<T>*> order = topological_order(&root);
  for (Node<T>* n : order)
    if (!n->is_leaf()) n->grad = Tensor<T>();  // stale intermediates from an earlier pass
  NoGradGuard no_grad;  // backward rules compute on tensors; nothing is recorded
  accumulate(root, std::move(seed));
  for (auto it = order.rbegin(); it != order.rend(); ++it) {
    Node<T>* n = *it;
    if (n->is_leaf() || !n->grad.defined()) continue;
    n->backward(*n);
    if (!n->retain_grad) n->grad = Tensor<T>();
  }
}

}  // namespace autograd

using autograd::NoGradGuard;
using autograd::EnableGradGuard;

/// A differentiable value: a handle to an autograd node. Copies share the node.
template <std::floating_point T = float>
class Var {
 public:
  using value_type = T;
  using Node = autograd::Node<T>;

  /// An undefined Var.
  Var() = default;
  /// A leaf holding `value`; with requires_grad, backward() fills its grad().
  Var(Tensor<T> value, bool requires_grad = false) : node_(std::make_shared<Node>()) {  // NOLINT
    node_->value = std::move(value);
    node_->requires_grad = requires_grad;
  }
  /// Wraps an existing node (used by ops).
  explicit Var(std::shared_ptr<Node> node) : node_(std::move(node)) {}

  bool defined() const { return node_ != nullptr; }
  const Tensor<T>& value() const { return checked()->value; }
  /// Mutable access for in-place parameter updates (optimizers, loading weights).
  Tensor<T>& mutable_value() { return checked()->value; }
  /// The accumulated gradient; undefined before the first backward().
  const Tensor<T>& grad() const { return checked()->grad; }
  Tensor<T>& mutable_grad() { return checked()->grad; }
  bool requires_grad() const { return checked()->requires_grad; }
  /// Only leaves may change this (a recorded result's flag follows its inputs).
  Var& set_requires_grad(bool on) {
    FEC_CHECK(checked()->is_leaf(), ValueError, "Var::set_requires_grad(): only a leaf may change it; "
              "this Var is the result of ", node_->op, "; use detach()");
    node_->requires_grad = on;
    return *this;
  }
  bool is_leaf() const { return checked()->is_leaf(); }
  const char* op_name() const { return checked()->op; }
  /// Keep this intermediate Var's gradient after backward().
  Var& retain_grad() {
    checked()->retain_grad = true;
    return *this;
  }

  const Shape& shape() const { return value().shape(); }
  index_t dim() const { return value().dim(); }
  index_t numel() const { return value().numel(); }
  index_t size(index_t d) const { return value().size(d); }
  T item() const { return value().item(); }

  /// Backward from a one-element output (seed 1).
  void backward() const {
    FEC_CHECK(numel() == 1, ShapeError, "Var::backward(): an output of shape ", to_string(shape()),
              " needs an explicit gradient; call backward(grad)");
    autograd::run_backward(*node_, Tensor<T>::ones(shape()));
  }
  /// Backward with an explicit output gradient of the output's shape.
  void backward(const Tensor<T>& grad_output) const {
    FEC_CHECK(grad_output.defined(), ValueError, "Var::backward(): the output gradient is undefined");
    autograd::run_backward(*checked(), grad_output.clone());
  }
  /// Drops the accumulated gradient.
  void zero_grad() { checked()->grad = Tensor<T>(); }
  /// A new leaf sharing this value, cut from the graph.
  Var detach() const { return Var(value(), false); }

  Node* node() const { return node_.get(); }
  const std::shared_ptr<Node>& node_ptr() const { return node_; }

 private:
  Node* checked() const {
    FEC_CHECK(node_ != nullptr, ValueError, "Var: use of an undefined Var");
    return node_.get();
  }
  std::shared_ptr<Node> node_;
};

/// A leaf that requires a gradient (a parameter or a differentiated input).
template <std::floating_point T>
Var<T> param(Tensor<T> value) {
  return Var<T>(std::move(value), true);
}

namespace autograd {

/// The result of an op with inputs `inputs`: records a node with rule `rule` when
/// gradients are on and some input requires one; otherwise a plain value.
template <std::floating_point T, class Rule>
Var<T> record(Tensor<T> value, const char* op, std::initializer_list<const Var<T>*> inputs, Rule&& rule) {
  auto node = std::make_shared<Node<T>>();
  node->value = std::move(value);
  node->op = op;
  if (is_grad_enabled()) {
    bool any = false;
    for (const Var<T>* v : inputs) any = any || v->requires_grad();
    if (any) {
      node->requires_grad = true;
      node->inputs.reserve(inputs.size());
      for (const Var<T>* v : inputs) node->inputs.push_back(v->node_ptr());
      node->backward = std::forward<Rule>(rule);
    }
  }
  return Var<T>(std::move(node));
}

/// Same for an op with a run-time number of inputs (concat, stack).
template <std::floating_point T, class Rule>
Var<T> record(Tensor<T> value, const char* op, const std::vector<Var<T>>& inputs, Rule&& rule) {
  auto node = std::make_shared<Node<T>>();
  node->value = std::move(value);
  node->op = op;
  if (is_grad_enabled()) {
    bool any = false;
    for (const auto& v : inputs) any = any || v.requires_grad();
    if (any) {
      node->requires_grad = true;
      for (const auto& v : inputs) node->inputs.push_back(v.node_ptr());
      node->backward = std::forward<Rule>(rule);
    }
  }
  return Var<T>(std::move(node));
}

/// Gradients of `output` (one element, or with `grad_output`) with respect to `wrt`,
/// returned in order; no .grad is modified. A Var the output does not depend on gets
/// a zero gradient.
template <std::floating_point T>
std::vector<Tensor<T>> grad(const Var<T>& output, const std::vector<Var<T>>& wrt,
                            Tensor<T> grad_output = Tensor<T>()) {
  if (!grad_output.defined()) {
    FEC_CHECK(output.numel() == 1, ShapeError, "grad(): an output of shape ", to_string(output.shape()),
              " needs an explicit grad_output");
    grad_output = Tensor<T>::ones(output.shape());
  }
  for (const auto& v : wrt)
    FEC_CHECK(v.requires_grad(), ValueError, "grad(): every Var in wrt must require a gradient");
  detail::Capture<T> capture;
  for (const auto& v : wrt) capture.grads.emplace(v.node(), Tensor<T>());
  detail::active_capture<T> = &capture;
  try {
    run_backward(*output.node(), std::move(grad_output));
  } catch (...) {
    detail::active_capture<T> = nullptr;
    throw;
  }
  detail::active_capture<T> = nullptr;
  std::vector<Tensor<T>> out;
  out.reserve(wrt.size());
  for (const auto& v : wrt) {  // a handle copy, not a move: a Var may appear twice in wrt
    const Tensor<T>& g = capture.grads[v.node()];
    out.push_back(g.defined() ? g : Tensor<T>::zeros(v.shape()));
  }
  return out;
}

}  // namespace autograd

using autograd::grad;

}  // namespace fec

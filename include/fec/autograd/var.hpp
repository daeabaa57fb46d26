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

#include <cstdint>
#include <functional>
#include <string>
#include <memory>
#include <span>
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
///
/// A node made by an op keeps edges to its inputs, the version of each input's value at
/// the time of the forward, and the rule that sends its gradient back. backward() runs the
/// rule once and then releases the node (rule, saved values and edges) unless the graph
/// is retained; a later backward() through it throws, as in PyTorch.
template <std::floating_point T>
struct Node {
  struct Edge {
    std::shared_ptr<Node> node;
    std::uint64_t version = 0;  // of node->value when the op ran
  };

  Tensor<T> value;
  Tensor<T> grad;            // undefined until a gradient arrives
  bool requires_grad = false;
  bool retain_grad = false;  // keep an intermediate node's gradient after backward
  bool leaf = true;          // false for the result of a recorded op
  bool released = false;     // backward ran through it and dropped its graph
  const char* op = "leaf";
  std::string name;          // a parameter's name, when a module walk has given it one
  std::vector<Edge> inputs;
  std::uint64_t output_version = 0;
  std::function<void(Node&)> backward;  // reads `grad`, accumulates into inputs

  bool is_leaf() const { return leaf; }
  std::size_t num_inputs() const { return inputs.size(); }
  Node& input(std::size_t i) const { return *inputs[i].node; }
  /// Whether input i wants a gradient (skip computing the ones nobody needs).
  bool input_needs_grad(std::size_t i) const { return inputs[i].node && inputs[i].node->requires_grad; }

  /// The value of input i as the forward saw it. Throws fec::Error naming the op and the
  /// input when it has been written in place since (an optimizer step, copy_(),
  /// load_state_dict(), a Polyak update), instead of differentiating with the new value.
  const Tensor<T>& input_value(std::size_t i) const {
    const Node& in = *inputs[i].node;
    if (in.value.version() != inputs[i].version) [[unlikely]]
      modified_error("input " + std::to_string(i) + " (" + in.describe() + ")");
    return in.value;
  }
  /// The shape of input i (a shape never changes in place: no version check).
  const Shape& input_shape(std::size_t i) const { return inputs[i].node->value.shape(); }
  /// This node's own value (the op's output), checked the same way.
  const Tensor<T>& output_value() const {
    if (value.version() != output_version) [[unlikely]] modified_error("its output (" + describe() + ")");
    return value;
  }

  /// Drops what only backward needs: the rule with its saved values, and the edges.
  void release() {
    backward = nullptr;
    inputs.clear();
    inputs.shrink_to_fit();
    released = true;
  }

  std::string describe() const {
    std::string s = leaf ? (name.empty() ? std::string("a tensor") : "parameter '" + name + "'")
                         : std::string("the result of ") + op;
    return s + " of shape " + to_string(value.shape());
  }

 private:
  [[noreturn]] void modified_error(const std::string& what) const {
    fail<Error>("backward(): ", op, " needs ", what,
                " as it was in the forward, but it was modified in place since (an optimizer step, copy_(), "
                "load_state_dict() or a Polyak update); run the forward again after the update, or clone() the "
                "value before changing it");
  }
};

namespace detail {

/// Set while grad() runs: where gradients of the requested nodes go instead of .grad.
/// Captures nest (a grad() inside a backward rule, or a checkpointed block's recompute):
/// each grad() restores the one that was active before it.
template <std::floating_point T>
struct Capture {
  std::unordered_map<const Node<T>*, Tensor<T>> grads;
  bool stop_at_captured = false;  // do not go past captured nodes (a checkpoint's inputs)
};

template <std::floating_point T>
inline thread_local Capture<T>* active_capture = nullptr;

/// Set while a checkpointed block runs its no-grad forward: collects every node that
/// requires a gradient and is read by an op inside the block (its inputs, parameters and
/// anything it captured), so the checkpoint knows where gradients must go.
template <std::floating_point T>
struct LeafObserver {
  std::vector<std::shared_ptr<Node<T>>> nodes;
  std::unordered_set<const Node<T>*> seen;
  void note(const std::shared_ptr<Node<T>>& n) {
    if (n && n->requires_grad && seen.insert(n.get()).second) nodes.push_back(n);
  }
};

template <std::floating_point T>
inline thread_local LeafObserver<T>* active_observer = nullptr;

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
      if (n.is_leaf() || cap->stop_at_captured) {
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

namespace detail {

[[noreturn]] inline void released_error(const char* op) {
  fail<Error>("backward(): the graph through ", op,
              " was already released by an earlier backward() or grad(); pass retain_graph = true to the first "
              "call to go through a graph twice, or run the forward again");
}

}  // namespace detail

/// Nodes reachable from `root` that take part in backward, inputs before users. With
/// `stop` set, the search does not go past nodes that `stop` captures.
template <std::floating_point T>
std::vector<Node<T>*> topological_order(Node<T>* root, const detail::Capture<T>* stop = nullptr,
                                       std::vector<std::shared_ptr<Node<T>>>* keep_alive = nullptr) {
  std::vector<Node<T>*> order;
  std::unordered_set<Node<T>*> seen;
  std::vector<std::pair<Node<T>*, std::size_t>> stack{{root, 0}};
  seen.insert(root);
  auto stops_at = [&](Node<T>* n) { return stop && stop->grads.count(n); };
  while (!stack.empty()) {
    auto& [node, next] = stack.back();
    if (!node->is_leaf() && node->released) detail::released_error(node->op);
    if (next < node->inputs.size() && !(node != root && stops_at(node))) {
      const std::shared_ptr<Node<T>>& edge = node->inputs[next++].node;
      Node<T>* child = edge.get();
      if (child && child->requires_grad && !seen.count(child)) {
        seen.insert(child);
        if (keep_alive) keep_alive->push_back(edge);
        stack.emplace_back(child, 0);
      }
    } else {
      order.push_back(node);
      stack.pop_back();
    }
  }
  return order;
}

/// Runs the backward pass from `root` with output gradient `seed`. Each node is released
/// right after its rule ran (so saved activations go as early as possible) unless
/// `retain_graph`.
template <std::floating_point T>
void run_backward(Node<T>& root, Tensor<T> seed, bool retain_graph = false) {
  FEC_CHECK(root.requires_grad, ValueError,
            "backward(): the output does not require a gradient (no input requires one, or it "
            "was computed under NoGradGuard)");
  FEC_CHECK(seed.shape() == root.value.shape(), ShapeError, "backward(): gradient of shape ",
            to_string(seed.shape()), " for an output of shape ", to_string(root.value.shape()));
  const detail::Capture<T>* cap = detail::active_capture<T>;
  // Releasing a node drops its edges, which may hold the last reference to its inputs.
  std::vector<std::shared_ptr<Node<T>>> keep_alive;
  const std::vector<Node<T>*> order =
      topological_order(&root, cap && cap->stop_at_captured ? cap : nullptr, &keep_alive);
  for (Node<T>* n : order)  // stale intermediates from an earlier pass (not a checkpoint's outer inputs)
    if (!n->is_leaf() && !(cap && cap->stop_at_captured && n != &root && cap->grads.count(n))) n->grad = Tensor<T>();
  NoGradGuard no_grad;  // backward rules compute on tensors; nothing is recorded
  accumulate(root, std::move(seed));
  for (auto it = order.rbegin(); it != order.rend(); ++it) {
    Node<T>* n = *it;
    if (n->is_leaf()) continue;
    if (cap && cap->stop_at_captured && n != &root && cap->grads.count(n)) continue;
    if (n->grad.defined()) n->backward(*n);
    if (!n->retain_grad) n->grad = Tensor<T>();
    if (!retain_graph) n->release();
  }
}

}  // namespace autograd

using autograd::NoGradGuard;
using autograd::EnableGradGuard;

/// A differentiable value. A Var made by an op while gradients are recorded, or a leaf that
/// requires a gradient, is a handle to a graph node, and copies share the node. A Var made
/// under NoGradGuard (or from inputs that need no gradient) holds just its value: no node is
/// made, which keeps the inference path free of allocations.
///
/// To keep a value without pinning the graph that made it (a replay buffer, a metric, a
/// target), store `v.detach()` or `v.value()`: a Var from an op holds its whole graph (and
/// every activation saved for backward) alive until backward() releases it.
template <std::floating_point T = float>
class Var {
 public:
  using value_type = T;
  using Node = autograd::Node<T>;

  /// An undefined Var.
  Var() = default;
  /// A Var holding `value`; with requires_grad it is a graph leaf whose grad() backward() fills.
  Var(Tensor<T> value, bool requires_grad = false) {  // NOLINT: a tensor is a constant Var
    if (requires_grad)
      *this = leaf(std::move(value), true);
    else
      plain_ = std::move(value);
  }
  /// A graph leaf (always a node, whatever requires_grad says), so that copies share it
  /// and set_requires_grad() is seen by all of them: what Parameter holds.
  static Var leaf(Tensor<T> value, bool requires_grad) {
    auto node = std::allocate_shared<Node>(fec::detail::PoolAllocator<Node>{});
    node->value = std::move(value);
    node->requires_grad = requires_grad;
    return Var(std::move(node));
  }
  /// Wraps an existing node (used by ops).
  explicit Var(std::shared_ptr<Node> node) : node_(std::move(node)) {}

  bool defined() const { return node_ != nullptr || plain_.defined(); }
  const Tensor<T>& value() const {
    if (node_) return node_->value;
    require_defined();
    return plain_;
  }
  /// Mutable access for in-place updates (optimizers, loading weights). Counts as an
  /// in-place write: the value's version is bumped, so a pending backward that saved the
  /// old value refuses to run instead of using the new one.
  Tensor<T>& mutable_value() {
    Tensor<T>& v = node_ ? node_->value : (require_defined(), plain_);
    v.mark_modified();
    return v;
  }
  /// The accumulated gradient; undefined before the first backward() (and for a Var
  /// without a node).
  const Tensor<T>& grad() const {
    require_defined();
    return node_ ? node_->grad : no_grad_tensor();
  }
  Tensor<T>& mutable_grad() { return checked()->grad; }
  bool requires_grad() const { return node_ ? node_->requires_grad : (require_defined(), false); }
  /// Only leaves may change this (a recorded result's flag follows its inputs). Turning it
  /// on for a Var without a node gives this handle a leaf node.
  Var& set_requires_grad(bool on) {
    require_defined();
    if (!node_) {
      if (on) *this = leaf(std::move(plain_), true);
      return *this;
    }
    FEC_CHECK(node_->is_leaf(), ValueError, "Var::set_requires_grad(): only a leaf may change it; "
              "this Var is the result of ", node_->op, "; use detach()");
    node_->requires_grad = on;
    return *this;
  }
  bool is_leaf() const { return node_ ? node_->is_leaf() : (require_defined(), true); }
  const char* op_name() const { return node_ ? node_->op : (require_defined(), "constant"); }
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

  /// Backward from a one-element output (seed 1). The graph is released as it goes, unless
  /// retain_graph: a second backward() through it then throws.
  void backward(bool retain_graph = false) const {
    require_graph("backward()");
    FEC_CHECK(numel() == 1, ShapeError, "Var::backward(): an output of shape ", to_string(shape()),
              " needs an explicit gradient; call backward(grad)");
    autograd::run_backward(*checked(), Tensor<T>::ones(shape()), retain_graph);
  }
  /// Backward with an explicit output gradient of the output's shape.
  void backward(const Tensor<T>& grad_output, bool retain_graph = false) const {
    FEC_CHECK(grad_output.defined(), ValueError, "Var::backward(): the output gradient is undefined");
    require_graph("backward()");
    autograd::run_backward(*checked(), grad_output.clone(), retain_graph);
  }
  /// Drops the accumulated gradient.
  void zero_grad() {
    if (node_) node_->grad = Tensor<T>();
  }
  /// A Var sharing this value, cut from the graph (no node, no gradient).
  Var detach() const { return Var(value(), false); }

  /// The graph node, or null for a Var that holds just a value.
  Node* node() const { return node_.get(); }
  const std::shared_ptr<Node>& node_ptr() const { return node_; }
  /// The node, made on demand for a value-only Var (an op recording this Var as an input).
  std::shared_ptr<Node> node_or_make() const {
    if (node_) return node_;
    return leaf(value(), false).node_;
  }
  /// True when both refer to the same node, or are value-only Vars over the same values.
  bool same_as(const Var& other) const {
    if (node_ || other.node_) return node_ == other.node_;
    return plain_.shares_storage_with(other.plain_) && plain_.data() == other.plain_.data() &&
           plain_.shape() == other.plain_.shape();
  }

 private:
  void require_defined() const { FEC_CHECK(defined(), ValueError, "Var: use of an undefined Var"); }
  void require_graph(const char* call) const {
    require_defined();
    FEC_CHECK(node_ != nullptr, ValueError, call,
              ": the output does not require a gradient (no input requires one, or it was computed under "
              "NoGradGuard)");
  }
  Node* checked() const {
    require_defined();
    FEC_CHECK(node_ != nullptr, ValueError,
              "Var: this Var holds only a value (it was made under NoGradGuard or needs no gradient) and has "
              "no graph node; use set_requires_grad(true) on a leaf first");
    return node_.get();
  }
  static const Tensor<T>& no_grad_tensor() {
    static const Tensor<T> undefined;
    return undefined;
  }
  std::shared_ptr<Node> node_;
  Tensor<T> plain_;  // the value of a Var without a node
};

/// A leaf that requires a gradient (a parameter or a differentiated input).
template <std::floating_point T>
Var<T> param(Tensor<T> value) {
  return Var<T>(std::move(value), true);
}

namespace autograd {

namespace detail {

/// The node of an op result with `inputs` (all defined), or null when nothing is recorded.
template <std::floating_point T, class Inputs, class Get>
std::shared_ptr<Node<T>> make_node(Tensor<T>& value, const char* op, const Inputs& inputs, Get get) {
  if (!is_grad_enabled()) {
    if (auto* obs = active_observer<T>)
      for (const auto& in : inputs) obs->note(get(in).node_ptr());
    return nullptr;
  }
  bool any = false;
  for (const auto& in : inputs) any = any || get(in).requires_grad();
  if (!any) return nullptr;
  auto node = std::allocate_shared<Node<T>>(fec::detail::PoolAllocator<Node<T>>{});
  node->value = std::move(value);
  node->op = op;
  node->leaf = false;
  node->requires_grad = true;
  node->output_version = node->value.version();
  node->inputs.reserve(inputs.size());
  for (const auto& in : inputs) {
    const Var<T>& v = get(in);
    node->inputs.push_back({v.node_or_make(), v.value().version()});
  }
  return node;
}

}  // namespace detail

/// The result of an op with inputs `inputs`: records a node with rule `rule` when
/// gradients are on and some input requires one; otherwise a value-only Var (no node, no
/// closure, nothing allocated beyond the value).
template <std::floating_point T, class Rule>
Var<T> record(Tensor<T> value, const char* op, std::initializer_list<const Var<T>*> inputs, Rule&& rule) {
  for (const Var<T>* v : inputs) (void)v->value();  // every input defined (throws otherwise)
  auto node = detail::make_node(value, op, inputs, [](const Var<T>* v) -> const Var<T>& { return *v; });
  if (!node) return Var<T>(std::move(value));
  node->backward = std::forward<Rule>(rule);
  return Var<T>(std::move(node));
}

/// Same for an op with a run-time number of inputs (concat, stack).
template <std::floating_point T, class Rule>
Var<T> record(Tensor<T> value, const char* op, std::span<const Var<T>> inputs, Rule&& rule) {
  for (const Var<T>& v : inputs) (void)v.value();
  auto node = detail::make_node(value, op, inputs, [](const Var<T>& v) -> const Var<T>& { return v; });
  if (!node) return Var<T>(std::move(value));
  node->backward = std::forward<Rule>(rule);
  return Var<T>(std::move(node));
}
template <std::floating_point T, class Rule>
Var<T> record(Tensor<T> value, const char* op, const std::vector<Var<T>>& inputs, Rule&& rule) {
  return record(std::move(value), op, std::span<const Var<T>>(inputs), std::forward<Rule>(rule));
}

namespace detail {

/// RAII: makes `c` the active capture and restores the previous one (captures nest).
template <std::floating_point T>
class CaptureScope {
 public:
  explicit CaptureScope(Capture<T>* c) : previous_(active_capture<T>) { active_capture<T> = c; }
  ~CaptureScope() { active_capture<T> = previous_; }
  CaptureScope(const CaptureScope&) = delete;
  CaptureScope& operator=(const CaptureScope&) = delete;

 private:
  Capture<T>* previous_;
};

template <std::floating_point T>
std::vector<Tensor<T>> grad_impl(const Var<T>& output, const std::vector<Var<T>>& wrt, Tensor<T> grad_output,
                                 bool retain_graph, bool stop_at_wrt) {
  if (!grad_output.defined()) {
    FEC_CHECK(output.numel() == 1, ShapeError, "grad(): an output of shape ", to_string(output.shape()),
              " needs an explicit grad_output");
    grad_output = Tensor<T>::ones(output.shape());
  }
  for (const auto& v : wrt)
    FEC_CHECK(v.requires_grad(), ValueError, "grad(): every Var in wrt must require a gradient");
  FEC_CHECK(output.requires_grad(), ValueError,
            "grad(): the output does not require a gradient (no input requires one, or it was computed under "
            "NoGradGuard)");
  Capture<T> capture;
  capture.stop_at_captured = stop_at_wrt;
  for (const auto& v : wrt) capture.grads.emplace(v.node(), Tensor<T>());
  {
    CaptureScope<T> scope(&capture);
    run_backward(*output.node(), std::move(grad_output), retain_graph);
  }
  std::vector<Tensor<T>> out;
  out.reserve(wrt.size());
  for (const auto& v : wrt) {  // a handle copy, not a move: a Var may appear twice in wrt
    const Tensor<T>& g = capture.grads[v.node()];
    out.push_back(g.defined() ? g : Tensor<T>::zeros(v.shape()));
  }
  return out;
}

}  // namespace detail

/// Gradients of `output` (one element, or with `grad_output`) with respect to `wrt`,
/// returned in order; no .grad is modified. A Var the output does not depend on gets a
/// zero gradient. The graph is released unless retain_graph. Calls nest: a grad() inside
/// a backward rule (or a checkpointed block) restores the outer one's capture.
template <std::floating_point T>
std::vector<Tensor<T>> grad(const Var<T>& output, const std::vector<Var<T>>& wrt,
                            Tensor<T> grad_output = Tensor<T>(), bool retain_graph = false) {
  return detail::grad_impl(output, wrt, std::move(grad_output), retain_graph, false);
}

}  // namespace autograd

using autograd::grad;

}  // namespace fec

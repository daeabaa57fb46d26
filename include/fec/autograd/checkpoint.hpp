// fec/autograd/checkpoint.hpp: activation checkpointing. checkpoint(fn, inputs...) runs a
// block without keeping its intermediate values and runs it again inside backward to get
// its gradients (torch.utils.checkpoint, the re-entrant form): memory for compute.
//
// The block's forward runs under NoGradGuard while an observer notes every value it reads
// that requires a gradient — its inputs, the parameters it uses and anything it captured —
// so one graph node stands for the whole block with exactly those as its inputs. In backward
// the block is recomputed with gradients on, and a nested grad() that stops at those nodes
// sends their gradients on through the checkpoint node. The gradients equal the plain ones
// bitwise (the same kernels run on the same values; tests/autograd/checkpoint_test.cpp).
//
// `fn` must compute the same thing both times: no dependence on state it changes, and no
// random draws (a Dropout inside would draw a different mask in the recompute).
#pragma once

#include <utility>
#include <vector>

#include "fec/autograd/var.hpp"

namespace fec {

namespace autograd::detail {

template <std::floating_point T>
class ObserverScope {
 public:
  explicit ObserverScope(LeafObserver<T>* o) : previous_(active_observer<T>) { active_observer<T> = o; }
  ~ObserverScope() { active_observer<T> = previous_; }
  ObserverScope(const ObserverScope&) = delete;
  ObserverScope& operator=(const ObserverScope&) = delete;

 private:
  LeafObserver<T>* previous_;
};

/// checkpoint() over a block taking its inputs as a vector.
template <std::floating_point T, class F>
Var<T> checkpoint_vector(F fn, const std::vector<Var<T>>& inputs) {
  for (const auto& v : inputs) (void)v.value();  // defined (throws otherwise)
  if (!is_grad_enabled()) return fn(inputs);
  LeafObserver<T> observer;
  for (const auto& v : inputs) observer.note(v.node_ptr());
  Var<T> out;
  {
    ObserverScope<T> scope(&observer);
    NoGradGuard no_grad;
    out = fn(inputs);
  }
  FEC_CHECK(out.defined(), ValueError, "checkpoint(): the block returned an undefined Var");
  if (observer.nodes.empty()) return out;  // nothing inside needs a gradient

  auto node = std::allocate_shared<Node<T>>(fec::detail::PoolAllocator<Node<T>>{});
  node->value = out.value();
  node->op = "checkpoint";
  node->leaf = false;
  node->requires_grad = true;
  node->output_version = node->value.version();
  for (const auto& n : observer.nodes) node->inputs.push_back({n, n->value.version()});
  // For each explicit input: the edge that carries it (or -1), and its value when it needs
  // no gradient (data: it has no graph to pin).
  std::vector<int> edge_of(inputs.size(), -1);
  std::vector<Tensor<T>> constant(inputs.size());
  for (std::size_t i = 0; i < inputs.size(); ++i) {
    if (inputs[i].requires_grad()) {
      for (std::size_t k = 0; k < observer.nodes.size(); ++k)
        if (observer.nodes[k].get() == inputs[i].node()) edge_of[i] = static_cast<int>(k);
    } else {
      constant[i] = inputs[i].value();
    }
  }
  node->backward = [fn, edge_of = std::move(edge_of), constant = std::move(constant)](Node<T>& n) {
    std::vector<Var<T>> stand_in(edge_of.size());
    for (std::size_t i = 0; i < edge_of.size(); ++i)
      stand_in[i] = edge_of[i] >= 0 ? Var<T>::leaf(n.input_value(static_cast<std::size_t>(edge_of[i])), true)
                                    : Var<T>(constant[i]);
    for (std::size_t k = 0; k < n.num_inputs(); ++k) (void)n.input_value(k);  // unchanged since the forward
    EnableGradGuard grad_on;
    const Var<T> again = fn(stand_in);
    FEC_CHECK(again.defined() && again.shape() == n.value.shape(), ValueError,
              "checkpoint(): the block's recompute returned a different shape than its forward ",
              to_string(n.value.shape()), "; the block must compute the same thing both times");
    if (!again.requires_grad()) return;  // the recompute reached nothing that needs a gradient
    // Gradients for every outer node (the block may read an input directly too) and for
    // the stand-ins; the nested grad() stops at the outer nodes.
    std::vector<Var<T>> wrt;
    for (std::size_t k = 0; k < n.num_inputs(); ++k) wrt.emplace_back(n.inputs[k].node);
    for (std::size_t i = 0; i < edge_of.size(); ++i)
      if (edge_of[i] >= 0) wrt.push_back(stand_in[i]);
    std::vector<Tensor<T>> g = grad_impl(again, wrt, n.grad, false, true);
    std::size_t next = n.num_inputs();
    for (std::size_t i = 0; i < edge_of.size(); ++i)
      if (edge_of[i] >= 0) kernels::add_inplace(g[static_cast<std::size_t>(edge_of[i])], g[next++]);
    for (std::size_t k = 0; k < n.num_inputs(); ++k) accumulate(n.input(k), std::move(g[k]));
  };
  return Var<T>(std::move(node));
}

}  // namespace autograd::detail

/// Runs `fn(inputs...)` (Vars in, one Var out) without keeping its intermediate values, and
/// recomputes it in backward. Parameters and other values `fn` uses get their gradients
/// too. Under NoGradGuard it is just fn(inputs...).
template <class F, std::floating_point T, class... Rest>
Var<T> checkpoint(F fn, const Var<T>& first, const Rest&... rest) {
  static_assert((std::is_same_v<Rest, Var<T>> && ...), "checkpoint(): every input must be a Var of one type");
  std::vector<Var<T>> inputs{first, rest...};
  auto call = [fn = std::move(fn)](const std::vector<Var<T>>& v) -> Var<T> {
    return [&]<std::size_t... I>(std::index_sequence<I...>) {
      return Var<T>(fn(v[I]...));
    }(std::index_sequence_for<Var<T>, Rest...>{});
  };
  return autograd::detail::checkpoint_vector<T>(std::move(call), inputs);
}

}  // namespace fec

// tests/ops/op_table.hpp: the one table of op test cases (DESIGN.md, "one table of op
// test cases driving correctness, gradient checks"). Each row names the op it covers, its
// input shapes, the domain each input is drawn from (positive for log/sqrt, away from the
// kinks of abs/relu/clamp, well-separated values for max) and the function under test.
// gradcheck_test.cpp runs the shared finite-difference checker on every row;
// torch_parity_test.cpp runs the same rows on PyTorch's inputs and compares values and
// gradients with the checked-in fixture (tests/data/ops/torch_golden.json).
#pragma once

#include <cmath>
#include <cstdint>
#include <functional>
#include <ostream>
#include <string>
#include <vector>

#include "support/gradcheck.hpp"

namespace fec::testing {

/// Draws an input tensor of a given shape.
using Sampler = std::function<Tensor<double>(const Shape&, Generator&)>;

/// The set an input is drawn from; `name` matches the Python fixture script's domains.
struct Domain {
  std::string name;
  Sampler sample;
};

/// Standard normal values.
inline Domain real_domain() {
  return {"real", [](const Shape& s, Generator& g) { return randn<double>(s, g); }};
}
/// Uniform in [0.5, 2): log, sqrt, divisors, variances, non-integer powers.
inline Domain positive_domain() {
  return {"positive", [](const Shape& s, Generator& g) { return rand_uniform<double>(s, g, 0.5, 2.0); }};
}
/// Uniform in [0.05, 0.95): probabilities and soft binary targets.
inline Domain unit_domain() {
  return {"unit", [](const Shape& s, Generator& g) { return rand_uniform<double>(s, g, 0.05, 0.95); }};
}
/// Uniform in [-2, 2) but at least 0.1 from every kink (abs, relu, clamp bounds), so a
/// central difference of width 2e-6 never straddles one.
inline Domain away_from(std::vector<double> kinks) {
  return {"away", [kinks](const Shape& s, Generator& g) {
            Tensor<double> t = Tensor<double>::empty(s);
            for (auto& v : t.span()) {
              bool near = true;
              while (near) {
                v = g.uniform(-2.0, 2.0);
                near = false;
                for (double k : kinks) near = near || std::abs(v - k) < 0.1;
              }
            }
            return t;
          }};
}
/// A shuffled grid with spacing 0.1 plus jitter below 0.02: no ties, so max is smooth.
inline Domain distinct_domain() {
  return {"distinct", [](const Shape& s, Generator& g) {
            Tensor<double> t = Tensor<double>::empty(s);
            const auto perm = g.permutation(t.numel());
            for (index_t i = 0; i < t.numel(); ++i)
              t[i] = 0.1 * static_cast<double>(perm[i] - t.numel() / 2) + g.uniform(-0.02, 0.02);
            return t;
          }};
}

/// Integers -1, 0 and 1: many exact ties between two inputs (maximum/minimum's half-and-half
/// rule, which a central difference at a tie also gives).
inline Domain grid_domain() {
  return {"grid", [](const Shape& s, Generator& g) {
            Tensor<double> t = Tensor<double>::empty(s);
            for (auto& v : t.span()) v = static_cast<double>(g.integer(-1, 1));
            return t;
          }};
}

struct OpArg {
  Shape shape;
  Domain domain;
};

struct OpCase {
  std::string name;  // unique; letters, digits and '_' (a GoogleTest parameter name)
  std::string op;    // the op the row covers, as named in required_ops()
  std::vector<OpArg> args;
  GradFn fn;
  GradCheckOptions options{};
};

/// GoogleTest prints a row by its name (not as raw bytes).
inline void PrintTo(const OpCase& c, std::ostream* os) { *os << c.name; }

/// The ops issues 2 and 9 require a gradient check for; every one needs a row.
inline const std::vector<std::string>& required_ops() {
  static const std::vector<std::string> ops{
      "add", "sub", "mul", "div", "neg", "exp", "log", "sqrt", "pow", "abs", "clamp", "tanh",
      "sigmoid", "relu", "leaky_relu", "gelu", "silu", "mish", "softmax", "log_softmax", "sum",
      "mean", "var", "max", "matmul", "linear", "reshape", "permute", "concat", "slice",
      "index_select", "mse_loss", "smooth_l1_loss", "binary_cross_entropy_with_logits",
      "gaussian_nll_loss", "elu", "sin", "cos", "minimum", "maximum", "where", "logsumexp", "chunk", "split",
      "repeat", "stack"};
  return ops;
}

/// FNV-1a-64 of the row name: each row's inputs come from its own seed, so adding a row
/// does not change the inputs of the others.
inline std::uint64_t case_seed(const std::string& name) {
  std::uint64_t h = 0xcbf29ce484222325ULL;
  for (unsigned char c : name) h = (h ^ c) * 0x100000001b3ULL;
  return h;
}

/// The row's inputs, drawn from its domains with the row's own seed.
inline std::vector<Tensor<double>> sample_inputs(const OpCase& c) {
  Generator gen(case_seed(c.name));
  std::vector<Tensor<double>> xs;
  for (const auto& a : c.args) xs.push_back(a.domain.sample(a.shape, gen));
  return xs;
}

namespace detail {

using Xs = std::vector<Var<double>>;

inline std::vector<OpCase> build_op_cases() {
  const Domain R = real_domain(), P = positive_domain(), U = unit_domain(), D = distinct_domain();
  const Domain NZ = away_from({0.0}), G = grid_domain();
  std::vector<OpCase> t;
  auto row = [&t](std::string name, std::string op, std::vector<OpArg> args, GradFn fn,
                  GradCheckOptions opt = {}) {
    t.push_back({std::move(name), std::move(op), std::move(args), std::move(fn), opt});
  };

  // Arithmetic, with every broadcasting pattern the issue names.
  row("add_same", "add", {{{2, 3}, R}, {{2, 3}, R}}, [](const Xs& x) { return x[0] + x[1]; });
  row("add_bcast_2x3_3", "add", {{{2, 3}, R}, {{3}, R}}, [](const Xs& x) { return add(x[0], x[1]); });
  row("add_bcast_scalar", "add", {{{2, 3}, R}, {{}, R}}, [](const Xs& x) { return add(x[0], x[1]); });
  row("add_bcast_4x1x3_2x1", "add", {{{4, 1, 3}, R}, {{2, 1}, R}}, [](const Xs& x) { return add(x[0], x[1]); });
  row("sub_bcast_2x3_2x1", "sub", {{{2, 3}, R}, {{2, 1}, R}}, [](const Xs& x) { return x[0] - x[1]; });
  row("sub_bcast_scalar_lhs", "sub", {{{}, R}, {{2, 3}, R}}, [](const Xs& x) { return sub(x[0], x[1]); });
  row("mul_same", "mul", {{{3, 4}, R}, {{3, 4}, R}}, [](const Xs& x) { return x[0] * x[1]; });
  row("mul_bcast_4x1x3_2x1", "mul", {{{4, 1, 3}, R}, {{2, 1}, R}}, [](const Xs& x) { return mul(x[0], x[1]); });
  row("mul_bcast_scalar", "mul", {{{}, R}, {{2, 3}, R}}, [](const Xs& x) { return mul(x[0], x[1]); });
  row("div_same", "div", {{{2, 3}, R}, {{2, 3}, P}}, [](const Xs& x) { return x[0] / x[1]; });
  row("div_bcast_2x3_3", "div", {{{2, 3}, R}, {{3}, P}}, [](const Xs& x) { return div(x[0], x[1]); });
  row("div_bcast_4x1x3_2x1", "div", {{{4, 1, 3}, R}, {{2, 1}, P}}, [](const Xs& x) { return div(x[0], x[1]); });
  row("div_bcast_scalar_den", "div", {{{2, 3}, R}, {{}, P}}, [](const Xs& x) { return div(x[0], x[1]); });
  row("neg", "neg", {{{2, 3}, R}}, [](const Xs& x) { return -x[0]; });
  row("pow_scalar_2_5", "pow", {{{2, 3}, P}}, [](const Xs& x) { return pow(x[0], 2.5); });
  row("pow_scalar_3_real", "pow", {{{2, 3}, R}}, [](const Xs& x) { return pow(x[0], 3.0); });
  row("pow_tensor_bcast", "pow", {{{2, 3}, P}, {{3}, R}}, [](const Xs& x) { return pow(x[0], x[1]); });
  row("scalar_forms", "scalar_forms", {{{2, 3}, P}},
      [](const Xs& x) { return ((2.0 - x[0]) * 3.0 + 1.5) / 2.0 + 1.0 / x[0] - (x[0] - 0.5); });

  // Pointwise functions and activations.
  row("exp", "exp", {{{3, 4}, R}}, [](const Xs& x) { return exp(x[0]); });
  row("log", "log", {{{3, 4}, P}}, [](const Xs& x) { return log(x[0]); });
  row("sqrt", "sqrt", {{{3, 4}, P}}, [](const Xs& x) { return sqrt(x[0]); });
  row("square", "square", {{{3, 4}, R}}, [](const Xs& x) { return square(x[0]); });
  row("abs", "abs", {{{3, 4}, NZ}}, [](const Xs& x) { return abs(x[0]); });
  row("clamp", "clamp", {{{4, 5}, away_from({-0.5, 0.7})}}, [](const Xs& x) { return clamp(x[0], -0.5, 0.7); });
  row("tanh", "tanh", {{{3, 4}, R}}, [](const Xs& x) { return tanh(x[0]); });
  row("sigmoid", "sigmoid", {{{3, 4}, R}}, [](const Xs& x) { return sigmoid(x[0]); });
  row("relu", "relu", {{{3, 4}, NZ}}, [](const Xs& x) { return relu(x[0]); });
  row("leaky_relu", "leaky_relu", {{{3, 4}, NZ}}, [](const Xs& x) { return leaky_relu(x[0], 0.2); });
  row("leaky_relu_default", "leaky_relu", {{{3, 4}, NZ}}, [](const Xs& x) { return leaky_relu(x[0]); });
  row("softplus", "softplus", {{{3, 4}, R}}, [](const Xs& x) { return softplus(x[0]); });
  row("silu", "silu", {{{3, 4}, R}}, [](const Xs& x) { return silu(x[0]); });
  row("mish", "mish", {{{3, 4}, R}}, [](const Xs& x) { return mish(x[0]); });
  row("gelu_exact", "gelu", {{{3, 4}, R}}, [](const Xs& x) { return gelu(x[0]); });
  row("gelu_tanh", "gelu", {{{3, 4}, R}},
      [](const Xs& x) { return gelu(x[0], GeluApproximation::tanh); });

  // Softmax families: last dim, a middle dim (inner stride > 1), negative dims.
  row("softmax_last", "softmax", {{{3, 4}, R}}, [](const Xs& x) { return softmax(x[0], 1); });
  row("softmax_dim0_3d", "softmax", {{{2, 3, 4}, R}}, [](const Xs& x) { return softmax(x[0], 0); });
  row("softmax_neg2", "softmax", {{{2, 3, 4}, R}}, [](const Xs& x) { return softmax(x[0], -2); });
  row("log_softmax_last", "log_softmax", {{{3, 4}, R}}, [](const Xs& x) { return log_softmax(x[0], -1); });
  row("log_softmax_dim1_3d", "log_softmax", {{{2, 3, 4}, R}}, [](const Xs& x) { return log_softmax(x[0], 1); });

  // Reductions: all, several dims with keepdim, negative dims.
  row("sum_all", "sum", {{{2, 3, 4}, R}}, [](const Xs& x) { return sum(x[0]); });
  row("sum_dims_0_2_keepdim", "sum", {{{2, 3, 4}, R}}, [](const Xs& x) { return sum(x[0], {0, 2}, true); });
  row("sum_neg1", "sum", {{{2, 3, 4}, R}}, [](const Xs& x) { return sum(x[0], {-1}); });
  row("mean_all", "mean", {{{2, 3, 4}, R}}, [](const Xs& x) { return mean(x[0]); });
  row("mean_dim1_keepdim", "mean", {{{2, 3, 4}, R}}, [](const Xs& x) { return mean(x[0], {1}, true); });
  row("mean_neg1_neg3", "mean", {{{2, 3, 4}, R}}, [](const Xs& x) { return mean(x[0], {-1, -3}); });
  row("var_all", "var", {{{3, 4}, R}}, [](const Xs& x) { return var(x[0]); });
  row("var_dim1", "var", {{{2, 3, 4}, R}}, [](const Xs& x) { return var(x[0], {1}); });
  row("var_dims_0_neg1_pop_keepdim", "var", {{{2, 3, 4}, R}},
      [](const Xs& x) { return var(x[0], {0, -1}, 0, true); });
  row("max_dim1", "max", {{{3, 4}, D}}, [](const Xs& x) { return max(x[0], 1); });
  row("max_dim0_keepdim", "max", {{{3, 4, 2}, D}}, [](const Xs& x) { return max(x[0], 0, true); });
  row("max_neg1", "max", {{{2, 3, 4}, D}}, [](const Xs& x) { return max(x[0], -1); });
  row("max_all", "max", {{{3, 4}, D}}, [](const Xs& x) { return max(x[0]); });

  // matmul: 2-D, batched, broadcast batch, the folded [B, M, K] x [K, N] path, 1-D forms.
  row("matmul_2d", "matmul", {{{3, 4}, R}, {{4, 5}, R}}, [](const Xs& x) { return matmul(x[0], x[1]); });
  row("matmul_batched", "matmul", {{{2, 3, 4}, R}, {{2, 4, 5}, R}}, [](const Xs& x) { return matmul(x[0], x[1]); });
  row("matmul_bcast_batch", "matmul", {{{2, 1, 3, 4}, R}, {{3, 4, 2}, R}},
      [](const Xs& x) { return matmul(x[0], x[1]); });
  row("matmul_batched_x_2d", "matmul", {{{2, 3, 4}, R}, {{4, 5}, R}}, [](const Xs& x) { return matmul(x[0], x[1]); });
  row("matmul_2d_x_batched", "matmul", {{{3, 4}, R}, {{2, 4, 5}, R}}, [](const Xs& x) { return matmul(x[0], x[1]); });
  row("matmul_1d_1d", "matmul", {{{4}, R}, {{4}, R}}, [](const Xs& x) { return matmul(x[0], x[1]); });
  row("matmul_1d_2d", "matmul", {{{4}, R}, {{4, 5}, R}}, [](const Xs& x) { return matmul(x[0], x[1]); });
  row("matmul_2d_1d", "matmul", {{{3, 4}, R}, {{4}, R}}, [](const Xs& x) { return matmul(x[0], x[1]); });
  row("matmul_1d_3d", "matmul", {{{4}, R}, {{2, 4, 3}, R}}, [](const Xs& x) { return matmul(x[0], x[1]); });
  row("matmul_3d_1d", "matmul", {{{2, 3, 4}, R}, {{4}, R}}, [](const Xs& x) { return matmul(x[0], x[1]); });

  // linear: with and without bias, batched (3-D) and 1-D inputs.
  row("linear_bias", "linear", {{{5, 3}, R}, {{4, 3}, R}, {{4}, R}},
      [](const Xs& x) { return linear(x[0], x[1], x[2]); });
  row("linear_no_bias", "linear", {{{5, 3}, R}, {{4, 3}, R}}, [](const Xs& x) { return linear(x[0], x[1]); });
  row("linear_3d_input", "linear", {{{2, 5, 3}, R}, {{4, 3}, R}, {{4}, R}},
      [](const Xs& x) { return linear(x[0], x[1], x[2]); });
  row("linear_1d_input", "linear", {{{3}, R}, {{4, 3}, R}, {{4}, R}},
      [](const Xs& x) { return linear(x[0], x[1], x[2]); });

  // Layout ops (linear maps; some rows square the result so the gradient also depends on
  // which value landed where).
  row("reshape_infer", "reshape", {{{2, 3, 4}, R}}, [](const Xs& x) { return square(reshape(x[0], {6, -1})); });
  row("flatten_middle", "flatten", {{{2, 3, 4}, R}}, [](const Xs& x) { return flatten(x[0], 1, 2); });
  row("unsqueeze_squeeze", "unsqueeze", {{{2, 3}, R}},
      [](const Xs& x) { return squeeze(square(unsqueeze(x[0], -1)), 2); });
  row("permute_201", "permute", {{{2, 3, 4}, R}}, [](const Xs& x) { return square(permute(x[0], {2, 0, 1})); });
  row("permute_negative_dims", "permute", {{{2, 3, 4}, R}}, [](const Xs& x) { return permute(x[0], {-1, 0, 1}); });
  row("transpose", "transpose", {{{2, 3, 4}, R}}, [](const Xs& x) { return transpose(x[0], 0, 2); });
  row("concat_3_pieces", "concat", {{{2, 1, 3}, R}, {{2, 2, 3}, R}, {{2, 3, 3}, R}},
      [](const Xs& x) { return square(concat(x, 1)); });
  row("concat_dim0_neg", "concat", {{{2, 3}, R}, {{1, 3}, R}},
      [](const Xs& x) { return concat<double>({x[0], x[1]}, -2); });
  row("slice_step2", "slice", {{{3, 7, 2}, R}}, [](const Xs& x) { return square(slice(x[0], 1, 1, 6, 2)); });
  row("slice_negative_bounds", "slice", {{{3, 7}, R}}, [](const Xs& x) { return slice(x[0], -1, -5, -1, 2); });
  row("slice_clipped_end", "slice", {{{5, 2}, R}}, [](const Xs& x) { return slice(x[0], 0, 2, 100); });
  row("select_negative", "select", {{{3, 4}, R}}, [](const Xs& x) { return select(x[0], 1, -2); });
  row("index_select_repeats", "index_select", {{{4, 3}, R}},
      [](const Xs& x) { return square(index_select(x[0], 0, {2, 0, 2, 2})); });
  row("index_select_last_dim", "index_select", {{{2, 3, 4}, R}},
      [](const Xs& x) { return index_select(x[0], -1, {1, 1, 0, 3}); });
  row("stack_dim1", "stack", {{{2, 3}, R}, {{2, 3}, R}}, [](const Xs& x) { return stack(x, 1); });
  row("broadcast_to", "broadcast_to", {{{3, 1}, R}}, [](const Xs& x) { return broadcast_to(x[0], {2, 3, 4}); });

  // Losses: each reduction, smooth_l1's beta, bce's pos_weight, gaussian_nll's full term
  // and shared (per-row) variance in both of torch's spellings, [N, 1] and [N].
  row("mse_mean", "mse_loss", {{{4, 3}, R}, {{4, 3}, R}}, [](const Xs& x) { return mse_loss(x[0], x[1]); });
  row("mse_sum", "mse_loss", {{{4, 3}, R}, {{4, 3}, R}},
      [](const Xs& x) { return mse_loss(x[0], x[1], Reduction::sum); });
  row("mse_none", "mse_loss", {{{4, 3}, R}, {{4, 3}, R}},
      [](const Xs& x) { return mse_loss(x[0], x[1], Reduction::none); });
  row("smooth_l1_mean", "smooth_l1_loss", {{{4, 3}, R}, {{4, 3}, R}},
      [](const Xs& x) { return smooth_l1_loss(x[0], x[1]); });
  row("smooth_l1_beta_0_5_sum", "smooth_l1_loss", {{{4, 3}, R}, {{4, 3}, R}},
      [](const Xs& x) { return smooth_l1_loss(x[0], x[1], Reduction::sum, 0.5); });
  row("smooth_l1_beta_2_none", "smooth_l1_loss", {{{4, 3}, R}, {{4, 3}, R}},
      [](const Xs& x) { return smooth_l1_loss(x[0], x[1], Reduction::none, 2.0); });
  row("bce_logits_mean", "binary_cross_entropy_with_logits", {{{4, 3}, R}, {{4, 3}, U}},
      [](const Xs& x) { return binary_cross_entropy_with_logits(x[0], x[1]); });
  row("bce_logits_pos_weight", "binary_cross_entropy_with_logits", {{{4, 3}, R}, {{4, 3}, U}, {{3}, P}},
      [](const Xs& x) { return binary_cross_entropy_with_logits(x[0], x[1], Reduction::mean, &x[2]); });
  row("bce_logits_none", "binary_cross_entropy_with_logits", {{{4, 3}, R}, {{4, 3}, U}},
      [](const Xs& x) { return binary_cross_entropy_with_logits(x[0], x[1], Reduction::none); });
  row("gaussian_nll_mean", "gaussian_nll_loss", {{{4, 3}, R}, {{4, 3}, R}, {{4, 3}, P}},
      [](const Xs& x) { return gaussian_nll_loss(x[0], x[1], x[2]); });
  row("gaussian_nll_full_sum", "gaussian_nll_loss", {{{4, 3}, R}, {{4, 3}, R}, {{4, 3}, P}},
      [](const Xs& x) { return gaussian_nll_loss(x[0], x[1], x[2], true, 1e-6, Reduction::sum); });
  row("gaussian_nll_row_var_4x1", "gaussian_nll_loss", {{{4, 3}, R}, {{4, 3}, R}, {{4, 1}, P}},
      [](const Xs& x) { return gaussian_nll_loss(x[0], x[1], x[2], true); });
  row("gaussian_nll_row_var_4", "gaussian_nll_loss", {{{4, 3}, R}, {{4, 3}, R}, {{4}, P}},
      [](const Xs& x) { return gaussian_nll_loss(x[0], x[1], x[2], false, 1e-6, Reduction::none); });

  // Issue 9's element-wise ops. minimum/maximum: distinct values, broadcasting, and exact
  // ties (grid values), where torch splits the gradient half and half. where: the
  // condition is x[0] > 0 (a constant; its row input gets no gradient).
  row("elu", "elu", {{{3, 4}, NZ}}, [](const Xs& x) { return elu(x[0]); });
  row("elu_alpha_0_5", "elu", {{{3, 4}, NZ}}, [](const Xs& x) { return elu(x[0], 0.5); });
  row("sin", "sin", {{{3, 4}, R}}, [](const Xs& x) { return sin(x[0]); });
  row("cos", "cos", {{{3, 4}, R}}, [](const Xs& x) { return cos(x[0]); });
  row("maximum_same", "maximum", {{{3, 4}, D}, {{3, 4}, D}}, [](const Xs& x) { return maximum(x[0], x[1]); });
  row("maximum_bcast_2x3_3", "maximum", {{{2, 3}, D}, {{3}, D}}, [](const Xs& x) { return maximum(x[0], x[1]); });
  row("maximum_ties", "maximum", {{{4, 3}, G}, {{4, 3}, G}}, [](const Xs& x) { return maximum(x[0], x[1]); });
  row("maximum_ties_bcast", "maximum", {{{4, 3}, G}, {{3}, G}}, [](const Xs& x) { return maximum(x[0], x[1]); });
  row("minimum_bcast_4x1x3_2x1", "minimum", {{{4, 1, 3}, D}, {{2, 1}, D}},
      [](const Xs& x) { return minimum(x[0], x[1]); });
  row("minimum_ties", "minimum", {{{4, 3}, G}, {{4, 3}, G}}, [](const Xs& x) { return minimum(x[0], x[1]); });
  row("where_same", "where", {{{3, 4}, NZ}, {{3, 4}, R}, {{3, 4}, R}}, [](const Xs& x) {
    return where(map(x[0].value(), [](double v) { return v > 0 ? 1.0 : 0.0; }), x[1], x[2]);
  });
  row("where_bcast", "where", {{{2, 1, 3}, NZ}, {{4, 3}, R}, {{2, 1, 1}, R}}, [](const Xs& x) {
    return where(map(x[0].value(), [](double v) { return v > 0 ? 1.0 : 0.0; }), x[1], x[2]);
  });
  row("logsumexp_last", "logsumexp", {{{3, 5}, R}}, [](const Xs& x) { return logsumexp(x[0], -1); });
  row("logsumexp_dim0_keepdim", "logsumexp", {{{3, 4, 2}, R}}, [](const Xs& x) { return logsumexp(x[0], 0, true); });
  row("logsumexp_middle", "logsumexp", {{{2, 3, 4}, R}}, [](const Xs& x) { return logsumexp(x[0], 1); });
  row("logsumexp_large", "logsumexp", {{{2, 6}, R}},  // exp(500) overflows double without the shift
      [](const Xs& x) { return logsumexp(x[0] * 10.0 + 800.0, 1); });

  // Issue 9's tensor manipulation: pieces recombined with different functions, so each
  // piece's gradient must land in its own place.
  row("chunk_uneven", "chunk", {{{2, 7, 2}, R}}, [](const Xs& x) {
    const auto p = chunk(x[0], 3, 1);  // sizes 3, 3, 1
    return concat({square(p[0]), p[1] * 2.0, exp(p[2])}, 1);
  });
  row("chunk_fewer_pieces", "chunk", {{{5, 2}, R}}, [](const Xs& x) {
    const auto p = chunk(x[0], 4);  // sizes 2, 2, 1: three pieces
    return concat({p[2], p[0] * 3.0, square(p[1])}, 0);
  });
  row("split_sizes_last_dim", "split", {{{2, 6}, R}}, [](const Xs& x) {
    const auto p = split(x[0], {1, 3, 2}, -1);
    return concat({p[2], square(p[0]), p[1] * -1.5}, 1);
  });
  row("split_size_2_dim0", "split", {{{5, 3}, R}}, [](const Xs& x) {
    const auto p = split(x[0], 2);  // sizes 2, 2, 1
    return concat({p[1] * 2.0, p[2], square(p[0])}, 0);
  });
  row("repeat_more_dims", "repeat", {{{2, 3}, R}}, [](const Xs& x) { return square(repeat(x[0], {2, 1, 2})); });
  row("repeat_same_rank", "repeat", {{{3, 1, 2}, R}}, [](const Xs& x) { return repeat(x[0], {1, 4, 1}) * x[0]; });
  row("stack_init_list_repeated", "stack", {{{2, 3}, R}, {{2, 3}, R}},
      [](const Xs& x) { return square(stack({x[0], x[1], x[0]}, -1)); });

  return t;
}

}  // namespace detail

/// Every row, built once.
inline const std::vector<OpCase>& op_cases() {
  static const std::vector<OpCase> cases = detail::build_op_cases();
  return cases;
}

/// The row called `name`, or nullptr.
inline const OpCase* find_op_case(const std::string& name) {
  for (const auto& c : op_cases())
    if (c.name == name) return &c;
  return nullptr;
}

}  // namespace fec::testing

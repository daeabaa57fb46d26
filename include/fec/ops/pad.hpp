// fec/ops/pad.hpp: differentiable padding with torch.nn.functional.pad's semantics.
// Amounts are listed last dimension first, (left, right) per dimension:
// {left, right, top, bottom, front, back}, each side on its own (asymmetric amounts).
// - constant: fill `value` (0 by default) on any number of trailing dimensions; negative
//   amounts crop, as torch.
// - reflect: mirror without repeating the edge (amount < size); replicate: repeat the edge;
//   circular: wrap around (amount <= size). These pad 1, 2 or 3 trailing dimensions of a
//   (C, spatial...) or (N, C, spatial...) input, as torch allows. Negative amounts: reflect
//   and replicate read the original tensor at the shifted positions, circular crops first
//   and then wraps the cropped tensor, as torch 1.13 does.
// The padding is a per-dimension source map (kernels/pad.hpp); backward adds each output
// gradient onto the element it was read from.
#pragma once

#include <initializer_list>
#include <memory>
#include <optional>
#include <span>
#include <string>

#include "fec/kernels/pad.hpp"
#include "fec/ops/detail.hpp"

namespace fec {

/// torch.nn.functional.pad's modes.
enum class PadMode { constant, reflect, replicate, circular };

inline const char* to_string(PadMode m) {
  switch (m) {
    case PadMode::constant: return "constant";
    case PadMode::reflect: return "reflect";
    case PadMode::replicate: return "replicate";
    case PadMode::circular: return "circular";
  }
  return "?";
}

namespace ops::detail {

inline std::string pads_string(std::span<const index_t> pads) {
  std::string s = "(";
  for (std::size_t i = 0; i < pads.size(); ++i) s += (i ? ", " : "") + std::to_string(pads[i]);
  return s + ")";
}

/// The source map of one dimension of size n padded by (l, r) in `mode`; checks torch's
/// limits. `dim` and `shape` only name the dimension in errors.
inline std::vector<index_t> pad_source_map(index_t n, index_t l, index_t r, PadMode mode, index_t dim,
                                           const Shape& shape, const char* call) {
  const index_t out = n + l + r;
  FEC_CHECK(out >= 0, ShapeError, call, ": padding (", l, ", ", r, ") leaves dimension ", dim, " of input ",
            to_string(shape), " with ", out, " elements");
  std::vector<index_t> src(static_cast<std::size_t>(out));
  switch (mode) {
    case PadMode::constant:
      for (index_t o = 0; o < out; ++o) src[o] = (o - l >= 0 && o - l < n) ? o - l : -1;
      break;
    case PadMode::reflect:
      FEC_CHECK(l < n && r < n, ValueError, call, ": reflect padding (", l, ", ", r,
                ") must be smaller than the size ", n, " of dimension ", dim, " of input ", to_string(shape));
      FEC_CHECK(out >= 1, ShapeError, call, ": reflect padding (", l, ", ", r, ") leaves dimension ", dim,
                " of input ", to_string(shape), " empty");
      for (index_t o = 0; o < out; ++o) {
        const index_t i = o - l;
        src[o] = i < 0 ? -i : i >= n ? 2 * (n - 1) - i : i;
      }
      break;
    case PadMode::replicate:
      FEC_CHECK(n >= 1 && out >= 1, ShapeError, call, ": replicate padding (", l, ", ", r, ") of dimension ", dim,
                " of input ", to_string(shape), " needs a non-empty input and output");
      for (index_t o = 0; o < out; ++o) src[o] = std::clamp<index_t>(o - l, 0, n - 1);
      break;
    case PadMode::circular: {
      // Crop by the negative amounts, then wrap the cropped tensor by the positive ones.
      const index_t crop = std::max<index_t>(-l, 0), kept = n + std::min<index_t>(l, 0) + std::min<index_t>(r, 0);
      const index_t pl = std::max<index_t>(l, 0), pr = std::max<index_t>(r, 0);
      FEC_CHECK(pl <= kept && pr <= kept, ValueError, call, ": circular padding (", l, ", ", r,
                ") wraps around more than once: dimension ", dim, " of input ", to_string(shape), " keeps ",
                kept, " elements");
      for (index_t o = 0; o < out; ++o) src[o] = crop + ((o - pl) % kept + kept) % kept;
      break;
    }
  }
  return src;
}

/// The plan of pad(x, pads, mode) on a tensor of `shape`, validated as torch does.
inline kernels::PadPlan pad_plan(const Shape& shape, std::span<const index_t> pads, PadMode mode, const char* call) {
  const index_t rank = static_cast<index_t>(shape.size());
  FEC_CHECK(pads.size() % 2 == 0, ValueError, call, ": padding length must be even ((left, right) per dimension, ",
            "last dimension first), got ", pads.size(), " values ", pads_string(pads));
  const index_t k = static_cast<index_t>(pads.size() / 2);
  if (mode == PadMode::constant) {
    FEC_CHECK(k <= rank, ShapeError, call, ": ", pads.size(), " padding values ", pads_string(pads), " pad ", k,
              " dimensions, input ", to_string(shape), " has ", rank);
  } else {
    FEC_CHECK(k >= 1 && k <= 3 && (rank == k + 1 || rank == k + 2), ShapeError, call, ": ", to_string(mode),
              " padding ", pads_string(pads), " pads ", k, " trailing dimensions and needs ",
              k >= 1 && k <= 3 ? "a rank-" + std::to_string(k + 1) + " or rank-" + std::to_string(k + 2) + " input"
                               : std::string("2, 4 or 6 values"),
              ", got input ", to_string(shape));
  }
  kernels::PadPlan p;
  const index_t lead = rank - k;
  for (index_t d = 0; d < lead; ++d) p.planes *= shape[d];
  for (index_t j = 0; j < k; ++j) {
    const index_t d = lead + j;                       // outermost padded dimension first
    const std::size_t at = static_cast<std::size_t>(2 * (rank - 1 - d));  // torch order: last dimension first
    p.in.push_back(shape[d]);
    p.source.push_back(pad_source_map(shape[d], pads[at], pads[at + 1], mode, d, shape, call));
    p.out.push_back(static_cast<index_t>(p.source.back().size()));
  }
  return p;
}

template <std::floating_point T>
Var<T> pad_op(const Var<T>& x, std::span<const index_t> pads, PadMode mode, std::optional<double> value,
              const char* call) {
  FEC_CHECK(mode == PadMode::constant || !value, ValueError, call, ": ", to_string(mode),
            " padding takes no value (only constant padding fills one)");
  const Shape& xs = x.shape();
  auto plan = std::make_shared<const kernels::PadPlan>(pad_plan(xs, pads, mode, call));
  Shape out;
  for (std::size_t d = 0; d < xs.size() - plan->dims(); ++d) out.push_back(xs[d]);
  for (index_t o : plan->out) out.push_back(o);
  Tensor<T> y = Tensor<T>::empty(out);
  if (plan->dims() == 0) {  // nothing to pad: a copy
    std::copy_n(x.value().data(), x.numel(), y.data());
  } else {
    kernels::pad_forward(*plan, x.value().data(), static_cast<T>(value.value_or(0.0)), y.data());
  }
  return autograd::record(std::move(y), "pad", {&x}, [plan](autograd::Node<T>& n) {
    Tensor<T> dx = Tensor<T>::empty(n.input_shape(0));
    if (plan->dims() == 0) std::copy_n(n.grad.data(), n.grad.numel(), dx.data());
    else kernels::pad_backward(*plan, n.grad.data(), dx.data());
    send(n, 0, std::move(dx));
  });
}

}  // namespace ops::detail

/// torch.nn.functional.pad(x, pads, mode, value): pads = {left, right, top, bottom, front,
/// back} (last dimension first; fewer pad fewer dimensions). `value` only with constant.
template <std::floating_point T>
Var<T> pad(const Var<T>& x, std::span<const index_t> pads, PadMode mode = PadMode::constant,
           std::optional<double> value = std::nullopt) {
  return ops::detail::pad_op(x, pads, mode, value, "pad()");
}
template <std::floating_point T>
Var<T> pad(const Var<T>& x, std::initializer_list<index_t> pads, PadMode mode = PadMode::constant,
           std::optional<double> value = std::nullopt) {
  return ops::detail::pad_op(x, std::span<const index_t>(pads.begin(), pads.size()), mode, value, "pad()");
}

}  // namespace fec

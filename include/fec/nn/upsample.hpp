// fec/nn/upsample.hpp: nn::Upsample, torch.nn.Upsample for (N,C,L), (N,C,H,W) and
// (N,C,T,H,W) inputs: a scale factor per spatial dimension
// (`nn::Upsample<float> up({.scale_factor = {1, 2, 2}});` doubles H and W of a video) or an
// output size, mode nearest by default, or nearest_exact / linear / bilinear / trilinear
// with align_corners (torch.nn.functional.interpolate's rules). Stateless; calls
// ops/interpolate.hpp.
#pragma once

#include "fec/nn/module.hpp"
#include "fec/ops/upsample.hpp"

namespace fec::nn {

template <std::floating_point T = float>
class Upsample : public Module {
 public:
  using Options = UpsampleFuncOptions;

  Upsample() = default;
  explicit Upsample(const Options& opt) : options_(opt) {
    FEC_CHECK(opt.size.empty() != opt.scale_factor.empty(), ValueError,
              "Upsample: give exactly one of size and scale_factor");
    for (double s : opt.scale_factor) FEC_CHECK(s > 0, ValueError, "Upsample: scale factors must be > 0, got ", s);
    for (index_t s : opt.size) FEC_CHECK(s >= 1, ValueError, "Upsample: sizes must be >= 1, got ", s);
    FEC_CHECK(ops::detail::is_linear_mode(opt.mode) || !opt.align_corners, ValueError,
              "Upsample: align_corners is only for the linear modes (linear, bilinear, trilinear), got mode ",
              to_string(opt.mode));
  }

  Var<T> forward(const Var<T>& x) const { return ops::detail::interpolate_op(x, options_, "Upsample::forward()"); }
  Var<T> operator()(const Var<T>& x) const { return forward(x); }
  void visit(Visitor<T>&) {}
  const Options& options() const { return options_; }

 private:
  Options options_;
};

}  // namespace fec::nn

// fec/nn/upsample.hpp: nn::Upsample, torch.nn.Upsample(mode="nearest") for (N,C,L),
// (N,C,H,W) and (N,C,T,H,W) inputs, with a scale factor per spatial dimension
// (`nn::Upsample<float> up({.scale_factor = {1, 2, 2}});` doubles H and W of a video) or an
// output size. Stateless; calls ops/upsample.hpp.
#pragma once

#include "fec/nn/module.hpp"
#include "fec/ops/upsample.hpp"

namespace fec::nn {

template <std::floating_point T = float>
class Upsample : public Module {
 public:
  using Options = UpsampleParams;

  Upsample() = default;
  explicit Upsample(const Options& opt) : options_(opt) {
    FEC_CHECK(opt.size.empty() != opt.scale_factor.empty(), ValueError,
              "Upsample: give exactly one of size and scale_factor");
    for (double s : opt.scale_factor) FEC_CHECK(s > 0, ValueError, "Upsample: scale factors must be > 0, got ", s);
    for (index_t s : opt.size) FEC_CHECK(s >= 1, ValueError, "Upsample: sizes must be >= 1, got ", s);
  }

  Var<T> forward(const Var<T>& x) const { return ops::detail::upsample_nearest_op(x, options_, "Upsample::forward()"); }
  Var<T> operator()(const Var<T>& x) const { return forward(x); }
  void visit(Visitor<T>&) {}
  const Options& options() const { return options_; }

 private:
  Options options_;
};

}  // namespace fec::nn

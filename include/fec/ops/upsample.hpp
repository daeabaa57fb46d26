// fec/ops/upsample.hpp: upsample_nearest, torch.nn.functional.interpolate(mode="nearest")
// for (N,C,L), (N,C,H,W) and (N,C,T,H,W): a scale factor per spatial dimension (output =
// floor(in * scale); the video U-Net upsamples NCTHW over H and W with {1, 2, 2}, or over
// T too with {2, 2, 2}) or an explicit output size. A thin front of interpolate()
// (ops/interpolate.hpp), whose parameters it takes: UpsampleFuncOptions is InterpolateFuncOptions.
#pragma once

#include "fec/ops/interpolate.hpp"

namespace fec {

/// nn::Upsample's and upsample_nearest's arguments (torch.nn.Upsample's: size or
/// scale_factor, mode, align_corners, recompute_scale_factor).
using UpsampleFuncOptions = InterpolateFuncOptions;

/// torch.nn.functional.interpolate(x, size or scale_factor, mode="nearest"); p.mode must be
/// nearest (the default); other modes go through interpolate().
template <std::floating_point T>
Var<T> upsample_nearest(const Var<T>& x, const UpsampleFuncOptions& p) {
  FEC_CHECK(p.mode == InterpolateMode::nearest, ValueError, "upsample_nearest(): mode must be nearest, got ",
            to_string(p.mode), "; call interpolate() for the other modes");
  return ops::detail::interpolate_op(x, p, "upsample_nearest()");
}

}  // namespace fec

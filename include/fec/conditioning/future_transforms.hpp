// fec/conditioning/future_transforms.hpp: the temporal perturbations of the evaluation
// protocol, as index maps from a source clip to the T frames the conditioner sees.
//
//   shift (paper Eq. 4):   j_i = clip(i + s, 0, T - 1)          boundary frames repeat
//   distinct window (Eq. 5): j_i = offset + s + i               T distinct frames of a longer
//                            (offset 6 in a 28-frame source)    source; never padded
//   rate warp:             j_i = rint(rate * i)                 half-to-even, as the reference
//   null future:           j_i = 0                              the first frame, T times
//
// The maps are applied to the per-frame embedding sequence (FutureConditioner) or to frames;
// the paper applies shifts before binning, which is what applying them to embeddings does
// without re-encoding (REFERENCES.md section 1).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <string>
#include <variant>
#include <vector>

#include "fec/core/error.hpp"
#include "fec/core/shape.hpp"

namespace fec::conditioning {

using fec::to_string;  // shapes; the overloads below add conditions and transforms

/// Eq. 4: j_i = clip(i + s, 0, T - 1). |s| >= T would leave no frame of the clip's own
/// window, so it is an error.
inline std::vector<index_t> shift_indices(index_t frames, index_t shift) {
  FEC_CHECK(frames > 0, ValueError, "shift_indices(): the clip has no frames (T = ", frames, ")");
  FEC_CHECK(std::abs(shift) < frames, ValueError, "shift_indices(): shift ", shift, " leaves no frames of a ",
            frames, "-frame clip (need |s| < T)");
  std::vector<index_t> j(static_cast<std::size_t>(frames));
  for (index_t i = 0; i < frames; ++i) j[i] = std::clamp<index_t>(i + shift, 0, frames - 1);
  return j;
}

/// Eq. 5: T distinct frames starting at offset + s of a source of `source_frames` frames.
/// The reference uses a 28-frame source, offset 6, T = 16 (s = 0 selects 6..21).
inline std::vector<index_t> window_indices(index_t source_frames, index_t frames, index_t shift,
                                           index_t offset = 6) {
  FEC_CHECK(frames > 0, ValueError, "window_indices(): T must be positive, got ", frames);
  const index_t start = offset + shift;
  FEC_CHECK(start >= 0 && start + frames <= source_frames, ValueError, "window_indices(): a ", frames,
            "-frame window at offset ", offset, " + shift ", shift, " = ", start, " needs source frames [", start,
            ", ", start + frames, "), the source has ", source_frames);
  std::vector<index_t> j(static_cast<std::size_t>(frames));
  for (index_t i = 0; i < frames; ++i) j[i] = start + i;
  return j;
}

/// Source frames a rate warp of T frames needs: rint(rate * (T - 1)) + 1.
inline index_t rate_warp_source_frames(index_t frames, double rate) {
  return static_cast<index_t>(std::nearbyint(rate * static_cast<double>(frames - 1))) + 1;
}

/// j_i = rint(rate * i), i = 0..T-1, ties to even (std::nearbyint in the default rounding
/// mode, like numpy's rint). rate 1 is the identity.
inline std::vector<index_t> rate_warp_indices(index_t source_frames, index_t frames, double rate) {
  FEC_CHECK(frames > 0, ValueError, "rate_warp_indices(): T must be positive, got ", frames);
  FEC_CHECK(std::isfinite(rate) && rate > 0, ValueError, "rate_warp_indices(): rate must be positive, got ", rate);
  const index_t need = rate_warp_source_frames(frames, rate);
  FEC_CHECK(need <= source_frames, ValueError, "rate_warp_indices(): rate ", rate, " over ", frames,
            " frames needs ", need, " source frames, the source has ", source_frames);
  std::vector<index_t> j(static_cast<std::size_t>(frames));
  for (index_t i = 0; i < frames; ++i)
    j[i] = static_cast<index_t>(std::nearbyint(rate * static_cast<double>(i)));
  return j;
}

/// The null future: the first frame repeated T times (a static clip).
inline std::vector<index_t> null_indices(index_t source_frames, index_t frames) {
  FEC_CHECK(source_frames > 0, ValueError, "null_indices(): the source clip is empty");
  FEC_CHECK(frames > 0, ValueError, "null_indices(): T must be positive, got ", frames);
  return std::vector<index_t>(static_cast<std::size_t>(frames), 0);
}

/// One of the transforms, as a value (for evaluation grids and logs).
struct Identity {};
struct Shift {
  index_t s = 0;
};
struct DistinctWindow {
  index_t s = 0;
  index_t offset = 6;
};
struct RateWarp {
  double rate = 1.0;
};
struct NullFuture {};
using FutureTransform = std::variant<Identity, Shift, DistinctWindow, RateWarp, NullFuture>;

/// The indices `t` selects from a source of `source_frames` frames, for a T-frame clip.
/// Identity and Shift act on the first T frames of the source.
inline std::vector<index_t> transform_indices(const FutureTransform& t, index_t source_frames, index_t frames) {
  struct Visitor {
    index_t source, frames;
    std::vector<index_t> operator()(Identity) const {
      FEC_CHECK(source >= frames, ValueError, "transform_indices(): identity needs ", frames,
                " source frames, the source has ", source);
      return shift_indices(frames, 0);
    }
    std::vector<index_t> operator()(Shift s) const {
      FEC_CHECK(source >= frames, ValueError, "transform_indices(): shift needs ", frames,
                " source frames, the source has ", source);
      return shift_indices(frames, s.s);
    }
    std::vector<index_t> operator()(DistinctWindow w) const { return window_indices(source, frames, w.s, w.offset); }
    std::vector<index_t> operator()(RateWarp r) const { return rate_warp_indices(source, frames, r.rate); }
    std::vector<index_t> operator()(NullFuture) const { return null_indices(source, frames); }
  };
  return std::visit(Visitor{source_frames, frames}, t);
}

/// How many source frames `t` reads for a T-frame clip: T for the identity, a shift and the
/// null future; T + 2 * offset for a distinct window (the reference's 28 frames for T = 16,
/// offset 6, so every s in -offset..offset fits); rint(rate * (T - 1)) + 1 for a rate warp.
inline index_t transform_source_frames(const FutureTransform& t, index_t frames) {
  FEC_CHECK(frames >= 1, ValueError, "transform_source_frames(): frames must be >= 1, got ", frames);
  if (const auto* w = std::get_if<DistinctWindow>(&t)) return frames + 2 * w->offset;
  if (const auto* r = std::get_if<RateWarp>(&t)) return rate_warp_source_frames(frames, r->rate);
  return frames;
}

/// "shift(+2)", "window(-4)", "rate(1.25)", "null", "identity" (for result tables).
inline std::string to_string(const FutureTransform& t) {
  struct Visitor {
    std::string operator()(Identity) const { return "identity"; }
    std::string operator()(Shift s) const { return "shift(" + std::string(s.s > 0 ? "+" : "") + std::to_string(s.s) + ")"; }
    std::string operator()(DistinctWindow w) const {
      return "window(" + std::string(w.s > 0 ? "+" : "") + std::to_string(w.s) + ")";
    }
    std::string operator()(RateWarp r) const {
      std::string v = std::to_string(r.rate);
      v.erase(v.find_last_not_of('0') + 1);
      if (!v.empty() && v.back() == '.') v.pop_back();
      return "rate(" + v + ")";
    }
    std::string operator()(NullFuture) const { return "null"; }
  };
  return std::visit(Visitor{}, t);
}

}  // namespace fec::conditioning

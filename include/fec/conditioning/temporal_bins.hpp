// fec/conditioning/temporal_bins.hpp: Pool_B of the paper (Sec. III-B): adaptive average
// pooling of the embedding sequence e_{1:T} into B bins (torch's adaptive_avg_pool1d rule:
// bin b covers [floor(b T / B), ceil((b + 1) T / B)), so any B <= T works), and the
// concatenation [u_1; ...; u_B] that the projection P takes.
#pragma once

#include "fec/ops/pooling.hpp"
#include "fec/ops/shape.hpp"

namespace fec::conditioning {

using fec::to_string;  // shapes; the overloads below add conditions and transforms

/// e [..., T, d_e] -> u [..., B, d_e].
template <std::floating_point T>
Var<T> temporal_bins(const Var<T>& embeddings, index_t bins) {
  FEC_CHECK(embeddings.dim() >= 2, ShapeError, "temporal_bins(): expected embeddings [..., T, d_e], got ",
            to_string(embeddings.shape()));
  const index_t frames = embeddings.size(-2), d = embeddings.size(-1);
  FEC_CHECK(bins > 0, ValueError, "temporal_bins(): the number of bins must be positive, got B = ", bins);
  FEC_CHECK(frames > 0, ValueError, "temporal_bins(): the clip is empty (T = 0)");
  FEC_CHECK(bins <= frames, ValueError, "temporal_bins(): B = ", bins, " bins need at least as many frames, got T = ",
            frames);
  Shape lead(embeddings.shape().begin(), embeddings.shape().end() - 2);
  const Var<T> seq = reshape(transpose(embeddings, -1, -2), {-1, d, frames});  // [N', d_e, T]
  Var<T> u = transpose(adaptive_avg_pool1d(seq, bins), -1, -2);                 // [N', B, d_e]
  Shape out = lead;
  out.push_back(bins);
  out.push_back(d);
  return reshape(u, out);
}

/// e [..., T, d_e] -> [u_1; ...; u_B] as [..., B * d_e] (bin-major), the input of P.
template <std::floating_point T>
Var<T> binned_features(const Var<T>& embeddings, index_t bins) {
  const Var<T> u = temporal_bins(embeddings, bins);
  return flatten(u, -2, -1);
}

}  // namespace fec::conditioning

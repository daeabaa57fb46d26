// fec/conditioning/future_conditioner.hpp: Future-Experience Conditioning (paper Sec. III-B):
//
//   e_{1:T} = E(v_{1:T})            frame-wise encoder (any FrameEncoder)
//   u_{1:B} = Pool_B(e_{1:T})       temporal bins (temporal_bins.hpp)
//   g       = P([u_1; ...; u_B])    projection Linear(B d_e -> d_g), optional LayerNorm
//
// embed() keeps the per-frame embeddings so a temporal perturbation (future_transforms.hpp)
// is applied to the sequence before binning, without encoding the frames again — the
// paper's temporal-shift protocol. Defaults: T = 16, B = 4, d_g = 256. FutureHead is the part
// after the encoder (bins, P, LayerNorm), for models that own the encoder themselves.
#pragma once

#include <optional>

#include "fec/conditioning/future_transforms.hpp"
#include "fec/conditioning/temporal_bins.hpp"
#include "fec/encoders/frame_encoder.hpp"
#include "fec/nn/linear.hpp"
#include "fec/nn/norm.hpp"

namespace fec::conditioning {

using fec::to_string;  // shapes; the overloads below add conditions and transforms

struct FutureConditionerOptions {
  index_t frames = 16;      ///< T: frames of the future clip
  index_t bins = 4;         ///< B: temporal bins
  index_t cond_dim = 256;   ///< d_g: size of g
  bool layer_norm = false;  ///< LayerNorm after the projection (the authors' code uses one)
};

/// The FEC head without the encoder: g = P([Pool_B(e_{1:T})]) (+ LayerNorm) from per-frame
/// embeddings [..., T, d_e]. FutureConditioner is an encoder plus this head; a policy that
/// shares one encoder between its observations and the future (policy::BCPolicy) holds the head
/// alone.
template <std::floating_point T = float>
class FutureHead : public nn::Module {
 public:
  using Options = FutureConditionerOptions;

  FutureHead() = default;
  FutureHead(index_t embedding_dim, const Options& opt, Generator& gen) : options_(opt), embedding_dim_(embedding_dim) {
    FEC_CHECK(opt.bins > 0, ValueError, "FutureConditioner: the number of bins must be positive, got B = ", opt.bins);
    FEC_CHECK(opt.frames >= opt.bins, ValueError, "FutureConditioner: T = ", opt.frames, " frames cannot fill B = ",
              opt.bins, " bins (need B <= T)");
    FEC_CHECK(opt.cond_dim > 0, ValueError, "FutureConditioner: d_g must be positive, got ", opt.cond_dim);
    FEC_CHECK(embedding_dim > 0, ValueError, "FutureConditioner: d_e must be positive, got ", embedding_dim);
    proj_ = nn::Linear<T>({.in = opt.bins * embedding_dim, .out = opt.cond_dim}, gen);
    if (opt.layer_norm) norm_ = nn::LayerNorm<T>(opt.cond_dim);
  }

  /// g from a T-frame embedding sequence [..., T, d_e] (T = options().frames).
  Var<T> forward(const Var<T>& embeddings) const {
    FEC_CHECK(embeddings.dim() >= 2 && embeddings.size(-1) == embedding_dim_, ShapeError,
              "FutureConditioner::condition(): expected embeddings [..., T, ", embedding_dim_, "], got ",
              to_string(embeddings.shape()));
    FEC_CHECK(embeddings.size(-2) == options_.frames, ShapeError, "FutureConditioner::condition(): expected T = ",
              options_.frames, " frames, got ", embeddings.size(-2), " (apply a transform to pick T frames)");
    Var<T> g = proj_(binned_features(embeddings, options_.bins));
    if (options_.layer_norm) g = norm_(g);
    return g;
  }
  Var<T> operator()(const Var<T>& embeddings) const { return forward(embeddings); }

  /// g after a temporal perturbation of a source sequence [..., S, d_e] (S >= what the
  /// transform needs: 28 for the distinct window, rint(rate (T - 1)) + 1 for a rate warp).
  Var<T> forward(const Var<T>& source_embeddings, const FutureTransform& transform) const {
    FEC_CHECK(source_embeddings.dim() >= 2, ShapeError, "FutureConditioner::condition(): expected embeddings [..., S, d_e], got ",
              to_string(source_embeddings.shape()));
    const auto idx = transform_indices(transform, source_embeddings.size(-2), options_.frames);
    return forward(index_select(source_embeddings, -2, idx));
  }

  /// Parameters "proj.*" and, with layer_norm, "norm.*".
  void visit(nn::Visitor<T>& v) {
    v.module("proj", proj_);
    if (options_.layer_norm) v.module("norm", norm_);
  }

  const Options& options() const { return options_; }
  index_t embedding_dim() const { return embedding_dim_; }
  nn::Linear<T>& projection() { return proj_; }

 private:
  Options options_;
  index_t embedding_dim_ = 0;
  nn::Linear<T> proj_;
  nn::LayerNorm<T> norm_;
};

template <class Encoder, std::floating_point T = float>
  requires encoders::FrameEncoder<Encoder, T>
class FutureConditioner : public nn::Module {
 public:
  /// Whether the encoder has a const forward (the const embed/forward/operator() below need one).
  static constexpr bool kConstEncoder = requires(const Encoder& e, const Var<T>& x) { e.forward(x); };
  using Options = FutureConditionerOptions;

  FutureConditioner(Encoder encoder, const Options& opt, Generator& gen)
      : encoder_(std::move(encoder)), head_(encoder_.embedding_dim(), opt, gen) {}

  /// Per-frame embeddings: clip [S, C, H, W] -> [S, d_e]; clips [N, S, C, H, W] -> [N, S, d_e].
  Var<T> embed(const Var<T>& clip) { return embed_with(encoder_, clip); }
  /// The same on a const conditioner, when the encoder has a const forward (ResNet18 in
  /// evaluation mode, ConvEncoder): several threads may run it on one conditioner at once.
  Var<T> embed(const Var<T>& clip) const
    requires kConstEncoder
  {
    return embed_with(encoder_, clip);
  }

  /// g from a T-frame embedding sequence [..., T, d_e] (T = options().frames).
  Var<T> condition(const Var<T>& embeddings) const { return head_(embeddings); }

  /// g after a temporal perturbation of a source sequence [..., S, d_e] (S >= what the
  /// transform needs: 28 for the distinct window, rint(rate (T - 1)) + 1 for a rate warp).
  Var<T> condition(const Var<T>& source_embeddings, const FutureTransform& transform) const {
    return head_.forward(source_embeddings, transform);
  }

  /// g straight from a clip: condition(embed(clip)).
  Var<T> forward(const Var<T>& clip) { return condition(embed(clip)); }
  Var<T> forward(const Var<T>& clip) const
    requires kConstEncoder
  {
    return condition(embed(clip));
  }
  Var<T> operator()(const Var<T>& clip) { return forward(clip); }
  Var<T> operator()(const Var<T>& clip) const
    requires kConstEncoder
  {
    return forward(clip);
  }

  /// Parameters "encoder.*", then the head's "proj.*" and "norm.*" (no extra prefix).
  void visit(nn::Visitor<T>& v) {
    v.module("encoder", encoder_);
    head_.visit(v);
  }

  const Options& options() const { return head_.options(); }
  Encoder& encoder() { return encoder_; }
  const Encoder& encoder() const { return encoder_; }
  FutureHead<T>& head() { return head_; }
  nn::Linear<T>& projection() { return head_.projection(); }

 private:
  // The one body of both embed()s: E is Encoder or const Encoder.
  template <class E>
  static Var<T> embed_with(E& encoder, const Var<T>& clip) {
    FEC_CHECK(clip.dim() == 4 || clip.dim() == 5, ShapeError,
              "FutureConditioner::embed(): expected a clip [T, C, H, W] or clips [N, T, C, H, W], got ",
              to_string(clip.shape()));
    const index_t c_at = clip.dim() - 3;
    FEC_CHECK(clip.size(c_at) == encoder.in_channels(), ShapeError, "FutureConditioner::embed(): the encoder takes ",
              encoder.in_channels(), " channels, the clip ", to_string(clip.shape()), " has ", clip.size(c_at));
    FEC_CHECK(clip.numel() > 0 && clip.size(c_at - 1) > 0, ValueError, "FutureConditioner::embed(): the clip ",
              to_string(clip.shape()), " is empty");
    if (clip.dim() == 4) return encoder.forward(clip);
    const index_t n = clip.size(0), s = clip.size(1);
    const Var<T> frames = flatten(clip, 0, 1);  // [N S, C, H, W]
    return reshape(encoder.forward(frames), {n, s, encoder.embedding_dim()});
  }
  Encoder encoder_;
  FutureHead<T> head_;
};

}  // namespace fec::conditioning

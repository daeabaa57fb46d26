// fec/encoders/frame_encoder.hpp: the FrameEncoder concept, E in the paper's Sec. III-B:
// anything that maps a batch of frames [N, C, H, W] to embeddings [N, d_e].
#pragma once

#include <concepts>

#include "fec/autograd/var.hpp"
#include "fec/nn/module.hpp"

namespace fec::encoders {

/// A module with forward(frames [N, C, H, W]) -> [N, embedding_dim()], that says how many
/// channels it takes. ResNet18 and ConvEncoder model it; so can a user's own encoder.
/// forward() may be non-const: batch norm in training mode updates running statistics.
template <class E, class T>
concept FrameEncoder = nn::ModuleOf<E, T> && requires(E& e, const Var<T>& frames) {
  { e.forward(frames) } -> std::same_as<Var<T>>;
  { e.embedding_dim() } -> std::convertible_to<index_t>;
  { e.in_channels() } -> std::convertible_to<index_t>;
};

}  // namespace fec::encoders

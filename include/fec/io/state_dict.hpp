// fec/io/state_dict.hpp: a module's state dict (parameters and buffers by their PyTorch
// names, nn::state_dict) to and from a safetensors file: the file-level face of
// nn::load_state_dict, so weights exported from PyTorch (`safetensors.torch.save_file(
// model.state_dict(), path)`) load here and the reverse.
//
// Loading converts any stored floating or integer dtype to T (io/tensor_file.hpp), as
// torch's load_state_dict copies across dtypes. Strict mode: missing, unexpected and
// mis-shaped keys are reported together in one ValueError naming the file, and the
// module is left unchanged. Non-strict mode loads every key that fits and returns the
// report of the rest.
//
// BatchNorm's step counter: a state dict saved from PyTorch with its floating-point tensors
// only (`{k: v for k, v in sd.items() if v.is_floating_point()}`) has no
// `num_batches_tracked`. torch's strict load_state_dict accepts it: BatchNorm's
// _load_from_state_dict fills a missing "<prefix>num_batches_tracked" in before loading
// when the dict carries no torch version metadata (a safetensors file never does). In
// Debian's torch 1.13 the filled-in value is 0 (newer releases keep the module's own
// counter). fec does what that torch does, in fill_missing_num_batches_tracked(), which
// io::load_state_dict and ResNet18::load_weights apply: the counter is set to 0 and counts
// as loaded, so a strict load passes. Every other missing key is still missing.
#pragma once

#include <filesystem>
#include <map>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "fec/core/error.hpp"
#include "fec/io/tensor_file.hpp"
#include "fec/nn/module.hpp"

namespace fec::io {

/// For every `num_batches_tracked` buffer of `module` (BatchNorm with running statistics)
/// that `dict` lacks, adds it as 0, as torch's BatchNorm does for a state dict without
/// version metadata (see the file comment). Returns the names it added.
template <std::floating_point T, nn::ModuleOf<T> M>
std::vector<std::string> fill_missing_num_batches_tracked(const M& module, nn::StateDict<T>& dict) {
  constexpr std::string_view leaf = "num_batches_tracked";
  std::vector<std::string> filled;
  for (const auto& [name, buffer] : nn::named_buffers<T>(module)) {
    const bool is_counter = name == leaf || (name.size() > leaf.size() && name.ends_with(leaf) &&
                                             name[name.size() - leaf.size() - 1] == '.');
    if (!is_counter || dict.contains(name)) continue;
    dict.emplace(name, Tensor<T>::zeros(buffer.shape()));
    filled.push_back(name);
  }
  return filled;
}

/// Writes `module`'s parameters and buffers to `path` (atomically), with string metadata,
/// stored as `as` (default: T's own dtype).
template <std::floating_point T, nn::ModuleOf<T> M>
void save_state_dict(const std::filesystem::path& path, const M& module,
                     const std::map<std::string, std::string>& metadata = {},
                     std::optional<Dtype> as = std::nullopt) {
  save_tensors<T>(path, nn::state_dict<T>(module), metadata, as);
}

/// Loads the tensors of `path` into `module` by name (see the file comment for strict and
/// non-strict, and for a missing num_batches_tracked). Throws IoError / ParseError for a file that cannot be read (naming it),
/// ValueError for a strict load that does not fit.
template <std::floating_point T, nn::ModuleOf<T> M>
nn::LoadReport load_state_dict(const std::filesystem::path& path, M& module, bool strict = true) {
  nn::StateDict<T> dict = load_tensors<T>(path);
  fill_missing_num_batches_tracked<T>(module, dict);
  try {
    return nn::load_state_dict(module, dict, strict);
  } catch (const ValueError& e) {
    fail<ValueError>("io::load_state_dict(): '", path.string(), "': ", e.what());
  }
}

}  // namespace fec::io

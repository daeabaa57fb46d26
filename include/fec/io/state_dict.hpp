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
#pragma once

#include <filesystem>
#include <map>
#include <optional>
#include <string>

#include "fec/core/error.hpp"
#include "fec/io/tensor_file.hpp"
#include "fec/nn/module.hpp"

namespace fec::io {

/// Writes `module`'s parameters and buffers to `path` (atomically), with string metadata,
/// stored as `as` (default: T's own dtype).
template <std::floating_point T, nn::ModuleOf<T> M>
void save_state_dict(const std::filesystem::path& path, const M& module,
                     const std::map<std::string, std::string>& metadata = {},
                     std::optional<Dtype> as = std::nullopt) {
  save_tensors<T>(path, nn::state_dict<T>(module), metadata, as);
}

/// Loads the tensors of `path` into `module` by name (see the file comment for strict and
/// non-strict). Throws IoError / ParseError for a file that cannot be read (naming it),
/// ValueError for a strict load that does not fit.
template <std::floating_point T, nn::ModuleOf<T> M>
nn::LoadReport load_state_dict(const std::filesystem::path& path, M& module, bool strict = true) {
  const nn::StateDict<T> dict = load_tensors<T>(path);
  try {
    return nn::load_state_dict(module, dict, strict);
  } catch (const ValueError& e) {
    fail<ValueError>("io::load_state_dict(): '", path.string(), "': ", e.what());
  }
}

}  // namespace fec::io

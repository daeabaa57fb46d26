// fec/io/tensor_file.hpp: named Tensors to and from safetensors files: the bridge
// between io/safetensors.hpp (raw entries, dtypes) and fec::Tensor / nn::StateDict.
// Any stored floating or integer dtype is converted to T on load (I64 step counters
// such as BatchNorm's num_batches_tracked load exactly for values below 2^24 in float).
#pragma once

#include <filesystem>
#include <map>
#include <optional>
#include <string>

#include "fec/core/tensor.hpp"
#include "fec/io/safetensors.hpp"

namespace fec::io {

/// Every tensor of a safetensors file, converted to T, by name.
template <std::floating_point T>
std::map<std::string, Tensor<T>> load_tensors(const SafetensorsFile& file) {
  std::map<std::string, Tensor<T>> out;
  for (const SafetensorsEntry& e : file.entries()) {
    Tensor<T> t = Tensor<T>::empty(Shape(e.shape.begin(), e.shape.end()));
    file.read_into<T>(e.name, t.span());
    out.emplace(e.name, std::move(t));
  }
  return out;
}

template <std::floating_point T>
std::map<std::string, Tensor<T>> load_tensors(const std::filesystem::path& path) {
  return load_tensors<T>(SafetensorsFile::open(path));
}

/// Writes named tensors (stored as `as`, default T's own dtype) with string metadata,
/// atomically (the previous file survives a failed write).
template <std::floating_point T>
void save_tensors(const std::filesystem::path& path, const std::map<std::string, Tensor<T>>& tensors,
                  const std::map<std::string, std::string>& metadata = {}, std::optional<Dtype> as = std::nullopt) {
  SafetensorsWriter w;
  for (const auto& [name, t] : tensors) w.add(name, Shape(t.shape()), t.span(), as);
  for (const auto& [k, v] : metadata) w.set_metadata(k, v);
  w.write(path);
}

}  // namespace fec::io

// tests/support/fixtures.hpp: loading the checked-in PyTorch fixtures (safetensors files
// under tests/data, written by the repo's fixture scripts) and comparing against them.
#pragma once

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <map>
#include <string>

#include "fec/core/tensor.hpp"
#include "fec/io/tensor_file.hpp"

namespace fec::testing {

/// tests/data/<relative>
inline std::filesystem::path data_path(const std::string& relative) {
  return std::filesystem::path(FEC_TEST_DATA_DIR) / relative;
}

/// All tensors of tests/data/<relative> (a .safetensors fixture), converted to T.
template <std::floating_point T>
std::map<std::string, Tensor<T>> load_fixture(const std::string& relative) {
  return io::load_tensors<T>(data_path(relative));
}

/// The fixture entry `name`; fails the test (throws) when it is absent.
template <std::floating_point T>
const Tensor<T>& fixture_entry(const std::map<std::string, Tensor<T>>& f, const std::string& name) {
  auto it = f.find(name);
  if (it == f.end()) throw std::runtime_error("fixture has no entry '" + name + "'");
  return it->second;
}

/// Max |a - b| / (|b| + tiny) over elements must be <= rtol, with shapes equal.
/// `atol_floor` guards entries whose reference is ~0.
template <std::floating_point T>
::testing::AssertionResult allclose(const Tensor<T>& actual, const Tensor<T>& expected, double rtol,
                                    double atol_floor = 1e-6) {
  if (actual.shape() != expected.shape())
    return ::testing::AssertionFailure() << "shape " << to_string(actual.shape()) << " vs expected "
                                         << to_string(expected.shape());
  double worst = 0;
  index_t at = 0;
  for (index_t i = 0; i < actual.numel(); ++i) {
    const double d = std::abs(double(actual[i]) - double(expected[i]));
    const double r = d / (std::abs(double(expected[i])) + atol_floor / rtol);
    if (!(r <= worst)) {
      worst = r;
      at = i;
    }
  }
  if (!(worst <= rtol))
    return ::testing::AssertionFailure() << "relative error " << worst << " > " << rtol << " at element " << at
                                         << ": " << actual[at] << " vs " << expected[at];
  return ::testing::AssertionSuccess();
}

}  // namespace fec::testing

// The consumer project's program: it includes fec the way a user does and uses real parts
// of it, so a package that installs, exports or propagates the wrong things fails to
// configure, compile, link or print "fec consumer: ok".
#include <fec/fec.hpp>

#include <iostream>
#include <numeric>
#include <string>

#if __has_include(<fec/core/tensor.hpp>)
#include <fec/core/tensor.hpp>
#define FEC_CONSUMER_HAS_TENSOR 1
#endif

static_assert(__cplusplus >= 202002L, "fec::fec must bring C++20 to its consumers");

namespace {

// FEC_CHECK must throw the named type with the streamed message.
bool check_errors() {
  try {
    const int got = 3;
    FEC_CHECK(got == 4, fec::ShapeError, "consumer(): expected ", 4, ", got ", got);
  } catch (const fec::Error& e) {
    const std::string what = e.what();
    if (dynamic_cast<const fec::ShapeError*>(&e) == nullptr ||
        what != "consumer(): expected 4, got 3") {
      std::cout << "unexpected error: " << what << "\n";
      return false;
    }
    std::cout << "FEC_CHECK threw fec::ShapeError: " << what << "\n";
    return true;
  }
  std::cout << "FEC_CHECK did not throw\n";
  return false;
}

#ifdef FEC_CONSUMER_HAS_TENSOR
// A reshape is a view of the same storage; the values read back in row-major order.
bool check_tensor() {
  const auto t = fec::Tensor<float>::from({2, 3}, {1, 2, 3, 4, 5, 6});
  const auto r = t.reshape({3, 2});
  const auto v = r.to_vector();
  const float total = std::accumulate(v.begin(), v.end(), 0.0f);
  const bool ok = r.shape() == fec::Shape{3, 2} && r.shares_storage_with(t) && total == 21.0f;
  std::cout << "fec::Tensor<float> reshape [2, 3] -> [3, 2], sum " << total << "\n";
  return ok;
}
#else
bool check_tensor() { return true; }
#endif

}  // namespace

int main() {
  const bool ok = check_errors() && check_tensor();
  std::cout << (ok ? "fec consumer: ok" : "fec consumer: FAILED") << "\n";
  return ok ? 0 : 1;
}

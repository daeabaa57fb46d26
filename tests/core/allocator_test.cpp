// tests/core/allocator_test.cpp: the caching allocator behind tensor storage: 64-byte
// alignment, reuse of a freed buffer of the same size class, and release.
#include <gtest/gtest.h>

#include <cstdint>

#include "fec/core/tensor.hpp"

namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

using fec::Tensor;

TEST(Allocator, BuffersAre64ByteAligned) {
  for (fec::index_t n : {1, 3, 15, 16, 17, 1000, 65537}) {
    const Tensor<float> f = Tensor<float>::empty({n});
    const Tensor<double> d = Tensor<double>::empty({n});
    EXPECT_EQ(reinterpret_cast<std::uintptr_t>(f.data()) % fec::kTensorAlignment, 0u) << n;
    EXPECT_EQ(reinterpret_cast<std::uintptr_t>(d.data()) % fec::kTensorAlignment, 0u) << n;
  }
  EXPECT_EQ(fec::kTensorAlignment, 64u);
}

TEST(Allocator, FreedBufferIsReused) {
  fec::release_cached_buffers();
  EXPECT_EQ(fec::cached_buffer_bytes(), 0u);
  const float* first = nullptr;
  {
    Tensor<float> t = Tensor<float>::empty({1000});  // 4000 bytes -> the 4096 class
    first = t.data();
    EXPECT_EQ(fec::cached_buffer_bytes(), 0u);
  }
  EXPECT_EQ(fec::cached_buffer_bytes(), 4096u);
  {
    Tensor<float> again = Tensor<float>::empty({900});  // same size class: same buffer
    EXPECT_EQ(again.data(), first);
    EXPECT_EQ(fec::cached_buffer_bytes(), 0u);
    Tensor<float> other = Tensor<float>::empty({2000});  // another class: a new buffer
    EXPECT_NE(other.data(), first);
  }
  EXPECT_EQ(fec::cached_buffer_bytes(), 4096u + 8192u);
  // A copied handle keeps the buffer alive; it returns to the cache with the last owner.
  {
    Tensor<float> a = Tensor<float>::empty({10});
    Tensor<float> b = a;
    const std::size_t before = fec::cached_buffer_bytes();
    a = Tensor<float>();
    EXPECT_EQ(fec::cached_buffer_bytes(), before);
  }
  fec::release_cached_buffers();
  EXPECT_EQ(fec::cached_buffer_bytes(), 0u);
}

TEST(Allocator, SteadyStateStepAllocatesNothingNew) {
  // The same sequence of shapes twice: the second pass is served from the cache.
  auto step = [] {
    Tensor<double> a = Tensor<double>::ones({64, 32});
    Tensor<double> b = a.clone();
    Tensor<double> c = Tensor<double>::zeros({7});
    return a.numel() + b.numel() + c.numel();
  };
  fec::release_cached_buffers();
  step();
  const std::size_t warm = fec::cached_buffer_bytes();
  EXPECT_GT(warm, 0u);
  step();
  EXPECT_EQ(fec::cached_buffer_bytes(), warm);
  fec::release_cached_buffers();
}

}  // namespace FEC_TEST_UNIT

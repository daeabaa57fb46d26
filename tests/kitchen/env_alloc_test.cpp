// The kitchen's rendered control step allocates nothing after warm-up (issue 9, "RL
// interfaces"): KitchenEnv renders into the observation it keeps, and the renderer reuses its
// z-buffer and id planes.
//
// This file is its own program (fec_kitchen_alloc_tests, tests/kitchen/CMakeLists.txt), not part
// of the folder's unity build: it replaces the global operator new/delete with counting ones,
// which must not leak into the other tests. Counting is switched on only around the measured
// calls, so GoogleTest's own allocations do not count; no assertion runs while it is on.
#include <gtest/gtest.h>

#include <array>
#include <atomic>
#include <cmath>
#include <cstdlib>
#include <new>
#include <vector>

#include <kitchen/env.hpp>

namespace {

std::atomic<bool> g_counting{false};
std::atomic<long> g_allocations{0};

void* counted_alloc(std::size_t n, std::size_t align = 0) {
  if (g_counting.load(std::memory_order_relaxed)) g_allocations.fetch_add(1, std::memory_order_relaxed);
  if (n == 0) n = 1;
  void* p = nullptr;
  if (align > alignof(std::max_align_t)) {
    if (posix_memalign(&p, align, n) != 0) p = nullptr;
  } else {
    p = std::malloc(n);
  }
  return p;
}

}  // namespace

// The replaceable allocation functions (all of them route through counted_alloc).
void* operator new(std::size_t n) {
  if (void* p = counted_alloc(n)) return p;
  throw std::bad_alloc();
}
void* operator new[](std::size_t n) {
  if (void* p = counted_alloc(n)) return p;
  throw std::bad_alloc();
}
void* operator new(std::size_t n, std::align_val_t a) {
  if (void* p = counted_alloc(n, static_cast<std::size_t>(a))) return p;
  throw std::bad_alloc();
}
void* operator new[](std::size_t n, std::align_val_t a) {
  if (void* p = counted_alloc(n, static_cast<std::size_t>(a))) return p;
  throw std::bad_alloc();
}
void* operator new(std::size_t n, const std::nothrow_t&) noexcept { return counted_alloc(n); }
void* operator new[](std::size_t n, const std::nothrow_t&) noexcept { return counted_alloc(n); }
// These replace the global operators, so free() does match counted_alloc's allocation; GCC 12
// cannot see that and warns (-Wmismatched-new-delete).
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic ignored "-Wmismatched-new-delete"
#endif
void operator delete(void* p) noexcept { std::free(p); }
void operator delete[](void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t) noexcept { std::free(p); }
void operator delete(void* p, std::align_val_t) noexcept { std::free(p); }
void operator delete[](void* p, std::align_val_t) noexcept { std::free(p); }
void operator delete(void* p, std::size_t, std::align_val_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t, std::align_val_t) noexcept { std::free(p); }

namespace {

using namespace fec::kitchen;

/// Heap allocations made by f() (nothing else runs meanwhile: the tests are single-threaded).
template <class F>
long allocations_of(F&& f) {
  g_allocations = 0;
  g_counting = true;
  f();
  g_counting = false;
  return g_allocations.load();
}

std::vector<int> g_sink;  // a global target, so the allocation below cannot be elided

std::array<double, 7> wiggle(int k) {
  std::array<double, 7> a{};
  for (int i = 0; i < 7; ++i) a[i] = std::sin(0.37 * k + 1.3 * i) * 1.2;
  return a;
}

TEST(KitchenAllocations, TheCounterSeesAllocations) {
  // Guards the measurement itself: a vector, and a copy of a rendered observation, do count.
  EXPECT_EQ(allocations_of([] { g_sink.assign(10, 1); }), 1);
  g_sink = {};
  KitchenEnv env({.task = "open_drawer", .render = true, .robot_free = true});
  env.reset(0);
  long copies = allocations_of([&] {
    const KitchenObservation copy = env.step(wiggle(0)).observation;
    (void)copy;
  });
  EXPECT_EQ(copies, 2);  // the two frames' buffers
}

TEST(KitchenAllocations, RenderedStepsAllocateNothingAfterWarmUp) {
  for (const char* task : {"open_drawer", "push_into_drawer", "OpenSingleDoor"}) {
    // 30-step episodes, so the measured window also covers resets after truncation.
    KitchenEnv env({.task = task,
                    .max_steps = 30,
                    .render = true,
                    .robot_free = true,
                    .robot_mask = true,
                    .object_ids = true,
                    .gripper_camera = true});
    std::uint64_t seed = 0;
    env.reset(seed);
    for (int k = 0; k < 3; ++k) env.step(wiggle(k));  // warm-up: the frames get their size
    int steps = 0, episodes = 0;
    double checksum = 0.0;
    const long n = allocations_of([&] {
      for (int k = 0; k < 100; ++k) {
        const auto& r = env.step(wiggle(k + 3));
        checksum += r.observation.rgb.rgb[k] + r.observation.gripper_rgb.rgb[k] + r.observation.robot_mask.data[k];
        ++steps;
        if (r.done()) {  // a new episode reuses the same buffers
          env.reset(++seed);
          ++episodes;
        }
      }
    });
    EXPECT_EQ(n, 0) << task << ": " << n << " heap allocations in " << steps << " rendered steps (" << episodes
                    << " resets)";
    EXPECT_EQ(steps, 100);
    EXPECT_GE(episodes, 3);
    EXPECT_GT(checksum, 0.0);  // the frames were rendered
    const auto& o = env.step(wiggle(0)).observation;
    EXPECT_EQ(o.rgb.rgb.size(), 64u * 64u * 3u);
    EXPECT_EQ(o.robot_free_rgb.rgb.size(), 64u * 64u * 3u);
    EXPECT_EQ(o.gripper_rgb.rgb.size(), 84u * 84u * 3u);
  }
}

TEST(KitchenAllocations, KeepingThePreviousObservationByCopyAssignmentAllocatesNothing) {
  // The RL loop's (s, a, s') pattern: the caller keeps the previous observation in its own
  // object and copy-assigns the new one into it; equal sizes reuse the buffers.
  KitchenEnv env({.task = "close_drawer", .render = true, .robot_free = true, .gripper_camera = true});
  KitchenObservation previous = env.reset(5);
  env.step(wiggle(0));
  previous = env.step(wiggle(1)).observation;
  const long n = allocations_of([&] {
    for (int k = 2; k < 50 && !env.done(); ++k) previous = env.step(wiggle(k)).observation;
  });
  EXPECT_EQ(n, 0);
  EXPECT_EQ(previous.step, env.steps());
}

}  // namespace

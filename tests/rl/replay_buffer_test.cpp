// tests/rl/replay_buffer_test.cpp: rl::ReplayBuffer: rows stay together, the ring overwrites
// the oldest row, sampling is uniform and reproducible, checkpoints round-trip, bad input is
// refused naming the values. (Allocation-free sampling: tests/alloc/alloc_test.cpp.)
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <limits>
#include <vector>

#include "fec/nn/linear.hpp"
#include "fec/rl/replay_buffer.hpp"
#include "support/expect_error.hpp"

namespace FEC_TEST_UNIT {

using fec::index_t;
using fec::Tensor;
using Buffer = fec::rl::ReplayBuffer<float>;

Buffer make(index_t capacity) {
  return Buffer(capacity, {{"obs", {2}}, {"action", {1}}, {"reward", {1}}, {"next_obs", {2}}, {"terminated", {1}}});
}

/// Transition k: obs (k, -k), action 10k, reward k / 2, next_obs (k + 1, -k - 1), terminated k % 2.
void add_transition(Buffer& b, int k) {
  const float obs[2] = {float(k), float(-k)}, act = 10.f * k, rew = k / 2.f, next[2] = {float(k + 1), float(-k - 1)},
              term = float(k % 2);
  b.add({std::span<const float>(obs), std::span<const float>(&act, 1), std::span<const float>(&rew, 1),
         std::span<const float>(next), std::span<const float>(&term, 1)});
}

TEST(ReplayBuffer, SampledRowsKeepTheirFieldsTogether) {
  Buffer b = make(100);
  for (int k = 0; k < 37; ++k) add_transition(b, k);
  EXPECT_EQ(b.size(), 37);
  EXPECT_EQ(b.position(), 37);
  fec::Generator gen(1);
  std::vector<Tensor<float>> out = b.make_batch(32);
  b.sample(gen, out);
  EXPECT_EQ(out[0].shape(), (fec::Shape{32, 2}));
  EXPECT_EQ(out[2].shape(), (fec::Shape{32, 1}));
  for (index_t i = 0; i < 32; ++i) {
    const float k = out[0].at({i, 0});
    EXPECT_GE(k, 0);
    EXPECT_LT(k, 37);
    EXPECT_EQ(out[0].at({i, 1}), -k);
    EXPECT_EQ(out[1][i], 10 * k);
    EXPECT_EQ(out[2][i], k / 2);
    EXPECT_EQ(out[3].at({i, 0}), k + 1);
    EXPECT_EQ(out[4][i], float(int(k) % 2));
  }
}

TEST(ReplayBuffer, RingOverwritesTheOldestRow) {
  Buffer b = make(4);
  for (int k = 0; k < 6; ++k) add_transition(b, k);
  EXPECT_EQ(b.size(), 4);
  EXPECT_EQ(b.position(), 2);
  const Tensor<float>& act = b.storage(b.field_index("action"));
  // rows 0 and 1 hold transitions 4 and 5, rows 2 and 3 still hold 2 and 3
  EXPECT_EQ(act[0], 40.f);
  EXPECT_EQ(act[1], 50.f);
  EXPECT_EQ(act[2], 20.f);
  EXPECT_EQ(act[3], 30.f);
}

TEST(ReplayBuffer, SamplingIsUniformAndReproducible) {
  Buffer b = make(10);
  for (int k = 0; k < 10; ++k) add_transition(b, k);
  fec::Generator gen(2);
  std::vector<Tensor<float>> out = b.make_batch(10);
  std::vector<int> counts(10, 0);
  for (int draw = 0; draw < 2000; ++draw) {  // 20000 rows, with replacement
    b.sample(gen, out);
    for (index_t i = 0; i < 10; ++i) ++counts[static_cast<std::size_t>(out[1][i] / 10)];
  }
  // Binomial(20000, 0.1): mean 2000, sd 42.4; +-250 is about 6 sd.
  for (int k = 0; k < 10; ++k) {
    EXPECT_GT(counts[k], 1750) << "row " << k;
    EXPECT_LT(counts[k], 2250) << "row " << k;
  }
  fec::Generator g1(9), g2(9);
  std::vector<Tensor<float>> x = b.make_batch(8), y = b.make_batch(8);
  b.sample(g1, x);
  b.sample(g2, y);
  EXPECT_EQ(x[1].to_vector(), y[1].to_vector());
}

TEST(ReplayBuffer, CheckpointRoundTrip) {
  Buffer b = make(8);
  for (int k = 0; k < 11; ++k) add_transition(b, k);  // wrapped: position 3
  fec::Generator init(3);
  fec::nn::Linear<float> net({.in = 2, .out = 1}, init);  // a checkpoint holds at least one module
  fec::io::Checkpoint<float> ckpt{.modules = {{"net", net}}};
  b.add_to(ckpt);
  const auto path = std::filesystem::temp_directory_path() / "fec_replay_roundtrip.safetensors";
  fec::io::save_checkpoint<float>(path, ckpt);

  Buffer c = make(8);
  fec::io::CheckpointTargets<float> targets{.modules = {{"net", net}}};
  c.add_targets(targets);
  c.restore(fec::io::load_checkpoint<float>(path, targets));
  EXPECT_EQ(c.size(), 8);
  EXPECT_EQ(c.position(), 3);
  for (std::size_t f = 0; f < b.num_fields(); ++f) EXPECT_EQ(c.storage(f).to_vector(), b.storage(f).to_vector());
  fec::Generator g1(4), g2(4);
  std::vector<Tensor<float>> x = b.make_batch(8), y = c.make_batch(8);
  b.sample(g1, x);
  c.sample(g2, y);
  for (std::size_t f = 0; f < x.size(); ++f) EXPECT_EQ(x[f].to_vector(), y[f].to_vector());

  // A buffer of another capacity refuses the checkpoint and stays as it was.
  Buffer d = make(16);
  add_transition(d, 1);
  fec::io::CheckpointTargets<float> t2{.modules = {{"net", net}}};
  d.add_targets(t2);
  const auto info = fec::io::load_checkpoint<float>(path, t2);
  EXPECT_TRUE(fec::testing::throws_with<fec::ValueError>([&] { d.restore(info); },
                                                         {"ReplayBuffer::restore()", "capacity 8", "16"}));
  EXPECT_EQ(d.size(), 1);
  std::filesystem::remove(path);
}

TEST(ReplayBuffer, BadInputIsRefusedNamingTheValues) {
  using fec::testing::throws_with;
  Buffer b = make(5);
  add_transition(b, 0);
  add_transition(b, 1);
  fec::Generator gen(0);
  std::vector<Tensor<float>> big = b.make_batch(3);
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { b.sample(gen, big); },
                                           {"ReplayBuffer::sample()", "batch of 3", "holding 2"}));
  const float obs[2] = {0, 0}, one = 1, nan = std::numeric_limits<float>::quiet_NaN(), three[3] = {0, 0, 0};
  EXPECT_TRUE(throws_with<fec::ValueError>(
      [&] {
        b.add({std::span<const float>(obs), std::span<const float>(&one, 1), std::span<const float>(&nan, 1),
               std::span<const float>(obs), std::span<const float>(&one, 1)});
      },
      {"ReplayBuffer::add()", "'reward'", "nan"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>(
      [&] {
        b.add({std::span<const float>(three), std::span<const float>(&one, 1), std::span<const float>(&one, 1),
               std::span<const float>(obs), std::span<const float>(&one, 1)});
      },
      {"ReplayBuffer::add()", "'obs'", "needs 2", "got 3"}));
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { b.add({std::span<const float>(obs)}); },
                                           {"ReplayBuffer::add()", "expected 5 values", "got 1"}));
  EXPECT_EQ(b.size(), 2);  // nothing was written by the refused calls
  std::vector<Tensor<float>> wrong = b.make_batch(2);
  wrong[3] = Tensor<float>::empty({2, 3});
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { b.sample(gen, wrong); },
                                           {"ReplayBuffer::sample()", "'next_obs'", "[2, 3]"}));
  EXPECT_TRUE(throws_with<fec::ValueError>([] { Buffer(0, {{"x", {1}}}); }, {"capacity must be >= 1", "got 0"}));
  EXPECT_TRUE(throws_with<fec::ValueError>([] { Buffer(4, {{"x", {1}}, {"x", {2}}}); }, {"'x' given twice"}));
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { (void)b.field_index("rewards"); },
                                           {"no field 'rewards'", "obs, action, reward"}));
}

}  // namespace FEC_TEST_UNIT

// tests/ops/shape_test.cpp: the differentiable layout ops of fec/ops/shape.hpp: values
// (Python slicing rules, repeated indices, concat/stack order), reshape as a view, and
// the shape errors.
#include <gtest/gtest.h>

#include "fec/core.hpp"
#include "support/expect_error.hpp"

namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

using fec::Shape;
using fec::Tensor;
using fec::Var;
using Vec = std::vector<double>;

Var<double> iota(Shape shape) {
  return Var<double>(Tensor<double>::arange(fec::numel(shape)).to<double>().reshape(std::move(shape)));
}

TEST(ShapeOps, ReshapeIsAViewAndFlattenSqueezeUnsqueeze) {
  const Var<double> x = iota({2, 3, 4});
  const Var<double> r = fec::reshape(x, {4, -1});
  EXPECT_EQ(r.shape(), (Shape{4, 6}));
  EXPECT_TRUE(r.value().shares_storage_with(x.value()));
  EXPECT_EQ(fec::flatten(x, 1).shape(), (Shape{2, 12}));
  EXPECT_EQ(fec::flatten(x).shape(), (Shape{24}));
  EXPECT_EQ(fec::unsqueeze(x, -1).shape(), (Shape{2, 3, 4, 1}));
  EXPECT_EQ(fec::unsqueeze(x, 0).shape(), (Shape{1, 2, 3, 4}));
  EXPECT_EQ(fec::squeeze(fec::unsqueeze(x, 1), 1).shape(), (Shape{2, 3, 4}));
}

TEST(ShapeOps, SliceFollowsPythonRules) {
  const Var<double> x = iota({10});
  EXPECT_EQ(fec::slice(x, 0, 1, 8, 3).value().to_vector(), (Vec{1, 4, 7}));        // x[1:8:3]
  EXPECT_EQ(fec::slice(x, 0, -4, -1).value().to_vector(), (Vec{6, 7, 8}));          // x[-4:-1]
  EXPECT_EQ(fec::slice(x, -1, -100, 2).value().to_vector(), (Vec{0, 1}));          // x[-100:2]
  EXPECT_EQ(fec::slice(x, 0, 8, 100, 1).value().to_vector(), (Vec{8, 9}));          // x[8:100]
  EXPECT_EQ(fec::slice(x, 0, 7, 3).numel(), 0);                                     // x[7:3] is empty
  const Var<double> m = iota({3, 4});
  EXPECT_EQ(fec::slice(m, 1, 1, 4, 2).value().to_vector(), (Vec{1, 3, 5, 7, 9, 11}));
  EXPECT_EQ(fec::select(m, 1, -1).value().to_vector(), (Vec{3, 7, 11}));
  EXPECT_EQ(fec::select(m, 0, 1).value().to_vector(), (Vec{4, 5, 6, 7}));
}

TEST(ShapeOps, IndexSelectWithRepeatsAccumulatesGradient) {
  Var<double> x = fec::param(iota({3, 2}).value().clone());
  const Var<double> y = fec::index_select(x, 0, {2, 0, 2, -1});
  EXPECT_EQ(y.value().to_vector(), (Vec{4, 5, 0, 1, 4, 5, 4, 5}));
  fec::sum(y).backward();
  EXPECT_EQ(x.grad().to_vector(), (Vec{1, 1, 0, 0, 3, 3}));
}

TEST(ShapeOps, ConcatStackPermuteValues) {
  const Var<double> a = iota({2, 1}), b(Tensor<double>::full({2, 2}, 9));
  EXPECT_EQ(fec::concat<double>({a, b}, 1).value().to_vector(), (Vec{0, 9, 9, 1, 9, 9}));
  EXPECT_EQ(fec::concat<double>({b, b, b}, 0).shape(), (Shape{6, 2}));
  const Var<double> c = iota({2}), d(Tensor<double>::full({2}, 5));
  EXPECT_EQ(fec::stack<double>({c, d}, 0).value().to_vector(), (Vec{0, 1, 5, 5}));
  EXPECT_EQ(fec::stack<double>({c, d}, -1).value().to_vector(), (Vec{0, 5, 1, 5}));
  EXPECT_EQ(fec::transpose(iota({2, 3}), 0, 1).value().to_vector(), (Vec{0, 3, 1, 4, 2, 5}));
  EXPECT_EQ(fec::broadcast_to(iota({2, 1}), {2, 3}).value().to_vector(), (Vec{0, 0, 0, 1, 1, 1}));
}

TEST(ShapeOps, ErrorsNameTheCallAndShapes) {
  using fec::testing::throws_with;
  const Var<double> x = iota({2, 3});
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { fec::reshape(x, {4, -1}); }, {"reshape()", "[2, 3]", "[4, -1]"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { fec::permute(x, {0}); }, {"permute()", "[2, 3]"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { fec::permute(x, {1, -1}); }, {"permute()", "twice"}));
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { fec::slice(x, 1, 0, 3, 0); }, {"slice()", "step", "0"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { fec::slice(x, 2, 0, 1); }, {"slice()", "2"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { fec::select(x, 1, 3); }, {"select()", "3", "[2, 3]"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { fec::index_select(x, 0, {0, 2}); },
                                           {"index_select()", "2", "[2, 3]"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { fec::concat<double>({x, iota({3, 2})}, 1); },
                                           {"concat()", "[2, 3]", "[3, 2]"}));
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { fec::concat<double>({}, 0); }, {"concat()"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { fec::stack<double>({x, iota({3, 2})}, 0); },
                                           {"stack()", "[2, 3]", "[3, 2]"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { fec::squeeze(x, 0); }, {"squeeze()", "[2, 3]", "size 2"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { fec::broadcast_to(x, {3, 3}); }, {"broadcast_to()", "[2, 3]", "[3, 3]"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { fec::flatten(x, 1, 0); }, {"flatten()"}));
}

TEST(ShapeOps, ChunkAndSplitFollowTorchsPieceSizes) {
  const Var<double> x = iota({2, 7});
  auto sizes = [](const std::vector<Var<double>>& ps, fec::index_t d) {
    std::vector<fec::index_t> out;
    for (const auto& p : ps) out.push_back(p.shape()[d]);
    return out;
  };
  using Sizes = std::vector<fec::index_t>;
  EXPECT_EQ(sizes(fec::chunk(x, 3, 1), 1), (Sizes{3, 3, 1}));
  EXPECT_EQ(sizes(fec::chunk(x, 7, -1), 1), (Sizes{1, 1, 1, 1, 1, 1, 1}));
  EXPECT_EQ(sizes(fec::chunk(x, 9, 1), 1), (Sizes{1, 1, 1, 1, 1, 1, 1}));  // fewer than asked
  EXPECT_EQ(sizes(fec::chunk(iota({5}), 4), 0), (Sizes{2, 2, 1}));         // ceil(5/4) = 2: three pieces
  EXPECT_EQ(sizes(fec::chunk(iota({0, 2}), 3), 0), (Sizes{0, 0, 0}));      // torch: `chunks` empty pieces
  EXPECT_EQ(sizes(fec::split(x, 3, 1), 1), (Sizes{3, 3, 1}));
  EXPECT_EQ(sizes(fec::split(x, 10, 1), 1), (Sizes{7}));
  EXPECT_EQ(sizes(fec::split(x, {2, 0, 5}, 1), 1), (Sizes{2, 0, 5}));
  EXPECT_EQ(sizes(fec::split(x, {7}, 1), 1), (Sizes{7}));  // a braced list is a list of sizes
  EXPECT_EQ(sizes(fec::split(iota({0, 2}), 2), 0), (Sizes{0}));
  const auto p = fec::split(x, {2, 5}, 1);
  EXPECT_EQ(p[1].value().to_vector(), (Vec{2, 3, 4, 5, 6, 9, 10, 11, 12, 13}));
  using fec::testing::throws_with;
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { fec::split(x, {2, 4}, 1); }, {"split()", "6", "[2, 7]", "7"}));
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { fec::split(x, 0, 1); }, {"split()", "0", "[2, 7]"}));
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { fec::chunk(x, 0, 1); }, {"chunk()", "0"}));
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { fec::chunk(x, 2, 2); }, {"chunk()", "2", "rank-2"}));
}

TEST(ShapeOps, RepeatTilesLikeTorch) {
  const Var<double> x = iota({2, 3});  // [[0 1 2] [3 4 5]]
  const Var<double> r = fec::repeat(x, {2, 2});
  EXPECT_EQ(r.shape(), (Shape{4, 6}));
  EXPECT_EQ(r.value().to_vector(), (Vec{0, 1, 2, 0, 1, 2, 3, 4, 5, 3, 4, 5, 0, 1, 2, 0, 1, 2, 3, 4, 5, 3, 4, 5}));
  EXPECT_EQ(fec::repeat(x, {3, 1, 1}).shape(), (Shape{3, 2, 3}));  // leading dims added
  EXPECT_EQ(fec::repeat(x, {0, 1}).shape(), (Shape{0, 3}));
  // Each element appears (product of repeats) times, so its gradient is that count.
  const Var<double> p = fec::param(Tensor<double>::ones({2, 3}));
  fec::sum(fec::repeat(p, {2, 1, 3})).backward();
  EXPECT_EQ(p.grad().to_vector(), Vec(6, 6.0));
  using fec::testing::throws_with;
  EXPECT_TRUE(throws_with<fec::ShapeError>([&] { fec::repeat(x, {2}); }, {"repeat()", "1 repeat counts", "[2, 3]"}));
  EXPECT_TRUE(throws_with<fec::ValueError>([&] { fec::repeat(x, {1, -1}); }, {"repeat()", "-1"}));
}

TEST(ShapeOps, ConcatAndStackTakeBracedLists) {
  const Var<double> a = iota({2, 1}), b = iota({2, 2});
  EXPECT_EQ(fec::concat({a, b}, 1).value().to_vector(), (Vec{0, 0, 1, 1, 2, 3}));
  EXPECT_EQ(fec::stack({a, a}, 0).shape(), (Shape{2, 2, 1}));
  EXPECT_TRUE(fec::testing::throws_with<fec::ShapeError>([&] { fec::stack({a, b}, 0); }, {"stack()", "[2, 1]", "[2, 2]"}));
}

}  // namespace FEC_TEST_UNIT

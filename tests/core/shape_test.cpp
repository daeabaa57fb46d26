// tests/core/shape_test.cpp: shape helpers and the NumPy broadcasting rule as a table of
// shapes that broadcast (with the result) and shapes that must throw naming both.
#include <gtest/gtest.h>

#include <optional>

#include "fec/core/shape.hpp"
#include "support/expect_error.hpp"

namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

using fec::Shape;

TEST(Shape, Helpers) {
  EXPECT_EQ(fec::to_string(fec::Shape{}), "[]");
  EXPECT_EQ(fec::to_string({2, 3, 4}), "[2, 3, 4]");
  EXPECT_EQ(fec::numel({}), 1);
  EXPECT_EQ(fec::numel({2, 0, 3}), 0);
  EXPECT_EQ(fec::contiguous_strides({2, 3, 4}), (Shape{12, 4, 1}));
  EXPECT_EQ(fec::contiguous_strides({}), Shape{});
  EXPECT_EQ(fec::normalize_dim(-1, 3, "f()"), 2);
  EXPECT_EQ(fec::normalize_dim(-3, 3, "f()"), 0);
  EXPECT_TRUE(fec::testing::throws_with<fec::ShapeError>([] { fec::normalize_dim(3, 3, "f()"); },
                                                         {"f()", "dimension 3", "rank-3"}));
  EXPECT_TRUE(fec::testing::throws_with<fec::ShapeError>([] { fec::normalize_dim(-4, 3, "f()"); }, {"-4"}));
  EXPECT_TRUE(fec::testing::throws_with<fec::ShapeError>([] { fec::normalize_dim(0, 0, "f()"); }, {"rank-0"}));
}

struct BroadcastRow {
  Shape a, b;
  std::optional<Shape> out;  // nullopt: must throw
};

TEST(Shape, BroadcastingRuleTable) {
  const std::vector<BroadcastRow> table{
      {{2, 3}, {2, 3}, Shape{2, 3}},
      {{2, 3}, {3}, Shape{2, 3}},
      {{2, 3}, {}, Shape{2, 3}},
      {{}, {}, Shape{}},
      {{4, 1, 3}, {2, 1}, Shape{4, 2, 3}},
      {{1}, {5, 4}, Shape{5, 4}},
      {{5, 1, 4}, {1, 3, 1}, Shape{5, 3, 4}},
      {{0}, {1}, Shape{0}},
      {{2, 0}, {2, 1}, Shape{2, 0}},
      {{8, 1, 6, 1}, {7, 1, 5}, Shape{8, 7, 6, 5}},  // NumPy's documentation example
      {{2, 3}, {2}, std::nullopt},
      {{2, 3}, {3, 2}, std::nullopt},
      {{4, 1, 3}, {2, 2}, std::nullopt},
      {{0}, {2}, std::nullopt},
      {{3}, {4}, std::nullopt},
  };
  for (const auto& r : table) {
    SCOPED_TRACE(fec::to_string(r.a) + " with " + fec::to_string(r.b));
    if (r.out) {
      EXPECT_EQ(fec::broadcast_shapes(r.a, r.b, "t()"), *r.out);
      EXPECT_EQ(fec::broadcast_shapes(r.b, r.a, "t()"), *r.out);  // symmetric
    } else {
      EXPECT_TRUE(fec::testing::throws_with<fec::ShapeError>([&] { fec::broadcast_shapes(r.a, r.b, "t()"); },
                                                             {"t()", fec::to_string(r.a), fec::to_string(r.b)}));
    }
  }
}

TEST(Shape, BroadcastStridesAreZeroOnBroadcastDims) {
  EXPECT_EQ(fec::broadcast_strides({3}, {2, 3}), (Shape{0, 1}));
  EXPECT_EQ(fec::broadcast_strides({4, 1, 3}, {4, 2, 3}), (Shape{3, 0, 1}));
  EXPECT_EQ(fec::broadcast_strides({}, {2, 2}), (Shape{0, 0}));
}

}  // namespace FEC_TEST_UNIT

namespace FEC_TEST_UNIT {

// Shape keeps its sizes inline: a std::vector-like sequence of at most kMaxRank sizes.
TEST(Shape, InlineSequence) {
  fec::Shape s{2, 3};
  s.push_back(4);
  s.insert(s.begin(), 1);
  EXPECT_EQ(s, (fec::Shape{1, 2, 3, 4}));
  s.erase(s.begin() + 1);
  EXPECT_EQ(s, (fec::Shape{1, 3, 4}));
  s.insert(s.end(), {7, 8});
  EXPECT_EQ(fec::to_string(s), "[1, 3, 4, 7, 8]");
  EXPECT_EQ(fec::Shape(3, 5), (fec::Shape{5, 5, 5}));
  const std::vector<fec::index_t> v{9, 8};
  const fec::Shape from_vector = v;
  EXPECT_EQ(from_vector.to_vector(), v);
  EXPECT_LT((fec::Shape{1, 2}), (fec::Shape{1, 3}));
  EXPECT_EQ(sizeof(fec::Shape), sizeof(fec::index_t) * fec::Shape::kMaxRank + sizeof(std::size_t));
  fec::Shape full(fec::Shape::kMaxRank, 1);
  EXPECT_TRUE(fec::testing::throws_with<fec::ShapeError>([&] { full.push_back(1); }, {"Shape", "rank 9", "8"}));
  EXPECT_EQ(full.size(), fec::Shape::kMaxRank);  // the failed push changed nothing
}

// checked_numel: a zero anywhere gives 0; a product past int64 throws.
TEST(Shape, CheckedNumel) {
  EXPECT_EQ(fec::checked_numel({2, 3, 4}, "t"), 24);
  EXPECT_EQ(fec::checked_numel({fec::index_t{1} << 62, 2, 0}, "t"), 0);
  EXPECT_TRUE(fec::testing::throws_with<fec::ValueError>(
      [] { (void)fec::checked_numel({fec::index_t{1} << 62, 4}, "load()"); }, {"load()", "2^63"}));
}

}  // namespace FEC_TEST_UNIT

// The evaluation protocol's index maps, pinned to REFERENCES.md section 1.
#include <gtest/gtest.h>

#include <numeric>

#include "fec/conditioning/future_transforms.hpp"

namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

using namespace fec::conditioning;
using Idx = std::vector<fec::index_t>;

Idx range(fec::index_t lo, fec::index_t hi) {
  Idx v(static_cast<std::size_t>(hi - lo));
  std::iota(v.begin(), v.end(), lo);
  return v;
}

TEST(Shift, Eq4ClipsIndicesAndRepeatsBoundaryFrames) {
  EXPECT_EQ(shift_indices(16, 0), range(0, 16));
  EXPECT_EQ(shift_indices(16, 2), (Idx{2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 15, 15}));
  EXPECT_EQ(shift_indices(16, -2), (Idx{0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13}));
  const Idx s6 = shift_indices(16, 6);
  EXPECT_EQ(s6.front(), 6);
  EXPECT_EQ(std::count(s6.begin(), s6.end(), 15), 7);  // frames 9..15 map past the end -> 15
  const Idx m6 = shift_indices(16, -6);
  EXPECT_EQ(std::count(m6.begin(), m6.end(), 0), 7);
  EXPECT_EQ(m6.back(), 9);
}

TEST(Shift, ShiftThatLeavesNoFramesIsAnError) {
  EXPECT_THROW(shift_indices(16, 16), fec::ValueError);
  EXPECT_THROW(shift_indices(16, -16), fec::ValueError);
  EXPECT_THROW(shift_indices(0, 0), fec::ValueError);
  try {
    shift_indices(4, 5);
  } catch (const fec::ValueError& e) {
    EXPECT_NE(std::string(e.what()).find("shift 5"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("4-frame"), std::string::npos) << e.what();
  }
}

TEST(DistinctWindow, Eq5SelectsSixteenDistinctFramesAtOffsetSixPlusS) {
  EXPECT_EQ(window_indices(28, 16, 0), range(6, 22));  // s = 0 selects frames 6..21
  EXPECT_EQ(window_indices(28, 16, -6), range(0, 16));
  EXPECT_EQ(window_indices(28, 16, 6), range(12, 28));
  EXPECT_EQ(window_indices(28, 16, 2), range(8, 24));
}

TEST(DistinctWindow, ShortSourceRaisesInsteadOfPadding) {
  EXPECT_THROW(window_indices(27, 16, 6), fec::ValueError);  // needs frames up to 27
  EXPECT_THROW(window_indices(28, 16, -7), fec::ValueError);
  try {
    window_indices(20, 16, 0);
    FAIL();
  } catch (const fec::ValueError& e) {
    EXPECT_NE(std::string(e.what()).find("the source has 20"), std::string::npos) << e.what();
  }
}

TEST(RateWarp, HalfToEvenRoundingAndSourceLengths) {
  EXPECT_EQ(rate_warp_source_frames(16, 1.25), 20);
  EXPECT_EQ(rate_warp_source_frames(16, 0.75), 12);
  EXPECT_EQ(rate_warp_indices(16, 16, 1.0), range(0, 16));
  // rint(1.25 i): 2.5 -> 2, 7.5 -> 8, 12.5 -> 12, 17.5 -> 18 (ties to even).
  EXPECT_EQ(rate_warp_indices(20, 16, 1.25), (Idx{0, 1, 2, 4, 5, 6, 8, 9, 10, 11, 12, 14, 15, 16, 18, 19}));
  // rint(0.75 i): 1.5 -> 2, 4.5 -> 4, 7.5 -> 8, 10.5 -> 10.
  EXPECT_EQ(rate_warp_indices(12, 16, 0.75), (Idx{0, 1, 2, 2, 3, 4, 4, 5, 6, 7, 8, 8, 9, 10, 10, 11}));
  EXPECT_THROW(rate_warp_indices(19, 16, 1.25), fec::ValueError);
  EXPECT_THROW(rate_warp_indices(20, 16, 0.0), fec::ValueError);
  EXPECT_THROW(rate_warp_indices(20, 16, std::nan("")), fec::ValueError);
}

TEST(NullFuture, FirstFrameRepeated) {
  EXPECT_EQ(null_indices(16, 16), Idx(16, 0));
  EXPECT_EQ(null_indices(1, 4), Idx(4, 0));
  EXPECT_THROW(null_indices(0, 16), fec::ValueError);
}

TEST(FutureTransform, VariantDispatchAndNames) {
  EXPECT_EQ(transform_indices(Identity{}, 16, 16), range(0, 16));
  EXPECT_EQ(transform_indices(Shift{2}, 16, 16), shift_indices(16, 2));
  EXPECT_EQ(transform_indices(DistinctWindow{0}, 28, 16), range(6, 22));
  EXPECT_EQ(transform_indices(RateWarp{1.25}, 20, 16), rate_warp_indices(20, 16, 1.25));
  EXPECT_EQ(transform_indices(NullFuture{}, 16, 16), Idx(16, 0));
  EXPECT_THROW(transform_indices(Shift{0}, 8, 16), fec::ValueError);
  EXPECT_EQ(to_string(Shift{2}), "shift(+2)");
  EXPECT_EQ(to_string(Shift{-4}), "shift(-4)");
  EXPECT_EQ(to_string(DistinctWindow{6}), "window(+6)");
  EXPECT_EQ(to_string(RateWarp{1.25}), "rate(1.25)");
  EXPECT_EQ(to_string(RateWarp{1.0}), "rate(1)");
  EXPECT_EQ(to_string(NullFuture{}), "null");
}

TEST(FutureTransform, SourceFramesEachTransformReads) {
  EXPECT_EQ(transform_source_frames(Identity{}, 16), 16);
  EXPECT_EQ(transform_source_frames(Shift{-6}, 16), 16);
  EXPECT_EQ(transform_source_frames(NullFuture{}, 16), 16);
  EXPECT_EQ(transform_source_frames(DistinctWindow{0}, 16), 28);  // the reference's 28-frame source
  EXPECT_EQ(transform_source_frames(RateWarp{1.25}, 16), 20);
  EXPECT_EQ(transform_source_frames(RateWarp{0.75}, 16), 12);
  // Every window shift of the protocol fits its source; one past it does not.
  for (fec::index_t s = -6; s <= 6; ++s)
    EXPECT_NO_THROW(transform_indices(DistinctWindow{s}, transform_source_frames(DistinctWindow{s}, 16), 16)) << s;
  EXPECT_THROW(transform_indices(DistinctWindow{7}, transform_source_frames(DistinctWindow{7}, 16), 16), fec::ValueError);
  EXPECT_THROW(transform_source_frames(Identity{}, 0), fec::ValueError);
}

}  // namespace FEC_TEST_UNIT

// Tests of kitchen/video_clips.hpp: the paired twin/robot clips of the video diffusion model
// and the PSNR its generated clips are measured by.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>

#include <kitchen/video_clips.hpp>

using namespace fec::kitchen;

namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

TEST(KitchenVideoClips, StepsSpanTheEpisode) {
  EXPECT_EQ(clip_steps(15, 16), (std::vector<int>{0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15}));
  EXPECT_EQ(clip_steps(45, 4), (std::vector<int>{0, 15, 30, 45}));
  EXPECT_EQ(clip_steps(5, 3), (std::vector<int>{0, 2, 5}));  // rint(2.5) = 2, half to even
  EXPECT_EQ(clip_steps(1, 3), (std::vector<int>{0, 0, 1}));  // rint(0.5) = 0
  EXPECT_THROW(clip_steps(0, 16), fec::ValueError);
  EXPECT_THROW(clip_steps(10, 1), fec::ValueError);
}

TEST(KitchenVideoClips, PairedClipIsOneRolloutWithAndWithoutTheArm) {
  const Episode ep = record_episode(TaskId::open_drawer, 3, {.width = 32, .height = 32});
  const PairedClip c = paired_clip(ep, 8);
  ASSERT_EQ(c.frames(), 8);
  ASSERT_EQ(c.twin.size(), 8u);
  ASSERT_EQ(c.robot_mask.size(), 8u);
  EXPECT_EQ(c.instruction, ep.instruction);
  EXPECT_EQ(c.steps.front(), 0);
  EXPECT_EQ(c.steps.back(), ep.steps());
  std::size_t robot_pixels = 0, differing = 0, differing_outside = 0;
  for (int f = 0; f < c.frames(); ++f) {
    const auto s = static_cast<std::size_t>(c.steps[static_cast<std::size_t>(f)]);
    EXPECT_EQ(c.robot[static_cast<std::size_t>(f)].rgb, ep.frames[s].rgb);
    EXPECT_EQ(c.twin[static_cast<std::size_t>(f)].rgb, ep.robot_free_frames[s].rgb);
    const Mask& m = c.robot_mask[static_cast<std::size_t>(f)];
    const auto& with_arm = c.robot[static_cast<std::size_t>(f)].rgb;
    const auto& twin = c.twin[static_cast<std::size_t>(f)].rgb;
    ASSERT_EQ(m.width, 32);
    ASSERT_EQ(m.height, 32);
    for (std::size_t i = 0; i < m.data.size(); ++i) {
      robot_pixels += m.data[i];
      const bool differs = !std::equal(with_arm.begin() + 3 * i, with_arm.begin() + 3 * i + 3, twin.begin() + 3 * i);
      differing += differs;
      differing_outside += differs && !m.data[i];
    }
  }
  EXPECT_GT(robot_pixels, 0u);
  EXPECT_GT(differing, 0u);
  // The arm is the only difference between the two renders: every differing pixel is a robot pixel.
  EXPECT_EQ(differing_outside, 0u);
}

TEST(KitchenVideoClips, ClipErrorPoolsSquaredErrorWholeAndMasked) {
  Image a{2, 1, {0, 0, 0, 0, 0, 0}}, b{2, 1, {255, 0, 0, 0, 51, 0}};
  Mask m{2, 1, {1, 0}};
  const ClipError e = clip_error({a, a}, {a, b}, {m, m});
  // Frame 1: pixel 0 differs by 1.0 in one channel (a robot pixel), pixel 1 by 0.2.
  EXPECT_EQ(e.whole.count, 12);
  EXPECT_EQ(e.masked.count, 6);
  EXPECT_NEAR(e.whole.sum, 1.0 + 0.04, 1e-12);
  EXPECT_NEAR(e.masked.sum, 1.0, 1e-12);
  EXPECT_NEAR(e.masked.psnr(), -10 * std::log10(1.0 / 6), 1e-12);
  EXPECT_NEAR(e.whole.psnr(), -10 * std::log10(1.04 / 12), 1e-12);
  const ClipError same = clip_error({a}, {a}, {m});
  EXPECT_TRUE(std::isinf(same.whole.psnr()));
  EXPECT_TRUE(std::isnan(SquaredError{}.psnr()));
  ClipError sum = e;
  sum += same;
  EXPECT_EQ(sum.whole.count, 18);
  EXPECT_THROW(clip_error({a}, {a, b}, {m, m}), fec::ValueError);
  EXPECT_THROW(clip_error({Image{1, 1, {0, 0, 0}}}, {a}, {m}), fec::ValueError);
}

}  // namespace FEC_TEST_UNIT

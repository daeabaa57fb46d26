// Tests of kitchen/renderer.hpp and kitchen/image.hpp: sizes, the z-buffer, flat colours,
// lights visibly on or off, robot-free frames, determinism and PNG strips.
#define STB_IMAGE_WRITE_IMPLEMENTATION
#define STB_IMAGE_IMPLEMENTATION
#include <gtest/gtest.h>

#include <cstring>
#include <filesystem>

#include <kitchen/renderer.hpp>
#include <kitchen/tasks.hpp>
#include <stb/stb_image.h>

#include "kitchen_test_util.hpp"

using namespace fec::kitchen;

namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

/// Pixel position of a world point for a camera (same pinhole model as the renderer).
std::pair<int, int> project(const Camera& cam, const Vec3& p) {
  const Vec3 f = (cam.target - cam.eye).normalized();
  const Vec3 r = f.cross(cam.up).normalized();
  const Vec3 u = r.cross(f);
  const Vec3 d = p - cam.eye;
  const double focal = 0.5 * cam.height / std::tan(0.5 * cam.fov_y_deg * std::numbers::pi / 180.0);
  return {static_cast<int>(0.5 * cam.width + focal * r.dot(d) / f.dot(d)),
          static_cast<int>(0.5 * cam.height - focal * u.dot(d) / f.dot(d))};
}

std::array<int, 3> pixel(const Image& img, std::pair<int, int> xy) {
  const auto* p = img.pixel(xy.first, xy.second);
  return {p[0], p[1], p[2]};
}

std::array<int, 3> bytes(Rgb c) {
  auto b = [](float v) { return static_cast<int>(std::clamp(v, 0.0f, 1.0f) * 255.0f + 0.5f); };
  return {b(c.r), b(c.g), b(c.b)};
}

int differing_pixels(const Image& a, const Image& b) {
  int n = 0;
  for (std::size_t i = 0; i < a.rgb.size(); i += 3)
    n += a.rgb[i] != b.rgb[i] || a.rgb[i + 1] != b.rgb[i + 1] || a.rgb[i + 2] != b.rgb[i + 2];
  return n;
}


TEST(KitchenRenderer, SizesAreConfigurable) {
  Renderer r;
  const SceneState s = sample_initial_state(TaskId::open_drawer, 0);
  for (int size : {64, 200}) {
    const Image img = r.render(s, static_camera(s.scene, size, size));
    EXPECT_EQ(img.width, size);
    EXPECT_EQ(img.height, size);
    EXPECT_EQ(img.rgb.size(), static_cast<std::size_t>(size * size * 3));
  }
  const Image wide = r.render(s, static_camera(s.scene, 160, 120));
  EXPECT_EQ(wide.width, 160);
  EXPECT_EQ(wide.height, 120);
  EXPECT_THROW(r.render(s, static_camera(s.scene, 0, 64)), fec::ValueError);
}

TEST(KitchenRenderer, FlatColoursAndTheZBuffer) {
  Renderer flat({.shading = Shading::flat});
  SceneState s = test::calvin_state(Vec3(0.0, -0.25, 0.4));  // arm out of the way
  s.blocks[0].position = Vec3(0.0, 0.10, layout::kBlockHalf);
  s.blocks[1].position = Vec3(0.0, 0.22, layout::kBlockHalf);  // behind the red block
  const Camera cam{Vec3(0.0, -0.30, layout::kBlockHalf), Vec3(0.0, 0.5, layout::kBlockHalf), Vec3::UnitZ(), 40.0, 64, 64};
  const Image img = flat.render(s, cam, false);
  EXPECT_EQ(pixel(img, {32, 32}), bytes(palette::kBlocks[0]));  // the nearer block wins
  s.blocks[0].position.x() = 0.3;                                // move it aside: now blue shows
  EXPECT_EQ(pixel(flat.render(s, cam, false), {32, 32}), bytes(palette::kBlocks[1]));
  // Lambert shading darkens lit colours by at most the ambient factor.
  Renderer lambert;
  const auto shaded = pixel(lambert.render(s, cam, false), {32, 32});
  for (int c = 0; c < 3; ++c) {
    EXPECT_LE(shaded[c], bytes(palette::kBlocks[1])[c]);
    EXPECT_GE(shaded[c], static_cast<int>(0.38 * bytes(palette::kBlocks[1])[c]) - 1);
  }
}

TEST(KitchenRenderer, LightsAreVisiblyOnOrOff) {
  Renderer r;
  SceneState s = test::calvin_state(Vec3(0.0, -0.25, 0.4));
  const Camera cam = static_camera(SceneKind::calvin, 200, 200);
  const auto led_px = project(cam, layout::calvin_led().center() + Vec3(0, 0, 0.009));
  const auto bulb_px = project(cam, layout::calvin_bulb_center());
  s.led = false;
  s.lightbulb = false;
  const Image off = r.render(s, cam, false);
  s.led = true;
  s.lightbulb = true;
  const Image on = r.render(s, cam, false);
  EXPECT_EQ(pixel(on, led_px), bytes(palette::kLedOn));
  EXPECT_EQ(pixel(on, bulb_px), bytes(palette::kBulbOn));
  const auto led_off = pixel(off, led_px), bulb_off = pixel(off, bulb_px);
  EXPECT_LT(led_off[1], 100);   // a dark green
  EXPECT_LT(bulb_off[0], 160);  // a grey bulb
  // Only the two lights changed.
  EXPECT_GT(differing_pixels(on, off), 10);
  EXPECT_LT(differing_pixels(on, off), 400);
}

TEST(KitchenRenderer, RobotFreeFrameIsTheSceneWithoutTheArm) {
  Renderer r;
  for (TaskId t : {TaskId::open_drawer, TaskId::robocasa_open_single_door}) {
    const SceneState s = sample_initial_state(t, 1);
    const Camera cam = static_camera(s.scene, 64, 64);
    const Image with = r.render(s, cam, true);
    const Image without = r.render(s, cam, false);
    const int diff = differing_pixels(with, without);
    EXPECT_GT(diff, 100) << task_name(t);         // the arm is visible
    EXPECT_LT(diff, 64 * 64 / 2) << task_name(t); // and it is not the whole frame
    // The robot-free frame does not depend on where the arm is.
    SceneState moved = s;
    moved.ee.position += Vec3(0.05, 0.0, 0.05);
    EXPECT_EQ(r.render(moved, cam, false), without);
    EXPECT_NE(r.render(moved, cam, true), with);
  }
}

TEST(KitchenRenderer, FramesShowJointStates) {
  Renderer r;
  SceneState s = sample_initial_state(TaskId::open_drawer, 2);
  const Camera cam = static_camera(s.scene, 64, 64);
  const Image closed = r.render(s, cam, false);
  s.joints.drawer = 0.22;
  EXPECT_GT(differing_pixels(r.render(s, cam, false), closed), 30);
  s = sample_initial_state(TaskId::robocasa_open_single_door, 2);
  const Image door_closed = r.render(s, static_camera(s.scene), false);
  s.joints.door = 1.5;
  EXPECT_GT(differing_pixels(r.render(s, static_camera(s.scene), false), door_closed), 100);
}

TEST(KitchenRenderer, GripperCameraSeesTheFingers) {
  Renderer r;
  const SceneState s = sample_initial_state(TaskId::open_drawer, 0);
  const Image img = r.render(s, gripper_camera(s));
  EXPECT_EQ(img.width, 84);
  int finger = 0;
  for (int y = 0; y < img.height; ++y)
    for (int x = 0; x < img.width; ++x) {
      const auto p = img.pixel(x, y);
      finger += p[0] < 60 && p[1] < 60 && p[2] < 60;
    }
  EXPECT_GT(finger, 50);
}

TEST(KitchenRenderer, PngStripRoundTrips) {
  Renderer r;
  const SceneState s = sample_initial_state(TaskId::push_into_drawer, 0);
  const Camera cam = static_camera(s.scene, 32, 32);
  const std::vector<std::vector<Image>> rows{{r.render(s, cam, true), r.render(s, cam, true), r.render(s, cam, true)},
                                             {r.render(s, cam, false), r.render(s, cam, false)}};
  const auto dir = std::filesystem::temp_directory_path() / "fec_kitchen_renderer_test";
  std::filesystem::create_directories(dir);
  const std::string path = (dir / "strip.png").string();
  write_png_strip(path, rows);
  int w = 0, h = 0, n = 0;
  unsigned char* data = stbi_load(path.c_str(), &w, &h, &n, 3);
  ASSERT_NE(data, nullptr);
  EXPECT_EQ(w, 3 * 32 + 2 * 2);
  EXPECT_EQ(h, 2 * 32 + 2);
  const Image tiled = tile_strip(rows);
  EXPECT_TRUE(std::equal(tiled.rgb.begin(), tiled.rgb.end(), data));
  // Row 1, column 0 is the robot-free frame.
  EXPECT_EQ(0, std::memcmp(data + 3 * (34 * w), rows[1][0].rgb.data(), 3 * 32));
  stbi_image_free(data);
  EXPECT_THROW(write_png((dir / "no_such_dir" / "x.png").string(), rows[0][0]), fec::IoError);
  std::filesystem::remove_all(dir);
}

}  // namespace FEC_TEST_UNIT

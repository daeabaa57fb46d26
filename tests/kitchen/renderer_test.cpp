// Tests of kitchen/renderer.hpp and kitchen/image.hpp: sizes, the z-buffer, flat colours,
// lights visibly on or off, robot-free frames, robot masks and object ids, determinism and PNG
// strips.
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

int count(const Mask& m) { return static_cast<int>(std::count(m.data.begin(), m.data.end(), std::uint8_t{1})); }

TEST(KitchenRenderer, RobotMaskIsExactlyThePixelsTheArmChanges) {
  int checked = 0;
  for (Shading shading : {Shading::flat, Shading::lambert})
    for (TaskId t : {TaskId::open_drawer, TaskId::push_into_drawer, TaskId::robocasa_open_single_door,
                     TaskId::robocasa_close_drawer})
      for (std::uint64_t seed : {0u, 1u, 2u}) {
        Renderer r({.shading = shading});
        const SceneState s = sample_initial_state(t, seed);
        const Camera cam = static_camera(s.scene, 64, 48);
        Mask mask, free_mask;
        ObjectIdImage ids, free_ids;
        const Image with = r.render(s, cam, true, {.robot_mask = &mask, .object_ids = &ids});
        const Image without = r.render(s, cam, false, {.robot_mask = &free_mask, .object_ids = &free_ids});
        // The extra planes have the camera's size and leave the colour image as it was.
        ASSERT_EQ(mask.width, 64);
        ASSERT_EQ(mask.height, 48);
        ASSERT_EQ(mask.data.size(), 64u * 48u);
        ASSERT_EQ(ids.data.size(), 64u * 48u);
        EXPECT_EQ(with, r.render(s, cam, true));
        // Robot-free: an empty mask, and no pixel names a robot part.
        EXPECT_EQ(count(free_mask), 0);
        EXPECT_EQ(std::count_if(free_ids.data.begin(), free_ids.data.end(), is_robot), 0);
        EXPECT_GT(count(mask), 100) << task_name(t);
        for (int y = 0; y < cam.height; ++y)
          for (int x = 0; x < cam.width; ++x) {
            const bool differs = pixel(with, {x, y}) != pixel(without, {x, y});
            // The arm changes exactly the pixels where it is the nearest surface...
            ASSERT_EQ(mask.at(x, y) == 1, differs) << task_name(t) << " seed " << seed << " at " << x << "," << y;
            // ...whose object id is a robot part; elsewhere the ids are the robot-free ones.
            ASSERT_EQ(is_robot(ids.at(x, y)), mask.at(x, y) == 1);
            if (!mask.at(x, y)) {
              ASSERT_EQ(ids.at(x, y), free_ids.at(x, y));
            }
          }
        ++checked;
      }
  EXPECT_EQ(checked, 24);
}

TEST(KitchenRenderer, ObjectIdsNameTheObjectAtItsProjection) {
  Renderer r;
  SceneState s = test::calvin_state(Vec3(-0.45, -0.30, 0.40));  // the arm in a corner
  s.led = true;
  const Camera cam = static_camera(SceneKind::calvin, 200, 200);
  ObjectIdImage ids;
  r.render(s, cam, true, {.object_ids = &ids});
  auto id_at = [&](const Vec3& p) { const auto [x, y] = project(cam, p); return ids.at(x, y); };
  EXPECT_EQ(id_at(layout::calvin_led().center()), ObjectId::led);
  EXPECT_EQ(id_at(layout::calvin_bulb_center()), ObjectId::lightbulb);
  EXPECT_EQ(id_at(layout::calvin_button_cap(0.0).center()), ObjectId::button);
  EXPECT_EQ(id_at(layout::calvin_switch_lever(0.0).center()), ObjectId::light_switch);
  EXPECT_EQ(id_at(layout::calvin_slider_panel(0.0).center() + Vec3(0.07, 0.0, 0.0)), ObjectId::slider);
  EXPECT_EQ(id_at(layout::calvin_slider_handle(0.0).center()), ObjectId::slider_handle);
  EXPECT_EQ(id_at(layout::calvin_drawer_handle(0.0).center()), ObjectId::drawer_handle);
  EXPECT_EQ(id_at(Vec3(0.0, 0.55, 0.315)), ObjectId::shelf);
  EXPECT_EQ(id_at(Vec3(0.45, 0.10, 0.0)), ObjectId::table);
  for (int b = 0; b < s.num_blocks; ++b)
    EXPECT_EQ(object_name(id_at(s.blocks[b].position)), "block_" + std::string(kBlockNames[b]));
  EXPECT_EQ(ids.at(0, 0), ObjectId::none);  // the sky above the scene
  // The arm's palm and elbow: the gripper and the arm.
  const ArmPose arm = solve_arm(s.scene, s.ee);
  EXPECT_EQ(id_at(arm.tcp - 0.055 * arm.tool.col(2)), ObjectId::gripper);
  // The elbow of this corner pose is outside the frame: test the first point of the forearm
  // (elbow to tool) that projects inside it.
  bool forearm_in_view = false;
  for (int i = 0; i <= 6 && !forearm_in_view; ++i) {
    const Vec3 p = arm.elbow + (0.1 * i) * (arm.tcp - arm.elbow);
    const auto [x, y] = project(cam, p);
    if (x < 0 || y < 0 || x >= cam.width || y >= cam.height) continue;
    forearm_in_view = true;
    EXPECT_EQ(ids.at(x, y), ObjectId::robot) << "forearm point " << i;
  }
  EXPECT_TRUE(forearm_in_view);
  // The nearer of two blocks on one ray wins, as for the colours; moved aside, the other shows.
  SceneState z = test::calvin_state(Vec3(0.0, -0.25, 0.4));
  z.blocks[0].position = Vec3(0.0, 0.10, layout::kBlockHalf);
  z.blocks[1].position = Vec3(0.0, 0.22, layout::kBlockHalf);
  const Camera low{Vec3(0.0, -0.30, layout::kBlockHalf), Vec3(0.0, 0.5, layout::kBlockHalf), Vec3::UnitZ(), 40.0, 64, 64};
  r.render(z, low, false, {.object_ids = &ids});
  EXPECT_EQ(ids.at(32, 32), ObjectId::block_red);
  z.blocks[0].position.x() = 0.3;
  r.render(z, low, false, {.object_ids = &ids});
  EXPECT_EQ(ids.at(32, 32), ObjectId::block_blue);
  // RoboCasa: the door, its handle and the counter.
  SceneState rc = test::robocasa_state(Vec3(0.45, -0.30, 0.25));
  const Camera rcam = static_camera(SceneKind::robocasa, 200, 200);
  r.render(rc, rcam, true, {.object_ids = &ids});
  auto rc_at = [&](const Vec3& p) { const auto [x, y] = project(rcam, p); return ids.at(x, y); };
  const Vec3 door = layout::robocasa_hinge() + 0.2 * layout::robocasa_door_u(0.0) + Vec3(0, 0, -0.45);
  EXPECT_EQ(rc_at(door), ObjectId::door);
  EXPECT_EQ(rc_at(layout::handle_bar(rc, Handle::door).center()), ObjectId::door_handle);
  EXPECT_EQ(rc_at(layout::robocasa_drawer_handle(0.0).center()), ObjectId::drawer_handle);
  EXPECT_EQ(rc_at(Vec3(-0.30, 0.45, 0.04)), ObjectId::counter);
  EXPECT_EQ(object_name(ObjectId::light_switch), "light_switch");
}

TEST(KitchenRenderer, GripperCameraMaskShowsTheGripper) {
  Renderer r;
  const SceneState s = sample_initial_state(TaskId::open_drawer, 0);
  Mask mask;
  ObjectIdImage ids;
  const Image img = r.render(s, gripper_camera(s), true, {.robot_mask = &mask, .object_ids = &ids});
  EXPECT_EQ(mask.width, 84);
  EXPECT_GT(count(mask), 50);
  EXPECT_LT(count(mask), 84 * 84 / 2);
  int fingers = 0;
  for (std::size_t i = 0; i < ids.data.size(); ++i) {
    ASSERT_EQ(is_robot(ids.data[i]), mask.data[i] == 1) << i;
    fingers += ids.data[i] == ObjectId::gripper;
  }
  EXPECT_GT(fingers, 50);
  const Image free = r.render(s, gripper_camera(s), false);
  for (int y = 0; y < img.height; ++y)
    for (int x = 0; x < img.width; ++x)
      ASSERT_EQ(mask.at(x, y) == 1, pixel(img, {x, y}) != pixel(free, {x, y})) << x << "," << y;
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

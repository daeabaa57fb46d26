// kitchen/renderer.hpp: a software rasteriser with a z-buffer that draws a SceneState, with or
// without the arm, from a static camera or the gripper camera.
//
// Everything is boxes (axis-aligned furniture, oriented arm links and door) and low-poly
// spheres (bulb, arm joints). Faces are culled by their world normal, clipped at the near
// plane, filled with edge functions at pixel centres and depth-tested on 1/z. Shading is flat
// (the base colour) or Lambert per face (ambient + diffuse from one directional light); lit
// lights (LED, bulb) are emissive. Robot-free mode draws the same scene without the arm: the
// digital-twin "transparent" frame the paper's inpainting starts from.
//
// Besides colour, the z-buffer keeps which object won each pixel, so a render can also give
// the per-pixel object ids and the robot mask (the pixels whose nearest surface is the arm,
// its base or the gripper): the masks the video-diffusion metrics (PSNR on robot pixels) need.
#pragma once

#include <algorithm>
#include <array>
#include <ostream>
#include <cmath>
#include <cstdint>
#include <string_view>
#include <vector>

#include <Eigen/Geometry>

#include "kitchen/image.hpp"
#include "kitchen/robot.hpp"

namespace fec::kitchen {

struct Rgb {
  float r = 0, g = 0, b = 0;
};

enum class Shading { flat, lambert };

/// What a pixel shows: the object whose surface is nearest there. Static mounts belong to the
/// object they carry (the button's base to `button`, the switch rail to `light_switch`, the
/// bulb socket to `lightbulb`); `drawer` is the front and tray of either scene's drawer.
enum class ObjectId : std::uint8_t {
  none,  ///< nothing drawn: the background
  floor,
  table,  ///< CALVIN table top, legs and drawer housing
  drawer,
  drawer_handle,
  shelf,  ///< CALVIN back shelf: body, top, cubby
  slider,
  slider_handle,
  light_switch,
  lightbulb,
  button,
  led,
  block_red,
  block_blue,
  block_pink,
  cabinet,  ///< RoboCasa cabinet body and the panel under the drawer
  counter,
  door,
  door_handle,
  robot,    ///< arm: base, links, joints
  gripper,  ///< wrist-to-palm link, palm, fingers
};

inline constexpr int kNumObjectIds = static_cast<int>(ObjectId::gripper) + 1;

/// The ids' names, in enum order (object_name()).
inline constexpr std::array<std::string_view, kNumObjectIds> kObjectNames = {
    "none", "floor", "table", "drawer", "drawer_handle", "shelf", "slider", "slider_handle",
    "light_switch", "lightbulb", "button", "led", "block_red", "block_blue", "block_pink",
    "cabinet", "counter", "door", "door_handle", "robot", "gripper"};

inline std::string_view object_name(ObjectId id) {
  const int i = static_cast<int>(id);
  return i >= 0 && i < kNumObjectIds ? kObjectNames[static_cast<std::size_t>(i)] : std::string_view("invalid");
}

/// Prints the id's name (gtest and error messages).
inline std::ostream& operator<<(std::ostream& os, ObjectId id) { return os << object_name(id); }

/// Part of the robot (what a robot-free render leaves out).
inline bool is_robot(ObjectId id) { return id == ObjectId::robot || id == ObjectId::gripper; }

using ObjectIdImage = LabelImage<ObjectId>;

/// Optional per-pixel outputs of a render besides the colour image; each is resized to the
/// camera and its buffer reused (no allocation once it has the size).
struct RenderTargets {
  Mask* robot_mask = nullptr;           ///< 1 where the nearest surface is the robot, else 0
  ObjectIdImage* object_ids = nullptr;  ///< the object of the nearest surface, per pixel
};

/// A pinhole camera; `fov_y_deg` is the vertical field of view.
struct Camera {
  Vec3 eye = Vec3::Zero();
  Vec3 target = Vec3::UnitY();
  Vec3 up = Vec3::UnitZ();
  double fov_y_deg = 45.0;
  int width = 64;
  int height = 64;
};

/// The fixed camera that sees the whole scene (CALVIN's static camera is 200x200).
inline Camera static_camera(SceneKind scene, int width = 64, int height = 64) {
  if (scene == SceneKind::calvin)
    return {Vec3(0.85, -1.15, 1.05), Vec3(0.0, 0.12, 0.02), Vec3::UnitZ(), 44.0, width, height};
  return {Vec3(-0.90, -0.95, 0.60), Vec3(0.04, 0.06, -0.16), Vec3::UnitZ(), 42.0, width, height};
}

/// The camera in the gripper, looking along the approach axis (CALVIN's is 84x84).
inline Camera gripper_camera(const SceneState& s, int width = 84, int height = 84) {
  const Eigen::Matrix3d r = tool_rotation(s.ee.orientation);
  const Vec3 d = r.col(2);
  return {s.ee.position - 0.04 * d, s.ee.position + 0.3 * d, -r.col(1), 75.0, width, height};
}

/// Colours of the scene (linear 0..1).
namespace palette {
inline constexpr Rgb kSky{0.80, 0.84, 0.90};
inline constexpr Rgb kFloor{0.42, 0.42, 0.45};
inline constexpr Rgb kWood{0.62, 0.45, 0.28};
inline constexpr Rgb kWoodDark{0.45, 0.31, 0.18};
inline constexpr Rgb kDrawer{0.78, 0.64, 0.42};
inline constexpr Rgb kHandle{0.15, 0.15, 0.17};
inline constexpr Rgb kCubby{0.12, 0.10, 0.09};
inline constexpr Rgb kSlider{0.25, 0.50, 0.55};
inline constexpr Rgb kSwitch{0.95, 0.55, 0.10};
inline constexpr Rgb kButtonBase{0.10, 0.10, 0.10};
inline constexpr Rgb kButtonCap{0.85, 0.85, 0.85};
inline constexpr Rgb kLedOn{0.20, 1.00, 0.30};
inline constexpr Rgb kLedOff{0.06, 0.22, 0.09};
inline constexpr Rgb kBulbOn{1.00, 0.95, 0.40};
inline constexpr Rgb kBulbOff{0.45, 0.45, 0.42};
inline constexpr std::array<Rgb, 3> kBlocks{{{0.85, 0.10, 0.10}, {0.12, 0.30, 0.90}, {1.00, 0.50, 0.78}}};
inline constexpr Rgb kCabinet{0.90, 0.88, 0.82};
inline constexpr Rgb kCabinetFront{0.80, 0.77, 0.70};
inline constexpr Rgb kDoor{0.70, 0.80, 0.88};
inline constexpr Rgb kCounter{0.30, 0.30, 0.32};
inline constexpr Rgb kRobot{0.93, 0.93, 0.93};
inline constexpr Rgb kRobotJoint{0.35, 0.35, 0.38};
inline constexpr Rgb kGripper{0.20, 0.20, 0.22};
}  // namespace palette

class Renderer {
 public:
  struct Options {
    Shading shading = Shading::lambert;
  };

  Renderer() = default;
  explicit Renderer(Options options) : options_(options) {}

  /// Renders `s` seen by `cam`; with_robot = false gives the robot-free frame. `extra` asks
  /// for the robot mask and object ids of the same render.
  Image render(const SceneState& s, const Camera& cam, bool with_robot = true, RenderTargets extra = {}) {
    Image out;
    render_into(s, cam, with_robot, out, extra);
    return out;
  }

  /// As render(), into `out` (its buffer is reused: no allocation once it has the size).
  void render_into(const SceneState& s, const Camera& cam, bool with_robot, Image& out, RenderTargets extra = {}) {
    FEC_CHECK(cam.width > 0 && cam.height > 0 && cam.width <= 4096 && cam.height <= 4096, ValueError,
              "Renderer::render(): camera size must be in 1..4096, got ", cam.width, "x", cam.height);
    FEC_CHECK(cam.fov_y_deg > 1.0 && cam.fov_y_deg < 170.0, ValueError,
              "Renderer::render(): fov_y_deg must be in (1, 170), got ", cam.fov_y_deg);
    begin(cam, out);
    if (s.scene == SceneKind::calvin)
      draw_calvin(s);
    else
      draw_robocasa(s);
    if (with_robot) draw_robot(s);
    image_ = nullptr;
    if (extra.object_ids) {
      resize(*extra.object_ids, cam);
      std::copy(ids_.begin(), ids_.end(), extra.object_ids->data.begin());
    }
    if (extra.robot_mask) {
      resize(*extra.robot_mask, cam);
      std::transform(ids_.begin(), ids_.end(), extra.robot_mask->data.begin(),
                     [](ObjectId id) { return static_cast<std::uint8_t>(is_robot(id)); });
    }
  }

 private:
  struct ScreenVertex {
    float x, y, iz;  // pixel coordinates and 1/depth
  };

  // ---- frame setup ----------------------------------------------------------------------------
  template <class T>
  static void resize(LabelImage<T>& plane, const Camera& cam) {
    plane.width = cam.width;
    plane.height = cam.height;
    plane.data.resize(static_cast<std::size_t>(cam.width) * cam.height);
  }

  void begin(const Camera& cam, Image& out) {
    out.width = cam.width;
    out.height = cam.height;
    const std::size_t n = static_cast<std::size_t>(cam.width) * cam.height;
    out.rgb.resize(3 * n);
    const std::uint8_t sky[3] = {to_byte(palette::kSky.r), to_byte(palette::kSky.g), to_byte(palette::kSky.b)};
    for (std::size_t i = 0; i < n; ++i) std::copy_n(sky, 3, out.rgb.data() + 3 * i);
    depth_.assign(n, 0.0f);
    ids_.assign(n, ObjectId::none);
    image_ = &out;
    eye_ = cam.eye;
    const Vec3 f = (cam.target - cam.eye).normalized();
    const Vec3 r = f.cross(cam.up).normalized();
    const Vec3 u = r.cross(f);
    view_.row(0) = r.transpose();
    view_.row(1) = u.transpose();
    view_.row(2) = f.transpose();
    focal_ = 0.5 * cam.height / std::tan(0.5 * cam.fov_y_deg * std::numbers::pi / 180.0);
    cx_ = 0.5 * cam.width;
    cy_ = 0.5 * cam.height;
  }

  static std::uint8_t to_byte(float v) { return static_cast<std::uint8_t>(std::clamp(v, 0.0f, 1.0f) * 255.0f + 0.5f); }

  Rgb shade(Rgb c, const Vec3& normal, bool emissive) const {
    if (emissive || options_.shading == Shading::flat) return c;
    static const Vec3 light = Vec3(0.35, -0.55, 1.0).normalized();
    const float k = static_cast<float>(0.38 + 0.62 * std::max(0.0, normal.dot(light)));
    return {c.r * k, c.g * k, c.b * k};
  }

  // ---- primitives -------------------------------------------------------------------------------
  /// A quad (a, b, c, d in order) with outward normal n; culled when it faces away.
  void draw_quad(const Vec3& a, const Vec3& b, const Vec3& c, const Vec3& d, const Vec3& n, Rgb color, bool emissive) {
    if (n.dot(a - eye_) >= 0.0) return;
    const Rgb lit = shade(color, n, emissive);
    draw_triangle(a, b, c, lit);
    draw_triangle(a, c, d, lit);
  }

  /// Oriented box: centre, rotation (columns = box axes), half extents.
  void draw_obox(const Vec3& c, const Eigen::Matrix3d& rot, const Vec3& h, Rgb color, bool emissive = false) {
    const Vec3 ax = rot.col(0) * h.x(), ay = rot.col(1) * h.y(), az = rot.col(2) * h.z();
    for (int axis = 0; axis < 3; ++axis)
      for (int side = -1; side <= 1; side += 2) {
        const Vec3 n = side * rot.col(axis);
        const Vec3 u = axis == 0 ? ay : (axis == 1 ? az : ax);
        const Vec3 v = axis == 0 ? az : (axis == 1 ? ax : ay);
        const Vec3 fc = c + (axis == 0 ? ax : (axis == 1 ? ay : az)) * side;
        draw_quad(fc - u - v, fc + u - v, fc + u + v, fc - u + v, n, color, emissive);
      }
  }

  void draw_box(const Aabb& b, Rgb color, bool emissive = false) {
    draw_obox(b.center(), Eigen::Matrix3d::Identity(), b.half(), color, emissive);
  }

  /// A square-section bar from a to b.
  void draw_link(const Vec3& a, const Vec3& b, double half_width, Rgb color) {
    const Vec3 z = (b - a).normalized();
    const Vec3 x = (std::abs(z.z()) < 0.9 ? z.cross(Vec3::UnitZ()) : z.cross(Vec3::UnitX())).normalized();
    Eigen::Matrix3d rot;
    rot << x, z.cross(x), z;
    draw_obox(0.5 * (a + b), rot, Vec3(half_width, half_width, 0.5 * (b - a).norm()), color);
  }

  /// Sphere as a once-subdivided octahedron (32 faces).
  void draw_sphere(const Vec3& c, double radius, Rgb color, bool emissive = false) {
    for (const auto& f : sphere_faces()) {
      const Vec3 a = c + radius * f[0], b = c + radius * f[1], d = c + radius * f[2];
      const Vec3 n = (f[0] + f[1] + f[2]).normalized();
      if (n.dot(a - eye_) >= 0.0) continue;
      draw_triangle(a, b, d, shade(color, n, emissive));
    }
  }

  static const std::vector<std::array<Vec3, 3>>& sphere_faces() {
    static const std::vector<std::array<Vec3, 3>> faces = [] {
      const std::array<Vec3, 6> v{Vec3::UnitX(), -Vec3::UnitX(), Vec3::UnitY(), -Vec3::UnitY(), Vec3::UnitZ(), -Vec3::UnitZ()};
      const int tri[8][3] = {{0, 2, 4}, {2, 1, 4}, {1, 3, 4}, {3, 0, 4}, {2, 0, 5}, {1, 2, 5}, {3, 1, 5}, {0, 3, 5}};
      std::vector<std::array<Vec3, 3>> out;
      for (const auto& t : tri) {
        const Vec3 a = v[t[0]], b = v[t[1]], c = v[t[2]];
        const Vec3 ab = (a + b).normalized(), bc = (b + c).normalized(), ca = (c + a).normalized();
        out.push_back({a, ab, ca});
        out.push_back({ab, b, bc});
        out.push_back({ca, bc, c});
        out.push_back({ab, bc, ca});
      }
      return out;
    }();
    return faces;
  }

  // ---- rasterisation ----------------------------------------------------------------------------
  void draw_triangle(const Vec3& a, const Vec3& b, const Vec3& c, Rgb color) {
    constexpr double near = 0.01;
    std::array<Vec3, 3> in{view_ * (a - eye_), view_ * (b - eye_), view_ * (c - eye_)};
    int behind = 0;
    for (const auto& p : in) behind += p.z() < near;
    if (behind == 3) return;
    if (behind == 0) {
      fill(project(in[0]), project(in[1]), project(in[2]), color);
      return;
    }
    // Sutherland-Hodgman against z = near; at most 4 vertices remain.
    std::array<Vec3, 4> poly;
    int n = 0;
    for (int i = 0; i < 3; ++i) {
      const Vec3& p = in[i];
      const Vec3& q = in[(i + 1) % 3];
      const bool p_in = p.z() >= near, q_in = q.z() >= near;
      if (p_in) poly[n++] = p;
      if (p_in != q_in) poly[n++] = p + (q - p) * ((near - p.z()) / (q.z() - p.z()));
    }
    const ScreenVertex s0 = project(poly[0]);
    for (int i = 1; i + 1 < n; ++i) fill(s0, project(poly[i]), project(poly[i + 1]), color);
  }

  ScreenVertex project(const Vec3& p) const {
    const double iz = 1.0 / p.z();
    return {static_cast<float>(cx_ + focal_ * p.x() * iz), static_cast<float>(cy_ - focal_ * p.y() * iz),
            static_cast<float>(iz)};
  }

  void fill(ScreenVertex v0, ScreenVertex v1, ScreenVertex v2, Rgb color) {
    float area = (v1.x - v0.x) * (v2.y - v0.y) - (v1.y - v0.y) * (v2.x - v0.x);
    if (std::abs(area) < 1e-9f) return;
    if (area < 0) {
      std::swap(v1, v2);
      area = -area;
    }
    const int w = image_->width, h = image_->height;
    const int x0 = std::max(0, static_cast<int>(std::floor(std::min({v0.x, v1.x, v2.x}))));
    const int x1 = std::min(w - 1, static_cast<int>(std::ceil(std::max({v0.x, v1.x, v2.x}))));
    const int y0 = std::max(0, static_cast<int>(std::floor(std::min({v0.y, v1.y, v2.y}))));
    const int y1 = std::min(h - 1, static_cast<int>(std::ceil(std::max({v0.y, v1.y, v2.y}))));
    if (x0 > x1 || y0 > y1) return;
    const std::uint8_t rgb[3] = {to_byte(color.r), to_byte(color.g), to_byte(color.b)};
    // Edge functions e_i(p) = A_i x + B_i y + C_i, positive inside; e_i weights vertex i.
    const float a0 = v1.y - v2.y, b0 = v2.x - v1.x, c0 = v1.x * v2.y - v2.x * v1.y;
    const float a1 = v2.y - v0.y, b1 = v0.x - v2.x, c1 = v2.x * v0.y - v0.x * v2.y;
    const float a2 = v0.y - v1.y, b2 = v1.x - v0.x, c2 = v0.x * v1.y - v1.x * v0.y;
    const float inv_area = 1.0f / area;
    // Depth 1/z is affine in screen space: iz(p) = (e0 iz0 + e1 iz1 + e2 iz2) / area.
    const float za = (a0 * v0.iz + a1 * v1.iz + a2 * v2.iz) * inv_area;
    const float zb = (b0 * v0.iz + b1 * v1.iz + b2 * v2.iz) * inv_area;
    const float zc = (c0 * v0.iz + c1 * v1.iz + c2 * v2.iz) * inv_area;
    for (int y = y0; y <= y1; ++y) {
      const float py = y + 0.5f;
      const float px0 = x0 + 0.5f;
      float e0 = a0 * px0 + b0 * py + c0;
      float e1 = a1 * px0 + b1 * py + c1;
      float e2 = a2 * px0 + b2 * py + c2;
      float iz = za * px0 + zb * py + zc;
      float* drow = depth_.data() + static_cast<std::size_t>(y) * w;
      ObjectId* irow = ids_.data() + static_cast<std::size_t>(y) * w;
      std::uint8_t* crow = image_->rgb.data() + 3 * static_cast<std::size_t>(y) * w;
      for (int x = x0; x <= x1; ++x) {
        if (e0 >= 0 && e1 >= 0 && e2 >= 0 && iz > drow[x]) {
          drow[x] = iz;
          irow[x] = id_;
          crow[3 * x] = rgb[0];
          crow[3 * x + 1] = rgb[1];
          crow[3 * x + 2] = rgb[2];
        }
        e0 += a0;
        e1 += a1;
        e2 += a2;
        iz += za;
      }
    }
  }

  // ---- scenes ----------------------------------------------------------------------------------
  // Each group of primitives first names its object (id_), which fill() writes next to the depth.
  void draw_floor() {
    id_ = ObjectId::floor;
    draw_box(box(-3.0, 3.0, -3.0, 3.0, layout::kFloorZ - 0.02, layout::kFloorZ), palette::kFloor);
  }

  void draw_calvin(const SceneState& s) {
    using namespace layout;
    namespace pal = palette;
    draw_floor();
    id_ = ObjectId::table;
    draw_box(calvin_table_top(), pal::kWood);
    for (double x : {-0.57, 0.57})
      for (double y : {0.03, 0.57}) draw_box(box(x - 0.025, x + 0.025, y - 0.025, y + 0.025, kFloorZ, -0.04), pal::kWoodDark);
    draw_box(calvin_drawer_housing(), pal::kWoodDark);
    const double q = s.joints.drawer;
    id_ = ObjectId::drawer;
    draw_box(calvin_drawer_front(q), pal::kDrawer);
    for (const Aabb& part : calvin_drawer_tray(q)) draw_box(part, pal::kDrawer);
    id_ = ObjectId::drawer_handle;
    const Aabb handle = calvin_drawer_handle(q);
    draw_box(handle, pal::kHandle);
    for (double x : {handle.lo.x() + 0.01, handle.hi.x() - 0.01})
      draw_box(box(x - 0.006, x + 0.006, handle.hi.y(), -q, -0.131, -0.119), pal::kHandle);
    id_ = ObjectId::shelf;
    draw_box(calvin_shelf_body(), pal::kWood);
    draw_box(calvin_shelf_top(), pal::kWoodDark);
    draw_box(calvin_shelf_opening(), pal::kCubby);
    id_ = ObjectId::slider;
    draw_box(calvin_slider_panel(s.joints.slider), pal::kSlider);
    id_ = ObjectId::slider_handle;
    draw_box(calvin_slider_handle(s.joints.slider), pal::kHandle);
    id_ = ObjectId::light_switch;
    draw_box(calvin_switch_rail(), pal::kHandle);
    draw_box(calvin_switch_lever(s.joints.light_switch), pal::kSwitch);
    id_ = ObjectId::lightbulb;
    draw_box(calvin_bulb_socket(), pal::kHandle);
    draw_sphere(calvin_bulb_center(), kBulbRadius, s.lightbulb ? pal::kBulbOn : pal::kBulbOff, s.lightbulb);
    id_ = ObjectId::button;
    draw_box(calvin_button_base(), pal::kButtonBase);
    draw_box(calvin_button_cap(s.joints.button), pal::kButtonCap);
    id_ = ObjectId::led;
    draw_box(calvin_led(), s.led ? pal::kLedOn : pal::kLedOff, s.led);
    for (int b = 0; b < s.num_blocks; ++b) {
      id_ = static_cast<ObjectId>(static_cast<int>(ObjectId::block_red) + b);
      const Vec3& p = s.blocks[b].position;
      draw_box({p.array() - kBlockHalf, p.array() + kBlockHalf}, pal::kBlocks[b]);
    }
  }

  void draw_robocasa(const SceneState& s) {
    using namespace layout;
    namespace pal = palette;
    draw_floor();
    id_ = ObjectId::cabinet;
    draw_box(robocasa_body(), pal::kCabinet);
    id_ = ObjectId::counter;
    draw_box(robocasa_counter(), pal::kCounter);
    id_ = ObjectId::cabinet;
    draw_box(robocasa_left_panel(), pal::kCabinetFront);
    const double q = s.joints.drawer;
    id_ = ObjectId::drawer;
    draw_box(robocasa_drawer_front(q), pal::kCabinetFront);
    for (const Aabb& part : robocasa_drawer_tray(q)) draw_box(part, pal::kCabinetFront);
    id_ = ObjectId::drawer_handle;
    draw_box(robocasa_drawer_handle(q), pal::kHandle);
    // The door: an oriented slab hinged at its left edge, with a vertical handle bar.
    const double a = s.joints.door;
    const Vec3 u = robocasa_door_u(a), n = robocasa_door_n(a);
    Eigen::Matrix3d rot;
    rot << u, n, Vec3::UnitZ();
    const double zc = 0.5 * (kDoorZ0 + kDoorZ1);
    const Vec3 center = robocasa_hinge() + 0.5 * kDoorWidth * u + Vec3(0, 0, zc);
    id_ = ObjectId::door;
    draw_obox(center, rot, Vec3(0.5 * kDoorWidth, 0.5 * kDoorThickness, 0.5 * (kDoorZ1 - kDoorZ0)), pal::kDoor);
    id_ = ObjectId::door_handle;
    const HandleBar bar = handle_bar(s, Handle::door);
    draw_obox(bar.center(), rot, Vec3(0.01, 0.01, 0.5 * (bar.b - bar.a).norm()), pal::kHandle);
  }

  void draw_robot(const SceneState& s) {
    namespace pal = palette;
    const ArmPose p = solve_arm(s.scene, s.ee);
    id_ = ObjectId::robot;
    draw_box(box(p.base.x() - 0.08, p.base.x() + 0.08, p.base.y() - 0.08, p.base.y() + 0.08, layout::kFloorZ, p.base.z()),
             pal::kRobotJoint);
    draw_link(p.base, p.shoulder, 0.05, pal::kRobot);
    draw_sphere(p.shoulder, 0.06, pal::kRobotJoint);
    draw_link(p.shoulder, p.elbow, 0.04, pal::kRobot);
    draw_sphere(p.elbow, 0.05, pal::kRobotJoint);
    draw_link(p.elbow, p.wrist, 0.035, pal::kRobot);
    draw_sphere(p.wrist, 0.04, pal::kRobotJoint);
    id_ = ObjectId::gripper;
    const Vec3 fx = p.tool.col(0), d = p.tool.col(2);
    const Vec3 palm = p.tcp - 0.055 * d;
    draw_link(p.wrist, palm, 0.022, pal::kGripper);
    draw_obox(palm, p.tool, Vec3(0.05, 0.022, 0.012), pal::kGripper);
    const double gap = 0.008 + 0.03 * p.opening;
    for (int side = -1; side <= 1; side += 2)
      draw_obox(p.tcp - 0.018 * d + side * gap * fx, p.tool, Vec3(0.006, 0.012, 0.026), pal::kGripper);
  }

  Options options_{};
  Image* image_ = nullptr;
  std::vector<float> depth_;
  std::vector<ObjectId> ids_;   // the object that won each pixel's depth test
  ObjectId id_ = ObjectId::none;  // the object being drawn
  Eigen::Matrix3d view_ = Eigen::Matrix3d::Identity();
  Vec3 eye_ = Vec3::Zero();
  double focal_ = 1.0, cx_ = 0.0, cy_ = 0.0;
};

}  // namespace fec::kitchen

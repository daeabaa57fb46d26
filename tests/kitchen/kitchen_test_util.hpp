// Shared helpers of the kitchen tests: exact state comparison and scripted moves.
#pragma once

#include <gtest/gtest.h>

#include <kitchen/bc.hpp>
#include <kitchen/env.hpp>

#include "fec/encoders/conv_encoder.hpp"

namespace fec::kitchen::test {

using SmallBCPolicy = policy::BCPolicy<encoders::ConvEncoder<float>>;

/// A tiny future-conditioned BC policy for the kitchen's 16x16 frames (K = 3, T = 4, B = 2,
/// d_g = 5, two tasks): fast to run, the kitchen's proprioception unless `proprio` says otherwise.
inline SmallBCPolicy small_bc_policy(index_t proprio = kProprioDim, bool future = true) {
  Generator gen(0);
  encoders::ConvEncoder<float> e(
      {.in_channels = 3, .width = 4, .depth = 3, .max_width = 8, .embedding_dim = 6, .groups = 0, .pool_size = 2}, gen);
  policy::BCPolicyOptions o;
  o.history = 3;
  o.proprio_dim = proprio;
  o.use_future = future;
  o.future = {.frames = 4, .bins = 2, .cond_dim = 5};
  o.num_tasks = 2;
  o.hidden = {16};
  o.obs_dim = 8;
  return SmallBCPolicy(std::move(e), o, gen);
}

/// Exact equality of two states (every field), through their full JSON plus the fields the
/// JSON does not carry.
inline bool same_state(const SceneState& a, const SceneState& b) {
  if (to_json(a) != to_json(b)) return false;
  if (a.ee.grasp_offset != b.ee.grasp_offset) return false;
  for (int i = 0; i < a.num_blocks; ++i)
    if (a.blocks[i].touched != b.blocks[i].touched) return false;
  return true;
}

/// An action that moves the tool centre point by `d` metres (|d_i| <= 0.02), gripper command `g`.
inline std::array<double, 7> move(const Vec3& d, double g = 1.0) {
  return {d.x() / kPositionStep, d.y() / kPositionStep, d.z() / kPositionStep, 0, 0, 0, g};
}

/// Steps the state straight towards `target` (one contact resolution per step) until there.
inline void drive_to(SceneState& s, const Vec3& target, double g = 1.0, int max_steps = 400) {
  for (int k = 0; k < max_steps && (target - s.ee.position).norm() > 1e-9; ++k) {
    Vec3 d = target - s.ee.position;
    for (int i = 0; i < 3; ++i) d[i] = std::clamp(d[i], -kPositionStep, kPositionStep);
    const Vec3 before = s.ee.position;
    const auto a = move(d, g);
    apply_action(s, a);
    resolve_contacts(s, before);
  }
}

/// A CALVIN state with everything at rest, the gripper open at `ee`, blocks far from the drawer.
inline SceneState calvin_state(const Vec3& ee = Vec3(0.0, 0.05, 0.2)) {
  SceneState s;
  s.scene = SceneKind::calvin;
  s.num_blocks = 3;
  s.blocks[0].position = Vec3(-0.20, 0.30, layout::kBlockHalf);
  s.blocks[1].position = Vec3(-0.05, 0.30, layout::kBlockHalf);
  s.blocks[2].position = Vec3(-0.30, 0.05, layout::kBlockHalf);
  s.ee.position = ee;
  return s;
}

inline SceneState robocasa_state(const Vec3& ee = Vec3(0.0, -0.08, 0.12)) {
  SceneState s;
  s.scene = SceneKind::robocasa;
  s.ee.position = ee;
  return s;
}

}  // namespace fec::kitchen::test

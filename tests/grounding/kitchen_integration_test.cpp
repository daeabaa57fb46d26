// The grounding pipeline against the analytic kitchen (examples/kitchen): over seeded
// initial states of every task, each of the kitchen's instructions (evaluation string and
// training variants) grounds to its task, and the robot-free rollout of the spec meets the
// kitchen's own success oracle. The kitchen writes the scene JSON; the library only reads it.
#include <gtest/gtest.h>

#include <cstdio>

#include <kitchen/tasks.hpp>

#include "grounding_fixtures.hpp"

using namespace fec::grounding;
namespace k = fec::kitchen;

TEST(KitchenIntegration, InstructionsGroundAndRolloutsMeetTheKitchenOracle) {
  constexpr int kSeeds = 50;
  const Ontology calvin = fec::test::kitchen("calvin"), robocasa = fec::test::kitchen("robocasa");
  RuleReasoner reasoner;
  int grounded = 0, oracle = 0, total = 0;
  for (const auto& info : k::kTasks) {
    const Ontology& o = info.scene == k::SceneKind::calvin ? calvin : robocasa;
    for (int seed = 0; seed < kSeeds; ++seed) {
      const k::SceneState ks = k::sample_initial_state(info.id, static_cast<std::uint64_t>(seed));
      const Ontology oi = o.initialise(SceneState::from_json(k::to_json(ks)));
      for (auto instruction : k::instructions(info.id)) {
        ++total;
        Grounding g;
        try {
          g = reasoner.ground(instruction, oi);
        } catch (const GroundingError& e) {
          ADD_FAILURE() << info.name << " seed " << seed << " \"" << instruction << "\": " << e.what();
          continue;
        }
        EXPECT_EQ(g.spec.task, info.name) << instruction;
        grounded += g.spec.task == info.name;
        const Rollout r = roll_out(g.spec, oi);
        const bool ok = k::task_success(info.id, k::scene_state_from_json(r.frames.front().to_json()),
                                        k::scene_state_from_json(r.frames.back().to_json()));
        EXPECT_TRUE(ok) << info.name << " seed " << seed;
        EXPECT_TRUE(check_completion(g.spec, r.frames.front(), r.frames.back()).success);
        oracle += ok;
      }
    }
  }
  std::printf("[ figure ] kitchen instructions grounded to their task: %d / %d; rollouts meeting the kitchen oracle: %d / %d\n",
              grounded, total, oracle, total);
}

TEST(KitchenIntegration, EverySampledSceneInitialisesTheOntology) {
  const Ontology calvin = fec::test::kitchen("calvin"), robocasa = fec::test::kitchen("robocasa");
  for (const auto scene : {k::SceneKind::calvin, k::SceneKind::robocasa}) {
    fec::Generator gen(7);
    for (int i = 0; i < 200; ++i) {
      const SceneState s = SceneState::from_json(k::to_json(k::sample_scene(scene, gen)));
      EXPECT_NO_THROW((scene == k::SceneKind::calvin ? calvin : robocasa).initialise(s)) << s.to_json().dump();
    }
  }
}

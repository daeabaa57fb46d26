// grounding_rollout: the grounding pipeline end to end on the analytic kitchen.
//
// For each of the ten kitchen tasks: take the kitchen's seeded initial state, ground the
// task's evaluation instruction with the rule reasoner, print the TaskSpec, roll the spec
// out (robot-free digital twin, T frames), check completion twice (the spec's success rule
// and the kitchen's own task oracle on the final state) and render every frame without the
// robot. Writes <out>/<task>.png (one strip per task) and <out>/rollouts.png (one row per task).
//
//   grounding_rollout --out grounding_rollouts --size 96 --seed 0
#define STB_IMAGE_WRITE_IMPLEMENTATION
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

#include <fec/grounding.hpp>
#include <kitchen/renderer.hpp>
#include <kitchen/tasks.hpp>

#include "kitchen_seed.hpp"

int main(int argc, char** argv) {
  namespace g = fec::grounding;
  namespace k = fec::kitchen;
  CLI::App app{"grounding_rollout: spec and robot-free rollout strip for each kitchen task"};
  std::string out = "grounding_rollouts", ontology_path = FEC_KITCHEN_ONTOLOGY;
  int size = 96;
  std::uint64_t seed = 0;
  app.add_option("--out", out, "output folder")->capture_default_str();
  app.add_option("--size", size, "frame width and height (pixels)")->check(CLI::Range(16, 1024))->capture_default_str();
  app.add_option("--seed", seed, "kitchen seed of the initial states")->capture_default_str();
  app.add_option("--ontology", ontology_path, "ontology JSON file")->capture_default_str();
  CLI11_PARSE(app, argc, argv);
  try {
    std::filesystem::create_directories(out);
    k::Renderer renderer;
    g::RuleReasoner reasoner;
    std::vector<std::vector<k::Image>> rows;
    int failures = 0;
    for (const auto& info : k::kTasks) {
      const std::string task(info.name), scene(k::scene_name(info.scene));
      const g::SceneState start = fec::examples::kitchen_seed_state(task + ":" + std::to_string(seed));
      const g::Ontology ontology = g::load_ontology(ontology_path, scene).initialise(start);
      const g::Grounding grounding = reasoner.ground(info.instruction, ontology);
      const g::TaskSpec& spec = grounding.spec;
      std::cout << "== " << task << ": \"" << info.instruction << "\"\n" << spec.to_json().dump(2) << "\n";
      const g::Rollout rollout = g::roll_out(spec, ontology);
      const bool rule_ok = g::check_completion(spec, rollout.frames.front(), rollout.frames.back()).success;
      const k::SceneState k_start = k::scene_state_from_json(rollout.frames.front().to_json());
      const k::SceneState k_end = k::scene_state_from_json(rollout.frames.back().to_json());
      const bool oracle_ok = k::task_success(info.id, k_start, k_end);
      const bool right_task = spec.task == task;
      failures += !(rule_ok && oracle_ok && right_task);
      std::printf("   grounded to %s (%s), %zu frames, success rule: %s, kitchen oracle: %s\n", spec.task.c_str(),
                  grounding.source.c_str(), rollout.frames.size(), rule_ok ? "met" : "NOT met",
                  oracle_ok ? "met" : "NOT met");
      const k::Camera cam = k::static_camera(info.scene, size, size);
      std::vector<k::Image> strip;
      for (const auto& frame : rollout.frames)
        strip.push_back(renderer.render(k::scene_state_from_json(frame.to_json()), cam, /*with_robot=*/false));
      k::write_png_strip((std::filesystem::path(out) / (task + ".png")).string(), {strip});
      rows.push_back(std::move(strip));
    }
    const auto all = (std::filesystem::path(out) / "rollouts.png").string();
    k::write_png_strip(all, rows);
    std::printf("wrote %zu strips and %s; %d task(s) failed\n", rows.size(), all.c_str(), failures);
    return failures == 0 ? 0 : 1;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "grounding_rollout: %s\n", e.what());
    return 2;
  }
}

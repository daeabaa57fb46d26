// tests/grounding/grounding_fixtures.hpp: the kitchen ontology and scene states the grounding
// tests share: a default CALVIN / RoboCasa state and, per task, a state where the task can
// run and one where its precondition fails (built by hand here, not by the library).
#pragma once

#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include <fec/grounding.hpp>

namespace fec::test {

inline const char* kitchen_ontology_path() { return FEC_KITCHEN_ONTOLOGY; }

inline grounding::Ontology kitchen(const std::string& scene) {
  return grounding::load_ontology(kitchen_ontology_path(), scene);
}

inline grounding::SceneState default_state(const std::string& scene) {
  grounding::SceneState s;
  s.scene = scene;
  if (scene == "calvin") {
    s.joints = {{"drawer", 0.0}, {"slider", 0.0}, {"button", 0.0}, {"switch", 0.0}};
    s.lights = {{"led", false}, {"lightbulb", false}};
    s.blocks["red"] = {{0.05, 0.12, 0.025}, false};
    s.blocks["blue"] = {{0.15, 0.20, 0.025}, false};
    s.blocks["pink"] = {{0.30, 0.10, 0.025}, false};
    s.extra["end_effector"] = {{"position", {0.0, -0.2, 0.3}}, {"gripper", "open"}};
  } else {
    s.joints = {{"drawer", 0.0}, {"door", 0.0}};
  }
  return s;
}

/// A state of `scene` where `task` can run (feasible) or where its precondition fails.
inline grounding::SceneState state_for(const std::string& scene, const std::string& task, bool feasible) {
  grounding::SceneState s = default_state(scene);
  const bool f = feasible;
  if (task == "open_drawer") s.joints["drawer"] = f ? 0.0 : 0.2;
  if (task == "close_drawer" || task == "push_into_drawer") s.joints["drawer"] = f ? 0.2 : 0.0;
  if (task == "move_slider_left") s.joints["slider"] = f ? 0.0 : 0.28;
  if ((task == "turn_on_lightbulb" && !f) || (task == "turn_off_lightbulb" && f)) {
    s.joints["switch"] = 0.088;
    s.lights["lightbulb"] = true;
  }
  if ((task == "turn_on_led" && !f) || (task == "turn_off_led" && f)) s.lights["led"] = true;
  if (task == "CloseDrawer") s.joints["drawer"] = f ? 0.28 : 0.0;
  if (task == "OpenSingleDoor") s.joints["door"] = f ? 0.0 : 1.6;
  return s;
}

inline std::string scene_of(const std::string& task) {
  return task == "CloseDrawer" || task == "OpenSingleDoor" ? "robocasa" : "calvin";
}

struct Paraphrase {
  std::string scene, task, kind, neutral, command;
  int line = 0;
  bool fresh = false;  ///< after the "# new set" marker: written from scratch for issue 13
};

/// The paraphrase set (tests/grounding/paraphrases.tsv).
inline std::vector<Paraphrase> paraphrases() {
  std::ifstream in(std::string(FEC_GROUNDING_TEST_DIR) + "/paraphrases.tsv");
  std::vector<Paraphrase> out;
  std::string line;
  bool fresh = false;
  for (int n = 1; std::getline(in, line); ++n) {
    if (line.rfind("# new set", 0) == 0) fresh = true;
    if (line.empty() || line[0] == '#') continue;
    std::istringstream ss(line);
    Paraphrase p;
    std::getline(ss, p.scene, '\t');
    std::getline(ss, p.task, '\t');
    std::getline(ss, p.kind, '\t');
    std::getline(ss, p.neutral, '\t');
    std::getline(ss, p.command);
    p.line = n;
    p.fresh = fresh;
    out.push_back(p);
  }
  return out;
}

}  // namespace fec::test

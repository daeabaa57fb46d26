// Tests for fec/grounding/reasoner.hpp: canonical specs and check_spec(), which decides
// whether any reasoner's spec is accepted.
#include <gtest/gtest.h>

#include "grounding_fixtures.hpp"

using namespace fec::grounding;
using fec::test::kitchen;
using fec::test::state_for;

namespace FEC_TEST_UNIT {  // unique per file in the unity build (tests/CMakeLists.txt)

void expect_refused(const TaskSpec& s, const Ontology& oi, const std::string& what) {
  try {
    check_spec(s, oi);
    ADD_FAILURE() << "expected check_spec to refuse (" << what << ")";
  } catch (const fec::ValueError& e) {
    EXPECT_NE(std::string(e.what()).find(what), std::string::npos) << e.what();
  }
}


TEST(CheckSpec, AcceptsCanonicalSpecsOfEveryTask) {
  for (const std::string scene : {"calvin", "robocasa"}) {
    const Ontology o = kitchen(scene);
    for (const auto& t : o.tasks) {
      const Ontology oi = o.initialise(state_for(scene, t.name, true));
      const std::string inst = t.transition.kind == TransitionKind::free_body ? "red" : "";
      EXPECT_NO_THROW(check_spec(canonical_spec(oi, t, inst), oi)) << t.name;
    }
  }
}

TEST(CheckSpec, RefusesWhatTheOntologyDoesNotAllow) {
  const Ontology oi = kitchen("calvin").initialise(state_for("calvin", "open_drawer", true));
  const TaskSpec good = canonical_spec(oi, *oi.find_task("open_drawer"));
  auto with = [&](auto f) {
    TaskSpec s = good;
    f(s);
    return s;
  };
  expect_refused(with([](TaskSpec& s) { s.task = "rm -rf /"; }), oi, "field 'task'");
  expect_refused(with([](TaskSpec& s) { s.scene = "robocasa"; }), oi, "field 'scene'");
  expect_refused(with([](TaskSpec& s) { s.interaction_part = "drawer_front"; }), oi, "field 'interaction_part'");
  expect_refused(with([](TaskSpec& s) { s.object = "slider"; }), oi, "field 'object'");
  expect_refused(with([](TaskSpec& s) { s.transition.joint = "slider"; }), oi, "field 'transition.joint'");
  expect_refused(with([](TaskSpec& s) { s.transition.from = 0.1; }), oi, "field 'transition.from'");
  expect_refused(with([](TaskSpec& s) { s.transition.to = 0.3; }), oi, "field 'transition.to'");
  expect_refused(with([](TaskSpec& s) { s.transition.to = 0.05; }), oi, "does not meet the success rule");
  expect_refused(with([](TaskSpec& s) { s.transition.profile = Profile::press; }), oi, "field 'transition.profile'");
  expect_refused(with([](TaskSpec& s) { s.constraints.joint_limits = std::array<double, 2>{0.0, 1.0}; }), oi,
                 "field 'constraints.joint_limits'");
  expect_refused(with([](TaskSpec& s) { s.success[0].value = 0.01; }), oi, "field 'success'");
  expect_refused(with([](TaskSpec& s) { s.instance = "red"; }), oi, "field 'instance'");
  // A spec for a task whose precondition fails in this state.
  const TaskSpec close = canonical_spec(oi, *oi.find_task("close_drawer"));
  expect_refused(close, oi, "precondition");
  // Frames, easing and free text are the reasoner's to choose.
  EXPECT_NO_THROW(check_spec(with([](TaskSpec& s) {
                               s.constraints.frames = 30;
                               s.constraints.easing = Easing::cosine;
                               s.caption = "the drawer opens";
                               s.transition.to = 0.2;
                             }),
                             oi));
}

TEST(CheckSpec, FreeBodySpecs) {
  const Ontology oi = kitchen("calvin").initialise(state_for("calvin", "push_into_drawer", true));
  const TaskSpec good = canonical_spec(oi, *oi.find_task("push_into_drawer"), "blue");
  EXPECT_NO_THROW(check_spec(good, oi));
  TaskSpec s = good;
  s.instance = "green";
  expect_refused(s, oi, "field 'instance'");
  s = good;
  s.transition.to_position[2] = 0.5;
  expect_refused(s, oi, "field 'transition.to'");
  s = good;
  s.transition.from_position[0] += 0.1;
  expect_refused(s, oi, "field 'transition.from'");
  s = good;
  s.constraints.joint_limits = std::array<double, 2>{0.0, 0.22};
  expect_refused(s, oi, "joint_limits");
}

}  // namespace FEC_TEST_UNIT

// Speed of the analytic kitchen, one core (the issue asks >= 100,000 control steps/s without
// rendering and >= 2,000 rendered 64x64 frames/s). Actions are recorded from the scripted
// expert beforehand, so the timings are the environment's alone; episodes restart from the
// next seed when they end (reset time included).
#include <benchmark/benchmark.h>

#include <kitchen/env.hpp>
#include <kitchen/expert.hpp>

namespace {

using namespace fec::kitchen;

/// Expert actions of a few episodes of `task`, replayed cyclically.
std::vector<Action> expert_actions(TaskId task, int episodes) {
  std::vector<Action> out;
  KitchenEnv env({.task = std::string(task_name(task))});
  for (int seed = 0; seed < episodes; ++seed) {
    ScriptedExpert expert(task, {.seed = static_cast<std::uint64_t>(seed)});
    expert.reset(env.reset(seed).state);
    while (!env.done()) {
      const Action a = expert.act(env.state());
      out.push_back(a);
      env.step(a);
    }
  }
  return out;
}

void BM_Kitchen_Step(benchmark::State& state) {
  const TaskId task = static_cast<TaskId>(state.range(0));
  const std::vector<Action> actions = expert_actions(task, 8);
  KitchenEnv env({.task = std::string(task_name(task))});
  std::uint64_t seed = 0;
  env.reset(seed);
  std::size_t k = 0;
  for (auto _ : state) {
    const auto& r = env.step(actions[k]);
    benchmark::DoNotOptimize(r.observation.state.joints.drawer);
    if (++k == actions.size()) k = 0;
    if (r.done()) env.reset(++seed);
  }
  state.SetItemsProcessed(state.iterations());
  state.SetLabel(std::string(task_name(task)));
}
BENCHMARK(BM_Kitchen_Step)->DenseRange(0, kNumTasks - 1);

void BM_Kitchen_Render64(benchmark::State& state) {
  const TaskId task = static_cast<TaskId>(state.range(0));
  const bool with_robot = state.range(1) != 0;
  // Frames along an expert episode, so the arm and the parts are where they are in use.
  KitchenEnv env({.task = std::string(task_name(task))});
  ScriptedExpert expert(task, {.seed = 1});
  expert.reset(env.reset(1).state);
  std::vector<SceneState> states{env.state()};
  while (!env.done()) {
    env.step(expert.act(env.state()));
    states.push_back(env.state());
  }
  Renderer renderer;
  const Camera cam = static_camera(task_info(task).scene, 64, 64);
  Image img;
  std::size_t k = 0;
  for (auto _ : state) {
    renderer.render_into(states[k], cam, with_robot, img);
    benchmark::DoNotOptimize(img.rgb.data());
    if (++k == states.size()) k = 0;
  }
  state.SetItemsProcessed(state.iterations());
  state.SetLabel(std::string(task_name(task)) + (with_robot ? " robot" : " robot-free"));
}
BENCHMARK(BM_Kitchen_Render64)
    ->ArgsProduct({{static_cast<int>(TaskId::open_drawer), static_cast<int>(TaskId::push_into_drawer),
                    static_cast<int>(TaskId::robocasa_open_single_door)},
                   {1, 0}});

/// A full rendered control step as a policy sees it: step + static 64x64 frame.
void BM_Kitchen_StepRendered64(benchmark::State& state) {
  const std::vector<Action> actions = expert_actions(TaskId::open_drawer, 8);
  KitchenEnv env({.task = "open_drawer", .render = true});
  std::uint64_t seed = 0;
  env.reset(seed);
  std::size_t k = 0;
  for (auto _ : state) {
    const auto& r = env.step(actions[k]);
    benchmark::DoNotOptimize(r.observation.rgb.rgb.data());
    if (++k == actions.size()) k = 0;
    if (r.done()) env.reset(++seed);
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_Kitchen_StepRendered64);

}  // namespace

BENCHMARK_MAIN();

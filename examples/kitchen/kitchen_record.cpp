// kitchen_record: records scripted-expert demonstrations into a dataset directory
// (safetensors per episode + index.json; format in README.md) and reads it back to check it.
//
//   kitchen_record --task open_drawer --episodes 20 --out demos/open_drawer --size 64
#define STB_IMAGE_WRITE_IMPLEMENTATION
#include <CLI/CLI.hpp>
#include <cstdio>

#include <kitchen/dataset.hpp>

int main(int argc, char** argv) {
  using namespace fec::kitchen;
  CLI::App app{"Record scripted-expert demonstrations of a kitchen task"};
  std::string task_name_arg = "open_drawer", out = "kitchen_demos";
  int episodes = 10, size = 64;
  std::uint64_t first_seed = 0;
  bool gripper = false, keep_failures = false;
  app.add_option("--task", task_name_arg, "task name (" + valid_task_names() + ")");
  app.add_option("--episodes", episodes, "number of episodes")->check(CLI::Range(1, 100000));
  app.add_option("--first-seed", first_seed, "seed of the first episode; episode i uses first_seed + i");
  app.add_option("--size", size, "static camera width and height")->check(CLI::Range(8, 1024));
  app.add_flag("--gripper-camera", gripper, "also record the 84x84 gripper camera");
  app.add_flag("--keep-failures", keep_failures, "keep episodes that did not succeed");
  app.add_option("--out", out, "output directory");
  CLI11_PARSE(app, argc, argv);
  try {
    const TaskId task = task_from_name(task_name_arg);
    std::vector<Episode> eps;
    int failures = 0;
    for (int i = 0; i < episodes; ++i) {
      Episode ep = record_episode(task, first_seed + i, {.width = size, .height = size, .gripper_camera = gripper});
      failures += !ep.succeeded();
      if (ep.succeeded() || keep_failures) eps.push_back(std::move(ep));
    }
    save_dataset(out, eps);
    const auto back = load_dataset(out);
    long steps = 0;
    for (const auto& ep : back) steps += ep.steps();
    std::printf("%s: %zu episodes (%d failed%s), %ld steps, written to %s and read back\n", task_name_arg.c_str(),
                back.size(), failures, keep_failures ? ", kept" : ", dropped", steps, out.c_str());
  } catch (const fec::Error& e) {
    std::fprintf(stderr, "kitchen_record: %s\n", e.what());
    return 1;
  }
  return 0;
}

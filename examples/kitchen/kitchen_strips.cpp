// kitchen_strips: for every task, rolls the scripted expert out and writes a PNG strip of the
// episode: row 0 the static camera with the arm, row 1 the same frames robot-free (the
// digital-twin view), row 2 the gripper camera resized to the static size.
//
//   kitchen_strips --out strips --size 64 --frames 8 --seed 0
#define STB_IMAGE_WRITE_IMPLEMENTATION
#include <CLI/CLI.hpp>
#include <cstdio>
#include <filesystem>

#include <kitchen/dataset.hpp>

int main(int argc, char** argv) {
  using namespace fec::kitchen;
  CLI::App app{"Write a PNG strip (with robot / robot-free / gripper camera) of an expert episode for every task"};
  std::string out = "kitchen_strips";
  int size = 64, frames = 8;
  std::uint64_t seed = 0;
  std::vector<std::string> only;
  app.add_option("--out", out, "output directory");
  app.add_option("--size", size, "frame width and height in pixels")->check(CLI::Range(8, 1024));
  app.add_option("--frames", frames, "frames per strip, evenly spaced over the episode")->check(CLI::Range(2, 64));
  app.add_option("--seed", seed, "episode seed");
  app.add_option("--task", only, "only these tasks (default: all ten)");
  CLI11_PARSE(app, argc, argv);
  try {
    std::filesystem::create_directories(out);
    std::vector<TaskId> tasks;
    for (const auto& name : only) tasks.push_back(task_from_name(name));
    if (tasks.empty())
      for (const auto& t : kTasks) tasks.push_back(t.id);
    for (TaskId task : tasks) {
      const Episode ep = record_episode(task, seed,
                                        {.width = size, .height = size, .gripper_camera = true, .gripper_width = size,
                                         .gripper_height = size});
      std::vector<std::vector<Image>> rows(3);
      const int last = static_cast<int>(ep.frames.size()) - 1;
      for (int k = 0; k < frames; ++k) {
        const int i = (last * k + (frames - 1) / 2) / (frames - 1);
        rows[0].push_back(ep.frames[i]);
        rows[1].push_back(ep.robot_free_frames[i]);
        rows[2].push_back(ep.gripper_frames[i]);
      }
      const std::string path = out + "/" + std::string(task_name(task)) + ".png";
      write_png_strip(path, rows);
      std::printf("%-20s %3d steps  success %d  \"%s\"  -> %s\n", std::string(task_name(task)).c_str(), ep.steps(),
                  ep.succeeded(), ep.instruction.c_str(), path.c_str());
    }
  } catch (const fec::Error& e) {
    std::fprintf(stderr, "kitchen_strips: %s\n", e.what());
    return 1;
  }
  return 0;
}

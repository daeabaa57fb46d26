// fec_crash_worker MODE DIR STEPS: trains one of the runs of crash_runs.hpp (MODE td3 or
// diffusion) to STEPS, resuming from DIR/run.ckpt when it exists, on one thread; the kill
// tests (kill_resume_test.cpp) start it and SIGKILL it at random moments. Exit 0 when the run
// reached STEPS, 1 on an error (printed).
#include <cstdio>
#include <cstdlib>
#include <string>

#include "crash_runs.hpp"
#include "fec/core/parallel.hpp"

int main(int argc, char** argv) {
  if (argc != 4) {
    std::fprintf(stderr, "usage: fec_crash_worker td3|diffusion DIR STEPS\n");
    return 2;
  }
  const std::string mode = argv[1];
  const std::filesystem::path dir = argv[2];
  const fec::index_t steps = std::atol(argv[3]);
  try {
    fec::set_num_threads(1);
    if (mode == "td3") {
      fec::testing::crash::run_td3(dir, steps);
    } else if (mode == "diffusion") {
      fec::testing::crash::run_diffusion(dir, steps);
    } else {
      std::fprintf(stderr, "fec_crash_worker: unknown mode '%s' (td3 or diffusion)\n", mode.c_str());
      return 2;
    }
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "fec_crash_worker %s: %s\n", mode.c_str(), e.what());
    return 1;
  }
}

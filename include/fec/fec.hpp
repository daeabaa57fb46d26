// fec/fec.hpp: the umbrella header. Including it brings in the whole toolkit;
// per-area umbrellas (core.hpp, nn.hpp, rl.hpp, grounding.hpp, ...) bring in one area.
#pragma once

#include "fec/core.hpp"

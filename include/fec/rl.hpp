// fec/rl.hpp: reinforcement learning: the Environment concept.
#pragma once

#include "fec/rl/env.hpp"

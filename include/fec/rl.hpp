// fec/rl.hpp: reinforcement learning: the Environment concept, replay buffer, exploration
// noise, normalisers and TD3.
#pragma once

#include "fec/rl/env.hpp"
#include "fec/rl/noise.hpp"
#include "fec/rl/normalizer.hpp"
#include "fec/rl/replay_buffer.hpp"
#include "fec/rl/reward.hpp"
#include "fec/rl/td3.hpp"

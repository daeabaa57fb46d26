// fec/fec.hpp: the umbrella header. Including it brings in the whole toolkit; the area
// umbrellas bring in one area each.
#pragma once

#include "fec/core.hpp"
#include "fec/nn.hpp"
#include "fec/optim.hpp"
#include "fec/io.hpp"
#include "fec/encoders.hpp"
#include "fec/conditioning.hpp"
#include "fec/grounding.hpp"
#include "fec/rl.hpp"
#include "fec/policy.hpp"
#include "fec/diffusion.hpp"

// fec/optim.hpp: the optimization area: optimizers (SGD, Adam, AdamW) with parameter groups
// and checkpointable state, gradient clipping, Polyak / EMA averaging of parameters, and
// learning-rate schedules. See docs/optim.md.
#pragma once

#include "fec/optim/adam.hpp"
#include "fec/optim/clip_grad.hpp"
#include "fec/optim/ema.hpp"
#include "fec/optim/lr_scheduler.hpp"
#include "fec/optim/optimizer.hpp"
#include "fec/optim/sgd.hpp"

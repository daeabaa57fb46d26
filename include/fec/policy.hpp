// fec/policy.hpp: the paper's controllers — BC with action chunks and its trainer, the residual
// actor and critics of BC+RL and the fine-tuning loop, flow-matching targets (docs/policy.md).
#pragma once

#include "fec/policy/bc.hpp"
#include "fec/policy/bc_trainer.hpp"
#include "fec/policy/flow_matching.hpp"
#include "fec/policy/flow_stream.hpp"
#include "fec/policy/flow_velocity.hpp"
#include "fec/policy/residual.hpp"
#include "fec/policy/residual_trainer.hpp"

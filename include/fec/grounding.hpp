// fec/grounding.hpp: the task-grounding area (paper Sec. III-C): ontology, scene state,
// structured task spec, reasoners (rule-based; HTTP when built with libcurl), lint pass and
// the robot-free digital-twin rollout. http_reasoner.hpp is included only where
// FEC_HAS_CURL is defined, so including this header never needs curl.
#pragma once

#include "fec/grounding/condition.hpp"
#include "fec/grounding/lint.hpp"
#include "fec/grounding/ontology.hpp"
#include "fec/grounding/reasoner.hpp"
#include "fec/grounding/rollout.hpp"
#include "fec/grounding/rule_reasoner.hpp"
#include "fec/grounding/scene_state.hpp"
#include "fec/grounding/task_spec.hpp"
#if defined(FEC_HAS_CURL) && FEC_HAS_CURL
#include "fec/grounding/http_reasoner.hpp"
#endif

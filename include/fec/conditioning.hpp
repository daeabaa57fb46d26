// fec/conditioning.hpp: Future-Experience Conditioning (paper Sec. III-B): temporal bins,
// the FutureConditioner, the evaluation's future transforms and the four future conditions.
#pragma once

#include "fec/conditioning/future_condition.hpp"
#include "fec/conditioning/future_conditioner.hpp"
#include "fec/conditioning/future_transforms.hpp"
#include "fec/conditioning/temporal_bins.hpp"

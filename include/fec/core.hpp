// fec/core.hpp: the tensor and autodiff core: Tensor (and its graph-free arithmetic),
// Generator, threads, Var and ops.
#pragma once

#include "fec/core/error.hpp"
#include "fec/core/parallel.hpp"
#include "fec/core/random.hpp"
#include "fec/core/shape.hpp"
#include "fec/core/tensor.hpp"
#include "fec/core/tensor_math.hpp"
#include "fec/autograd/var.hpp"
#include "fec/autograd/checkpoint.hpp"
#include "fec/core/allocator.hpp"
#include "fec/ops/arithmetic.hpp"
#include "fec/ops/linalg.hpp"
#include "fec/ops/loss.hpp"
#include "fec/ops/pointwise.hpp"
#include "fec/ops/reduce.hpp"
#include "fec/ops/select.hpp"
#include "fec/ops/shape.hpp"
#include "fec/ops/softmax.hpp"

// fec/io.hpp: files: safetensors (validated reader, writer), dtypes, atomic writes, named
// tensors and state dicts, checkpoints.
#pragma once

#include "fec/io/atomic_file.hpp"
#include "fec/io/checkpoint.hpp"
#include "fec/io/dtype.hpp"
#include "fec/io/safetensors.hpp"
#include "fec/io/state_dict.hpp"
#include "fec/io/tensor_file.hpp"

// fec/nn.hpp: the neural-network layers: module machinery, initialisers, Linear,
// convolutions, pooling, upsampling, normalisation, dropout, embeddings, attention, FiLM,
// activations and containers. The functional forms come with their modules
// (fec/ops/conv.hpp, fec/ops/attention.hpp, ...).
#pragma once

#include "fec/nn/activation.hpp"
#include "fec/nn/attention.hpp"
#include "fec/nn/container.hpp"
#include "fec/nn/conv.hpp"
#include "fec/nn/dropout.hpp"
#include "fec/nn/embedding.hpp"
#include "fec/nn/film.hpp"
#include "fec/nn/init.hpp"
#include "fec/nn/linear.hpp"
#include "fec/nn/module.hpp"
#include "fec/nn/norm.hpp"
#include "fec/nn/pooling.hpp"
#include "fec/nn/upsample.hpp"
#include "fec/ops/attention.hpp"
#include "fec/ops/norm.hpp"

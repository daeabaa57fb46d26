// fec/encoders.hpp: frame encoders E (paper Sec. III-B): the FrameEncoder concept,
// ResNet-18 with torchvision's names, and a small convolutional encoder.
#pragma once

#include "fec/encoders/conv_encoder.hpp"
#include "fec/encoders/frame_encoder.hpp"
#include "fec/encoders/resnet.hpp"

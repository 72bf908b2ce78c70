// Precompiled header for the libraries that use LibTorch.
#pragma once
#include "cmake/pch_light.hpp"
#include <torch/torch.h>
#include <torch/script.h>

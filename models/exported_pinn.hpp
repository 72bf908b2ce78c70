// A PINN as `pirl train` exports it (model.pt): a TorchScript module with
// forward(xi, t), neg_log(xi, t) for value models, and the attributes k (the
// feature count) and output (its output transform). `pirl predict` loads
// one and evaluates it; every failure is an InputError naming the file.
#pragma once
#include <cstdint>
#include <string>

#include <torch/script.h>

#include "models/choices.hpp"

namespace pirl::models {

struct ExportedPinn {
  torch::jit::Module module;
  std::string path;    // for messages
  int64_t k = 0;
  OutputTransform output = OutputTransform::identity;
};

// The file opens and is not empty (checked before anything is loaded).
void check_exported_file(const std::string& path);

// Loads `path` onto `device` and checks its attributes.
ExportedPinn load_exported_pinn(const std::string& path, const c10::Device& device);

struct Prediction {
  torch::Tensor value;  // [rows, 1], float64 on the CPU: phi, F or u
  torch::Tensor V;      // value_exp models: -log phi, same shape; else undefined
};

// Evaluates the model at X = [xi_1..xi_k, t] ([rows, k + 1], float64).
Prediction predict(ExportedPinn& m, const torch::Tensor& X, const c10::Device& device);

}  // namespace pirl::models

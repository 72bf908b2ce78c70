// The files of `pirl predict`: the points CSV it reads (columns xi_1..xi_k,
// then t, after one header line) and the predictions CSV it writes (the
// input columns plus `value` and, for value models, `V` = -log phi).
#pragma once
#include <cstdint>
#include <istream>
#include <string>

#include <torch/torch.h>

namespace pirl::io {

// Reads the points for a model with k features: an InputError names the file,
// the line and the column of any bad cell. Blank lines are skipped. Returns
// [rows, k + 1] float64.
torch::Tensor read_points_csv(std::istream& in, const std::string& path, int64_t k);

// The predictions CSV text: X's columns, `value` and, when V is defined, `V`.
std::string predictions_csv_text(const torch::Tensor& X, const torch::Tensor& value, const torch::Tensor& V);

}  // namespace pirl::io

// The run's tensor device: where every tensor of a run is created.
//
// The device comes from the config's top-level "device" key or the --device
// flag (the flag wins), is validated once in io (io/device_spelling.hpp), and
// reaches the algorithms as RunContext::device. Code that creates tensors asks
// for run_options(ctx, dtype) or run_device(ctx) instead of naming the CPU.
// Host-side data (Eigen matrices, CSV rows) crosses to the device with
// .to(run_device(ctx)) and comes back with .to(torch::kCPU).
//
// Header-only and LibTorch-dependent: include it only from libraries that
// link LibTorch (core itself does not).
#pragma once
#include <string>

#include <Eigen/Dense>
#include <ATen/ATen.h>
#include <c10/core/Device.h>
#include <c10/core/TensorOptions.h>
#include <torch/cuda.h>

#include "core/context.hpp"
#include "core/error.hpp"

namespace pirl {

inline c10::Device run_device(const RunContext& ctx) { return c10::Device(ctx.device); }

inline c10::TensorOptions run_options(const RunContext& ctx, c10::ScalarType dtype) {
  return c10::TensorOptions().dtype(dtype).device(run_device(ctx));
}

// Host ↔ tensor bridges. An Eigen matrix becomes the row-major (rows×cols)
// tensor with the same entries, created with `to` (dtype and device); a 2-D
// tensor on any device comes back as a float64 Eigen matrix.
inline at::Tensor matrix_to_tensor(const Eigen::Ref<const Eigen::MatrixXd>& m, const c10::TensorOptions& to) {
  Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> r = m;
  return at::from_blob(r.data(), {r.rows(), r.cols()}, c10::TensorOptions().dtype(at::kDouble)).clone().to(to);
}

inline Eigen::MatrixXd tensor_to_matrix(const at::Tensor& t) {
  at::Tensor c = t.detach().to(c10::kCPU, at::kDouble).contiguous();
  return Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(
      c.data_ptr<double>(), c.size(0), c.size(1));
}

}  // namespace pirl

#include "training/data.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <sstream>

#include "core/error.hpp"
#include "core/format.hpp"

namespace pirl::training {

namespace {

bool value_problem(const Domain& dom) { return dom.model.problem == reduction::ProblemKind::value; }

}  // namespace

models::OutputTransform resolve_output(const Domain& dom, const TrainOptions& o) {
  using models::OutputTransform;
  return o.output.value_or(value_problem(dom) ? OutputTransform::value_exp : OutputTransform::safety_linear);
}

pde::ResidualScale resolve_residual(const Domain& dom, const TrainOptions& o) {
  return o.residual.value_or(value_problem(dom) ? pde::ResidualScale::log : pde::ResidualScale::plain);
}

DataLoss resolve_data_loss(const Domain& dom, const TrainOptions& o) {
  return o.data_loss.value_or(value_problem(dom) ? DataLoss::relative : DataLoss::mse);
}

std::pair<double, double> pde_time_range(const Domain& dom, const TrainOptions& o) {
  if (o.pde_t.size() == 2) return {o.pde_t[0], o.pde_t[1]};
  return {dom.t_axis.front(), dom.t_axis.back()};
}

Shard shard_of(int64_t n, int64_t rank, int64_t world) {
  return {n * rank / world, n * (rank + 1) / world - n * rank / world};
}

torch::Tensor to_tensor(const Eigen::MatrixXd& m, const torch::TensorOptions& to) {
  Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> r = m;
  return torch::from_blob(r.data(), {r.rows(), r.cols()}, torch::kFloat64).clone().to(to.device(), to.dtype().toScalarType());
}

torch::Tensor to_tensor(const std::vector<double>& v, const torch::TensorOptions& to) {
  return torch::tensor(v, torch::kFloat64).view({-1, 1}).to(to.device(), to.dtype().toScalarType());
}

void check_data_rows(const sampling::Dataset& data, const DataSelection& sel, DataLoss data_loss,
                     models::OutputTransform output) {
  if ((data_loss == DataLoss::relative || output == models::OutputTransform::value_exp) &&
      data_loss != DataLoss::log_weighted)
    for (size_t r : sel.rows)
      if (!(data.rows[r].value > 0))
        throw InputError(data.where(r) + ": value phi = " + format_sci(data.rows[r].value) +
                         " must be > 0 for train.data_loss = relative / train.output = value_exp" +
                         (data.rows[r].log_value < -700
                              ? " (phi = exp(-V) underflows for V = " + format_sci(-data.rows[r].log_value) +
                                    "; train.data_loss = \"log_weighted\" fits V instead)"
                              : std::string()));
  if (data_loss == DataLoss::log_weighted)
    for (size_t r : sel.rows)
      if (!std::isfinite(data.rows[r].log_value) || !std::isfinite(data.rows[r].stderr_log))
        throw InputError(data.where(r) + ": V = -log phi is not finite (phi = " + format_sci(data.rows[r].value) +
                         "), which train.data_loss = \"log_weighted\" fits");
}

DataRows data_rows(const sampling::Dataset& data, const DataSelection& sel, int k, bool log_space) {
  const int64_t nd = int64_t(sel.rows.size());
  DataRows d;
  d.X.resize(nd, k);
  for (int64_t i = 0; i < nd; ++i) {
    const auto& row = data.rows[sel.rows[size_t(i)]];
    for (int j = 0; j < k; ++j) d.X(i, j) = row.xi[size_t(j)];
    d.t.push_back(row.t);
    if (log_space) {
      d.y.push_back(-row.log_value);
      d.w.push_back(1.0 / (row.stderr_log * row.stderr_log + 1e-6));
    } else {
      d.y.push_back(row.value);
      double floor = 1e-3 * std::abs(row.value);
      d.w.push_back(1.0 / (row.stderr_value * row.stderr_value + floor * floor + 1e-300));
    }
  }
  return d;
}

std::vector<double> scaled_sqrt_weights(const std::vector<double>& w, const std::vector<double>& y, bool log_space) {
  std::vector<double> rel;
  for (size_t i = 0; i < w.size(); ++i) {
    const double yi = log_space ? 1.0 : y[i];
    if (yi != 0) rel.push_back(1.0 / (w[i] * yi * yi));
  }
  double kappa = 1.0;
  if (!rel.empty()) {
    std::nth_element(rel.begin(), rel.begin() + long(rel.size() / 2), rel.end());
    kappa = rel[rel.size() / 2];
  }
  std::vector<double> sw = w;
  for (auto& x : sw) x = std::sqrt(x * kappa);
  return sw;
}

void check_float32_weighted(const sampling::Dataset& data, const DataSelection& sel, const DataRows& rows,
                            const std::vector<double>& sqrt_w) {
  for (size_t i = 0; i < rows.y.size(); ++i)
    if ((rows.y[i] != 0 && std::abs(rows.y[i]) < 1e-30) || sqrt_w[i] > 1e30) {
      std::ostringstream m;
      m << data.where(sel.rows[i]) << " (t = " << rows.t[i] << "): value " << rows.y[i]
        << " is below what a float32 weighted data loss can represent; use train.data_loss = log_weighted (fits V = "
           "-log phi) or train.dtype = float64";
      throw InputError("train.data_loss: " + m.str());
    }
}

DataTensors data_tensors(const DataRows& rows, const std::vector<double>& sqrt_w, const torch::TensorOptions& dt,
                         const Shard& shard, bool sharded) {
  DataTensors d;
  d.n_all = int64_t(rows.y.size());
  d.shard = sharded ? shard : Shard{0, d.n_all};
  d.X = to_tensor(rows.X, dt);
  d.t = to_tensor(rows.t, dt);
  d.y = to_tensor(rows.y, dt);
  d.sw = to_tensor(sqrt_w, dt);
  d.inv_y = 1.0 / d.y;
  if (sharded)
    for (auto* x : {&d.X, &d.t, &d.y, &d.sw, &d.inv_y}) *x = x->narrow(0, shard.lo, shard.n);
  return d;
}

}  // namespace pirl::training

#include "systems/sde.hpp"

#include <sstream>

#include <torch/torch.h>

namespace pirl::systems {

Diffusion::Diffusion(const DiffusionSpec& spec, int n) : kind_(spec.kind), n_(n), m_(n) {
  switch (kind_) {
    case DiffusionSpec::Kind::scalar:
      scalar_ = spec.scalar;
      diag_ = Eigen::VectorXd::Constant(n, spec.scalar);
      break;
    case DiffusionSpec::Kind::diagonal:
      diag_ = spec.diagonal;
      break;
    case DiffusionSpec::Kind::dense:
      dense_ = spec.dense;
      m_ = int(dense_.cols());
      break;
  }
}

Eigen::MatrixXd Diffusion::matrix() const {
  if (kind_ == DiffusionSpec::Kind::dense) return dense_;
  return diag_.asDiagonal();
}

Eigen::VectorXd Diffusion::apply(const Eigen::Ref<const Eigen::VectorXd>& w) const {
  if (kind_ == DiffusionSpec::Kind::dense) return dense_ * w;
  return diag_.cwiseProduct(w);
}

Eigen::VectorXd Diffusion::apply_transpose(const Eigen::Ref<const Eigen::VectorXd>& v) const {
  if (kind_ == DiffusionSpec::Kind::dense) return dense_.transpose() * v;
  return diag_.cwiseProduct(v);
}

double Diffusion::quadratic(const Eigen::Ref<const Eigen::VectorXd>& v,
                            const Eigen::Ref<const Eigen::VectorXd>& u) const {
  return apply_transpose(v).dot(apply_transpose(u));
}

Sde Sde::from_options(const SystemOptions& opt, bool include_nominal) {
  Sde s;
  s.n_ = opt.dim;
  s.kind_ = opt.drift.kind;
  s.theta_ = opt.drift.theta;
  s.sigma_ = Diffusion(opt.sigma, opt.dim);
  if (s.kind_ == DriftSpec::Kind::linear) {
    s.A_ = LinearOperator::from_spec(opt.drift.A);
    if (include_nominal && opt.nominal.K.size() > 0) {
      // A_eff = A + σ K. K is m×n; validated shapes.
      Eigen::MatrixXd sk = s.sigma_.matrix() * opt.nominal.K;
      LinearOperator::Csr extra = sk.sparseView();
      s.A_ = LinearOperator(LinearOperator::Csr(s.A_.csr() + extra));
    }
  }
  return s;
}

Eigen::VectorXd Sde::drift(const Eigen::Ref<const Eigen::VectorXd>& x) const {
  if (kind_ == DriftSpec::Kind::linear) return A_.apply(x);
  return -theta_ * x.array().cube().matrix();
}

at::Tensor Sde::drift_torch(const at::Tensor& X) const {
  if (kind_ == DriftSpec::Kind::cubic) return -theta_ * X.pow(3);
  // X Aᵀ through a sparse COO copy of A, so that a large banded A stays O(nnz).
  const auto& a = A_.csr();
  std::vector<int64_t> rows, cols;
  std::vector<double> val;
  rows.reserve(size_t(a.nonZeros()));
  cols.reserve(size_t(a.nonZeros()));
  val.reserve(size_t(a.nonZeros()));
  for (int i = 0; i < a.outerSize(); ++i)
    for (LinearOperator::Csr::InnerIterator it(a, i); it; ++it) {
      rows.push_back(it.row());
      cols.push_back(it.col());
      val.push_back(it.value());
    }
  auto ind = torch::stack({torch::tensor(rows, torch::kInt64), torch::tensor(cols, torch::kInt64)});
  auto As = torch::sparse_coo_tensor(ind, torch::tensor(val, torch::kFloat64), {n_, n_})
                .to(X.device(), X.scalar_type())
                .coalesce();
  return torch::mm(As, X.t()).t();
}

std::string Sde::describe() const {
  std::ostringstream s;
  s << "n=" << n_ << ", m=" << noise_dim() << ", drift=";
  if (kind_ == DriftSpec::Kind::linear)
    s << "linear (nnz " << A_.nnz() << ")";
  else
    s << "cubic (theta " << theta_ << ")";
  return s.str();
}

}  // namespace pirl::systems

#include "systems/sde.hpp"

#include <sstream>

#include <torch/torch.h>

#include "core/error.hpp"
#include "systems/user_module.hpp"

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
    case DiffusionSpec::Kind::module:
      user_ = UserModule::open(spec.module, "module");
      m_ = spec.cols;
      diagonal_form_ = spec.diagonal_form;
      break;
  }
}

Eigen::MatrixXd Diffusion::matrix() const {
  if (kind_ == DiffusionSpec::Kind::module)
    throw InputError("system.sigma: sigma(x) of \"" + user_->path() +
                     "\" is state dependent; this part of pirl needs a constant sigma");
  if (kind_ == DiffusionSpec::Kind::dense) return dense_;
  return diag_.asDiagonal();
}

at::Tensor Diffusion::at(const at::Tensor& X) const {
  TORCH_CHECK(user_, "Diffusion::at needs a state-dependent sigma");
  return user_->call("sigma", X);
}

Eigen::MatrixXd Diffusion::matrix_at(const Eigen::Ref<const Eigen::VectorXd>& x) const {
  if (!state_dependent()) return matrix();
  torch::NoGradGuard g;
  Eigen::VectorXd xc = x;
  at::Tensor S = at(torch::from_blob(xc.data(), {1, n_}, torch::kFloat64).clone()).contiguous();
  Eigen::MatrixXd out = Eigen::MatrixXd::Zero(n_, m_);
  const double* d = S.data_ptr<double>();
  if (diagonal_form_) {
    for (int i = 0; i < n_; ++i) out(i, i) = d[i];
  } else {
    for (int i = 0; i < n_; ++i)
      for (int j = 0; j < m_; ++j) out(i, j) = d[size_t(i) * m_ + j];  // row-major [1, n, m]
  }
  return out;
}

Eigen::VectorXd Diffusion::apply(const Eigen::Ref<const Eigen::VectorXd>& w) const {
  if (state_dependent()) matrix();  // throws: no constant σ to apply
  if (kind_ == DiffusionSpec::Kind::dense) return dense_ * w;
  return diag_.cwiseProduct(w);
}

Eigen::VectorXd Diffusion::apply_transpose(const Eigen::Ref<const Eigen::VectorXd>& v) const {
  if (state_dependent()) matrix();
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
  if (s.kind_ == DriftSpec::Kind::module) s.user_ = UserModule::open(opt.drift.module, "module");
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
  if (kind_ == DriftSpec::Kind::module) {
    torch::NoGradGuard g;
    Eigen::VectorXd xc = x;
    at::Tensor F = user_->call("drift", torch::from_blob(xc.data(), {1, n_}, torch::kFloat64).clone()).contiguous();
    return Eigen::Map<const Eigen::VectorXd>(F.data_ptr<double>(), n_);
  }
  return -theta_ * x.array().cube().matrix();
}

at::Tensor Sde::drift_torch(const at::Tensor& X) const {
  if (kind_ == DriftSpec::Kind::cubic) return -theta_ * X.pow(3);
  if (kind_ == DriftSpec::Kind::module) return user_->call("drift", X);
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

void Sde::euler_rows(const double* X, const double* Z, int64_t B, double dt, double* Xn, double noise_scale) const {
  torch::NoGradGuard g;
  const int64_t n = n_, m = sigma_.cols();
  at::Tensor x = torch::from_blob(const_cast<double*>(X), {B, n}, torch::kFloat64);
  at::Tensor z = torch::from_blob(const_cast<double*>(Z), {B, m}, torch::kFloat64);
  at::Tensor noise;
  switch (sigma_.kind()) {
    case DiffusionSpec::Kind::scalar:
    case DiffusionSpec::Kind::diagonal: {
      const Eigen::VectorXd& d = sigma_.diagonal();
      noise = z * torch::from_blob(const_cast<double*>(d.data()), {1, n}, torch::kFloat64);
      break;
    }
    case DiffusionSpec::Kind::dense: {
      Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> S = sigma_.matrix();
      noise = torch::mm(z, torch::from_blob(S.data(), {n, m}, torch::kFloat64).t());
      break;
    }
    case DiffusionSpec::Kind::module: {
      at::Tensor S = sigma_.at(x);
      noise = sigma_.diagonal_form() ? S * z : torch::bmm(S, z.unsqueeze(2)).squeeze(2);
      break;
    }
  }
  at::Tensor out = x + drift_torch(x) * dt + noise * (noise_scale < 0 ? std::sqrt(dt) : noise_scale);
  out = out.contiguous();
  std::copy(out.data_ptr<double>(), out.data_ptr<double>() + B * n, Xn);
}

std::string Sde::describe() const {
  std::ostringstream s;
  s << "n=" << n_ << ", m=" << noise_dim() << ", drift=";
  if (kind_ == DriftSpec::Kind::linear)
    s << "linear (nnz " << A_.nnz() << ")";
  else if (kind_ == DriftSpec::Kind::module)
    s << "drift(x) of " << user_->path();
  else
    s << "cubic (theta " << theta_ << ")";
  if (sigma_.state_dependent()) s << ", sigma(x) of the problem module" << (sigma_.diagonal_form() ? " (diagonal)" : "");
  return s.str();
}

}  // namespace pirl::systems

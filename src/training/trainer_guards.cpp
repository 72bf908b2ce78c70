// The trainer's numerical guards: a non-finite loss, gradient or parameter
// stops the run (RuntimeFailure) with where it comes from, before it reaches
// the parameters and the checkpoint.
#include <sstream>

#include "core/error.hpp"
#include "core/format.hpp"
#include "training/trainer.hpp"

namespace pirl::training {

namespace {

int64_t first_bad(const torch::Tensor& t) {
  auto bad = torch::logical_not(torch::isfinite(t.to(torch::kFloat64))).reshape({-1}).nonzero();
  return bad.numel() ? bad[0][0].item<int64_t>() : -1;
}

}  // namespace

std::string PinnTrainer::last_good() const {
  return checkpoint_.enabled() ? "; last good checkpoint: " + checkpoint_.path().string() : std::string();
}

void PinnTrainer::check_finite(const char* phase) const {
  if (!std::isfinite(loss_->terms().loss)) throw RuntimeFailure(diagnose(phase));
}

// A finite loss can still have a non-finite gradient (e.g. an infinite
// derivative); stop before it reaches the parameters and the checkpoint.
void PinnTrainer::check_gradients(const char* phase) const {
  const LossTerms& t = loss_->terms();
  for (const auto& np : res_.field->named_parameters()) {
    const auto& g = np.value().grad();
    if (g.defined() && !std::isfinite(g.sum().item<double>()) && first_bad(g) >= 0)
      throw RuntimeFailure("train: non-finite gradient at " + std::string(phase) + " step " + std::to_string(step_) +
                           " for parameter " + np.key() + " (loss " + format_sci(t.loss) + ", pde " + format_sci(t.pde) +
                           ", data " + format_sci(t.data) + ")" + last_good());
  }
}

void PinnTrainer::check_parameters(int64_t chunk_end) const {
  for (const auto& np : res_.field->named_parameters())
    if (first_bad(np.value()) >= 0)
      throw RuntimeFailure("train: L-BFGS chunk ending at step " + std::to_string(chunk_end) + " made parameter " +
                           np.key() + " non-finite" + last_good());
}

// PDE point i of the current set, as "(xi = [...], t = ...)".
std::string PinnTrainer::point_of(int64_t i) const {
  const PdePoints& p = points_->current();
  std::ostringstream m;
  m.precision(6);
  auto X = p.X[i].to(torch::kFloat64);
  m << "(xi = [";
  for (int j = 0; j < dom_.k(); ++j) m << (j ? ", " : "") << X[j].item<double>();
  m << "], t = " << p.t[i][0].item<double>() << ")";
  return m.str();
}

// Where a non-finite loss comes from: the term, the first point whose
// residual or prediction is not finite, and what at that point is not.
std::string PinnTrainer::diagnose(const char* phase) const {
  const LossTerms& last = loss_->terms();
  const PdePoints& p = points_->current();
  const auto& sel = res_.selection;
  const int64_t nc = p.collocation, d_lo = tensors_.shard.lo;
  std::ostringstream m;
  m << "train: non-finite loss at " << phase << " step " << step_ << " (loss " << format_sci(last.loss) << " = " << o_.w_pde
    << " * pde " << format_sci(last.pde) << " + " << o_.w_data << " * data " << format_sci(last.data) << ")";
  for (const auto& np : res_.field->named_parameters())
    if (first_bad(np.value()) >= 0) {
      m << ": parameter " << np.key() << " is not finite: the previous update diverged (train.lr too large?)";
      return m.str();
    }
  if (!std::isfinite(last.pde) && last.R.defined()) {
    const int64_t i = first_bad(last.R);
    if (i >= 0) {
      m << ": the PDE residual is " << format_sci(last.R.reshape({-1})[i].item<double>()) << " at "
        << (i < nc ? "collocation point " + std::to_string(p.first + i)
                   : data_.where(sel.rows[size_t(d_lo + i - nc)]) + " (anchor)")
        << " " << point_of(i);
      const double u = last.u.reshape({-1})[i].item<double>();
      if (!std::isfinite(u)) m << "; the network's value there is " << format_sci(u);
      for (auto [name, c] : {std::pair<const char*, torch::Tensor>{"alpha", p.c.alpha}, {"alpha*beta", p.c.drift},
                             {"r", p.c.r}})
        if (c.defined() && c.numel() > i && !std::isfinite(c.reshape({-1})[i].item<double>()))
          m << "; the coefficient " << name << "(xi) there is " << format_sci(c.reshape({-1})[i].item<double>());
    } else {
      m << ": every PDE residual is finite but the mean of their squares overflows (the residual is too large for "
        << enum_name(o_.dtype) << ")";
    }
  } else if (!std::isfinite(last.data) && last.ud.defined()) {
    const int64_t i = first_bad(last.ud - tensors_.y);
    if (i >= 0)
      m << ": the data term is not finite at " << data_.where(sel.rows[size_t(i)]) << " (prediction "
        << format_sci(last.ud.reshape({-1})[i].item<double>()) << ", data " << format_sci(rows_.y[size_t(d_lo + i)]) << ")";
    else
      m << ": every data error is finite but their mean overflows";
  } else {
    m << ": both terms are finite; their weighted sum overflows (train.w_pde, train.w_data)";
  }
  m << last_good();
  return m.str();
}

}  // namespace pirl::training

#include "reference/exact_solution.hpp"

#include <cmath>

#include "core/error.hpp"
#include "core/timer.hpp"
#include "reference/fd.hpp"
#include "reference/riccati.hpp"

namespace pirl::reference {

double ExactSolution::cost_to_go(const Eigen::Ref<const Eigen::VectorXd>& xi, double t) const {
  return -std::log(value(xi, t));
}

bool riccati_applies(const reduction::ReducedModel& model, std::string* why) {
  auto fail = [&](const std::string& w) {
    if (why) *why = w;
    return false;
  };
  if (model.problem != reduction::ProblemKind::value) return fail("safety problems have no Riccati solution");
  if (!model.cost.is_quadratic()) return fail("the cost is not quadratic");
  if (!model.is_linear()) return fail("some alpha is not constant or some drift is not affine");
  for (int i = 0; i < model.k(); ++i) {
    const auto& d = model.features[size_t(i)].drift;
    const double intercept = d.kind == reduction::Fit1D::Kind::affine ? d.intercept : d.value;
    const double scale = d.kind == reduction::Fit1D::Kind::affine ? std::abs(d.slope) : 0.0;
    if (std::abs(intercept) > 1e-12 * std::max(1.0, scale))
      return fail("the drift of xi_" + std::to_string(i + 1) + " has a nonzero intercept " +
                  std::to_string(intercept));
    if (!(model.features[size_t(i)].alpha.value > 0.0))
      return fail("alpha of xi_" + std::to_string(i + 1) + " is not positive");
  }
  return true;
}

std::unique_ptr<ExactSolution> make_exact_solution(const reduction::ReducedModel& model, double T,
                                                   const std::vector<std::vector<double>>& region,
                                                   const std::vector<double>& times,
                                                   const ReferenceOptions& opt) {
  Stopwatch clock;
  if (!(T > 0.0) || !std::isfinite(T)) throw InputError("problem.T: expected a positive number, got " + std::to_string(T));
  std::string why;
  const bool lq = riccati_applies(model, &why);
  using M = ReferenceMethod;
  if (opt.method == M::riccati && !lq) throw InputError("reference.method: \"riccati\" does not apply: " + why);
  std::unique_ptr<ExactSolution> sol;
  if (opt.method == M::riccati || (opt.method == M::automatic && lq)) {
    auto r = std::make_unique<ReducedRiccati>(model, T, times, opt);
    sol = std::move(r);
  } else {
    sol = solve_fd(model, T, region, times, opt);
  }
  ReferenceSummary& s = sol->summary_;
  if (s.reason.empty())
    s.reason = opt.method == M::automatic ? "linear-quadratic value problem"
                                          : std::string("reference.method = ") + enum_name(opt.method);
  else if (opt.method == M::automatic && !lq)
    s.reason = why + "; " + s.reason;
  s.wall_s = clock.seconds();
  return sol;
}

}  // namespace pirl::reference

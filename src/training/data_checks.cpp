#include "training/data_checks.hpp"

#include <algorithm>
#include <cmath>
#include <unordered_set>

#include "core/error.hpp"
#include "core/format.hpp"
#include "training/train.hpp"

namespace pirl::training {

namespace {

constexpr double kSigmas = 4.0;      // standard errors a row may stray
constexpr double kRelSlack = 1e-6;   // text round-trips of exact values
constexpr double kHorizonTol = 1e-12;

std::string num(double v) { return format_number(v, 4); }

std::string point(const std::vector<double>& xi) {
  std::string s = "(";
  for (size_t i = 0; i < xi.size(); ++i) s += (i ? ", " : "") + num(xi[i]);
  return s + ")";
}

// Accumulates the rows that fail one check; the first names the finding.
struct Tally {
  explicit Tally(const char* c) : check(c) {}
  const char* check;
  int64_t rows = 0;
  std::string first, detail;
  void add(const sampling::Dataset& d, size_t r, const std::string& what) {
    if (rows++ == 0) {
      first = d.where(r);
      detail = what;
    }
  }
  void emit(DataCheckReport& rep, const std::string& sentence) const {
    if (rows == 0) return;
    rep.findings.push_back({check, rows, first, sentence + "; the first, at " + first + ", has " + detail});
  }
};

std::string rows_text(int64_t n) { return std::to_string(n) + (n == 1 ? " row" : " rows"); }

bool costs_nonnegative(const systems::FeatureCost& c) {
  if (!c.is_quadratic()) return false;
  const auto& s = c.spec();
  auto nonneg = [](const Eigen::VectorXd& w) { return w.size() == 0 || w.minCoeff() >= 0.0; };
  return nonneg(s.weights) && nonneg(s.terminal_weights);
}

// Index of v on a sorted axis, or −1 when no axis value is within tol.
int64_t axis_index(const std::vector<double>& axis, double v, double tol) {
  auto it = std::lower_bound(axis.begin(), axis.end(), v - tol);
  if (it != axis.end() && std::abs(*it - v) <= tol) return int64_t(it - axis.begin());
  return -1;
}

double axis_tol(const std::vector<double>& axis) {
  const double span = axis.empty() ? 1.0 : axis.back() - axis.front();
  return 1e-9 * std::max(1.0, std::abs(span));
}

void check_terminal_value(const Domain& dom, const sampling::Dataset& data, DataCheckReport& rep) {
  Tally t{"terminal"};
  int64_t terminal_rows = 0;
  for (size_t r = 0; r < data.rows.size(); ++r) {
    const auto& row = data.rows[r];
    if (std::abs(row.horizon) > kHorizonTol) continue;
    ++terminal_rows;
    const Eigen::Map<const Eigen::VectorXd> xi(row.xi.data(), Eigen::Index(row.xi.size()));
    const double g = dom.model.cost.terminal(xi);
    const double phi = std::exp(-g);
    bool bad;
    if (row.value > 1e-250 || !std::isfinite(row.log_value) || phi > 1e-250)
      bad = std::abs(row.value - phi) > kSigmas * row.stderr_value + kRelSlack * phi;
    else  // both underflow (costs of ~1e3): compare V = −log φ, which stays finite
      bad = std::abs(row.log_value + g) > kSigmas * row.stderr_log + kRelSlack * std::max(1.0, std::abs(g));
    if (bad)
      t.add(data, r, "phi = " + num(row.value) + " (V = " + num(-row.log_value) + "), stderr " + num(row.stderr_value) +
                         ", where the config's terminal cost gives phi = exp(-" + num(g) + ") = " + num(std::exp(-g)));
  }
  if (terminal_rows > 0) rep.checks.push_back("terminal");
  t.emit(rep, rows_text(t.rows) + " of the " + std::to_string(terminal_rows) +
                  " at t = T disagree with the configured terminal condition phi = exp(-r_T(xi)) by more than " +
                  "4 standard errors: the data were made for another terminal cost");
}

void check_terminal_safety(const Domain& dom, const sampling::Dataset& data, DataCheckReport& rep) {
  Tally t{"terminal"};
  rep.checks.push_back("terminal");
  for (size_t r = 0; r < data.rows.size(); ++r) {
    const auto& row = data.rows[r];
    const Eigen::Map<const Eigen::VectorXd> xi(row.xi.data(), Eigen::Index(row.xi.size()));
    const double b = dom.model.cost.barrier(xi);
    const bool outside = b <= 0.0;
    if (!outside && std::abs(row.horizon) > kHorizonTol) continue;
    if (std::abs(b) < 1e-12) continue;  // on the boundary: either value is defensible
    const double expect = outside ? 0.0 : 1.0;
    if (std::abs(row.value - expect) > kSigmas * row.stderr_value + kRelSlack)
      t.add(data, r, "F = " + num(row.value) + " at horizon " + num(row.horizon) + ", where the barrier r(xi) = " +
                         num(b) + " makes F = " + num(expect));
  }
  t.emit(rep, rows_text(t.rows) + " at horizon 0 or outside the safe set {r(xi) > 0} disagree with F = 1{r(xi) > 0}: "
                  "the data were made for another barrier");
}

void check_range(const Domain& dom, const sampling::Dataset& data, DataCheckReport& rep) {
  const bool safety = dom.model.problem == reduction::ProblemKind::safety;
  const bool bounded = safety || costs_nonnegative(dom.model.cost);
  Tally lo{"range"}, hi{"range"};
  rep.checks.push_back("range");
  for (size_t r = 0; r < data.rows.size(); ++r) {
    const auto& row = data.rows[r];
    const char* q = safety ? "F = " : "phi = ";
    if (row.value < (safety ? -1e-12 : 0.0)) lo.add(data, r, q + num(row.value));
    const double slack = safety ? 1e-12 : kSigmas * row.stderr_value + 1e-9;
    if (bounded && row.value > 1.0 + slack) hi.add(data, r, q + num(row.value) + ", stderr " + num(row.stderr_value));
  }
  if (safety) {
    lo.emit(rep, rows_text(lo.rows) + " have F < 0, which no probability has");
    hi.emit(rep, rows_text(hi.rows) + " have F > 1, which no probability has");
  } else {
    lo.emit(rep, rows_text(lo.rows) + " have phi = E exp(-S) < 0, which no cost gives");
    hi.emit(rep, rows_text(hi.rows) + " have phi > 1 beyond 4 standard errors, although the configured costs are " +
                     "non-negative everywhere, so that phi = E exp(-S) <= 1");
  }
}

void check_stderr(const Domain& dom, const sampling::Dataset& data, DataCheckReport& rep) {
  const bool safety = dom.model.problem == reduction::ProblemKind::safety;
  Tally t{"stderr"};
  int64_t mc = 0;
  for (size_t r = 0; r < data.rows.size(); ++r) {
    const auto& row = data.rows[r];
    if (row.n_paths <= 0 || std::abs(row.horizon) <= kHorizonTol) continue;
    ++mc;
    if (row.stderr_value > 0.0) continue;
    const bool degenerate = safety ? (row.value == 0.0 || row.value == 1.0) : row.value == 1.0;
    if (!degenerate)
      t.add(data, r, (safety ? "F = " : "phi = ") + num(row.value) + " from " + std::to_string(row.n_paths) +
                         " paths with stderr 0");
  }
  if (mc > 0) rep.checks.push_back("stderr");
  t.emit(rep, rows_text(t.rows) + " of the " + std::to_string(mc) +
                  " Monte Carlo rows off the terminal slice have a zero standard error, which only a degenerate " +
                  "estimate has: the weighted data losses would fall back to their floor there");
}

void check_coverage(const Domain& dom, const sampling::Dataset& data, DataCheckReport& rep) {
  const int k = dom.k();
  if (k == 0 || dom.t_axis.empty() || data.k != k) return;
  rep.checks.push_back("coverage");
  std::vector<double> times = dom.t_axis;
  std::sort(times.begin(), times.end());
  std::vector<std::vector<double>> axes = dom.xi_axes;
  for (auto& a : axes) std::sort(a.begin(), a.end());
  int64_t n_points = 1;
  for (const auto& a : axes) n_points *= int64_t(a.size());
  const int64_t nt = int64_t(times.size());
  auto& c = rep.coverage;
  c.grid_times = nt;
  c.grid_points = n_points * nt;
  std::unordered_set<int64_t> seen;
  std::vector<bool> time_seen(size_t(nt), false);
  const double ttol = axis_tol(times);
  for (const auto& row : data.rows) {
    const int64_t ti = axis_index(times, row.t, ttol);
    int64_t flat = 0;
    bool on = ti >= 0;
    for (int i = 0; on && i < k; ++i) {
      const int64_t xi = axis_index(axes[size_t(i)], row.xi[size_t(i)], axis_tol(axes[size_t(i)]));
      on = xi >= 0;
      flat = flat * int64_t(axes[size_t(i)].size()) + xi;
    }
    if (!on) {
      ++c.off_grid_rows;
      continue;
    }
    time_seen[size_t(ti)] = true;
    seen.insert(flat * nt + ti);
  }
  c.covered = int64_t(seen.size());
  c.times_with_rows = std::count(time_seen.begin(), time_seen.end(), true);
  if (c.covered == 0) {  // nothing on the grid: the data live elsewhere, and coverage says nothing
    rep.findings.push_back({"coverage", c.grid_points, "",
                            "no row lies on the config's grid (" + std::to_string(c.off_grid_rows) +
                                " rows off it): the grid's lateral faces and test slices select no data"});
    return;
  }
  std::string missing_times;
  int64_t n_missing_times = 0;
  for (int64_t i = 0; i < nt; ++i)
    if (!time_seen[size_t(i)]) missing_times += (n_missing_times++ ? ", " : "") + num(times[size_t(i)]);
  if (n_missing_times > 0)
    rep.findings.push_back({"coverage", n_missing_times * n_points, "t = " + missing_times,
                            "no row at t = " + missing_times + " (" + std::to_string(n_missing_times) + " of " +
                                std::to_string(nt) + " grid times)"});
  // Points missing from the times that do have rows.
  int64_t missing = 0;
  std::string first;
  for (int64_t ti = 0; ti < nt; ++ti) {
    if (!time_seen[size_t(ti)]) continue;
    for (int64_t p = 0; p < n_points; ++p) {
      if (seen.count(p * nt + ti)) continue;
      if (missing++ == 0) {
        std::vector<double> xi(static_cast<size_t>(k));
        int64_t q = p;
        for (int i = k - 1; i >= 0; --i) {
          const int64_t m = int64_t(axes[size_t(i)].size());
          xi[size_t(i)] = axes[size_t(i)][size_t(q % m)];
          q /= m;
        }
        first = "xi = " + point(xi) + ", t = " + num(times[size_t(ti)]);
      }
    }
  }
  if (missing > 0)
    rep.findings.push_back({"coverage", missing, first,
                            std::to_string(missing) + " of the " + std::to_string(c.times_with_rows * n_points) +
                                " grid points of the times with data have no row, the first at " + first});
}

}  // namespace

DataCheckReport check_data(const Domain& dom, const sampling::Dataset& data) {
  DataCheckReport rep;
  rep.rows = int64_t(data.rows.size());
  if (dom.model.problem == reduction::ProblemKind::value)
    check_terminal_value(dom, data, rep);
  else
    check_terminal_safety(dom, data, rep);
  check_range(dom, data, rep);
  check_stderr(dom, data, rep);
  check_coverage(dom, data, rep);
  return rep;
}

std::string describe(const DataFinding& f) { return "data check " + f.check + ": " + f.message; }

void enforce_data_checks(const DataCheckReport& rep, bool strict, const RunContext& ctx, const std::string& source) {
  if (rep.ok()) return;
  if (strict) {
    std::string msg = "train.strict_data: " + (source.empty() ? std::string("the dataset") : source) + " fails " +
                      std::to_string(rep.findings.size()) + " data check" + (rep.findings.size() == 1 ? "" : "s") + ":";
    for (const auto& f : rep.findings) msg += "\n  " + describe(f);
    throw InputError(msg + "\n(set train.strict_data to false to train on it with warnings)");
  }
  if (!ctx.writes()) return;
  for (const auto& f : rep.findings) *ctx.log << "train: warning: " << describe(f) << "\n";
}

}  // namespace pirl::training

// `pirl run` on problems written in Python (experiments/own/): the PINN at the
// degenerate boundary ξ = 0, its exported TorchScript with the user's
// terminal cost inside, and the independent full-dimensional check, which
// passes for an exact reduction and exposes a failing Assumption 1.
#include <cmath>
#include <cstdlib>
#include <fstream>

#include <gtest/gtest.h>

#include "support/test_support.hpp"

namespace pirl {
namespace {

// experiments/own/<name>.json shrunk to a test's size: a coarser grid, fewer
// paths and steps, and a 60-state full-dimensional check.
nlohmann::json tiny(const std::string& name) {
  nlohmann::json j = test::read_json(test::source_path("experiments/own/" + name + ".json"));
  j["module"] = test::source_path("experiments/own/" + j["module"].get<std::string>());
  j["grid"]["xi"] = {{{"min", 0.0}, {"max", 3.0}, {"step", 0.25}}};
  j["grid"]["t"] = {{"min", 0.0}, {"max", 1.0}, {"step", 0.25}};
  j["train"]["interior_t"] = {0.5, 1.0};
  j["simulate"]["paths"] = 1000;
  j["simulate"]["dt_sim"] = 0.005;
  j["train"]["adam_steps"] = 1500;
  j["train"]["lbfgs_steps"] = 300;
  j["evaluate"]["test_t"] = {0.25};
  j["evaluate"]["full_check"] = {{"states", 60}, {"paths", 400}};
  return j;
}

TEST(OwnProblem, RadialRunIsAccurateAtTheDegenerateBoundaryAndPassesTheFullCheck) {
  const auto dir = test::fresh_dir("own_radial");
  const auto out = dir / "run";
  const test::CliResult r =
      test::run_pirl({"run", test::write_config(dir, "c.json", tiny("radial")), "--out", out.string(), "-q"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto m = test::read_json(out / "metrics.json");
  EXPECT_TRUE(m["exact"].get<bool>());
  // The test slice against finite differences (ξ = 0 included), and at ξ = 0 alone.
  EXPECT_LT(m["test"]["pct_err"].get<double>(), 0.5) << m["test"].dump();
  // The full-dimensional check: independent n = 100 Monte Carlo agrees.
  const auto& fc = m["full_check"];
  EXPECT_EQ(fc["rows"].get<int64_t>(), 60);
  EXPECT_GE(fc["within_3se"].get<double>(), 0.9) << fc.dump();
  EXPECT_LT(fc["max_rel_se"].get<double>(), 0.005) << fc.dump();
  EXPECT_TRUE(std::filesystem::exists(out / "full_check.csv"));
  const std::string report = test::read_text(out / "report.md");
  EXPECT_NE(report.find("## Independent full-dimensional check"), std::string::npos);

  // The PINN at ξ = 0 (the boundary where α vanishes) against the reference there.
  if (std::system("/usr/bin/python3 -c 'import torch' >/dev/null 2>&1") != 0) GTEST_SKIP() << "no python3-torch";
  {
    std::ofstream py(dir / "check.py");
    py << "import sys, torch, csv\n"
          "m = torch.jit.load(sys.argv[1])\n"
          "rows = [r for r in csv.DictReader(open(sys.argv[2])) if float(r['xi_1']) == 0.0]\n"
          "assert rows, 'no reference rows at xi = 0'\n"
          "xi = torch.tensor([[0.0]] * len(rows), dtype=torch.float64)\n"
          "t = torch.tensor([float(r['t']) for r in rows], dtype=torch.float64)\n"
          "u = m(xi, t).view(-1)\n"
          "err = max(abs(float(u[i]) - float(r['phi'])) / float(r['phi']) for i, r in enumerate(rows))\n"
          "# the terminal transform is the user's g: at t = T the model is exp(-g(0)) = 1\n"
          "assert abs(float(m(xi[:1], torch.tensor([1.0], dtype=torch.float64))) - 1.0) < 1e-6\n"
          "g = m.neg_log(torch.tensor([[2.0]], dtype=torch.float64), torch.tensor([1.0], dtype=torch.float64))\n"
          "assert abs(float(g) - 0.3 * 2.0 / (1.0 + 0.5 * 2.0)) < 1e-6, float(g)\n"
          "print(err)\n";
  }
  const std::string cmd = "/usr/bin/python3 " + (dir / "check.py").string() + " " + (out / "model.pt").string() + " " +
                          (out / "reference.csv").string() + " > " + (dir / "py.txt").string() + " 2>&1";
  ASSERT_EQ(std::system(cmd.c_str()), 0) << test::read_text(dir / "py.txt");
  EXPECT_LT(std::stod(test::read_text(dir / "py.txt")), 0.005) << "PINN relative error at xi = 0";
}

TEST(OwnProblem, TheFullCheckExposesAFailingAssumptionOne) {
  // f = −D x with an anisotropic D and ξ = ‖x‖²: with the override, the run
  // goes on with the fitted model, its report flags it, and the
  // full-dimensional Monte Carlo disagrees with the PINN far beyond its
  // standard errors (while it agrees for the radial system above).
  const auto dir = test::fresh_dir("own_anisotropic");
  const auto out = dir / "run";
  nlohmann::json j = tiny("anisotropic");
  j["reduction"]["allow_inexact"] = true;
  const test::CliResult r = test::run_pirl({"run", test::write_config(dir, "c.json", j), "--out", out.string(), "-q"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto m = test::read_json(out / "metrics.json");
  EXPECT_FALSE(m["exact"].get<bool>());
  const auto& fc = m["full_check"];
  EXPECT_LT(fc["within_3se"].get<double>(), 0.5) << fc.dump();
  EXPECT_GT(fc["pct_err"].get<double>(), 10 * 100 * fc["median_rel_se"].get<double>()) << fc.dump();
  EXPECT_NE(test::read_text(out / "report.md").find("**Inexact reduction.**"), std::string::npos);
}

// `pirl control` on a module's dynamics. With only the drift from the module
// (f(x) = A x of experiments/own/value_3d.pt) and the built-in linear
// features and quadratic cost, the problem is the built-in control_3d's, so
// the exact LQ controller and the refinement apply, and every number equals
// the built-in run's up to the float64 drift arithmetic (A x by torch
// instead of pirl's sparse loop).
nlohmann::json tiny_control(bool module) {
  nlohmann::json j = test::read_json(test::source_path("experiments/control_3d.json"));
  j["simulate"]["paths"] = 1000;
  j["grid"]["xi"] = {{{"min", -2.5}, {"max", 2.5}, {"step", 0.5}}, {{"min", -2.5}, {"max", 2.5}, {"step", 0.5}}};
  j["train"]["adam_steps"] = 300;
  j["train"]["lbfgs_steps"] = 0;
  j["control"]["rollouts"] = 256;
  j["control"]["refine"] = {{"naive_rollouts", {64, 256}}, {"is_rollouts", {64}}, {"replications", 4}};
  if (module) {
    j["module"] = test::source_path("experiments/own/value_3d.pt");
    j["system"]["drift"] = {{"type", "module"}};
  }
  return j;
}

TEST(OwnProblem, ControlOnAModuleDriftMatchesTheBuiltInSystem) {
  const auto dir = test::fresh_dir("own_control");
  nlohmann::json m[2];
  for (int module = 0; module < 2; ++module) {
    const auto out = dir / (module ? "module" : "builtin");
    const test::CliResult r = test::run_pirl(
        {"control", test::write_config(dir, module ? "m.json" : "b.json", tiny_control(module)), "--out", out.string(), "-q"});
    ASSERT_EQ(r.exit_code, 0) << r.err;
    m[module] = test::read_json(out / "metrics.json");
  }
  for (const char* c : {"pinn", "optimal", "zero"}) {
    const double b = m[0]["cost"][c]["mean"].get<double>(), u = m[1]["cost"][c]["mean"].get<double>();
    EXPECT_NEAR(u, b, 1e-6 * std::abs(b)) << c;
  }
  // The refinement ran on the module's dynamics too, with the same result.
  ASSERT_TRUE(m[1]["refine"].contains("states")) << m[1]["refine"].dump();
  EXPECT_EQ(m[1]["refine"]["states"].size(), m[0]["refine"]["states"].size());
  const double vb = m[0]["refine"]["variance_ratio_min"].get<double>(), vm = m[1]["refine"]["variance_ratio_min"].get<double>();
  EXPECT_NEAR(vm, vb, 1e-6 * vb);
}

TEST(OwnProblem, ControlOnTheRadialModuleSystem) {
  // Nonlinear drift, non-quadratic costs: no exact controller, so the PINN's
  // u* = −σᵀ∇ₓV is compared with no control; it must not cost more.
  const auto dir = test::fresh_dir("own_radial_control");
  nlohmann::json j = tiny("radial_control");
  j["evaluate"].erase("full_check");
  j["control"]["rollouts"] = 1000;
  const auto out = dir / "run";
  const test::CliResult r = test::run_pirl({"control", test::write_config(dir, "c.json", j), "--out", out.string(), "-q"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto m = test::read_json(out / "metrics.json");
  const double pinn = m["cost"]["pinn"]["mean"].get<double>(), zero = m["cost"]["zero"]["mean"].get<double>();
  EXPECT_LE(pinn, zero + 3 * m["cost"]["pinn"]["se"].get<double>()) << m["cost"].dump();
  EXPECT_NE(m["notes"].dump().find("no exact optimal controller"), std::string::npos);
}

}  // namespace
}  // namespace pirl

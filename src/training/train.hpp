// The PINN trainer: data selection, collocation, loss, Adam then L-BFGS,
// checkpoints with exact resume, and evaluation against an exact reference.
//
// In-process use (what `pirl train` and `pirl run` do):
//   training::Domain dom = ...;                        // reduced model, T, grid, test slices
//   auto res = training::train(dom, dataset, cfg.train, ctx, {run_dir});
//   auto ev  = training::evaluate(res.field, dom, truth, &res.selection);
//   models::export_torchscript(res.field, run_dir / "model.pt");
//   dir.write_json("metrics.json", io::train_metrics_json(res.summary, ev));  // io/training_json.hpp
#pragma once
#include <array>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include <Eigen/Dense>
#include <nlohmann/json.hpp>

#include "core/context.hpp"
#include "models/field.hpp"
#include "reduction/reduced_model.hpp"
#include "sampling/dataset.hpp"
#include "systems/cost.hpp"
#include "training/data_checks.hpp"
#include "training/options.hpp"

namespace pirl::training {

// The PDE problem the PINN solves and where it is evaluated.
struct Domain {
  reduction::ReducedModel model;             // coefficients, cost r(ξ), problem kind
  double T = 1.0;                            // value: final time; safety: longest horizon
  std::vector<std::vector<double>> xi_axes;  // data grid per feature; its box is the PDE's ξ box
  std::vector<double> t_axis;                // data grid times
  std::vector<double> test_t;                // evaluation slices (evaluate.test_t)

  int k() const { return int(xi_axes.size()); }
};

// Which dataset rows are training data, and why.
struct DataSelection {
  std::vector<size_t> rows;  // indices into Dataset::rows
  int64_t interior = 0;      // rows chosen for t ∈ interior_t (off the faces)
  int64_t lateral = 0;       // rows on the lateral faces of the ξ box
  double interior_lo = 0.0, interior_hi = 0.0;
  Protocol protocol = Protocol::well_posed;
  std::vector<bool> is_training;  // per dataset row
};
DataSelection select_training_rows(const Domain& dom, const sampling::Dataset& data, const TrainOptions& o);

// True when xi lies on a lateral face of the grid box.
bool on_lateral_face(const Domain& dom, const std::vector<double>& xi);

struct TrainControl {
  std::filesystem::path dir;  // checkpoint.pt and loss_history.csv go here; empty = keep in memory
  bool resume = false;        // continue from dir/checkpoint.pt
  int64_t stop_after = -1;    // stop as if killed after this many steps (a checkpoint is written); tests
};

struct HistoryRow {
  int64_t step = 0;
  int phase = 0;  // 0 Adam, 1 L-BFGS
  double lr = 0, loss = 0, pde = 0, data = 0, wall_s = 0;
};

// Why the trainer stopped: every step done, or stopped early (a signal, or
// TrainControl::stop_after) after writing a checkpoint.
enum class Termination { completed, stopped };
constexpr std::array<EnumName<Termination>, 2> enum_names(Termination) {
  return {{{Termination::completed, "completed"}, {Termination::stopped, "stopped"}}};
}

struct TrainSummary {
  // What was asked and used.
  uint64_t seed = 0;
  models::OutputTransform output = models::OutputTransform::identity;  // resolved
  pde::ResidualScale residual = pde::ResidualScale::plain;               // resolved
  DataLoss data_loss = DataLoss::mse;                                    // resolved
  Protocol protocol = Protocol::well_posed;
  FloatType dtype = FloatType::float32;
  models::Derivatives derivatives = models::Derivatives::autograd;       // as asked
  int64_t adam_steps = 0, lbfgs_steps = 0;  // asked
  int64_t n_collocation = 0, n_data = 0, n_data_interior = 0, n_data_lateral = 0;
  int64_t parameters = 0;
  int ranks = 1;                  // data-parallel processes (each took a shard of the points)
  // What happened.
  int64_t steps_done = 0;         // Adam steps + L-BFGS iterations completed
  int64_t resumed_from = -1;      // step of the checkpoint resumed from
  Termination termination = Termination::completed;
  double final_loss = 0, final_pde = 0, final_data = 0;
  double train_s = 0, steps_per_s = 0;  // this process only (excludes the run resumed from)
  std::vector<HistoryRow> history;
  DataCheckReport data_checks;  // the dataset's diagnostics (training/data_checks.hpp)
};

struct TrainResult {
  models::PinnField field{nullptr};
  DataSelection selection;
  TrainSummary summary;
};

// Trains a PINN on `data` (its rows selected by `o`) plus the PDE of `dom`.
// The dataset's diagnostics (check_data) run first: each finding is a
// warning on ctx.log, and an InputError when o.strict_data. Throws InputError
// on inconsistent inputs (exit 2) and RuntimeFailure on a non-finite loss
// (exit 1; the last good checkpoint stays in control.dir).
TrainResult train(const Domain& dom, const sampling::Dataset& data, const TrainOptions& o, const RunContext& ctx,
                  const TrainControl& control = {});

// Builds the (untrained) field exactly as train() does; useful for loading.
models::FieldOptions field_options(const Domain& dom, const TrainOptions& o, uint64_t seed);

// A learned decoder cost (systems/cost.hpp) as the value transform's terminal
// cost: its layers and clamping box, in float64.
models::TerminalCost decoder_terminal(const systems::DecoderNet& d);

// ---- evaluation against an exact reference

using Truth = std::function<double(const Eigen::VectorXd& xi, double t)>;

struct SliceError {
  double t = 0.0;
  int64_t points = 0;
  double abs_err = 0.0;    // mean |pred − truth|
  double pct_err = 0.0;    // mean |pred − truth| / |truth| · 100
  double max_abs_err = 0.0;
  double v_abs_err = 0.0;  // value problems: mean |−log pred − (−log truth)|
};

struct EvalSummary {
  std::vector<SliceError> slices;  // every grid time
  SliceError test;                 // all grid points of the test slices
  SliceError test_unseen;          // test-slice points that were not training data
};

// Errors on the grid (xi_axes × t_axis), test slices from dom.test_t.
EvalSummary evaluate(models::PinnField& field, const Domain& dom, const Truth& truth,
                     const DataSelection* trained = nullptr, const sampling::Dataset* data = nullptr);


// Writes loss_history.csv (step,phase,lr,loss,pde,data,wall_s) atomically.
void write_history_csv(const std::vector<HistoryRow>& h, const std::filesystem::path& path);

}  // namespace pirl::training

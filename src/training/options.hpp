// Options of the PINN trainer (`train` section of a config).
#pragma once
#include <array>
#include <cstdint>
#include <optional>
#include <vector>

#include "core/choices.hpp"
#include "core/enum_names.hpp"
#include "models/choices.hpp"
#include "pde/residual_scale.hpp"

namespace pirl::training {

// Which dataset rows are training data (TrainOptions::protocol).
enum class Protocol { well_posed, paper };
constexpr std::array<EnumName<Protocol>, 2> enum_names(Protocol) {
  return {{{Protocol::well_posed, "well_posed"}, {Protocol::paper, "paper"}}};
}

// The data term of the loss (TrainOptions::data_loss).
enum class DataLoss { mse, relative, weighted, log_weighted };
constexpr std::array<EnumName<DataLoss>, 4> enum_names(DataLoss) {
  return {{{DataLoss::mse, "mse"},
           {DataLoss::relative, "relative"},
           {DataLoss::weighted, "weighted"},
           {DataLoss::log_weighted, "log_weighted"}}};
}

// How collocation points are drawn (TrainOptions::sampler).
enum class CollocationSampler { halton, random };
constexpr std::array<EnumName<CollocationSampler>, 2> enum_names(CollocationSampler) {
  return {{{CollocationSampler::halton, "halton"}, {CollocationSampler::random, "random"}}};
}

// The Adam learning rate over the steps (TrainOptions::lr_schedule).
enum class LrSchedule { constant, exponential, cosine };
constexpr std::array<EnumName<LrSchedule>, 3> enum_names(LrSchedule) {
  return {{{LrSchedule::constant, "constant"}, {LrSchedule::exponential, "exponential"}, {LrSchedule::cosine, "cosine"}}};
}

struct TrainOptions {
  // ---- network
  std::vector<int64_t> hidden = {32, 32, 32};  // hidden layer widths (the paper's 3 x 32)
  Activation activation = Activation::tanh;
  models::Init init = models::Init::glorot_uniform;
  bool normalize = true;                       // map the (ξ, t) domain box affinely onto [-1, 1]
  // Unset ("auto"): value_exp for value problems, safety_linear for safety
  // (see models/choices.hpp).
  std::optional<models::OutputTransform> output;
  FloatType dtype = FloatType::float32;
  models::Derivatives derivatives = models::Derivatives::autograd;  // how input derivatives are computed

  // ---- data selection (which dataset rows are training data)
  // "well_posed": interior rows with t in interior_t plus rows on the lateral
  // faces of the ξ grid box for every t (cheap reduced MC makes them available);
  // "paper": interior_t rows only, as in the paper (ill-posed: no lateral data).
  Protocol protocol = Protocol::well_posed;
  // [lo, hi] times of interior data; empty = the paper's choice: the last third
  // of [0, T] for value problems ([1, 1.5] for T = 1.5), the first half for safety.
  std::vector<double> interior_t;
  bool exclude_test = true;  // never train on interior rows at an evaluate.test_t slice
  // Any finding of the dataset's diagnostics (training/data_checks.hpp) is
  // an input error rather than a warning.
  bool strict_data = false;

  // ---- loss
  double w_pde = 1.0;   // ω_p
  double w_data = 1.0;  // ω_d
  // Unset ("auto"): log for value problems, plain for safety (see pde/residual_scale.hpp).
  std::optional<pde::ResidualScale> residual;
  // "mse": mean (u − ū)² as in the paper; "relative": mean ((u − ū)/ū)²;
  // "weighted": κ · mean ((u − ū)/s)², s² = SE² + (1e-3·|ū|)², inverse-variance
  // weights with κ = median s²/ū² (the loss then reads as a squared relative
  // error, like "relative", without dividing by noisy ū). "auto": relative for
  // value problems, mse for safety (unset). "log_weighted" (value problems):
  // the same inverse-variance fit in V = −log φ space against the dataset's V̄
  // and its delta-method standard error; finite where φ̄ underflows.
  std::optional<DataLoss> data_loss;

  // ---- collocation
  int64_t collocation = 600;      // PDE points on box × time (the paper's 600)
  CollocationSampler sampler = CollocationSampler::halton;  // halton (randomly shifted) | random
  int64_t resample_every = 0;      // draw a fresh collocation set every this many Adam steps (0 = never)
  bool anchors = true;             // also enforce the PDE at the data points
  // [lo, hi] of the PDE time domain; empty = the data grid's time range.
  std::vector<double> pde_t;

  // ---- optimisation
  int64_t adam_steps = 5000;
  double lr = 1e-3;
  LrSchedule lr_schedule = LrSchedule::exponential;  // lr -> lr_final
  double lr_final = 1e-4;
  int64_t lbfgs_steps = 0;        // L-BFGS iterations after Adam (strong Wolfe line search)
  int64_t lbfgs_history = 50;
  int64_t lbfgs_chunk = 20;       // iterations per optimizer.step() call (checkpoint/log granularity)

  // ---- bookkeeping
  int64_t log_every = 10;          // rows of loss_history.csv (every this many steps)
  int64_t checkpoint_every = 1000; // steps between checkpoints (0 = only at the end)
};

}  // namespace pirl::training

#include "training/trainer.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "core/device.hpp"
#include "core/error.hpp"
#include "core/format.hpp"
#include "core/interrupt.hpp"
#include "core/lbfgs.hpp"

namespace pirl::training {

PinnTrainer::PinnTrainer(const Domain& dom, const sampling::Dataset& data, const TrainOptions& o,
                         const RunContext& ctx, const TrainControl& control)
    : dom_(dom), data_(data), o_(o), ctx_(ctx), control_(control),
      comm_(ctx.world_size() > 1 ? ctx.comm : nullptr), checkpoint_(control.dir) {
  check_inputs();
  sum_.seed = ctx.seed;
  sum_.output = resolve_output(dom, o);
  sum_.residual = resolve_residual(dom, o);
  sum_.data_loss = resolve_data_loss(dom, o);
  sum_.protocol = o.protocol;
  sum_.dtype = o.dtype;
  sum_.derivatives = o.derivatives;
  sum_.adam_steps = o.adam_steps;
  sum_.lbfgs_steps = o.lbfgs_steps;
  sum_.ranks = ctx.world_size();

  res_.selection = select_training_rows(dom, data, o);
  const auto& sel = res_.selection;
  sum_.n_data = int64_t(sel.rows.size());
  sum_.n_data_interior = sel.interior;
  sum_.n_data_lateral = sel.lateral;
  if (sel.rows.empty()) throw InputError("train: no dataset rows are selected as training data (train.interior_t)");

  dtype_ = o.dtype == FloatType::float64 ? torch::kFloat64 : torch::kFloat32;
  dt_ = run_options(ctx, dtype_);  // RunContext::device, validated by the CLI
  check_data_rows(data, sel, sum_.data_loss, sum_.output);
  build_field();
  pde_.emplace(dom.model);
  build_data();
  points_.emplace(dom, o, ctx.seed, *pde_, tensors_, dt_, shard_of(o.collocation, ctx.rank(), ctx.world_size()),
                  comm_ != nullptr);
  sum_.n_collocation = o.collocation;
  loss_.emplace(res_.field, *pde_, jet_, sum_.residual, tensors_, sum_.data_loss, o,
                ctx);
  total_ = o.adam_steps + o.lbfgs_steps;
  adam_ = std::make_unique<FusedAdam>(res_.field->parameters(), torch::optim::AdamOptions(o.lr));
  lbfgs_ = std::make_unique<torch::optim::LBFGS>(res_.field->parameters(),
                                                  strong_wolfe_lbfgs(o.lbfgs_history).max_iter(o.lbfgs_chunk));
}

void PinnTrainer::check_inputs() const {
  const int k = dom_.k();
  if (k != dom_.model.k())
    throw InputError("train: the grid has " + std::to_string(k) + " feature axes but the reduced model has " +
                     std::to_string(dom_.model.k()) + " features");
  if (data_.k != 0 && data_.k != k)
    throw InputError("train: the dataset has k = " + std::to_string(data_.k) + ", the problem k = " + std::to_string(k));
  if (data_.problem != dom_.model.problem)
    throw InputError(std::string("train: a ") + reduction::to_string(data_.problem) + " dataset for a " +
                     reduction::to_string(dom_.model.problem) + " problem");
}

void PinnTrainer::build_field() {
  models::PinnField field(field_options(dom_, o_, ctx_.seed));
  jet_ = models::jet_function(o_.derivatives, field->net()->options(), dom_.k(), ctx_.log, dt_.device());
  field->to(dt_.device(), dtype_);
  res_.field = field;
  for (const auto& p : field->parameters()) sum_.parameters += p.numel();
}

void PinnTrainer::build_data() {
  const bool log_space = sum_.data_loss == DataLoss::log_weighted;
  if (log_space && sum_.output != models::OutputTransform::value_exp)
    throw InputError("train.data_loss: \"log_weighted\" fits V = -log phi and needs train.output = value_exp "
                     "(a value problem), got output " + std::string(enum_name(sum_.output)));
  rows_ = data_rows(data_, res_.selection, dom_.k(), log_space);
  const std::vector<double> sqrt_w = scaled_sqrt_weights(rows_.w, rows_.y, log_space);
  if (dtype_ == torch::kFloat32 && sum_.data_loss == DataLoss::weighted)
    check_float32_weighted(data_, res_.selection, rows_, sqrt_w);
  tensors_ = data_tensors(rows_, sqrt_w, dt_, shard_of(int64_t(rows_.y.size()), ctx_.rank(), ctx_.world_size()),
                          comm_ != nullptr);
}

TrainResult PinnTrainer::run() {
  if (control_.resume) resume();
  if (!control_.dir.empty() && ctx_.writes()) std::filesystem::create_directories(control_.dir);
  start_step_ = step_;
  progress_.emplace("train", total_, "steps", *ctx_.log, 1.0, ctx_.progress, start_step_);
  sum_.termination = Termination::completed;
  adam_phase();
  if (sum_.termination == Termination::completed && o_.lbfgs_steps > 0) lbfgs_phase();
  finish();
  return res_;
}

void PinnTrainer::resume() {
  step_ = checkpoint_.load(res_.field, *adam_, *lbfgs_, sum_.history, ctx_.seed, *ctx_.log);
  saved_step_ = step_;
  sum_.resumed_from = step_;
}

void PinnTrainer::adam_phase() {
  while (step_ < o_.adam_steps) {
    const PdePoints& p = points_->at(collocation_epoch(o_, step_));
    const double lr = learning_rate(o_, step_);
    for (auto& g : adam_->param_groups()) static_cast<torch::optim::AdamOptions&>(g.options()).lr(lr);
    adam_->zero_grad();
    auto L = (*loss_)(p);
    check_finite("Adam");
    L.backward();
    sync_gradients();
    check_gradients("Adam");
    adam_->step();
    if (step_ % o_.log_every == 0) record(0, lr);
    ++step_;
    show(lr);
    if (o_.checkpoint_every > 0 && step_ % o_.checkpoint_every == 0) save_checkpoint();
    interrupt_now("Adam");
    if (stop_now()) {
      sum_.termination = Termination::stopped;
      return;
    }
  }
}

void PinnTrainer::lbfgs_phase() {
  // The last collocation set of the Adam phase.
  const PdePoints& p = points_->at(collocation_epoch(o_, std::max<int64_t>(0, o_.adam_steps - 1)));
  int64_t last_ckpt = step_;
  PinnLoss& loss = *loss_;
  while (step_ < total_) {
    const int64_t iters = std::min<int64_t>(o_.lbfgs_chunk, total_ - step_);
    set_lbfgs_chunk(*lbfgs_, iters);
    lbfgs_->step([&]() -> torch::Tensor {
      lbfgs_->zero_grad();
      auto L = loss(p);
      const double l = loss.terms().loss;
      if (!std::isfinite(l)) return comm_ ? torch::full({}, l, L.options()) : L;  // reported after step() returns
      L.backward();
      if (!comm_) return L;
      sync_gradients();
      return torch::full({}, l, L.options());  // the full-batch loss, the same on every rank
    });
    check_finite("L-BFGS");
    check_parameters(step_ + iters);
    step_ += iters;
    record(1, 1.0);
    show(1.0);
    if (o_.checkpoint_every > 0 && step_ - last_ckpt >= o_.checkpoint_every) {
      save_checkpoint();
      last_ckpt = step_;
    }
    interrupt_now("L-BFGS");
    if (stop_now()) {
      sum_.termination = Termination::stopped;
      return;
    }
  }
}

void PinnTrainer::finish() {
  // Final loss terms at the final parameters (L-BFGS's last closure call may
  // have been a line-search trial point).
  (*loss_)(points_->current());
  check_finite("final");
  const LossTerms& t = loss_->terms();
  sum_.steps_done = step_;
  sum_.final_loss = t.loss;
  sum_.final_pde = t.pde;
  sum_.final_data = t.data;
  sum_.train_s = clock_.seconds();
  sum_.steps_per_s = sum_.train_s > 0 ? double(step_ - start_step_) / sum_.train_s : 0.0;
  save_checkpoint();
  progress_->finish("loss " + format_sci(t.loss) + " pde " + format_sci(t.pde) + " data " + format_sci(t.data));
}

void PinnTrainer::record(int phase, double lr) {
  const LossTerms& t = loss_->terms();
  sum_.history.push_back({step_, phase, lr, t.loss, t.pde, t.data, clock_.seconds()});
}

void PinnTrainer::show(double lr) {
  const LossTerms& t = loss_->terms();
  progress_->update(step_, "loss " + format_sci(t.loss) + " pde " + format_sci(t.pde) + " data " + format_sci(t.data) + " lr " + format_sci(lr));
}

void PinnTrainer::save_checkpoint() {
  // Saving twice at one step would turn the previous checkpoint into a copy
  // of the latest (the state does not change between the two saves).
  if (!checkpoint_.enabled() || step_ == saved_step_ || !ctx_.writes()) return;
  saved_step_ = step_;
  checkpoint_.save(res_.field, *adam_, *lbfgs_, step_, sum_.history, ctx_.seed, dt_);
  write_history_csv(sum_.history, control_.dir / "loss_history.csv");
}

void PinnTrainer::interrupt_now(const char* phase) {
  // Distributed ranks stop at the same step: the one where any rank's
  // signal entered the loss terms' allreduce.
  if (const int sig = comm_ ? loss_->terms().stop : ctx_.interrupted()) {
    save_checkpoint();
    throw Interrupted(sig, "train: interrupted by " + signal_name(sig) + " during " + phase + " at step " +
                               std::to_string(step_) + " of " + std::to_string(total_) + "; " +
                               (checkpoint_.enabled() ? "checkpoint saved: " + checkpoint_.path().string()
                                                      : std::string("nothing saved (no run directory)")));
  }
}

// Distributed: adds the ranks' gradients (one flat float64 buffer per step).
void PinnTrainer::sync_gradients() {
  if (!comm_) return;
  std::vector<torch::Tensor> flat;
  for (auto& p : res_.field->parameters())
    flat.push_back(p.grad().defined() ? p.grad().reshape({-1}).to(torch::kFloat64)
                                      : torch::zeros({p.numel()}, torch::kFloat64));
  auto buf = torch::cat(flat).to(torch::kCPU).contiguous();  // Gloo reduces host memory
  comm_->allreduce_sum(buf.data_ptr<double>(), size_t(buf.numel()));
  int64_t off = 0;
  for (auto& p : res_.field->parameters()) {
    auto g = buf.narrow(0, off, p.numel()).view(p.sizes()).to(p.device(), p.scalar_type());
    if (p.grad().defined())
      p.mutable_grad().copy_(g);
    else
      p.mutable_grad() = g;
    off += p.numel();
  }
}

}  // namespace pirl::training

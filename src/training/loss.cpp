#include "training/loss.hpp"

#include <csignal>

namespace pirl::training {

DataLossKind data_loss_kind(DataLoss data_loss) {
  switch (data_loss) {
    case DataLoss::relative: return DataLossKind::relative;
    case DataLoss::weighted:
    case DataLoss::log_weighted: return DataLossKind::weighted;
    case DataLoss::mse: break;
  }
  return DataLossKind::mse;
}

torch::Tensor mean_over(const torch::Tensor& e2, double count) { return count > 0 ? e2.sum() / count : e2.mean(); }

torch::Tensor data_term(DataLossKind kind, const torch::Tensor& u, const DataTensors& d, double count) {
  switch (kind) {
    case DataLossKind::relative:
      return mean_over(((u - d.y) * d.inv_y).pow(2), count);
    case DataLossKind::weighted:
      return mean_over((d.sw * (u - d.y)).pow(2), count);
    case DataLossKind::mse:
      break;
  }
  return mean_over((u - d.y).pow(2), count);
}

PinnLoss::PinnLoss(models::PinnField field, const pde::FeaturePde& pde, models::JetFunction jet,
                   pde::ResidualScale scale, const DataTensors& data, DataLoss data_loss,
                   const TrainOptions& o, const RunContext& ctx)
    : field_(std::move(field)), pde_(pde), jet_(std::move(jet)), scale_(scale), data_(data),
      kind_(data_loss_kind(data_loss)), log_space_(data_loss == DataLoss::log_weighted), o_(o), ctx_(ctx),
      comm_(ctx.world_size() > 1 ? ctx.comm : nullptr),
      points_all_(double(o.collocation + (o.anchors ? data.n_all : 0))), rows_all_(double(data.n_all)) {}

torch::Tensor PinnLoss::operator()(const PdePoints& p) {
  auto j = pde_.jet(field_, p.X, p.t, jet_, p.c);  // the generator L u as one stream of the fused jet
  auto R = pde_.residual(j, p.c, scale_);
  auto Lp = mean_over(R.pow(2), comm_ ? points_all_ : 0.0);
  const int64_t nc = p.collocation, nd = data_.shard.n;
  torch::Tensor ud = log_space_ ? (o_.anchors ? j.g.narrow(0, nc, nd) : field_->neg_log(data_.X, data_.t))
                                : (o_.anchors ? j.u.narrow(0, nc, nd) : field_->forward(data_.X, data_.t));
  last_.R = R.detach();
  last_.u = j.u.detach();
  last_.ud = ud.detach();
  torch::Tensor Ld = data_term(kind_, ud, data_, comm_ ? rows_all_ : 0.0);
  auto L = o_.w_pde * Lp + o_.w_data * Ld;
  if (comm_) {  // the full-batch terms: this rank's partial sums plus the others'
    double terms[3] = {Lp.item<double>(), Ld.item<double>(), ctx_.interrupted() ? 1.0 : 0.0};
    comm_->allreduce_sum(terms, 3);
    last_.pde = terms[0];
    last_.data = terms[1];
    last_.loss = o_.w_pde * last_.pde + o_.w_data * last_.data;
    last_.stop = terms[2] > 0 ? (ctx_.interrupted() ? ctx_.interrupted() : SIGTERM) : 0;
    return L;
  }
  last_.pde = Lp.item<double>();
  last_.data = Ld.item<double>();
  last_.loss = L.item<double>();
  return L;
}

}  // namespace pirl::training

#include "training/checkpoint.hpp"

#include <string>

#include "core/checkpoint.hpp"
#include "core/error.hpp"

namespace pirl::training {

torch::Tensor history_tensor(const std::vector<HistoryRow>& h) {
  auto t = torch::zeros({int64_t(h.size()), 7}, torch::kFloat64);
  auto a = t.accessor<double, 2>();
  for (size_t i = 0; i < h.size(); ++i) {
    a[int64_t(i)][0] = double(h[i].step);
    a[int64_t(i)][1] = h[i].phase;
    a[int64_t(i)][2] = h[i].lr;
    a[int64_t(i)][3] = h[i].loss;
    a[int64_t(i)][4] = h[i].pde;
    a[int64_t(i)][5] = h[i].data;
    a[int64_t(i)][6] = h[i].wall_s;
  }
  return t;
}

std::vector<HistoryRow> history_from(const torch::Tensor& t) {
  std::vector<HistoryRow> h(size_t(t.size(0)));
  auto a = t.accessor<double, 2>();
  for (size_t i = 0; i < h.size(); ++i) {
    h[i].step = int64_t(a[int64_t(i)][0]);
    h[i].phase = int(a[int64_t(i)][1]);
    h[i].lr = a[int64_t(i)][2];
    h[i].loss = a[int64_t(i)][3];
    h[i].pde = a[int64_t(i)][4];
    h[i].data = a[int64_t(i)][5];
    h[i].wall_s = a[int64_t(i)][6];
  }
  return h;
}

namespace {

// The payload's layout: a LibTorch archive of model, adam, lbfgs, step,
// history and seed.
const CheckpointFormat kFormat{"train", 1};

}  // namespace

TrainCheckpoint::TrainCheckpoint(const std::filesystem::path& dir)
    : path_(dir.empty() ? std::filesystem::path() : dir / "checkpoint.pt") {}

void TrainCheckpoint::save(models::PinnField& field, FusedAdam& adam, torch::optim::LBFGS& lbfgs, int64_t step,
                           const std::vector<HistoryRow>& history, uint64_t seed,
                           const torch::TensorOptions& dt) const {
  if (!enabled()) return;
  torch::serialize::OutputArchive a, am, aa, al;
  field->save(am);
  adam.save(aa);
  // LBFGS keeps its `al` scratch vector pre-sized with undefined tensors,
  // which the archive cannot pickle; they are overwritten before each use,
  // so empty placeholders change nothing.
  for (auto& kv : lbfgs.state()) {
    auto& st = static_cast<torch::optim::LBFGSParamState&>(*kv.second);
    if (st.al()) {
      auto v = *st.al();
      for (auto& x : v)
        if (!x.defined()) x = torch::empty({0}, dt);
      st.al(v);
    }
  }
  lbfgs.save(al);
  a.write("model", am);
  a.write("adam", aa);
  a.write("lbfgs", al);
  a.write("step", torch::tensor({step}, torch::kInt64));
  a.write("history", history_tensor(history));
  a.write("seed", torch::tensor({int64_t(seed)}, torch::kInt64));
  std::string payload;
  a.save_to([&](const void* buf, size_t n) -> size_t {
    payload.append(static_cast<const char*>(buf), n);
    return n;
  });
  CheckpointFile(path_, kFormat).save(payload, seed);
}

int64_t TrainCheckpoint::load(models::PinnField& field, FusedAdam& adam, torch::optim::LBFGS& lbfgs,
                              std::vector<HistoryRow>& history, uint64_t seed, std::ostream& log) const {
  if (!enabled()) throw InputError("--resume: no run directory to resume from");
  // The latest checkpoint, or the previous one when the latest is damaged
  // (a kill while it was written, a bad disk) or does not fit this
  // configuration: never a corrupt one.
  int64_t step = 0;
  auto accept = [&](const std::string& payload) -> std::string {
    torch::Tensor st, h;
    try {
      torch::serialize::InputArchive a, am, aa, al;
      a.load_from(payload.data(), payload.size());
      a.read("model", am);
      field->load(am);
      a.read("adam", aa);
      adam.load(aa);
      a.read("lbfgs", al);
      lbfgs.load(al);
      a.read("step", st);
      a.read("history", h);
    } catch (const c10::Error& e) {
      std::string w = e.what_without_backtrace();
      return "does not match this configuration (" + w.substr(0, w.find('\n')) + ")";
    }
    step = st.item<int64_t>();
    history = history_from(h);
    return {};
  };
  auto explain = [&](uint64_t written) {
    return "written with seed " + std::to_string(written) + ", this run uses --seed " + std::to_string(seed);
  };
  const LoadedCheckpoint c = CheckpointFile(path_, kFormat).load(seed, accept, explain);
  if (!c.passed_over.empty())
    log << "train: note: " << c.passed_over << "; resuming from " << c.path.filename().string() << " (step " << step
        << ")\n";
  return step;
}

}  // namespace pirl::training

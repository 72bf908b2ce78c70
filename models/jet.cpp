#include "models/jet.hpp"

#include <algorithm>
#include <cstdlib>
#include <ostream>
#include <sstream>

#include "core/error.hpp"
#include "models/jet_support.hpp"

namespace pirl::models {
namespace {

// Points per block. 64 points x 6 streams x 32 neurons is 48 KiB in float32:
// a layer's input and output jets of one block stay in L2 through the GEMM
// and the activation pass, and 64 is a multiple of every vector width.
constexpr int64_t kBlock = 64;

// Sizes of one evaluation and where each block keeps what backward needs.
struct JetShape {
  int64_t points = 0;   // N
  int64_t d = 0;        // inputs
  int64_t q = 0;        // inputs with a second derivative
  // Weighted mode: one second-order stream, sum_j w_j(p) d^2/dz_j^2 over
  // j < q with per-point weights, instead of q diagonal ones.
  bool weighted = false;
  // Generator mode (weighted too): that stream carries the whole generator
  // sum_k b_k(p) d/dz_k + sum_j w_j(p) d^2/dz_j^2, and first-order streams
  // exist only along the q second-order inputs.
  bool first_order = false;
  int64_t df = 0;       // first-order streams: d, or q in the generator mode
  int64_t streams = 0;  // S = 1 + df + second_streams()
  int64_t second_streams() const { return weighted ? 1 : q; }
  int64_t blocks = 0;
  std::vector<int64_t> widths;  // hidden widths, then 1 (the output)
  // Per hidden layer, offsets inside a block's workspace of the
  // pre-activation jet A (width x S x kBlock), the activation's value V and
  // first derivative D (width x kBlock each), and the post-activation jet H
  // (width x S x kBlock), the next layer's input, which backward reads back
  // rather than recomputing it.
  std::vector<int64_t> offset_a, offset_v, offset_d, offset_h;
  int64_t block_stride = 0;
};

template <typename T>
struct JetLayer {
  const T* weight;  // out x in, row-major (torch::nn::Linear's layout)
  const T* bias;    // out
  int64_t out;
  int64_t in;
};

// Per hidden layer, the offsets inside a block's workspace of A, V, D and H
// (see JetShape), from sh.widths and sh.streams; both jets' shapes.
template <class Shape>
void lay_out_block(Shape& sh) {
  int64_t off = 0;
  for (size_t l = 0; l + 1 < sh.widths.size(); ++l) {
    sh.offset_a.push_back(off);
    off += sh.widths[l] * sh.streams * kBlock;
    sh.offset_v.push_back(off);
    off += sh.widths[l] * kBlock;
    sh.offset_d.push_back(off);
    off += sh.widths[l] * kBlock;
    sh.offset_h.push_back(off);
    off += sh.widths[l] * sh.streams * kBlock;
  }
  sh.block_stride = off;
}

// d x d: the index of the Hessian pair (j, k), in either order, in the
// row-major upper triangle the third-order jet stores.
std::vector<int64_t> pair_index(int64_t d) {
  std::vector<int64_t> idx(size_t(d * d));
  int64_t q = 0;
  for (int64_t j = 0; j < d; ++j)
    for (int64_t k = j; k < d; ++k, ++q) idx[size_t(j * d + k)] = idx[size_t(k * d + j)] = q;
  return idx;
}

JetShape make_shape(int64_t points, int64_t d, int64_t q, bool weighted, bool first_order,
                    const std::vector<int64_t>& widths) {
  JetShape sh;
  sh.points = points;
  sh.d = d;
  sh.q = q;
  sh.first_order = first_order;
  // q = 0: no second-order stream either way, but a generator still has its
  // first-order part.
  sh.weighted = (weighted && q > 0) || first_order;
  sh.df = first_order ? q : d;
  sh.streams = 1 + sh.df + sh.second_streams();
  sh.blocks = (points + kBlock - 1) / kBlock;
  sh.widths = widths;
  lay_out_block(sh);
  return sh;
}

// The third-order jet of a multi-output MLP (jet3.inc): value, gradient,
// Hessian (upper triangle, P = d(d+1)/2 pairs) and the gradient of a
// constant operator M : grad^2, S = 1 + d + P + d streams per neuron.
struct Jet3Shape {
  int64_t points = 0, d = 0, pairs = 0, streams = 0, blocks = 0;
  std::vector<int64_t> widths;  // hidden widths, then K (the outputs)
  std::vector<int64_t> pair;    // d x d: the stream index of the pair (j, k) in either order
  std::vector<int64_t> offset_a, offset_v, offset_d, offset_h;
  int64_t block_stride = 0;
};

Jet3Shape make_shape3(int64_t points, int64_t d, const std::vector<int64_t>& widths) {
  Jet3Shape sh;
  sh.points = points;
  sh.d = d;
  sh.pairs = d * (d + 1) / 2;
  sh.streams = 1 + d + sh.pairs + d;
  sh.blocks = (points + kBlock - 1) / kBlock;
  sh.widths = widths;
  sh.pair = pair_index(d);
  lay_out_block(sh);
  return sh;
}

// The kernels, once per instruction set (see jet.inc for why). Their
// vector-typed helpers have internal linkage, so the ABI note is moot.
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wpsabi"
namespace isa_generic {
#define JET_VBYTES 16
#define JET_MR 4
#define JET_NV 2
#define JET_TR 2
#define JET_TK 2
#include "models/jet.inc"
#include "models/jet3.inc"
#undef JET_MR
#undef JET_VBYTES
#undef JET_NV
#undef JET_TR
#undef JET_TK
}  // namespace isa_generic

#pragma GCC push_options
#pragma GCC target("avx2,fma")
namespace isa_avx2 {
#define JET_VBYTES 32
#define JET_MR 4
#define JET_NV 2
#define JET_TR 2
#define JET_TK 4
#include "models/jet.inc"
#include "models/jet3.inc"
#undef JET_MR
#undef JET_VBYTES
#undef JET_NV
#undef JET_TR
#undef JET_TK
}  // namespace isa_avx2
#pragma GCC pop_options

#pragma GCC push_options
#pragma GCC target("avx512f,avx512vl,avx512dq,avx512bw,avx2,fma")
namespace isa_avx512 {
#define JET_VBYTES 64
#define JET_MR 8
#define JET_NV 2
#define JET_TR 4
#define JET_TK 4
#include "models/jet.inc"
#include "models/jet3.inc"
#undef JET_MR
#undef JET_VBYTES
#undef JET_NV
#undef JET_TR
#undef JET_TK
}  // namespace isa_avx512
#pragma GCC pop_options


int activation_code(Activation a) {
  switch (a) {
    case Activation::tanh: return isa_generic::kTanh;
    case Activation::sin: return isa_generic::kSin;
    case Activation::softplus: return isa_generic::kSoftplus;
    case Activation::gelu: break;
  }
  return -1;
}

JetIsa resolve_isa(JetIsa isa) {
  if (isa == JetIsa::automatic) return jet_isa_selected();
  TORCH_CHECK(jet_isa_available(isa), "mlp_jet_fused: instruction set ", to_string(isa), " not available on this CPU");
  return isa;
}

// The kernel `fn` of the chosen instruction set.
#define PIRL_JET_ISA_DISPATCH(isa, fn, ...)                          \
  switch (isa) {                                                      \
    case JetIsa::avx512: return isa_avx512::fn<T>(__VA_ARGS__);       \
    case JetIsa::avx2: return isa_avx2::fn<T>(__VA_ARGS__);           \
    default: return isa_generic::fn<T>(__VA_ARGS__);                  \
  }

template <typename T>
void run_forward(JetIsa isa, int act, const JetShape& sh, const JetLayer<T>* layers, const T* z, const T* w,
                 const T* fo, T* ws, T* value, T* grad, T* hess) {
  PIRL_JET_ISA_DISPATCH(isa, jet_forward, act, sh, layers, z, w, fo, ws, value, grad, hess)
}

template <typename T>
void run_backward(JetIsa isa, int act, const JetShape& sh, const JetLayer<T>* layers, const T* z, const T* w,
                  const T* fo, const T* ws, const T* gv, const T* gg, const T* gh, T* const* dw, T* const* db) {
  PIRL_JET_ISA_DISPATCH(isa, jet_backward, act, sh, layers, z, w, fo, ws, gv, gg, gh, dw, db)
}

template <typename T>
void run_forward3(JetIsa isa, int act, const Jet3Shape& sh, const JetLayer<T>* layers, const T* z, const T* M, T* ws,
                  T* value, T* grad, T* hess, T* op) {
  PIRL_JET_ISA_DISPATCH(isa, jet3_forward, act, sh, layers, z, M, ws, value, grad, hess, op)
}

template <typename T>
void run_backward3(JetIsa isa, int act, const Jet3Shape& sh, const JetLayer<T>* layers, const T* z, const T* M,
                   const T* ws, const T* gv, const T* gg, const T* gh, const T* go, T* const* dw, T* const* db) {
  PIRL_JET_ISA_DISPATCH(isa, jet3_backward, act, sh, layers, z, M, ws, gv, gg, gh, go, dw, db)
}
#undef PIRL_JET_ISA_DISPATCH

template <typename T>
std::vector<JetLayer<T>> layer_views(const std::vector<torch::Tensor>& params) {
  std::vector<JetLayer<T>> layers;
  for (size_t i = 0; i < params.size(); i += 2) {
    const auto& w = params[i];
    layers.push_back({w.data_ptr<T>(), params[i + 1].data_ptr<T>(), w.size(0), w.size(1)});
  }
  return layers;
}

// The jets' workspace: every layer's streams at every point, which the
// forward pass writes and the backward reads back. For a feature polish's
// 5,000 states it is 330 MB ([16, 64, 128, 64, 16]) to 580 MB ([64, 128,
// 128, 128, 64]) in float64, above the 256 MiB up to which glibc serves
// allocations from the heap (tune_heap_for_tensors, core/machine.hpp), so a
// fresh buffer per evaluation is mapped and unmapped each time, and the
// kernels then page-fault all of it in: on the 2-core VM of 2026-12-20 that
// made the polish 4.9-5.9x slower (experiments/benchmarks/polish_ab.sh;
// perf: exc_page_fault under gemm_nn_rows and expand_jet3). Each
// thread keeps the last few workspaces it handed out and hands one out again
// once nothing else holds its storage (the graph that saved it is gone).
// The kernels write every element before they read it, so a reused buffer
// gives the same bits as a fresh one.
torch::Tensor workspace(int64_t numel, const torch::TensorOptions& opt) {
  constexpr size_t kSlots = 4;
  thread_local std::vector<torch::Tensor> slots;
  auto idle = [](const torch::Tensor& t) { return t.use_count() == 1 && t.storage().use_count() == 1; };
  torch::Tensor* spare = nullptr;
  for (auto& t : slots) {
    if (!idle(t)) continue;
    if (t.numel() == numel && t.dtype() == opt.dtype() && t.device() == opt.device()) return t;
    if (!spare) spare = &t;
  }
  torch::Tensor fresh = torch::empty({numel}, opt);
  if (spare)
    *spare = fresh;
  else if (slots.size() < kSlots)
    slots.push_back(fresh);
  return fresh;
}

std::vector<int64_t> widths_of(const std::vector<torch::Tensor>& params) {
  std::vector<int64_t> w;
  for (size_t i = 0; i < params.size(); i += 2) w.push_back(params[i].size(0));
  return w;
}

using torch::autograd::AutogradContext;
using torch::autograd::variable_list;

// params = {W_0, b_0, ..., W_L, b_L}: passed as a TensorList so that autograd
// registers each as an input and routes backward's gradients to it. w is the
// weighted mode's (N x q) weights, or an empty 1-D tensor for the diagonal
// mode (apply() takes no undefined tensors); b the generator mode's (N x d)
// first-order coefficients, or empty. Neither gets a gradient.
class FusedJetFunction : public torch::autograd::Function<FusedJetFunction> {
 public:
  static variable_list forward(AutogradContext* ctx, const torch::Tensor& z, const torch::Tensor& w,
                               const torch::Tensor& b, int64_t q, int64_t act, int64_t isa, at::TensorList params) {
    const int64_t n = z.size(0), d = z.size(1);
    std::vector<torch::Tensor> ps(params.begin(), params.end());
    JetShape sh = make_shape(n, d, q, w.dim() == 2, b.dim() == 2, widths_of(ps));
    auto opt = z.options();
    torch::Tensor ws = workspace(std::max<int64_t>(1, sh.blocks * sh.block_stride), opt);
    torch::Tensor value = torch::empty({n, 1}, opt), grad = torch::empty({n, sh.df}, opt),
                  hess = torch::empty({n, sh.second_streams()}, opt);
    AT_DISPATCH_FLOATING_TYPES(z.scalar_type(), "mlp_jet_fused", [&] {
      auto layers = layer_views<scalar_t>(ps);
      run_forward<scalar_t>(JetIsa(isa), int(act), sh, layers.data(), z.data_ptr<scalar_t>(),
                            w.dim() == 2 ? w.data_ptr<scalar_t>() : nullptr,
                            sh.first_order ? b.data_ptr<scalar_t>() : nullptr, ws.data_ptr<scalar_t>(),
                            value.data_ptr<scalar_t>(), grad.data_ptr<scalar_t>(), hess.data_ptr<scalar_t>());
    });
    std::vector<torch::Tensor> saved = {z};
    saved.insert(saved.end(), ps.begin(), ps.end());
    ctx->save_for_backward(saved);
    ctx->saved_data["weights"] = w;
    ctx->saved_data["first_order"] = b;
    ctx->saved_data["workspace"] = ws;
    ctx->saved_data["q"] = q;
    ctx->saved_data["act"] = act;
    ctx->saved_data["isa"] = isa;
    return {value, grad, hess};
  }

  static variable_list backward(AutogradContext* ctx, variable_list upstream) {
    auto saved = ctx->get_saved_variables();
    torch::Tensor z = saved[0];
    std::vector<torch::Tensor> ps(saved.begin() + 1, saved.end());
    const int64_t q = ctx->saved_data["q"].toInt();
    const int act = int(ctx->saved_data["act"].toInt());
    const JetIsa isa = JetIsa(ctx->saved_data["isa"].toInt());
    torch::Tensor ws = ctx->saved_data["workspace"].toTensor();
    torch::Tensor w = ctx->saved_data["weights"].toTensor();
    torch::Tensor b = ctx->saved_data["first_order"].toTensor();
    JetShape sh = make_shape(z.size(0), z.size(1), q, w.dim() == 2, b.dim() == 2, widths_of(ps));
    auto gv = upstream[0].to(z.scalar_type()).contiguous();
    auto gg = upstream[1].to(z.scalar_type()).contiguous();
    auto gh = upstream[2].to(z.scalar_type()).contiguous();
    std::vector<torch::Tensor> grads;
    for (const auto& p : ps) grads.push_back(torch::zeros_like(p));
    AT_DISPATCH_FLOATING_TYPES(z.scalar_type(), "mlp_jet_fused_backward", [&] {
      auto layers = layer_views<scalar_t>(ps);
      std::vector<scalar_t*> dw, db;
      for (size_t i = 0; i < grads.size(); i += 2) {
        dw.push_back(grads[i].data_ptr<scalar_t>());
        db.push_back(grads[i + 1].data_ptr<scalar_t>());
      }
      run_backward<scalar_t>(isa, act, sh, layers.data(), z.data_ptr<scalar_t>(),
                             w.dim() == 2 ? w.data_ptr<scalar_t>() : nullptr,
                             sh.first_order ? b.data_ptr<scalar_t>() : nullptr, ws.data_ptr<scalar_t>(),
                             gv.data_ptr<scalar_t>(), gg.data_ptr<scalar_t>(), gh.data_ptr<scalar_t>(), dw.data(),
                             db.data());
    });
    // One entry per forward argument: z, w, b, q, act, isa get none.
    variable_list out(6);
    out.insert(out.end(), grads.begin(), grads.end());
    return out;
  }
};

// The third-order jet as one autograd Function (same conventions as
// FusedJetFunction; M is the constant d x d operator, no gradient).
class FusedJet3Function : public torch::autograd::Function<FusedJet3Function> {
 public:
  static variable_list forward(AutogradContext* ctx, const torch::Tensor& z, const torch::Tensor& M, int64_t act,
                               int64_t isa, at::TensorList params) {
    const int64_t n = z.size(0), d = z.size(1);
    std::vector<torch::Tensor> ps(params.begin(), params.end());
    const Jet3Shape sh = make_shape3(n, d, widths_of(ps));
    const int64_t K = sh.widths.back();
    auto opt = z.options();
    torch::Tensor ws = workspace(std::max<int64_t>(1, sh.blocks * sh.block_stride), opt);
    torch::Tensor value = torch::empty({n, K}, opt), grad = torch::empty({n, K, d}, opt),
                  hess = torch::empty({n, K, sh.pairs}, opt), op = torch::empty({n, K, d}, opt);
    AT_DISPATCH_FLOATING_TYPES(z.scalar_type(), "mlp_jet3_fused", [&] {
      auto layers = layer_views<scalar_t>(ps);
      run_forward3<scalar_t>(JetIsa(isa), int(act), sh, layers.data(), z.data_ptr<scalar_t>(), M.data_ptr<scalar_t>(),
                             ws.data_ptr<scalar_t>(), value.data_ptr<scalar_t>(), grad.data_ptr<scalar_t>(),
                             hess.data_ptr<scalar_t>(), op.data_ptr<scalar_t>());
    });
    std::vector<torch::Tensor> saved = {z, M};
    saved.insert(saved.end(), ps.begin(), ps.end());
    ctx->save_for_backward(saved);
    ctx->saved_data["workspace"] = ws;
    ctx->saved_data["act"] = act;
    ctx->saved_data["isa"] = isa;
    return {value, grad, hess, op};
  }

  static variable_list backward(AutogradContext* ctx, variable_list upstream) {
    auto saved = ctx->get_saved_variables();
    torch::Tensor z = saved[0], M = saved[1];
    std::vector<torch::Tensor> ps(saved.begin() + 2, saved.end());
    const int act = int(ctx->saved_data["act"].toInt());
    const JetIsa isa = JetIsa(ctx->saved_data["isa"].toInt());
    torch::Tensor ws = ctx->saved_data["workspace"].toTensor();
    const Jet3Shape sh = make_shape3(z.size(0), z.size(1), widths_of(ps));
    std::vector<torch::Tensor> up;
    for (size_t i = 0; i < 4; ++i) {
      const auto& u = upstream[i];
      up.push_back(u.defined() ? u.to(z.scalar_type()).contiguous() : torch::Tensor());
    }
    const int64_t n = z.size(0), K = sh.widths.back(), d = sh.d;
    const std::vector<int64_t> sizes[4] = {{n, K}, {n, K, d}, {n, K, sh.pairs}, {n, K, d}};
    for (size_t i = 0; i < 4; ++i)
      if (!up[i].defined()) up[i] = torch::zeros(sizes[i], z.options());
    std::vector<torch::Tensor> grads;
    for (const auto& p : ps) grads.push_back(torch::zeros_like(p));
    AT_DISPATCH_FLOATING_TYPES(z.scalar_type(), "mlp_jet3_fused_backward", [&] {
      auto layers = layer_views<scalar_t>(ps);
      std::vector<scalar_t*> dw, db;
      for (size_t i = 0; i < grads.size(); i += 2) {
        dw.push_back(grads[i].data_ptr<scalar_t>());
        db.push_back(grads[i + 1].data_ptr<scalar_t>());
      }
      run_backward3<scalar_t>(isa, act, sh, layers.data(), z.data_ptr<scalar_t>(), M.data_ptr<scalar_t>(),
                              ws.data_ptr<scalar_t>(), up[0].data_ptr<scalar_t>(), up[1].data_ptr<scalar_t>(),
                              up[2].data_ptr<scalar_t>(), up[3].data_ptr<scalar_t>(), dw.data(), db.data());
    });
    // z, M, act, isa get none.
    variable_list out(4);
    out.insert(out.end(), grads.begin(), grads.end());
    return out;
  }
};

// The upper triangle (N x K x P) as the full symmetric N x K x d x d.
torch::Tensor symmetric_from_pairs(const torch::Tensor& pairs, int64_t d) {
  auto index = torch::tensor(pair_index(d), torch::kLong).to(pairs.device());
  auto sizes = pairs.sizes().vec();
  sizes.pop_back();
  sizes.push_back(d);
  sizes.push_back(d);
  return pairs.index_select(2, index).view(sizes);
}

// The checks both fused jets make on the points z and the network's
// parameters, and the parameters {W_0, b_0, ..., W_L, b_L}; `who` names the
// caller in the messages.
std::vector<torch::Tensor> checked_jet_params(PinnMlp& net, const torch::Tensor& z, const char* who) {
  const PinnOptions& o = net->options();
  // z are collocation points: the jet has no backward for them.
  TORCH_CHECK(!z.requires_grad(), who, ": z must not require grad (no gradient with respect to z)");
  TORCH_CHECK(z.dim() == 2 && z.size(1) == o.inputs, who, ": z must be N x ", o.inputs, ", got ", z.sizes());
  TORCH_CHECK(z.device().is_cpu(), who, ": CPU tensors only");
  TORCH_CHECK(z.scalar_type() == torch::kFloat || z.scalar_type() == torch::kDouble, who,
              ": float32 or float64 only, got ", z.scalar_type());
  std::vector<torch::Tensor> params;
  for (const auto& lin : net->layers()) {
    TORCH_CHECK(lin->weight.scalar_type() == z.scalar_type() && lin->bias.defined() &&
                    lin->bias.scalar_type() == z.scalar_type(),
                who, ": parameters and z must have the same dtype");
    TORCH_CHECK(lin->weight.is_contiguous() && lin->bias.is_contiguous(), who, ": parameters must be contiguous");
    params.push_back(lin->weight);
    params.push_back(lin->bias);
  }
  return params;
}

}  // namespace

bool jet3_supports(Activation activation, int64_t inputs, std::string* why) {
  std::ostringstream reason;
  if (activation_code(activation) < 0)
    reason << "activation \"" << enum_name(activation) << "\" is not one of tanh, sin, softplus";
  else if (inputs < 1 || inputs > kJet3MaxInputs)
    reason << inputs << " inputs (the third-order jet carries d(d+3)/2 + 1 streams; at most " << kJet3MaxInputs
           << " inputs)";
  if (why) *why = reason.str();
  return reason.str().empty();
}

bool jet3_supports(const PinnOptions& options, std::string* why) {
  return jet3_supports(options.activation, options.inputs, why);
}

EncoderJet mlp_jet3_fused(PinnMlp& net, const torch::Tensor& z, const torch::Tensor& M, JetIsa isa) {
  const PinnOptions& o = net->options();
  std::string why;
  TORCH_CHECK(jet3_supports(o, &why), "mlp_jet3_fused: unsupported network: ", why);
  const std::vector<torch::Tensor> params = checked_jet_params(net, z, "mlp_jet3_fused");
  TORCH_CHECK(M.dim() == 2 && M.size(0) == o.inputs && M.size(1) == o.inputs, "mlp_jet3_fused: M must be ",
              o.inputs, " x ", o.inputs, ", got ", M.sizes());
  // The kernel reads M as symmetric.
  const torch::Tensor Ms = (0.5 * (M + M.t())).detach().to(z.scalar_type()).contiguous();
  auto out = FusedJet3Function::apply(z.contiguous(), Ms, int64_t(activation_code(o.activation)),
                                      int64_t(resolve_isa(isa)), at::TensorList(params));
  EncoderJet j;
  j.value = out[0];
  j.grad = out[1];
  j.hess = symmetric_from_pairs(out[2], z.size(1));
  j.op_grad = out[3];
  return j;
}

EncoderJet mlp_jet3_autograd(PinnMlp& net, const torch::Tensor& z_in, const torch::Tensor& M) {
  torch::AutoGradMode on(true);
  const torch::Tensor z = z_in.detach().requires_grad_(true);
  const torch::Tensor Ms = (0.5 * (M + M.t())).detach().to(z.scalar_type());
  const torch::Tensor u = net->forward(z);
  const int64_t K = u.size(1), d = z.size(1);
  auto grad_of = [&](const torch::Tensor& y) {
    torch::Tensor g = torch::autograd::grad({y.sum()}, {z}, {}, /*retain_graph=*/true, /*create_graph=*/true,
                                            /*allow_unused=*/true)[0];
    return g.defined() ? g : torch::zeros_like(z);
  };
  std::vector<torch::Tensor> gs, hs, os;
  for (int64_t o = 0; o < K; ++o) {
    const torch::Tensor g = grad_of(u.select(1, o));
    std::vector<torch::Tensor> rows;
    for (int64_t j = 0; j < d; ++j) rows.push_back(grad_of(g.select(1, j)));
    const torch::Tensor H = torch::stack(rows, 1);  // N x d x d
    gs.push_back(g);
    hs.push_back(H);
    os.push_back(grad_of((H * Ms).sum({1, 2})));
  }
  EncoderJet j;
  j.value = u;
  j.grad = torch::stack(gs, 1);
  j.hess = torch::stack(hs, 1);
  j.op_grad = torch::stack(os, 1);
  return j;
}

bool jet_isa_available(JetIsa isa) {
  switch (isa) {
    case JetIsa::automatic:
    case JetIsa::generic: return true;
    case JetIsa::avx2: return __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
    case JetIsa::avx512:
      return __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512vl") &&
             __builtin_cpu_supports("avx512dq") && __builtin_cpu_supports("avx512bw") &&
             jet_isa_available(JetIsa::avx2);
  }
  return false;
}

namespace {

JetIsa widest_available() {
  if (jet_isa_available(JetIsa::avx512)) return JetIsa::avx512;
  if (jet_isa_available(JetIsa::avx2)) return JetIsa::avx2;
  return JetIsa::generic;
}

}  // namespace

JetIsa jet_isa_selected() {
  // PIRL_JET_ISA pins the variant: the kernels round differently, so a run
  // made on an AVX2 CPU is reproduced bit for bit on an AVX-512 one only with
  // PIRL_JET_ISA=avx2.
  if (const char* env = std::getenv("PIRL_JET_ISA"); env && *env) {
    const std::string want(env);
    for (JetIsa isa : {JetIsa::generic, JetIsa::avx2, JetIsa::avx512})
      if (want == to_string(isa)) {
        if (!jet_isa_available(isa))
          throw InputError("PIRL_JET_ISA=" + want + ": this CPU does not have " + want + " (it has up to " +
                           to_string(widest_available()) + ")");
        return isa;
      }
    throw InputError("PIRL_JET_ISA=" + want + ": expected one of generic, avx2, avx512 (or unset: the widest the CPU has)");
  }
  return widest_available();
}

std::string to_string(JetIsa isa) {
  switch (isa) {
    case JetIsa::automatic: return "automatic";
    case JetIsa::generic: return "generic";
    case JetIsa::avx2: return "avx2";
    case JetIsa::avx512: return "avx512";
  }
  return "?";
}

bool jet_supports(const PinnOptions& options, int64_t q, std::string* why) {
  std::ostringstream reason;
  if (activation_code(options.activation) < 0)
    reason << "activation \"" << enum_name(options.activation) << "\" is not one of tanh, sin, softplus";
  else if (q < 0 || q > options.inputs)
    reason << q << " second-order inputs requested for a network with " << options.inputs << " inputs";
  if (why) *why = reason.str();
  return reason.str().empty();
}

MlpJet mlp_jet_fused(PinnMlp& net, const torch::Tensor& z, int64_t q, JetIsa isa, const torch::Tensor& weights,
                     const torch::Tensor& first_order) {
  const PinnOptions& o = net->options();
  std::string why;
  TORCH_CHECK(jet_supports(o, q, &why), "mlp_jet_fused: unsupported network: ", why);
  const std::vector<torch::Tensor> params = checked_jet_params(net, z, "mlp_jet_fused");
  torch::Tensor w = torch::empty({0}, z.options()), b = torch::empty({0}, z.options());
  check_jet_generator(weights, first_order, z.size(0), z.size(1), q, "mlp_jet_fused");
  if (weights.defined()) w = weights.detach().to(z.scalar_type()).contiguous();
  if (first_order.defined()) b = first_order.detach().to(z.scalar_type()).contiguous();
  auto out = FusedJetFunction::apply(z.contiguous(), w, b, q, int64_t(activation_code(o.activation)),
                                     int64_t(resolve_isa(isa)), at::TensorList(params));
  MlpJet j;
  j.value = out[0];
  j.grad = out[1];
  (first_order.defined() ? j.generator : weights.defined() ? j.hess_weighted : j.hess_diag) = out[2];
  return j;
}

DerivativePath resolve_derivatives(const PinnOptions& options, int64_t q, Derivatives requested, std::ostream* log,
                                   c10::Device device) {
  if (requested == Derivatives::autograd) return DerivativePath::autograd;
  std::string why;
  if (!device.is_cpu())
    why = "the fused jet runs on the CPU only, the device is " + device.str();
  else if (jet_supports(options, q, &why))
    return DerivativePath::jet;
  if (requested == Derivatives::jet)
    throw_input("train.derivatives",
                "\"jet\" does not support this network (" + why + "); use \"autograd\" or \"auto\"");
  if (log) *log << "note: train.derivatives: the fused jet does not support this network (" << why
                << "); using autograd\n";
  return DerivativePath::autograd;
}

MlpJet mlp_jet(PinnMlp& net, const torch::Tensor& z, int64_t q, DerivativePath path, const torch::Tensor& weights,
               const torch::Tensor& first_order) {
  return path == DerivativePath::jet ? mlp_jet_fused(net, z, q, JetIsa::automatic, weights, first_order)
                                     : mlp_jet_autograd(net, z, q, weights, first_order);
}

MlpJet mlp_jet(PinnMlp& net, const torch::Tensor& z, int64_t q, Derivatives derivatives, std::ostream* log) {
  return mlp_jet(net, z, q, resolve_derivatives(net->options(), q, derivatives, log));
}

double jet_flops(const PinnOptions& options, int64_t q, int64_t n_points, JetMode mode) {
  const int64_t df = mode == JetMode::generator ? q : options.inputs;
  const int64_t second = mode == JetMode::diagonal ? q : mode == JetMode::weighted ? std::min<int64_t>(q, 1) : 1;
  const double s = double(1 + df + second);
  std::vector<int64_t> widths = options.hidden;
  widths.push_back(1);
  double per_point = 0;
  int64_t in = options.inputs;
  for (size_t l = 0; l < widths.size(); ++l) {
    double macs = double(widths[l]) * double(in) * s;
    per_point += 2 * macs;           // forward: A = W H
    per_point += 2 * macs;           // backward: dW += dA H^T
    if (l > 0) per_point += 2 * macs;  // backward: dH = W^T dA (none for the inputs)
    in = widths[l];
  }
  return per_point * double(n_points);
}

}  // namespace pirl::models

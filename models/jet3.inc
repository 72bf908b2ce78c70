// Kernels of the third-order jet of a multi-output MLP (a feature encoder,
// models/jet.hpp: mlp_jet3_fused). Included by jet.cpp once per instruction
// set right after jet.inc, whose vector types, activations and small GEMMs
// it shares (the same rules apply: nothing that is not inlined or defined in
// these two files).
//
// Layout of one block of kBlock points (Jet3Shape in jet.cpp): a layer of
// width n is n rows of S = 1 + d + P + d streams, P = d(d+1)/2:
//   s = 0                 the value u,
//   s = 1 + j             du/dz_j,
//   s = 1 + d + p(j, k)   d^2u/dz_j dz_k for j <= k (row-major upper triangle),
//   s = 1 + d + P + j     d/dz_j (M : grad^2 u), M a constant symmetric d x d
//                         operator (in the feature loss, a diffusion's
//                         (1/2) sigma sigma^T in the encoder's coordinates).
// Through h = s(a), with u = a_grad^T M a_grad, m = M : grad^2 a and
// v = M a_grad:
//   h_j  = s' a_j
//   h_jk = s'' a_j a_k + s' a_jk
//   T_j  = s''' a_j u + s'' (2 sum_l v_l a_lj + a_j m) + s' t_j,
// where t_j is the pre-activation's own T stream. The output layer is linear,
// so every output's jet is a row of the last hidden layer's streams.

template <int A, typename T>
struct Act4 {
  typedef VecT<T> V;
  static V d4(V v, V d1);
};
template <typename T>
struct Act4<kTanh, T> {
  typedef VecT<T> V;
  static V d4(V v, V d1) { return T(8) * v * d1 * (T(2) - T(3) * v * v); }
};
template <typename T>
struct Act4<kSin, T> {
  typedef VecT<T> V;
  static V d4(V v, V d1) { return v; }
};
template <typename T>
struct Act4<kSoftplus, T> {
  typedef VecT<T> V;
  // d1 = sigmoid: s'''' = s'' (1 - 6 sigmoid + 6 sigmoid^2).
  static V d4(V v, V d1) { return d1 * (T(1) - d1) * (T(1) - T(6) * d1 + T(6) * d1 * d1); }
};

// The input jet: value z_k, d z_k / dz_j = delta_jk, higher streams 0.
template <typename T>
inline void build_input_jet3(const Jet3Shape& sh, const T* z, int64_t p0, int64_t count, T* H) {
  const int64_t S = sh.streams, d = sh.d;
  for (int64_t i = 0; i < d * S * kBlock; ++i) H[i] = T(0);
  for (int64_t k = 0; k < d; ++k) {
    T* row = H + k * S * kBlock;
    for (int64_t p = 0; p < count; ++p) row[p] = z[(p0 + p) * d + k];
    T* gk = row + (1 + k) * kBlock;
    for (int64_t p = 0; p < kBlock; ++p) gk[p] = T(1);
  }
}

// Loads a pre-activation's streams at point offset p and forms v = M a_grad,
// u = a_grad . v and m = M : grad^2 a.
template <typename T>
struct Jet3Point {
  VecT<T> a1[kJet3MaxInputs], a2[kJet3MaxInputs * (kJet3MaxInputs + 1) / 2], t[kJet3MaxInputs];
  VecT<T> mv[kJet3MaxInputs], u, m;
  void load(const Jet3Shape& sh, const T* M, const T* a, int64_t p) {
    const int64_t d = sh.d, P = sh.pairs;
    for (int64_t j = 0; j < d; ++j) a1[j] = vload(a + (1 + j) * kBlock + p);
    for (int64_t q = 0; q < P; ++q) a2[q] = vload(a + (1 + d + q) * kBlock + p);
    for (int64_t j = 0; j < d; ++j) t[j] = vload(a + (1 + d + P + j) * kBlock + p);
    u = vsplat(T(0));
    m = vsplat(T(0));
    for (int64_t k = 0; k < d; ++k) {
      VecT<T> acc = vsplat(T(0));
      for (int64_t l = 0; l < d; ++l) acc += M[k * d + l] * a1[l];
      mv[k] = acc;
      u += a1[k] * acc;
    }
    int64_t q = 0;
    for (int64_t j = 0; j < d; ++j)
      for (int64_t k = j; k < d; ++k, ++q) m += (j == k ? M[j * d + k] : T(2) * M[j * d + k]) * a2[q];
  }
  // The Hessian entry (l, j) in either order.
  VecT<T> hess(const Jet3Shape& sh, int64_t l, int64_t j) const { return a2[sh.pair[size_t(l * sh.d + j)]]; }
};

// The activation's value and first derivative at the pre-activation values.
template <int A, typename T>
inline void activate_values3(const Jet3Shape& sh, int64_t n, const T* Apre, T* Vout, T* D) {
  constexpr int L = Simd<T>::lanes;
  for (int64_t i = 0; i < n; ++i) {
    const T* a = Apre + i * sh.streams * kBlock;
    for (int64_t p = 0; p < kBlock; p += L) {
      VecT<T> v, d1;
      Act<A, T>::eval(vload(a + p), &v, &d1);
      vstore(Vout + i * kBlock + p, v);
      vstore(D + i * kBlock + p, d1);
    }
  }
}

template <int A, typename T>
inline void expand_jet3(const Jet3Shape& sh, int64_t n, const T* M, const T* Apre, const T* Vin, const T* D, T* H) {
  typedef VecT<T> V;
  constexpr int L = Simd<T>::lanes;
  const int64_t S = sh.streams, d = sh.d, P = sh.pairs;
  Jet3Point<T> pt;
  for (int64_t i = 0; i < n; ++i) {
    const T* a = Apre + i * S * kBlock;
    T* h = H + i * S * kBlock;
    for (int64_t p = 0; p < kBlock; p += L) {
      V v = vload(Vin + i * kBlock + p), d1 = vload(D + i * kBlock + p);
      V d2 = Act<A, T>::d2(v, d1), d3 = Act<A, T>::d3(v, d1);
      pt.load(sh, M, a, p);
      vstore(h + p, v);
      for (int64_t j = 0; j < d; ++j) vstore(h + (1 + j) * kBlock + p, d1 * pt.a1[j]);
      int64_t q = 0;
      for (int64_t j = 0; j < d; ++j)
        for (int64_t k = j; k < d; ++k, ++q)
          vstore(h + (1 + d + q) * kBlock + p, d2 * pt.a1[j] * pt.a1[k] + d1 * pt.a2[q]);
      for (int64_t j = 0; j < d; ++j) {
        V r = vsplat(T(0));
        for (int64_t l = 0; l < d; ++l) r += pt.mv[l] * pt.hess(sh, l, j);
        vstore(h + (1 + d + P + j) * kBlock + p,
               d3 * pt.a1[j] * pt.u + d2 * (T(2) * r + pt.a1[j] * pt.m) + d1 * pt.t[j]);
      }
    }
  }
}

// Chain rule backwards through the activation, in place: X holds dL/dH on
// entry and dL/dA on exit (the adjoint of expand_jet3, term by term).
template <int A, typename T>
inline void activate_backward3(const Jet3Shape& sh, int64_t n, const T* M, const T* Apre, const T* Vin, const T* D,
                               T* X) {
  typedef VecT<T> V;
  constexpr int L = Simd<T>::lanes;
  const int64_t S = sh.streams, d = sh.d, P = sh.pairs;
  Jet3Point<T> pt;
  V g1[kJet3MaxInputs], gt[kJet3MaxInputs], r[kJet3MaxInputs], o1[kJet3MaxInputs];
  for (int64_t i = 0; i < n; ++i) {
    const T* a = Apre + i * S * kBlock;
    T* x = X + i * S * kBlock;
    for (int64_t p = 0; p < kBlock; p += L) {
      V v = vload(Vin + i * kBlock + p), d1 = vload(D + i * kBlock + p);
      V d2 = Act<A, T>::d2(v, d1), d3 = Act<A, T>::d3(v, d1), d4 = Act4<A, T>::d4(v, d1);
      pt.load(sh, M, a, p);
      for (int64_t j = 0; j < d; ++j) {
        g1[j] = vload(x + (1 + j) * kBlock + p);
        gt[j] = vload(x + (1 + d + P + j) * kBlock + p);
      }
      // h and h_j.
      V da0 = vload(x + p) * d1;
      for (int64_t j = 0; j < d; ++j) {
        da0 += g1[j] * d2 * pt.a1[j];
        o1[j] = g1[j] * d1;
      }
      // h_jk: the Hessian streams are rewritten in place as they are read.
      int64_t q = 0;
      for (int64_t j = 0; j < d; ++j)
        for (int64_t k = j; k < d; ++k, ++q) {
          T* xq = x + (1 + d + q) * kBlock + p;
          V g = vload(xq);
          da0 += g * (d3 * pt.a1[j] * pt.a1[k] + d2 * pt.a2[q]);
          o1[j] += g * d2 * pt.a1[k];
          o1[k] += g * d2 * pt.a1[j];
          vstore(xq, g * d1);
        }
      // T_j. With c_j = dL/dT_j: sc = sum_j c_j a_j, R = grad^2 a c.
      V sc = vsplat(T(0));
      for (int64_t j = 0; j < d; ++j) sc += gt[j] * pt.a1[j];
      for (int64_t l = 0; l < d; ++l) {
        V acc = vsplat(T(0));
        for (int64_t j = 0; j < d; ++j) acc += pt.hess(sh, l, j) * gt[j];
        r[l] = acc;
      }
      for (int64_t j = 0; j < d; ++j) {
        V rr = vsplat(T(0));
        for (int64_t l = 0; l < d; ++l) rr += pt.mv[l] * pt.hess(sh, l, j);
        da0 += gt[j] * (d4 * pt.a1[j] * pt.u + d3 * (T(2) * rr + pt.a1[j] * pt.m) + d2 * pt.t[j]);
      }
      for (int64_t k = 0; k < d; ++k) {
        V mr = vsplat(T(0));
        for (int64_t l = 0; l < d; ++l) mr += M[k * d + l] * r[l];
        o1[k] += gt[k] * (d3 * pt.u + d2 * pt.m) + T(2) * d3 * sc * pt.mv[k] + T(2) * d2 * mr;
      }
      q = 0;
      for (int64_t j = 0; j < d; ++j)
        for (int64_t k = j; k < d; ++k, ++q) {
          T* xq = x + (1 + d + q) * kBlock + p;
          V via_v = j == k ? gt[j] * pt.mv[j] : gt[k] * pt.mv[j] + gt[j] * pt.mv[k];
          T mjk = j == k ? M[j * d + k] : T(2) * M[j * d + k];
          vstore(xq, vload(xq) + d2 * (T(2) * via_v + mjk * sc));
        }
      for (int64_t j = 0; j < d; ++j) {
        vstore(x + (1 + j) * kBlock + p, o1[j]);
        vstore(x + (1 + d + P + j) * kBlock + p, gt[j] * d1);
      }
      vstore(x + p, da0);
    }
  }
}

template <int A, typename T>
void forward3_impl(const Jet3Shape& sh, const JetLayer<T>* layers, const T* z, const T* M, T* ws, T* value, T* grad,
                   T* hess, T* opgrad) {
  const int64_t S = sh.streams, d = sh.d, P = sh.pairs, C = S * kBlock;
  const int64_t hidden = int64_t(sh.widths.size()) - 1, K = sh.widths.back();
  std::vector<T> input(static_cast<size_t>(d * C)), out(static_cast<size_t>(K * C));
  for (int64_t b = 0; b < sh.blocks; ++b) {
    const int64_t p0 = b * kBlock, count = std::min<int64_t>(kBlock, sh.points - p0);
    build_input_jet3(sh, z, p0, count, input.data());
    const T* in = input.data();
    T* base = ws + b * sh.block_stride;
    for (int64_t l = 0; l < hidden; ++l) {
      const JetLayer<T>& Ly = layers[l];
      T* Apre = base + sh.offset_a[size_t(l)];
      T* Vv = base + sh.offset_v[size_t(l)];
      T* Dd = base + sh.offset_d[size_t(l)];
      T* H = base + sh.offset_h[size_t(l)];
      gemm_nn(Ly.weight, Ly.out, Ly.in, in, C, Apre);
      for (int64_t i = 0; i < Ly.out; ++i)
        for (int64_t p = 0; p < kBlock; ++p) Apre[i * C + p] += Ly.bias[i];
      activate_values3<A>(sh, Ly.out, Apre, Vv, Dd);
      expand_jet3<A>(sh, Ly.out, M, Apre, Vv, Dd, H);
      in = H;
    }
    const JetLayer<T>& Ly = layers[hidden];
    gemm_nn(Ly.weight, K, Ly.in, in, C, out.data());
    for (int64_t o = 0; o < K; ++o) {
      const T* row = out.data() + o * C;
      for (int64_t p = 0; p < count; ++p) {
        const int64_t n = (p0 + p) * K + o;
        value[n] = row[p] + Ly.bias[o];
        for (int64_t j = 0; j < d; ++j) grad[n * d + j] = row[(1 + j) * kBlock + p];
        for (int64_t q = 0; q < P; ++q) hess[n * P + q] = row[(1 + d + q) * kBlock + p];
        for (int64_t j = 0; j < d; ++j) opgrad[n * d + j] = row[(1 + d + P + j) * kBlock + p];
      }
    }
  }
}

template <int A, typename T>
void backward3_impl(const Jet3Shape& sh, const JetLayer<T>* layers, const T* z, const T* M, const T* ws,
                    const T* gvalue, const T* ggrad, const T* ghess, const T* gop, T* const* dweight,
                    T* const* dbias) {
  const int64_t S = sh.streams, d = sh.d, P = sh.pairs, C = S * kBlock;
  const int64_t hidden = int64_t(sh.widths.size()) - 1, K = sh.widths.back();
  int64_t widest = d;
  for (int64_t w : sh.widths) widest = std::max(widest, w);
  std::vector<T> input(static_cast<size_t>(d * C)), g(static_cast<size_t>(K * C)),
      x(static_cast<size_t>(widest * C)), y(static_cast<size_t>(widest * C));
  std::vector<std::vector<T>> wt(static_cast<size_t>(hidden + 1));
  for (int64_t l = 1; l <= hidden; ++l) {
    const JetLayer<T>& Ly = layers[l];
    wt[size_t(l)].resize(static_cast<size_t>(Ly.in * Ly.out));
    for (int64_t i = 0; i < Ly.out; ++i)
      for (int64_t k = 0; k < Ly.in; ++k) wt[size_t(l)][size_t(k * Ly.out + i)] = Ly.weight[i * Ly.in + k];
  }
  constexpr int64_t lanes = Simd<T>::lanes;
  std::vector<std::vector<T>> dwv(static_cast<size_t>(hidden + 1)), dbv(static_cast<size_t>(hidden + 1));
  for (int64_t l = 0; l <= hidden; ++l) {
    dwv[size_t(l)].assign(static_cast<size_t>(layers[l].out * layers[l].in * lanes), T(0));
    dbv[size_t(l)].assign(static_cast<size_t>(layers[l].out * lanes), T(0));
  }
  for (int64_t b = 0; b < sh.blocks; ++b) {
    const int64_t p0 = b * kBlock, count = std::min<int64_t>(kBlock, sh.points - p0);
    const T* base = ws + b * sh.block_stride;
    std::fill(g.begin(), g.end(), T(0));
    for (int64_t o = 0; o < K; ++o) {
      T* row = g.data() + o * C;
      for (int64_t p = 0; p < count; ++p) {
        const int64_t n = (p0 + p) * K + o;
        row[p] = gvalue[n];
        for (int64_t j = 0; j < d; ++j) row[(1 + j) * kBlock + p] = ggrad[n * d + j];
        for (int64_t q = 0; q < P; ++q) row[(1 + d + q) * kBlock + p] = ghess[n * P + q];
        for (int64_t j = 0; j < d; ++j) row[(1 + d + P + j) * kBlock + p] = gop[n * d + j];
      }
    }
    auto layer_input = [&](int64_t l) -> const T* {
      if (l > 0) return base + sh.offset_h[size_t(l - 1)];
      build_input_jet3(sh, z, p0, count, input.data());
      return input.data();
    };
    {
      const JetLayer<T>& Ly = layers[hidden];
      gemm_nt(g.data(), K, layer_input(hidden), Ly.in, C, dwv[size_t(hidden)].data());
      bias_sums(g.data(), K, C, dbv[size_t(hidden)].data());
      if (hidden > 0) gemm_nn(wt[size_t(hidden)].data(), Ly.in, K, g.data(), C, x.data());
    }
    for (int64_t l = hidden - 1; l >= 0; --l) {
      const JetLayer<T>& Ly = layers[l];
      const T* Apre = base + sh.offset_a[size_t(l)];
      const T* Vv = base + sh.offset_v[size_t(l)];
      const T* Dd = base + sh.offset_d[size_t(l)];
      activate_backward3<A>(sh, Ly.out, M, Apre, Vv, Dd, x.data());
      gemm_nt(x.data(), Ly.out, layer_input(l), Ly.in, C, dwv[size_t(l)].data());
      bias_sums(x.data(), Ly.out, C, dbv[size_t(l)].data());
      if (l > 0) {
        gemm_nn(wt[size_t(l)].data(), Ly.in, Ly.out, x.data(), C, y.data());
        std::swap(x, y);
      }
    }
  }
  for (int64_t l = 0; l <= hidden; ++l) {
    for (int64_t i = 0; i < layers[l].out * layers[l].in; ++i)
      dweight[l][i] += hsum<T>(vload(dwv[size_t(l)].data() + i * lanes));
    for (int64_t i = 0; i < layers[l].out; ++i) dbias[l][i] += hsum<T>(vload(dbv[size_t(l)].data() + i * lanes));
  }
}

template <typename T>
void jet3_forward(int act, const Jet3Shape& sh, const JetLayer<T>* layers, const T* z, const T* M, T* ws, T* value,
                  T* grad, T* hess, T* opgrad) {
  switch (act) {
    case kTanh: return forward3_impl<kTanh>(sh, layers, z, M, ws, value, grad, hess, opgrad);
    case kSin: return forward3_impl<kSin>(sh, layers, z, M, ws, value, grad, hess, opgrad);
    default: return forward3_impl<kSoftplus>(sh, layers, z, M, ws, value, grad, hess, opgrad);
  }
}

template <typename T>
void jet3_backward(int act, const Jet3Shape& sh, const JetLayer<T>* layers, const T* z, const T* M, const T* ws,
                   const T* gv, const T* gg, const T* gh, const T* go, T* const* dw, T* const* db) {
  switch (act) {
    case kTanh: return backward3_impl<kTanh>(sh, layers, z, M, ws, gv, gg, gh, go, dw, db);
    case kSin: return backward3_impl<kSin>(sh, layers, z, M, ws, gv, gg, gh, go, dw, db);
    default: return backward3_impl<kSoftplus>(sh, layers, z, M, ws, gv, gg, gh, go, dw, db);
  }
}

template void jet3_forward<float>(int, const Jet3Shape&, const JetLayer<float>*, const float*, const float*, float*,
                                  float*, float*, float*, float*);
template void jet3_forward<double>(int, const Jet3Shape&, const JetLayer<double>*, const double*, const double*,
                                   double*, double*, double*, double*, double*);
template void jet3_backward<float>(int, const Jet3Shape&, const JetLayer<float>*, const float*, const float*,
                                   const float*, const float*, const float*, const float*, const float*,
                                   float* const*, float* const*);
template void jet3_backward<double>(int, const Jet3Shape&, const JetLayer<double>*, const double*, const double*,
                                    const double*, const double*, const double*, const double*, const double*,
                                    double* const*, double* const*);

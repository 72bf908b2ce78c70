// Kernels of the fused MLP derivative jet (models/jet.cpp).
//
// This file is included by jet.cpp once per instruction set, each time inside
// its own namespace and under `#pragma GCC target`, so that one binary built
// with the project's portable flags still runs AVX2/AVX-512 code where the
// CPU has it (chosen at run time). It must therefore call nothing that is not
// inlined or defined here: no std:: math, no Eigen (whose SIMD paths are fixed
// by the command-line flags, and whose inline functions would be ODR-merged
// across instruction sets).
//
// Before including, jet.cpp defines:
//   JET_VBYTES      the native vector width in bytes (16, 32, 64);
//   JET_MR, JET_NV  rows x vectors of the register tile of Out = W In;
//   JET_TR, JET_TK  rows x rows of the register tile of dW += dA In^T.
//
// Layout of one block of kBlock points (see JetShape in jet.cpp): the jet of
// a layer of width n is n rows of S streams of kBlock points,
//   X[(i * S + s) * kBlock + p],
// s = 0 the value, s = 1 + j the first derivative along z_j (j < df, the
// first-order streams: df = d, or q in the generator mode), and s = 1 + df + j
// the diagonal second derivative along z_j (j < q), or, in the weighted mode
// (sh.weighted), the one stream s = 1 + df of the weighted sum
// sum_j w_j(p) d^2/dz_j^2 with per-point weights W[j * kBlock + p]. In the
// generator mode (sh.first_order) that stream also carries the first-order
// part sum_k b_k(p) d/dz_k of a generator with per-point coefficients b: it
// enters at the input jet (d z_k along it is b_k) and propagates exactly like
// the weighted sum, h = s'(a) a + s''(a) sum_j w_j a_j^2, so no first-order
// stream is needed along an input that the residual only sees through the
// generator (time). A row is
// one contiguous run of C = S * kBlock numbers, so every layer is one small
// row-major GEMM over all streams at once, and the activation's chain rule is
// an elementwise pass along the points.

// Native vectors of the instruction set (JET_VBYTES): wider-than-native GCC
// vectors are split into poorly scheduled pieces and passed through memory.
template <typename T>
struct Simd;
template <>
struct Simd<float> {
  typedef float V __attribute__((vector_size(JET_VBYTES)));
  typedef int32_t I __attribute__((vector_size(JET_VBYTES)));
  static constexpr int lanes = JET_VBYTES / 4;
};
template <>
struct Simd<double> {
  typedef double V __attribute__((vector_size(JET_VBYTES)));
  typedef int64_t I __attribute__((vector_size(JET_VBYTES)));
  static constexpr int lanes = JET_VBYTES / 8;
};

template <typename T>
using VecT = typename Simd<T>::V;
template <typename T>
using IVecT = typename Simd<T>::I;

template <typename T>
inline VecT<T> vload(const T* p) {
  VecT<T> v;
  __builtin_memcpy(&v, p, sizeof v);
  return v;
}
template <typename T>
inline void vstore(T* p, VecT<T> v) {
  __builtin_memcpy(p, &v, sizeof v);
}
template <typename T>
inline VecT<T> vsplat(T x) {
  return VecT<T>{} + x;
}
template <typename T>
inline VecT<T> vsel(IVecT<T> mask, VecT<T> a, VecT<T> b) {
  return mask ? a : b;
}
template <typename T>
inline VecT<T> vabs(VecT<T> x) {
  return vsel<T>(x < 0, -x, x);
}
template <typename T>
inline VecT<T> vmin(VecT<T> a, VecT<T> b) {
  return vsel<T>(a < b, a, b);
}
template <typename T>
inline VecT<T> vmax(VecT<T> a, VecT<T> b) {
  return vsel<T>(a > b, a, b);
}
template <typename T>
inline T hsum(VecT<T> v) {
  T s = 0;
  for (int l = 0; l < Simd<T>::lanes; ++l) s += v[l];
  return s;
}

// ---------------------------------------------------------------------------
// Vectorised elementary functions. Branch-free (both sides of a case are
// computed and blended) so that they vectorise. Coefficients are the
// Cephes / fdlibm ones; double versions are accurate to a few ulp, which the
// float64 tests against LibTorch's (Sleef) functions need at 1e-10.

// exp(x), x clamped to the normal range.
inline VecT<double> vexp(VecT<double> x) {
  typedef VecT<double> V;
  typedef IVecT<double> I;
  x = vmax<double>(vmin<double>(x, vsplat(708.0)), vsplat(-708.0));
  const double magic = 6755399441055744.0;  // 1.5 * 2^52: adding it rounds to an integer
  V t = x * 1.44269504088896338700 + magic;
  V k = t - magic;
  V r = x - k * 6.93147180369123816490e-01;  // ln2 split: k * hi is exact
  r = r - k * 1.90821492927058770002e-10;
  // Taylor series to r^13 on |r| <= ln2/2: truncation error < 1e-17.
  V p = vsplat(1.0 / 6227020800.0);
  p = p * r + 1.0 / 479001600.0;
  p = p * r + 1.0 / 39916800.0;
  p = p * r + 1.0 / 3628800.0;
  p = p * r + 1.0 / 362880.0;
  p = p * r + 1.0 / 40320.0;
  p = p * r + 1.0 / 5040.0;
  p = p * r + 1.0 / 720.0;
  p = p * r + 1.0 / 120.0;
  p = p * r + 1.0 / 24.0;
  p = p * r + 1.0 / 6.0;
  p = p * r + 0.5;
  p = p * r + 1.0;
  p = p * r + 1.0;
  // 2^k from the integer sitting in t's low mantissa bits.
  I bits = (I)t;
  V scale = (V)((bits + 1023) << 52);
  return p * scale;
}

inline VecT<float> vexp(VecT<float> x) {
  typedef VecT<float> V;
  typedef IVecT<float> I;
  x = vmax<float>(vmin<float>(x, vsplat(88.3f)), vsplat(-87.3f));
  const float magic = 12582912.0f;  // 1.5 * 2^23
  V t = x * 1.44269504088896341f + magic;
  V k = t - magic;
  V r = x - k * 0.693359375f;
  r = r - k * -2.12194440e-4f;
  V p = vsplat(1.9875691500E-4f);
  p = p * r + 1.3981999507E-3f;
  p = p * r + 8.3334519073E-3f;
  p = p * r + 4.1665795894E-2f;
  p = p * r + 1.6666665459E-1f;
  p = p * r + 5.0000001201E-1f;
  p = p * r * r + r + 1.0f;
  I bits = (I)t;
  V scale = (V)((bits + 127) << 23);
  return p * scale;
}

inline VecT<double> vtanh(VecT<double> x) {
  typedef VecT<double> V;
  V ax = vabs<double>(x);
  // |x| >= 0.625: 1 - 2 / (exp(2|x|) + 1); tanh(20) is 1 to double precision.
  V e = vexp(vmin<double>(ax + ax, vsplat(40.0)));
  V big = 1.0 - 2.0 / (e + 1.0);
  big = vsel<double>(x < 0, -big, big);
  // |x| < 0.625: Cephes rational approximation (no cancellation near 0).
  V s = x * x;
  V pn = (s * -9.64399179425052238628E-1 + -9.92877231001918586564E1) * s + -1.61468768441708447952E3;
  V qd = ((s + 1.12811678491632931402E2) * s + 2.23548839060100448583E3) * s + 4.84406305325125486048E3;
  V small = x + x * s * (pn / qd);
  return vsel<double>(ax < 0.625, small, big);
}

inline VecT<float> vtanh(VecT<float> x) {
  typedef VecT<float> V;
  V ax = vabs<float>(x);
  V e = vexp(vmin<float>(ax + ax, vsplat(20.0f)));
  V big = 1.0f - 2.0f / (e + 1.0f);
  big = vsel<float>(x < 0, -big, big);
  V z = x * x;
  V small = ((((z * -5.70498872745E-3f + 2.06390887954E-2f) * z - 5.37397155531E-2f) * z +
              1.33314422036E-1f) * z - 3.33332819422E-1f) * z * x + x;
  return vsel<float>(ax < 0.625f, small, big);
}

// sin and cos together: reduce by pi/2 (Cody-Waite), fdlibm kernels on
// [-pi/4, pi/4], then rotate by the quadrant.
inline void vsincos(VecT<double> x, VecT<double>* sin_out, VecT<double>* cos_out) {
  typedef VecT<double> V;
  typedef IVecT<double> I;
  const double magic = 6755399441055744.0;
  V t = x * 6.36619772367581382433e-01 + magic;
  V j = t - magic;
  V r = x - j * 1.57079632673412561417e+00;  // first 33 bits of pi/2
  r = r - j * 6.07710050650619224932e-11;
  r = r - j * 2.02226624879595063154e-21;
  I quadrant = ((I)t) & 3;
  V z = r * r;
  V ps = ((((z * 1.58969099521155010221e-10 + -2.50507602534068634195e-08) * z + 2.75573137070700676789e-06) * z +
           -1.98412698298579493134e-04) * z + 8.33333333332248946124e-03) * z + -1.66666666666666324348e-01;
  V s = r + r * z * ps;
  V pc = ((((z * -1.13596475577881948265e-11 + 2.08757232129817482790e-09) * z + -2.75573143513906633035e-07) * z +
           2.48015872894767294178e-05) * z + -1.38888888888741095749e-03) * z + 4.16666666666666019037e-02;
  V c = 1.0 - 0.5 * z + z * z * pc;
  I swap = (quadrant & 1) != 0;
  V sv = vsel<double>(swap, c, s);
  V cv = vsel<double>(swap, s, c);
  *sin_out = vsel<double>((quadrant & 2) != 0, -sv, sv);
  *cos_out = vsel<double>(((quadrant + 1) & 2) != 0, -cv, cv);
}

inline void vsincos(VecT<float> x, VecT<float>* sin_out, VecT<float>* cos_out) {
  typedef VecT<float> V;
  typedef IVecT<float> I;
  const float magic = 12582912.0f;
  V t = x * 0.636619772367581343f + magic;
  V j = t - magic;
  V r = x - j * 1.5703125f;
  r = r - j * 4.837512969970703125e-4f;
  r = r - j * 7.54978995489188216e-8f;
  I quadrant = ((I)t) & 3;
  V z = r * r;
  V s = ((z * -1.9515295891E-4f + 8.3321608736E-3f) * z - 1.6666654611E-1f) * z * r + r;
  V c = ((z * 2.443315711809948E-005f - 1.388731625493765E-003f) * z + 4.166664568298827E-002f) * z * z -
        0.5f * z + 1.0f;
  I swap = (quadrant & 1) != 0;
  V sv = vsel<float>(swap, c, s);
  V cv = vsel<float>(swap, s, c);
  *sin_out = vsel<float>((quadrant & 2) != 0, -sv, sv);
  *cos_out = vsel<float>(((quadrant + 1) & 2) != 0, -cv, cv);
}

// log(1 + e) for e in [0, 1] (fdlibm's log kernel; e is never formed as 1 + e
// first, so small e keeps its precision).
inline VecT<double> vlog1p_unit(VecT<double> e) {
  typedef VecT<double> V;
  auto up = (e + 1.0) > 1.41421356237309504880;
  V f = vsel<double>(up, (e - 1.0) * 0.5, e);  // 1 + f = (1 + e) / 2^k, k in {0, 1}
  V k = vsel<double>(up, vsplat(1.0), vsplat(0.0));
  V hfsq = 0.5 * f * f;
  V s = f / (2.0 + f);
  V z = s * s;
  V R = z * (6.666666666666735130e-01 +
             z * (3.999999999940941908e-01 +
                  z * (2.857142874366239149e-01 +
                       z * (2.222219843214978396e-01 +
                            z * (1.818357216161805012e-01 + z * (1.531383769920937332e-01 + z * 1.479819860511658591e-01))))));
  return k * 6.93147180369123816490e-01 + ((f - (hfsq - (s * (hfsq + R) + k * 1.90821492927058770002e-10))));
}

inline VecT<float> vlog1p_unit(VecT<float> e) {
  typedef VecT<float> V;
  auto up = (e + 1.0f) > 1.41421356f;
  V f = vsel<float>(up, (e - 1.0f) * 0.5f, e);
  V k = vsel<float>(up, vsplat(1.0f), vsplat(0.0f));
  V hfsq = 0.5f * f * f;
  V s = f / (2.0f + f);
  V z = s * s;
  V w = z * z;
  V R = z * (0.66666662693f + w * 0.28498786688f) + w * (0.40000972152f + w * 0.24279078841f);
  return k * 0.693359375f + ((f - (hfsq - (s * (hfsq + R) + k * -2.12194440e-4f))));
}

// ---------------------------------------------------------------------------
// Activations: value and first derivative from the pre-activation; the second
// and third derivatives follow cheaply from those two (no new transcendental).

enum ActCode : int { kTanh = 0, kSin = 1, kSoftplus = 2 };

template <int A, typename T>
struct Act;

template <typename T>
struct Act<kTanh, T> {
  typedef VecT<T> V;
  static void eval(V x, V* v, V* d1) {
    *v = vtanh(x);
    *d1 = T(1) - *v * *v;
  }
  static V d2(V v, V d1) { return T(-2) * v * d1; }
  static V d3(V v, V d1) { return T(-2) * d1 * (T(1) - T(3) * v * v); }
};

template <typename T>
struct Act<kSin, T> {
  typedef VecT<T> V;
  static void eval(V x, V* v, V* d1) { vsincos(x, v, d1); }
  static V d2(V v, V d1) { return -v; }
  static V d3(V v, V d1) { return -d1; }
};

// softplus(x) = log(1 + e^x), with LibTorch's default threshold: linear above
// x = 20, where its derivatives are exactly 1, 0, 0.
template <typename T>
struct Act<kSoftplus, T> {
  typedef VecT<T> V;
  static void eval(V x, V* v, V* d1) {
    V e = vexp(-vabs<T>(x));
    V sp = vmax<T>(x, vsplat(T(0))) + vlog1p_unit(e);
    V sig = vsel<T>(x >= 0, T(1) / (T(1) + e), e / (T(1) + e));
    auto linear = x > T(20);
    *v = vsel<T>(linear, x, sp);
    *d1 = vsel<T>(linear, vsplat(T(1)), sig);
  }
  static V d2(V v, V d1) { return d1 * (T(1) - d1); }
  static V d3(V v, V d1) { return d1 * (T(1) - d1) * (T(1) - T(2) * d1); }
};

// ---------------------------------------------------------------------------
// Small GEMMs on a block.

// Out[i][c] = sum_k W[i][k] In[k][c] for rows i0 .. i0+R, all c < C.
template <typename T, int R>
inline void gemm_nn_rows(const T* W, int64_t kk, const T* In, int64_t C, T* Out, int64_t i0) {
  typedef VecT<T> V;
  constexpr int L = Simd<T>::lanes;
  constexpr int NV = JET_NV;
  for (int64_t c0 = 0; c0 < C; c0 += NV * L) {
    V acc[R][NV];
#pragma GCC unroll 8
    for (int r = 0; r < R; ++r)
#pragma GCC unroll 8
      for (int v = 0; v < NV; ++v) acc[r][v] = vsplat(T(0));
    for (int64_t k = 0; k < kk; ++k) {
      V x[NV];
#pragma GCC unroll 8
      for (int v = 0; v < NV; ++v) x[v] = vload(In + k * C + c0 + v * L);
#pragma GCC unroll 8
      for (int r = 0; r < R; ++r) {
        T w = W[(i0 + r) * kk + k];
#pragma GCC unroll 8
        for (int v = 0; v < NV; ++v) acc[r][v] += w * x[v];
      }
    }
#pragma GCC unroll 8
    for (int r = 0; r < R; ++r)
#pragma GCC unroll 8
      for (int v = 0; v < NV; ++v) vstore(Out + (i0 + r) * C + c0 + v * L, acc[r][v]);
  }
}

// Out (m x C) = W (m x kk, row-major) * In (kk x C). C is a multiple of
// JET_NV * lanes (it is S * kBlock).
template <typename T>
inline void gemm_nn(const T* W, int64_t m, int64_t kk, const T* In, int64_t C, T* Out) {
  int64_t i = 0;
  for (; i + JET_MR <= m; i += JET_MR) gemm_nn_rows<T, JET_MR>(W, kk, In, C, Out, i);
  for (; i < m; ++i) gemm_nn_rows<T, 1>(W, kk, In, C, Out, i);
}

// dW[i][k] += sum_c dA[i][c] In[k][c] for an R x K tile at (i0, k0). The
// sums stay vectors (dWv, one per weight) across blocks and are reduced once
// at the end: a horizontal sum per weight and block would cost as much as the
// multiply-adds themselves.
template <typename T, int R, int K>
inline void gemm_nt_tile(const T* dA, const T* In, int64_t C, T* dWv, int64_t kk, int64_t i0, int64_t k0) {
  typedef VecT<T> V;
  constexpr int L = Simd<T>::lanes;
  V acc[R][K];
#pragma GCC unroll 8
  for (int r = 0; r < R; ++r)
#pragma GCC unroll 8
    for (int t = 0; t < K; ++t) acc[r][t] = vsplat(T(0));
  for (int64_t c = 0; c < C; c += L) {
    V a[R], b[K];
#pragma GCC unroll 8
    for (int r = 0; r < R; ++r) a[r] = vload(dA + (i0 + r) * C + c);
#pragma GCC unroll 8
    for (int t = 0; t < K; ++t) b[t] = vload(In + (k0 + t) * C + c);
#pragma GCC unroll 8
    for (int r = 0; r < R; ++r)
#pragma GCC unroll 8
      for (int t = 0; t < K; ++t) acc[r][t] += a[r] * b[t];
  }
#pragma GCC unroll 8
  for (int r = 0; r < R; ++r)
#pragma GCC unroll 8
    for (int t = 0; t < K; ++t) {
      T* slot = dWv + ((i0 + r) * kk + k0 + t) * L;
      vstore(slot, vload(slot) + acc[r][t]);
    }
}

template <typename T, int R>
inline void gemm_nt_rows(const T* dA, const T* In, int64_t C, T* dWv, int64_t kk, int64_t i0) {
  int64_t k = 0;
  for (; k + JET_TK <= kk; k += JET_TK) gemm_nt_tile<T, R, JET_TK>(dA, In, C, dWv, kk, i0, k);
  for (; k < kk; ++k) gemm_nt_tile<T, R, 1>(dA, In, C, dWv, kk, i0, k);
}

// dWv (m x kk vector partial sums) += dA (m x C) * In (kk x C)^T.
template <typename T>
inline void gemm_nt(const T* dA, int64_t m, const T* In, int64_t kk, int64_t C, T* dWv) {
  int64_t i = 0;
  for (; i + JET_TR <= m; i += JET_TR) gemm_nt_rows<T, JET_TR>(dA, In, C, dWv, kk, i);
  for (; i < m; ++i) gemm_nt_rows<T, 1>(dA, In, C, dWv, kk, i);
}

// dbv[i] += the value stream of row i of dA, as vector partial sums.
template <typename T>
inline void bias_sums(const T* dA, int64_t m, int64_t C, T* dbv) {
  constexpr int L = Simd<T>::lanes;
  for (int64_t i = 0; i < m; ++i) {
    VecT<T> acc = vload(dbv + i * L);
    for (int64_t p = 0; p < kBlock; p += L) acc += vload(dA + i * C + p);
    vstore(dbv + i * L, acc);
  }
}

// ---------------------------------------------------------------------------
// One block, forward and backward.

template <typename T>
struct BlockIo {
  int64_t p0 = 0;     // first point of the block
  int64_t count = 0;  // valid points (the rest of the block is zero padding)
};

// The jet of the inputs: value z, d(z)/dz_j = e_j (j < df), second
// derivatives 0; in the generator mode, its stream of z_k is b_k (the
// generator's first-order coefficient; zero on the padding points).
template <typename T>
inline void build_input_jet(const JetShape& sh, const T* z, const T* fo, const BlockIo<T>& io, T* H) {
  const int64_t S = sh.streams, d = sh.d, df = sh.df;
  for (int64_t i = 0; i < d * S * kBlock; ++i) H[i] = T(0);
  for (int64_t k = 0; k < d; ++k) {
    T* row = H + k * S * kBlock;
    for (int64_t p = 0; p < io.count; ++p) row[p] = z[(io.p0 + p) * d + k];
    if (k < df) {
      T* gk = row + (1 + k) * kBlock;
      for (int64_t p = 0; p < kBlock; ++p) gk[p] = T(1);
    }
    if (sh.first_order) {
      T* gen = row + (1 + df) * kBlock;
      for (int64_t p = 0; p < io.count; ++p) gen[p] = fo[(io.p0 + p) * d + k];
    }
  }
}

// The weighted mode's per-point weights of one block, W[j * kBlock + p]
// (zero on the padding points).
template <typename T>
inline void build_block_weights(const JetShape& sh, const T* w, const BlockIo<T>& io, T* W) {
  if (!sh.weighted) return;
  for (int64_t j = 0; j < sh.q; ++j) {
    T* row = W + j * kBlock;
    for (int64_t p = 0; p < kBlock; ++p) row[p] = p < io.count ? w[(io.p0 + p) * sh.q + j] : T(0);
  }
}

// The activation's value and first derivative at the pre-activation values
// (stream 0): the only transcendental work of a layer. Kept for backward.
template <int A, typename T>
inline void activate_values(const JetShape& sh, int64_t n, const T* Apre, T* Vout, T* D) {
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

// The post-activation jet from the pre-activation jet: h = s(a),
// h_j = s'(a) a_j, h_jj = s''(a) a_j^2 + s'(a) a_jj. Stored in the
// workspace: backward reads it back (as cheap as recomputing it in cache
// time, and it frees backward of one elementwise pass per layer).
// In the weighted mode the one second-order stream is
// h_w = s''(a) sum_j w_j a_j^2 + s'(a) a_w: the weights are per point, the
// same in every layer, so the weighted sum propagates as one stream.
template <int A, typename T>
inline void expand_jet(const JetShape& sh, int64_t n, const T* Apre, const T* Vin, const T* D, const T* W, T* H) {
  typedef VecT<T> V;
  constexpr int L = Simd<T>::lanes;
  const int64_t S = sh.streams, df = sh.df, q = sh.q;
  for (int64_t i = 0; i < n; ++i) {
    const T* a = Apre + i * S * kBlock;
    T* h = H + i * S * kBlock;
    for (int64_t p = 0; p < kBlock; p += L) {
      V v = vload(Vin + i * kBlock + p);
      V d1 = vload(D + i * kBlock + p);
      V d2 = Act<A, T>::d2(v, d1);
      vstore(h + p, v);
      for (int64_t j = 0; j < df; ++j) vstore(h + (1 + j) * kBlock + p, d1 * vload(a + (1 + j) * kBlock + p));
      if (sh.weighted) {
        V Q = vsplat(T(0));
        for (int64_t j = 0; j < q; ++j) {
          V aj = vload(a + (1 + j) * kBlock + p);
          Q += vload(W + j * kBlock + p) * aj * aj;
        }
        vstore(h + (1 + df) * kBlock + p, d2 * Q + d1 * vload(a + (1 + df) * kBlock + p));
        continue;
      }
      for (int64_t j = 0; j < q; ++j) {
        V aj = vload(a + (1 + j) * kBlock + p);
        vstore(h + (1 + df + j) * kBlock + p, d2 * aj * aj + d1 * vload(a + (1 + df + j) * kBlock + p));
      }
    }
  }
}

// Chain rule backwards through the activation, in place: X holds dL/dH on
// entry and dL/dA (the pre-activation jet) on exit.
template <int A, typename T>
inline void activate_backward(const JetShape& sh, int64_t n, const T* Apre, const T* Vin, const T* D, const T* W,
                              T* X) {
  typedef VecT<T> V;
  constexpr int L = Simd<T>::lanes;
  const int64_t S = sh.streams, df = sh.df, q = sh.q;
  for (int64_t i = 0; i < n; ++i) {
    const T* a = Apre + i * S * kBlock;
    T* x = X + i * S * kBlock;
    for (int64_t p = 0; p < kBlock; p += L) {
      V v = vload(Vin + i * kBlock + p);
      V d1 = vload(D + i * kBlock + p);
      V d2 = Act<A, T>::d2(v, d1);
      V da0 = vload(x + p) * d1;
      for (int64_t j = 0; j < df; ++j) {
        T* xj = x + (1 + j) * kBlock + p;
        V g = vload(xj);
        da0 += g * d2 * vload(a + (1 + j) * kBlock + p);
        vstore(xj, g * d1);
      }
      if (q > 0 && sh.weighted) {
        V d3 = Act<A, T>::d3(v, d1);
        T* xw = x + (1 + df) * kBlock + p;
        V g = vload(xw);
        V Q = vsplat(T(0));
        for (int64_t j = 0; j < q; ++j) {
          V aj = vload(a + (1 + j) * kBlock + p);
          V wj = vload(W + j * kBlock + p);
          Q += wj * aj * aj;
          T* xj = x + (1 + j) * kBlock + p;
          vstore(xj, vload(xj) + T(2) * g * d2 * wj * aj);
        }
        da0 += g * (d3 * Q + d2 * vload(a + (1 + df) * kBlock + p));
        vstore(xw, g * d1);
      } else if (q > 0) {
        V d3 = Act<A, T>::d3(v, d1);
        for (int64_t j = 0; j < q; ++j) {
          V aj = vload(a + (1 + j) * kBlock + p);
          V ajj = vload(a + (1 + df + j) * kBlock + p);
          T* xj = x + (1 + j) * kBlock + p;
          T* xjj = x + (1 + df + j) * kBlock + p;
          V g = vload(xjj);
          da0 += g * (d3 * aj * aj + d2 * ajj);
          vstore(xj, vload(xj) + T(2) * g * d2 * aj);
          vstore(xjj, g * d1);
        }
      }
      vstore(x + p, da0);
    }
  }
}

template <typename T>
inline void add_bias(const JetShape& sh, int64_t n, const T* b, T* X) {
  for (int64_t i = 0; i < n; ++i) {
    T* row = X + i * sh.streams * kBlock;
    for (int64_t p = 0; p < kBlock; ++p) row[p] += b[i];
  }
}

template <int A, typename T>
void forward_impl(const JetShape& sh, const JetLayer<T>* layers, const T* z, const T* w, const T* fo, T* ws, T* value,
                  T* grad, T* hess) {
  const int64_t S = sh.streams, df = sh.df, h2 = sh.second_streams(), C = S * kBlock;
  const int64_t hidden = int64_t(sh.widths.size()) - 1;
  std::vector<T> input(static_cast<size_t>(sh.d * C)), out(static_cast<size_t>(C)),
      wblk(static_cast<size_t>(std::max<int64_t>(1, sh.q) * kBlock));
  for (int64_t b = 0; b < sh.blocks; ++b) {
    BlockIo<T> io{b * kBlock, std::min<int64_t>(kBlock, sh.points - b * kBlock)};
    build_input_jet(sh, z, fo, io, input.data());
    build_block_weights(sh, w, io, wblk.data());
    const T* in = input.data();
    T* base = ws + b * sh.block_stride;
    for (int64_t l = 0; l < hidden; ++l) {
      const JetLayer<T>& L = layers[l];
      T* Apre = base + sh.offset_a[size_t(l)];
      T* Vv = base + sh.offset_v[size_t(l)];
      T* D = base + sh.offset_d[size_t(l)];
      T* H = base + sh.offset_h[size_t(l)];  // kept for backward
      gemm_nn(L.weight, L.out, L.in, in, C, Apre);
      add_bias(sh, L.out, L.bias, Apre);
      activate_values<A>(sh, L.out, Apre, Vv, D);
      expand_jet<A>(sh, L.out, Apre, Vv, D, wblk.data(), H);
      in = H;
    }
    const JetLayer<T>& L = layers[hidden];
    gemm_nn(L.weight, int64_t(1), L.in, in, C, out.data());
    for (int64_t p = 0; p < io.count; ++p) {
      int64_t n = io.p0 + p;
      value[n] = out[size_t(p)] + L.bias[0];
      for (int64_t j = 0; j < df; ++j) grad[n * df + j] = out[size_t((1 + j) * kBlock + p)];
      for (int64_t j = 0; j < h2; ++j) hess[n * h2 + j] = out[size_t((1 + df + j) * kBlock + p)];
    }
  }
}

template <int A, typename T>
void backward_impl(const JetShape& sh, const JetLayer<T>* layers, const T* z, const T* w, const T* fo, const T* ws,
                   const T* gvalue, const T* ggrad, const T* ghess, T* const* dweight, T* const* dbias) {
  const int64_t S = sh.streams, df = sh.df, h2 = sh.second_streams(), C = S * kBlock;
  const int64_t hidden = int64_t(sh.widths.size()) - 1;
  int64_t widest = sh.d;
  for (int64_t w : sh.widths) widest = std::max(widest, w);
  std::vector<T> input(static_cast<size_t>(sh.d * C)), g(static_cast<size_t>(C)), x(static_cast<size_t>(widest * C)),
      y(static_cast<size_t>(widest * C)), wblk(static_cast<size_t>(std::max<int64_t>(1, sh.q) * kBlock));
  // W^T of every layer, so that dL/dIn = W^T dL/dA is the same row-major GEMM.
  std::vector<std::vector<T>> wt(static_cast<size_t>(hidden + 1));
  for (int64_t l = 1; l <= hidden; ++l) {
    const JetLayer<T>& L = layers[l];
    wt[size_t(l)].resize(static_cast<size_t>(L.in * L.out));
    for (int64_t i = 0; i < L.out; ++i)
      for (int64_t k = 0; k < L.in; ++k) wt[size_t(l)][size_t(k * L.out + i)] = L.weight[i * L.in + k];
  }
  // Vector partial sums (lanes per weight), plain arrays of T: std::vector
  // of an over-aligned vector type does not keep its alignment.
  constexpr int64_t lanes = Simd<T>::lanes;
  std::vector<std::vector<T>> dwv(static_cast<size_t>(hidden + 1)), dbv(static_cast<size_t>(hidden + 1));
  for (int64_t l = 0; l <= hidden; ++l) {
    dwv[size_t(l)].assign(static_cast<size_t>(layers[l].out * layers[l].in * lanes), T(0));
    dbv[size_t(l)].assign(static_cast<size_t>(layers[l].out * lanes), T(0));
  }
  for (int64_t b = 0; b < sh.blocks; ++b) {
    BlockIo<T> io{b * kBlock, std::min<int64_t>(kBlock, sh.points - b * kBlock)};
    const T* base = ws + b * sh.block_stride;
    // Upstream gradients in stream layout; padding points get 0 and so add nothing.
    std::fill(g.begin(), g.end(), T(0));
    for (int64_t p = 0; p < io.count; ++p) {
      int64_t n = io.p0 + p;
      g[size_t(p)] = gvalue[n];
      for (int64_t j = 0; j < df; ++j) g[size_t((1 + j) * kBlock + p)] = ggrad[n * df + j];
      for (int64_t j = 0; j < h2; ++j) g[size_t((1 + df + j) * kBlock + p)] = ghess[n * h2 + j];
    }
    build_block_weights(sh, w, io, wblk.data());
    auto layer_input = [&](int64_t l) -> const T* {
      if (l > 0) return base + sh.offset_h[size_t(l - 1)];  // the forward pass's H
      build_input_jet(sh, z, fo, io, input.data());
      return input.data();
    };
    // Output layer (width 1).
    {
      const JetLayer<T>& L = layers[hidden];
      gemm_nt(g.data(), int64_t(1), layer_input(hidden), L.in, C, dwv[size_t(hidden)].data());
      bias_sums(g.data(), int64_t(1), C, dbv[size_t(hidden)].data());
      if (hidden > 0) gemm_nn(wt[size_t(hidden)].data(), L.in, int64_t(1), g.data(), C, x.data());
    }
    for (int64_t l = hidden - 1; l >= 0; --l) {
      const JetLayer<T>& L = layers[l];
      const T* Apre = base + sh.offset_a[size_t(l)];
      const T* Vv = base + sh.offset_v[size_t(l)];
      const T* D = base + sh.offset_d[size_t(l)];
      activate_backward<A>(sh, L.out, Apre, Vv, D, wblk.data(), x.data());
      gemm_nt(x.data(), L.out, layer_input(l), L.in, C, dwv[size_t(l)].data());
      bias_sums(x.data(), L.out, C, dbv[size_t(l)].data());
      if (l > 0) {
        gemm_nn(wt[size_t(l)].data(), L.in, L.out, x.data(), C, y.data());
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

// w: the weighted mode's weights (N x q, row-major), else unused (may be
// null); fo: the generator mode's first-order coefficients (N x d), likewise.
template <typename T>
void jet_forward(int act, const JetShape& sh, const JetLayer<T>* layers, const T* z, const T* w, const T* fo, T* ws,
                 T* value, T* grad, T* hess) {
  switch (act) {
    case kTanh: return forward_impl<kTanh>(sh, layers, z, w, fo, ws, value, grad, hess);
    case kSin: return forward_impl<kSin>(sh, layers, z, w, fo, ws, value, grad, hess);
    default: return forward_impl<kSoftplus>(sh, layers, z, w, fo, ws, value, grad, hess);
  }
}

template <typename T>
void jet_backward(int act, const JetShape& sh, const JetLayer<T>* layers, const T* z, const T* w, const T* fo,
                  const T* ws, const T* gvalue, const T* ggrad, const T* ghess, T* const* dweight, T* const* dbias) {
  switch (act) {
    case kTanh: return backward_impl<kTanh>(sh, layers, z, w, fo, ws, gvalue, ggrad, ghess, dweight, dbias);
    case kSin: return backward_impl<kSin>(sh, layers, z, w, fo, ws, gvalue, ggrad, ghess, dweight, dbias);
    default: return backward_impl<kSoftplus>(sh, layers, z, w, fo, ws, gvalue, ggrad, ghess, dweight, dbias);
  }
}

template void jet_forward<float>(int, const JetShape&, const JetLayer<float>*, const float*, const float*,
                                 const float*, float*, float*, float*, float*);
template void jet_forward<double>(int, const JetShape&, const JetLayer<double>*, const double*, const double*,
                                  const double*, double*, double*, double*, double*);
template void jet_backward<float>(int, const JetShape&, const JetLayer<float>*, const float*, const float*,
                                  const float*, const float*, const float*, const float*, const float*,
                                  float* const*, float* const*);
template void jet_backward<double>(int, const JetShape&, const JetLayer<double>*, const double*, const double*,
                                   const double*, const double*, const double*, const double*, const double*,
                                   double* const*, double* const*);

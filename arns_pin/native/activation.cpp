// The float32 activation of the ELM population fitness, compiled (issue 24, part 3).
//
// T = tanh(z / 2) = 2 / (1 + exp(-z)) - 1 from y = -z, in place, for
// arns_pin.control.elm.PopulationFitness's float32 path. numpy's float32 exp runs at ~0.55 G/s
// on an AVX2 machine and was half of the fitness's time; this loop vectorizes (8 lanes on
// AVX2) and runs every step in registers, in one pass over the block. arns_hidden_tanh_half
// also computes y itself, -[A, b] [Z^T; 1], each node row of samples summed over the K = 6
// inputs left to right (the twin's order) into an L1-resident row, then activated: the
// GEMM of inner dimension 6 it replaces wrote the block that the activation read back.
//
// The arithmetic is that of the numpy twin (arns_pin/native/activation.py, _twin_segment),
// operation for operation in the same order, each one IEEE float32 (multiply, add, subtract,
// divide, compare, integer add and shift), so both give the same bits whatever the vector
// width:
//   x = clamp(y, -32, 32)            beyond |y| = 18.1, T is +-1 in float32 anyway: the clamp
//                                    changes no result and keeps every step normal
//   t = x * log2(e) + 1.5 * 2^23     n = round-to-nearest-even(x log2 e) in t's low bits
//   m = t - 1.5 * 2^23               n as a float (exact)
//   r = x - m ln2                    one float32 ln 2: the reduction's error grows with |n|,
//                                    where T's sensitivity to e, 2e / (1 + e)^2, decays as
//                                    e^-|y| (T stays within 3.1 x 2^-24: no Cody-Waite pair)
//   p = a degree-3 polynomial in Horner form, then p (r r) + r + 1  (exp(r) to ~3 ulp)
//   e = p 2^n                        n added to p's exponent field: bits(t) << 23 is n << 23
//                                    modulo 2^32 (1.5 * 2^23's own bits shift out)
//   T = 2 / (e + 1) - 1
// Built with -ffp-contract=off (no FMA contraction: numpy rounds each multiply and add) and no
// -ffast-math (no reassociation, no reciprocal approximation); -fno-trapping-math only lets GCC
// if-convert the clamp (no value changes). The loader checks the result against the numpy
// twin once per process before it uses this library.
//
// C ABI only (loaded through ctypes): no Python headers.

#include <cstdint>
#include <cstring>

namespace {

constexpr float kLog2e = 1.44269504088896341f;
constexpr float kMagic = 12582912.0f;  // 1.5 * 2^23: adding it rounds to an integer
constexpr float kLn2 = 0.6931472f;
// (exp(r) - 1 - r) / r^2 on [-ln 2 / 2, ln 2 / 2], fitted for the relative error of exp(r).
constexpr float kP0 = 0.008333755f;
constexpr float kP1 = 0.04189851f;
constexpr float kP2 = 0.16666888f;
constexpr float kP3 = 0.49999145f;

}  // namespace

// One clone per instruction set, chosen by the loader of the host (an ifunc): AVX2 where the
// CPU has it, the x86-64 baseline (SSE2) elsewhere; the bits are the same in both.
#if defined(__x86_64__) && defined(__linux__) && defined(__GNUC__)
#define ARNS_CLONES __attribute__((target_clones("avx2", "default")))
#else
#define ARNS_CLONES
#endif

// T of one value y = -z: the steps above, in their order (inlined into each loop below).
inline float tanh_half(float x, float low, float high) {
  x = high < x ? high : x;
  x = low > x ? low : x;
  const float t = x * kLog2e + kMagic;
  const float m = t - kMagic;
  const float r = x - m * kLn2;
  float p = r * kP0 + kP1;
  p = p * r + kP2;
  p = p * r + kP3;
  p = p * (r * r);
  p = p + r;
  p = p + 1.0f;
  std::uint32_t p_bits, t_bits;
  std::memcpy(&p_bits, &p, sizeof p);
  std::memcpy(&t_bits, &t, sizeof t);
  p_bits += t_bits << 23;
  std::memcpy(&p, &p_bits, sizeof p);
  return 2.0f / (p + 1.0f) - 1.0f;
}

// One contiguous segment of n floats, in place. The clamp's bounds come from the caller (the
// twin's own constants): as compile-time constants, GCC splits the loop's paths at the clamp
// and blends precomputed results (~20 % slower); as values it emits one vminps and one vmaxps,
// in the operand order that keeps NaN, as np.minimum and np.maximum keep it.
ARNS_CLONES __attribute__((visibility("hidden"))) void arns_tanh_half_segment(
    float* __restrict y, std::int64_t n, float low, float high) {
  for (std::int64_t i = 0; i < n; ++i) {
    y[i] = tanh_half(y[i], low, high);
  }
}

// One node row of the fused hidden layer, K inputs known at compile time (the unrolled sum
// vectorizes over the samples): y[s] = T(w[0] x[0][s] + w[1] x[1][s] + ... + w[K-1] x[K-1][s]),
// the products added left to right, each rounded (no FMA): the twin's order.
template <int K>
inline void hidden_row_fixed(const float* __restrict w, const float* __restrict x,
                             std::int64_t x_row, std::int64_t n, float* __restrict y, float low,
                             float high) {
  float wk[K];
  for (int k = 0; k < K; ++k) wk[k] = w[k];
  for (std::int64_t s = 0; s < n; ++s) {
    float acc = wk[0] * x[s];
    for (int k = 1; k < K; ++k) acc = acc + wk[k] * x[k * x_row + s];
    y[s] = acc;
  }
  for (std::int64_t s = 0; s < n; ++s) y[s] = tanh_half(y[s], low, high);
}

// The same for any number of inputs (not vectorized; the library's ELM has K = 6).
inline void hidden_row_any(const float* __restrict w, std::int64_t k_in,
                           const float* __restrict x, std::int64_t x_row, std::int64_t n,
                           float* __restrict y, float low, float high) {
  for (std::int64_t s = 0; s < n; ++s) {
    float acc = w[0] * x[s];
    for (std::int64_t k = 1; k < k_in; ++k) acc = acc + w[k] * x[k * x_row + s];
    y[s] = tanh_half(acc, low, high);
  }
}

ARNS_CLONES __attribute__((visibility("hidden"))) void arns_hidden_row(
    const float* w, std::int64_t k_in, const float* x, std::int64_t x_row, std::int64_t n,
    float* y, float low, float high) {
  if (k_in == 6) {
    hidden_row_fixed<6>(w, x, x_row, n, y, low, high);
  } else {
    hidden_row_any(w, k_in, x, x_row, n, y, low, high);
  }
}

// rows segments of cols floats each, the first at data, the next row_stride floats further;
// x clamped to [low, high] (-32, 32).
extern "C" __attribute__((visibility("default"))) void arns_tanh_half(
    float* data, std::int64_t rows, std::int64_t cols, std::int64_t row_stride, float low,
    float high) {
  for (std::int64_t k = 0; k < rows; ++k) {
    arns_tanh_half_segment(data + k * row_stride, cols, low, high);
  }
}

// The fused hidden layer and activation of blocks x nodes rows: row j of block c has the
// weights w + c w_block + j w_row (k_in of them, contiguous), reads the k_in input rows x,
// x + x_row, ... (n contiguous samples each) and writes its n values of T at
// y + c y_block + j y_row. All strides in floats.
extern "C" __attribute__((visibility("default"))) void arns_hidden_tanh_half(
    const float* w, std::int64_t blocks, std::int64_t nodes, std::int64_t k_in,
    std::int64_t w_block, std::int64_t w_row, const float* x, std::int64_t x_row,
    std::int64_t n, float* y, std::int64_t y_block, std::int64_t y_row, float low, float high) {
  for (std::int64_t c = 0; c < blocks; ++c) {
    for (std::int64_t j = 0; j < nodes; ++j) {
      arns_hidden_row(w + c * w_block + j * w_row, k_in, x, x_row, n, y + c * y_block + j * y_row,
                      low, high);
    }
  }
}

// The fold of the float32 fitness's Gram matrices, float64, for n_pop individuals: from the
// Gram matrix a (r x r, contiguous) of [T; 1; t], g = 4 H^T H (l x l) and rhs = 4 H^T t of
// H = (1 + T) / 2, as the numpy twin (fold_tanh_gram_numpy) computes them, in its order:
// g[i][j] = (a[i][j] + s[i]) + (s[j] + n), rhs[i] = (a[i][l + 1] + a[l][l + 1]) * 2, with
// s = column l of a, n = a[l][l]. numpy runs this as 1800 broadcast loops of 60 elements
// (~0.25 ms for Table 2's population); here it is a few microseconds.
extern "C" __attribute__((visibility("default"))) void arns_fold_tanh_gram(
    const double* a, std::int64_t n_pop, std::int64_t r, std::int64_t l, double* g,
    double* rhs) {
  for (std::int64_t k = 0; k < n_pop; ++k) {
    const double* ak = a + k * r * r;
    const double n = ak[l * r + l];
    double* gk = g + k * l * l;
    for (std::int64_t i = 0; i < l; ++i) {
      const double si = ak[i * r + l];
      for (std::int64_t j = 0; j < l; ++j) {
        gk[i * l + j] = (ak[i * r + j] + si) + (ak[j * r + l] + n);
      }
      rhs[k * l + i] = (ak[i * r + l + 1] + ak[l * r + l + 1]) * 2.0;
    }
  }
}

// The layout version the loader expects (a stale library is refused).
extern "C" __attribute__((visibility("default"))) int arns_activation_version() { return 5; }

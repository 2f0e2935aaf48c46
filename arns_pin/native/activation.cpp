// The float32 activation of the ELM population fitness, compiled (issue 24, part 3).
//
// T = tanh(z / 2) = 2 / (1 + exp(-z)) - 1 from y = -z, in place, for
// arns_pin.control.elm.PopulationFitness's float32 path. numpy's float32 exp runs at ~0.55 G/s
// on an AVX2 machine and was half of the fitness's time; this loop vectorizes (8 lanes on
// AVX2) and runs every step in registers, in one pass over the block.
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

// One contiguous segment of n floats, in place. The clamp's bounds come from the caller (the
// twin's own constants): as compile-time constants, GCC splits the loop's paths at the clamp
// and blends precomputed results (~20 % slower); as values it emits one vminps and one vmaxps,
// in the operand order that keeps NaN, as np.minimum and np.maximum keep it.
ARNS_CLONES __attribute__((visibility("hidden"))) void arns_tanh_half_segment(
    float* __restrict y, std::int64_t n, float low, float high) {
  for (std::int64_t i = 0; i < n; ++i) {
    float x = y[i];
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
    y[i] = 2.0f / (p + 1.0f) - 1.0f;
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

// The layout version the loader expects (a stale library is refused).
extern "C" __attribute__((visibility("default"))) int arns_activation_version() { return 3; }

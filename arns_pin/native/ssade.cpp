// One SSADE generation's optimizer step (Eq. 36-44), bit for bit arns_pin.optim.ssade's numpy
// code (its Python twin): see arns_pin/native/ssade_step.py.
//
// Every value is computed by the same IEEE double operations in the same order as numpy's:
// -ffp-contract=off (no FMA), no -ffast-math (no reassociation). The two reductions of Eq. 36
// reproduce numpy's own order: np.einsum("ij,ij->i") of numpy's baseline build (SSE, two
// lanes, four vectors a step, each lane's products added innermost first) and the pairwise
// sum of np.add.reduce. The load check (ssade_step.py) compares the whole step with the twin,
// so a numpy whose order differs is refused there, not trusted.
//
// No Pinocchio, no BLAS: plain C++17, compiled in about a second; the trial loop has an AVX2
// clone (blends over 4 lanes, each lane the scalar's operations).

#include <cmath>
#include <cstdint>
#include <cstring>

namespace {

constexpr int kVersion = 1;

// The slots of the kept arrays, in ssade_step.py's SLOTS order.
enum Slot {
  kX, kFun, kSecondary, kLower, kUpper, kUniforms, kScale, kRate, kJRand, kScalars,
  kFTrial, kSTrial, kScratch, kDonorRows, kSlots
};

// scalars: [0] d_max (in, out), [1] stage_factor, [2] n_pbest, [3] difference_weight (NaN:
// F_i), [4] tie_tolerance, [5] stage (out), [6] d_ave (out), [7] has secondary.
struct Step {
  double* x;
  double* fun;
  double* secondary;
  const double* lower;
  const double* upper;
  const double* uniforms;
  const double* scale;
  const double* rate;
  const int64_t* j_rand;
  double* scalars;
  const double* f_trial;
  const double* s_trial;
  double* scratch;  // n doubles: the distances of Eq. 36
  int64_t* donor_rows;  // 3 n: each individual's base, first and second rows (Eq. 39-41)
  int n, d;
};

Step bind(const int64_t* slots, int n, int d) {
  auto p = [slots](int k) { return reinterpret_cast<double*>(slots[k]); };
  return Step{p(kX), p(kFun), p(kSecondary), p(kLower), p(kUpper), p(kUniforms), p(kScale),
              p(kRate), reinterpret_cast<const int64_t*>(slots[kJRand]), p(kScalars),
              p(kFTrial), p(kSTrial), p(kScratch),
              reinterpret_cast<int64_t*>(slots[kDonorRows]), n, d};
}

// ndarray.argmin: the first minimum, or the first NaN (numpy's NaN propagates to argmin).
int argmin_first(const double* v, int n) {
  int best = 0;
  for (int i = 0; i < n; ++i) {
    if (std::isnan(v[i])) return i;
    if (v[i] < v[best]) best = i;
  }
  return best;
}

inline double square_of_difference(double a, double b) {
  const double diff = a - b;
  return diff * diff;
}

// One lane's step of np.einsum("ij,ij->i") (numpy's baseline SSE loop, two lanes, four
// vectors a step): the products of elements 6, 4, 2, 0 (from the lane's first) added onto its
// sum in that order, innermost first.
inline double lane_step(double sum, const double* a, const double* b) {
  sum = square_of_difference(a[6], b[6]) + sum;
  sum = square_of_difference(a[4], b[4]) + sum;
  sum = square_of_difference(a[2], b[2]) + sum;
  return square_of_difference(a[0], b[0]) + sum;
}

// sum_j (a_j - b_j)^2 of R rows a in np.einsum("ij,ij->i")'s order on the differences: lane
// l holds elements 8 k + l + 2 m (lane_step), the tail two at a time (a missing lane adds
// 0 * 0), then lane 0 + lane 1, added to the output's 0. R rows at once: each row's chain of
// dependent additions is that order's, and the rows' chains overlap in the pipeline.
template <int R>
void distances_squared(const double* const* a, const double* b, int d, double* out) {
  double lane[R][2];
  for (int q = 0; q < R; ++q) lane[q][0] = lane[q][1] = 0.0;
  int k = 0;
  for (; d - k >= 8; k += 8) {
    for (int q = 0; q < R; ++q) {
      lane[q][0] = lane_step(lane[q][0], a[q] + k, b + k);
      lane[q][1] = lane_step(lane[q][1], a[q] + k + 1, b + k + 1);
    }
  }
  for (; k < d; k += 2) {
    for (int q = 0; q < R; ++q) {
      lane[q][0] = square_of_difference(a[q][k], b[k]) + lane[q][0];
      if (k + 1 < d) lane[q][1] = square_of_difference(a[q][k + 1], b[k + 1]) + lane[q][1];
    }
  }
  for (int q = 0; q < R; ++q) {
    const double sum = lane[q][0] + lane[q][1];
    out[q] = 0.0 + sum;
  }
}

// numpy's pairwise_sum (np.add.reduce of a contiguous float64 array): eight accumulators
// below 128 values, halves (multiples of 8) above.
double pairwise_sum(const double* a, int64_t n) {
  if (n < 8) {
    double res = 0.0;
    for (int64_t i = 0; i < n; ++i) res += a[i];
    return res;
  }
  if (n <= 128) {
    double r[8];
    for (int j = 0; j < 8; ++j) r[j] = a[j];
    int64_t i = 8;
    for (; i < n - (n % 8); i += 8) {
      for (int j = 0; j < 8; ++j) r[j] += a[i + j];
    }
    double res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
    for (; i < n; ++i) res += a[i];
    return res;
  }
  int64_t half = n / 2;
  half -= half % 8;
  return pairwise_sum(a, half) + pairwise_sum(a + half, n - half);
}

// d_ave of Eq. 36: mean_distance_to_best's sqrt of each row's einsum, their pairwise sum / N.
double mean_distance(const Step& s, int best) {
  const double* xb = s.x + static_cast<int64_t>(best) * s.d;
  const double* rows[4];
  int i = 0;
  for (; i + 4 <= s.n; i += 4) {
    for (int q = 0; q < 4; ++q) rows[q] = s.x + static_cast<int64_t>(i + q) * s.d;
    distances_squared<4>(rows, xb, s.d, s.scratch + i);
  }
  for (; i < s.n; ++i) {
    rows[0] = s.x + static_cast<int64_t>(i) * s.d;
    distances_squared<1>(rows, xb, s.d, s.scratch + i);
  }
  for (i = 0; i < s.n; ++i) s.scratch[i] = std::sqrt(s.scratch[i]);
  const double total = 0.0 + pairwise_sum(s.scratch, s.n);
  return total / static_cast<double>(s.n);
}

// evolution_stage (Eq. 38).
int stage_of(double d_bar, double c) {
  if (d_bar > c) return 1;
  if (d_bar >= 1.0 - c) return 2;
  return 3;
}

// The indices of the k smallest keys of a row, in order, with i and `skip` excluded (+inf in
// the twin); 1 if two of the k + 1 smallest are equal where their order decides one of the k
// (numpy's argsort is not stable there: the twin runs that generation).
int smallest_keys(const double* keys, int n, int i, int skip, int k, int* out) {
  double value[4];
  int index[4];
  int count = 0;
  for (int j = 0; j < n; ++j) {
    const double v = (j == i || j == skip) ? INFINITY : keys[j];
    if (count == k + 1 && !(v < value[k])) continue;
    int at = count < k + 1 ? count++ : k;
    for (; at > 0 && v < value[at - 1]; --at) {
      value[at] = value[at - 1];
      index[at] = index[at - 1];
    }
    value[at] = v;
    index[at] = j;
  }
  for (int m = 0; m < k && m + 1 < count; ++m) {
    if (value[m] == value[m + 1]) return 1;
  }
  for (int m = 0; m < k; ++m) out[m] = index[m];
  return 0;
}

// NaN-last "less" of np.argsort(kind="stable").
bool sort_less(double a, double b) { return a < b || (std::isnan(b) && !std::isnan(a)); }

// argsort(fun, kind="stable")[:k], by insertion (k = n_pbest is small).
void top_stable(const double* fun, int n, int k, int* top) {
  int count = 0;
  for (int j = 0; j < n; ++j) {
    if (count == k && !sort_less(fun[j], fun[top[k - 1]])) continue;
    int at = count < k ? count++ : k - 1;
    for (; at > 0 && sort_less(fun[j], fun[top[at - 1]]); --at) top[at] = top[at - 1];
    top[at] = j;
  }
}

// Individual i's donors: the rows of Eq. 39-41 and its F_i and lambda.
struct Donors {
  const double* base;    // S1, S2: T_r1 or T_pbest; S3: T_i
  const double* first;   // S1: T_r2; S2: T_r1; S3: T_r1
  const double* second;  // S1: T_r3; S2: T_r2; S3: T_r2
  const double* best;    // S3: T_best
  double f, lambda;
  bool exploit;
};

// Component j of the mutant (Eq. 39-41), in _mutants' order of in-place operations.
template <bool Exploit>
inline double mutant(const Donors& r, int64_t j) {
  if (Exploit) {  // ((T_best - T_i) F + T_i) + (T_r1 - T_r2) lambda
    double v = r.best[j] - r.base[j];
    v = v * r.f;
    v = v + r.base[j];
    double t = r.first[j] - r.second[j];
    t = t * r.lambda;
    return v + t;
  }
  double v = r.first[j] - r.second[j];  // (T_first - T_second) F + T_base
  v = v * r.f;
  return v + r.base[j];
}

// Vectorized where the CPU has AVX2 (each lane the same IEEE operations as a scalar: the same
// bits), else the x86-64 baseline; elsewhere plain.
#if defined(__x86_64__) && defined(__GNUC__)
#define ARNS_CLONES __attribute__((target_clones("avx2", "default")))
#else
#define ARNS_CLONES
#endif

// Individual i's trial (Eq. 42-43): the mutant where u <= CR_i or j = j_rand, re-drawn as
// u' (t^U - t^L) + t^L where it leaves the box, else the target's component. Every lane
// computes all three and selects (blends, no branch): the crossover's mask is random, and a
// branch on it is mispredicted about half the time (the reason for the twin's _select_bits).
template <bool Exploit>
ARNS_CLONES void trial_row(const Step& s, int i, const Donors& r, double* __restrict trial) {
  const int64_t row = static_cast<int64_t>(i) * s.d;
  const double* __restrict target = s.x + row;
  const int64_t blocks = static_cast<int64_t>(s.n) * s.n + s.n;
  const double* __restrict redraw_u = s.uniforms + blocks + row;
  const double* __restrict crossover_u =
      s.uniforms + blocks + static_cast<int64_t>(s.n) * s.d + row;
  const double* __restrict lower = s.lower;
  const double* __restrict upper = s.upper;
  const double rate = s.rate[i];
  const int64_t j_rand = s.j_rand[i];
  double* __restrict out = trial + row;
  const Donors donor = r;
  for (int64_t j = 0; j < s.d; ++j) {
    const double v = mutant<Exploit>(donor, j);
    const double lo = lower[j], hi = upper[j];
    const double width = hi - lo;
    const double scaled = redraw_u[j] * width;
    const double redrawn = scaled + lo;
    const bool outside = (v < lo) | (v > hi);
    const bool take = (crossover_u[j] <= rate) | (j == j_rand);
    const double value = outside ? redrawn : v;
    out[j] = take ? value : target[j];
  }
}

// Each individual's donor rows (random indices of its row of keys, Eq. 39-41) into
// donor_rows[3 i .. 3 i + 2] (base, first, second); 1 on a tie of keys (the twin runs the
// generation), 2 if T_pbest's index leaves the top (the twin raises).
int donor_rows(const Step& s, int i, int stage, int best, const int* top, int n_pbest) {
  const double* keys = s.uniforms + static_cast<int64_t>(i) * s.n;
  int k[3];
  if (smallest_keys(keys, s.n, i, stage == 3 ? best : -1, stage == 1 ? 3 : 2, k)) return 1;
  int64_t* rows = s.donor_rows + 3 * static_cast<int64_t>(i);
  if (stage == 1) {  // DE/rand/1: r1 + F (r2 - r3)
    rows[0] = k[0], rows[1] = k[1], rows[2] = k[2];
    return 0;
  }
  rows[0] = i, rows[1] = k[0], rows[2] = k[1];  // S3: T_i, r1, r2
  if (stage == 3) return 0;
  const double pick = s.uniforms[static_cast<int64_t>(s.n) * s.n + i] * n_pbest;
  const int64_t at = static_cast<int64_t>(pick);  // astype(intp): toward zero
  if (at >= n_pbest) return 2;
  rows[0] = top[at];  // DE/pbest/1: T_pbest + F (r1 - r2)
  return 0;
}

// Individual i's Donors from its rows.
Donors donors_of(const Step& s, int i, int stage, int best) {
  const int64_t d = s.d;
  const int64_t* rows = s.donor_rows + 3 * static_cast<int64_t>(i);
  const double f = s.scale[i];
  const double weight = s.scalars[3];
  return Donors{s.x + rows[0] * d, s.x + rows[1] * d, s.x + rows[2] * d, s.x + best * d, f,
                std::isnan(weight) ? f : weight, stage == 3};
}

}  // namespace

extern "C" {

__attribute__((visibility("default"))) int arns_ssade_version() { return kVersion; }

__attribute__((visibility("default"))) int arns_ssade_slots() { return kSlots; }

// Eq. 36-43 of one generation: the stage and the trials (written into `trial`, N x D), from
// the population, its fitness, the generation's draws and the box. Returns 0; or 1 (tied
// keys), 2 (T_pbest's index out of the top), 3 (N_pbest > 64), with nothing written: the twin
// runs the generation instead.
__attribute__((visibility("default"))) int arns_ssade_trial(const int64_t* slots, int n, int d,
                                                            double* trial) {
  const Step s = bind(slots, n, d);
  double* scalars = s.scalars;
  const int best = argmin_first(s.fun, n);
  const double d_ave = mean_distance(s, best);
  const double d_max = d_ave > scalars[0] ? d_ave : scalars[0];  // Python's max(d_max, d_ave)
  const double d_bar = d_max > 0.0 ? d_ave / d_max : 0.0;
  const int stage = stage_of(d_bar, scalars[1]);
  const int n_pbest = static_cast<int>(scalars[2]);
  int top[64];
  if (stage == 2) {
    if (n_pbest > 64) return 3;
    top_stable(s.fun, n, n_pbest, top);
  }
  for (int i = 0; i < n; ++i) {  // all donors first: a refusal writes no trial
    const int code = donor_rows(s, i, stage, best, top, n_pbest);
    if (code) return code;
  }
  for (int i = 0; i < n; ++i) {
    const Donors r = donors_of(s, i, stage, best);
    if (r.exploit) {
      trial_row<true>(s, i, r, trial);
    } else {
      trial_row<false>(s, i, r, trial);
    }
  }
  scalars[0] = d_max;
  scalars[5] = stage;
  scalars[6] = d_ave;
  return 0;
}

// Eq. 44 (select_trials, either path: for finite values they agree, see there) and
// PopulationState.offer's copies: the trials that win replace their targets' rows, fitness
// and secondary. Returns how many won.
__attribute__((visibility("default"))) int arns_ssade_select(const int64_t* slots, int n, int d,
                                                             const double* trial) {
  const Step s = bind(slots, n, d);
  const bool secondary = s.scalars[7] != 0.0;
  const double tolerance = s.scalars[4];
  int won = 0;
  for (int i = 0; i < n; ++i) {
    const double ft = s.f_trial[i], fx = s.fun[i];
    bool win = ft <= fx;
    if (secondary) {
      const double tau = std::isfinite(fx) ? tolerance * std::fabs(fx) : 0.0;
      const bool better = ft < fx - tau;
      const bool tie = ft == fx || std::fabs(ft - fx) <= tau;
      const double st = s.s_trial[i], sx = s.secondary[i];
      win = ((st < sx || (st == sx && ft <= fx)) && tie) || better;
    }
    if (!win) continue;
    ++won;
    std::memcpy(s.x + static_cast<int64_t>(i) * d, trial + static_cast<int64_t>(i) * d,
                sizeof(double) * d);
    s.fun[i] = ft;
    if (secondary) s.secondary[i] = s.s_trial[i];
  }
  return won;
}

}  // extern "C"

// The ELM control law of arns_pin.control.adaptive_robust, compiled (issue 13).
//
// AdaptiveRobustController.torque (Eq. 47), its adaptation (Eq. 34), the guard (input and
// target clips, enabled mask), the online gate (OnlineGate.update, _sweep, record), the
// boundary layer and the beta_bound projection: the same floating-point operations in the
// same order as the numpy code, so the same bits. What numpy does that is not one IEEE
// operation per element is reproduced as numpy 2.x does it:
//   - the block input layer's matmul: numpy's own ILP64 cblas_dgemv (passed in by the
//     loader), called with the arguments numpy's matmul passes for a C-contiguous matrix;
//   - hb.sum(axis=1) and u.sum(): the add reduction, 0 + numpy's pairwise_sum (8 accumulators
//     for 8 <= n <= 128, halves above, a plain loop below 8);
//   - scipy's expit: 1 / (1 + exp(-x)) with glibc's exp (the same libm function);
//   - einsum's sum of products on numpy's SSE baseline (X86_V2): "ij,ij->i" as two-lane
//     accumulators unrolled by 4 in numpy's order, "jn,jn->n" as out = a * b + out per j,
//     multiply and add rounded separately (no FMA in the baseline);
//   - np.clip: array bounds as numpy's C++ loop (NaN kept, ties keep the bound), scalar
//     bounds as its vector loop (ties keep x);
//   - np.sign (sign(+-0) = +0, NaN kept), np.maximum (NaN kept).
// Built with -ffp-contract=off (no FMA contraction) and no -ffast-math. The loader checks the
// result against the Python law once per process before it uses this library.
//
// The state lives in numpy arrays the Python objects own (beta_hat, the gate's filters, Gram,
// gains, previous step): this code reads and writes them in place through the addresses the
// loader hands over, so reset(), beta, pickling and every reader keep working.
//
// C ABI only (loaded through ctypes): no Python headers.

#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <cstring>

namespace {

// cblas_dgemv of numpy's ILP64 OpenBLAS.
using Gemv = void (*)(int, int, std::int64_t, std::int64_t, double, const double*,
                      std::int64_t, const double*, std::int64_t, double, double*, std::int64_t);
constexpr int kColMajor = 102;
constexpr int kTrans = 112;
constexpr int kTerms = 2;  // the gate's terms: the ELM term and the robust term
constexpr int kInputs = 5;  // x = [qddot_d, qdot_d, q_d, e, edot] (Eq. 30)

// The addresses handed over by arns_law_new, in this order (0 for an absent part).
enum Slot {
  kInput,  // (6 n) q, qdot, ref.q, ref.qdot, ref.qddot, inertia_diag: written by Python
  kK, kLam, kEmax, kMu, kMuJoint, kA, kB,  // configuration, read only
  kInLow, kInHigh, kTargetLow, kTargetHigh, kEnabled,  // the guard (kEnabled as 0/1 doubles)
  kBeta, kX, kXIn, kZ, kHb,  // state and the Python law's work buffers
  kGain, kRaw, kFiltered, kGateB, kGram, kPrev, kScalars, kWeights,  // the gate
  kXRef, kZRef, kHbRef,  // guard (g): the network on the reference inputs
  kSlots
};

struct Law {
  int n, l;
  double phi, bound;  // 0: sign(r) (Eq. 46); 0: no projection
  Gemv gemv;
  double* at[kSlots];
  double *r, *edot, *tau, *terms, *acc, *tau_ref;  // between the torque and the commit
};

// numpy's pairwise_sum (loops_utils.h.src) of n contiguous doubles.
double pairwise(const double* a, std::int64_t n) {
  if (n < 8) {
    double res = -0.0;
    for (std::int64_t i = 0; i < n; ++i) res += a[i];
    return res;
  }
  if (n <= 128) {
    double r[8];
    for (int j = 0; j < 8; ++j) r[j] = a[j];
    std::int64_t i = 8;
    for (; i < n - (n % 8); i += 8) {
      for (int j = 0; j < 8; ++j) r[j] += a[i + j];
    }
    double res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
    for (; i < n; ++i) res += a[i];
    return res;
  }
  std::int64_t n2 = n / 2;
  n2 -= n2 % 8;
  return pairwise(a, n2) + pairwise(a + n2, n - n2);
}

// np.add.reduce of a contiguous row: the identity 0 plus the pairwise sum.
double row_sum(const double* a, std::int64_t n) { return 0.0 + pairwise(a, n); }

// einsum("ij,ij->i") of one row (sum_of_products_contig_contig_outstride0_two, 2 lanes).
double einsum_dot(const double* a, const double* b, std::int64_t count) {
  double acc[2] = {0.0, 0.0};
  for (; count >= 8; count -= 8, a += 8, b += 8) {
    for (int lane = 0; lane < 2; ++lane) {
      double t = a[6 + lane] * b[6 + lane] + acc[lane];
      t = a[4 + lane] * b[4 + lane] + t;
      t = a[2 + lane] * b[2 + lane] + t;
      acc[lane] = a[lane] * b[lane] + t;
    }
  }
  for (; count > 0; count -= 2, a += 2, b += 2) {
    for (int lane = 0; lane < 2 && lane < count; ++lane) acc[lane] = a[lane] * b[lane] + acc[lane];
  }
  return 0.0 + (acc[0] + acc[1]);
}

// np.clip with array bounds (numpy's clip.cpp): Min(Max(x, low), high).
double clip_array(double x, double low, double high) {
  const double m = (std::isnan(x) || x > low) ? x : low;
  return (std::isnan(m) || m < high) ? m : high;
}

// np.clip with scalar bounds (numpy's vector loop: a tie keeps x, NaN kept).
double clip_scalar(double x, double low, double high) {
  const double m = low > x ? low : x;
  return high < m ? high : m;
}

double sign(double x) { return x > 0.0 ? 1.0 : (x < 0.0 ? -1.0 : (x == 0.0 ? 0.0 : x)); }

// OnlineGate.update after its dt > 0 test: the filters, the averages, one sweep, the gains.
void gate_update(Law& L, const double* qdot, double dt) {
  const int n = L.n, m = kTerms;
  double* prev = L.at[kPrev];  // rows: qdot, a, p_j; rows 1.. are the filter's input u
  double* f = L.at[kFiltered];  // [2][m + 1][n]
  const double* w_k = L.at[kWeights];
  const double* w_l = w_k + n;
  const double w = w_k[2 * n];
  double* u = prev + n;
  for (int i = 0; i < n; ++i) u[i] = (qdot[i] - prev[i]) / dt - u[i];
  double* f0 = f;
  double* f1 = f + (m + 1) * n;
  for (int row = 0; row <= m; ++row) {
    for (int i = 0; i < n; ++i) {
      const int k = row * n + i;
      f0[k] = f0[k] + w_k[i] * (u[k] - f0[k]);
    }
  }
  for (int row = 0; row <= m; ++row) {
    for (int i = 0; i < n; ++i) {
      const int k = row * n + i;
      f1[k] = f1[k] + w_l[i] * (f0[k] - f1[k]);
    }
  }
  const double* y = f1;
  const double* p = f1 + n;
  double* b = L.at[kGateB];
  double* gram = L.at[kGram];
  for (int k = 0; k < m * n; ++k) b[k] = b[k] + w * (y[k % n] * p[k] - b[k]);
  for (int j = 0; j < m; ++j) {
    for (int k = 0; k < m; ++k) {
      double* G = gram + (j * m + k) * n;
      for (int i = 0; i < n; ++i) G[i] = G[i] + w * (p[j * n + i] * p[k * n + i] - G[i]);
    }
  }
  double* evidence = L.at[kScalars];
  *evidence = *evidence + w * (1.0 - *evidence);
  double* g = L.at[kRaw];
  for (int k = 0; k < m; ++k) {  // OnlineGate._sweep
    for (int i = 0; i < n; ++i) {
      double e = 0.0;  // einsum("jn,jn->n", gram[:, k], g)
      for (int j = 0; j < m; ++j) e = gram[(j * m + k) * n + i] * g[j * n + i] + e;
      const double gkk = gram[(k * m + k) * n + i];
      const double rest = (b[k * n + i] - e) + gkk * g[k * n + i];
      const double power = (std::isnan(gkk) || gkk >= 1e-300) ? gkk : 1e-300;
      g[k * n + i] = clip_scalar(rest / power, 0.0, 1.0);
    }
  }
  double* gain = L.at[kGain];
  for (int k = 0; k < m * n; ++k) gain[k] = g[k] * *evidence;
}

// AdaptiveRobustController._hidden_term: h beta_hat (n) into tau for the flat input x_in,
// the hidden outputs g(A x + b) left in z and their products with beta_hat in hb.
void hidden_term(Law& L, const double* x_in, double* z, double* hb, double* tau) {
  const int n = L.n, l = L.l;
  const std::int64_t rows = static_cast<std::int64_t>(n) * l, cols = kInputs * n;
  L.gemv(kColMajor, kTrans, cols, rows, 1.0, L.at[kA], cols, x_in, 1, 0.0, z, 1);
  const double* bias = L.at[kB];
  for (std::int64_t k = 0; k < rows; ++k) z[k] += bias[k];
  for (std::int64_t k = 0; k < rows; ++k) z[k] = 1 / (1 + std::exp(-z[k]));
  const double* beta = L.at[kBeta];
  for (std::int64_t k = 0; k < rows; ++k) hb[k] = z[k] * beta[k];
  for (int i = 0; i < n; ++i) tau[i] = row_sum(hb + static_cast<std::int64_t>(i) * l, l);
}

// AdaptiveRobustController._keep_damping_errors (guard (g)): where r (tau - tau_ref) < 0, the
// term and the hidden outputs on the reference inputs (e, edot at 0 clipped into the box).
void keep_damping_errors(Law& L) {
  const int n = L.n, l = L.l;
  double* x_ref = L.at[kXRef];
  std::memcpy(x_ref, L.at[kXIn], sizeof(double) * kInputs * n);
  for (int k = 0; k < kInputs * n; ++k) {
    if (k % kInputs >= 3) x_ref[k] = clip_array(0.0, L.at[kInLow][k], L.at[kInHigh][k]);
  }
  hidden_term(L, x_ref, L.at[kZRef], L.at[kHbRef], L.tau_ref);
  double* z = L.at[kZ];
  for (int i = 0; i < n; ++i) {
    if (!(L.r[i] * (L.tau[i] - L.tau_ref[i]) >= 0.0)) {
      L.tau[i] = L.tau_ref[i];
      std::memcpy(z + static_cast<std::int64_t>(i) * l, L.at[kZRef] + static_cast<std::int64_t>(i) * l,
                  sizeof(double) * l);
    }
  }
}

// AdaptiveRobustController._elm_term: r, edot and the (guarded) h beta_hat into L.tau.
void elm_term(Law& L) {
  const int n = L.n, l = L.l;
  const double* in = L.at[kInput];
  const double *q = in, *qdot = in + n, *rq = in + 2 * n, *rqdot = in + 3 * n, *rqddot = in + 4 * n;
  double* x = L.at[kX];
  const double* lam = L.at[kLam];
  for (int i = 0; i < n; ++i) {
    double* xi = x + kInputs * i;
    xi[0] = rqddot[i];
    xi[1] = rqdot[i];
    xi[2] = rq[i];
    xi[3] = q[i] - rq[i];
    xi[4] = qdot[i] - rqdot[i];
    L.edot[i] = xi[4];
    L.r[i] = xi[4] + lam[i] * xi[3];
  }
  const double* x_in = x;
  const bool guarded = L.at[kInLow] != nullptr;
  if (guarded) {
    double* clipped = L.at[kXIn];
    for (int k = 0; k < kInputs * n; ++k) {
      clipped[k] = clip_array(x[k], L.at[kInLow][k], L.at[kInHigh][k]);
    }
    x_in = clipped;
  }
  hidden_term(L, x_in, L.at[kZ], L.at[kHb], L.tau);
  if (L.at[kZRef] != nullptr) keep_damping_errors(L);
  if (guarded) {
    for (int i = 0; i < n; ++i) {
      L.tau[i] = clip_array(L.tau[i], L.at[kTargetLow][i], L.at[kTargetHigh][i]);
      L.tau[i] *= L.at[kEnabled][i];
    }
  }
}

// AdaptiveRobustController._adapt and, with the gate, OnlineGate.record.
void commit(Law& L, double dt) {
  const int n = L.n, l = L.l;
  double* hb = L.at[kHb];
  const double* h = L.at[kZ];
  const double* mu_joint = L.at[kMuJoint];
  for (int i = 0; i < n; ++i) {
    const double c = mu_joint != nullptr ? (dt * mu_joint[i]) * L.r[i] : dt * L.r[i];
    for (int j = 0; j < l; ++j) hb[i * l + j] = h[i * l + j] * c;
  }
  const std::int64_t size = static_cast<std::int64_t>(n) * l;
  if (mu_joint == nullptr) {
    for (std::int64_t k = 0; k < size; ++k) hb[k] *= L.at[kMu][k];
  }
  if (L.at[kInLow] != nullptr) {
    for (int i = 0; i < n; ++i) for (int j = 0; j < l; ++j) hb[i * l + j] *= L.at[kEnabled][i];
  }
  const double* gain = L.at[kGain];
  if (gain != nullptr) {
    for (int i = 0; i < n; ++i) for (int j = 0; j < l; ++j) hb[i * l + j] *= gain[i];
  }
  double* beta = L.at[kBeta];
  for (std::int64_t k = 0; k < size; ++k) beta[k] += hb[k];
  if (L.bound > 0.0) {
    for (int i = 0; i < n; ++i) {
      double* row = beta + static_cast<std::int64_t>(i) * l;
      const double norm = std::sqrt(einsum_dot(row, row, l));
      if (norm > L.bound) {
        const double scale = L.bound / norm;
        for (int j = 0; j < l; ++j) row[j] *= scale;
      }
    }
  }
  if (gain != nullptr) {
    double* prev = L.at[kPrev];
    std::memcpy(prev, L.at[kInput] + n, sizeof(double) * n);  // qdot
    std::memcpy(prev + n, L.acc, sizeof(double) * n);
    std::memcpy(prev + 2 * n, L.terms, sizeof(double) * kTerms * n);
    L.at[kScalars][1] = dt;
  }
}

}  // namespace

#define ARNS_API __attribute__((visibility("default")))

extern "C" {

// A law of n joints and l hidden nodes over the arrays at `slots` (kSlots addresses, 0 for
// an absent part); phi: the boundary layer [rad/s] or 0 for sign(r); bound: beta_bound or 0.
ARNS_API void* arns_law_new(int n, int l, double phi, double bound, const std::int64_t* slots,
                            void* gemv) {
  Law* L = new Law();
  L->n = n;
  L->l = l;
  L->phi = phi;
  L->bound = bound;
  L->gemv = reinterpret_cast<Gemv>(gemv);
  for (int k = 0; k < kSlots; ++k) L->at[k] = reinterpret_cast<double*>(slots[k]);
  L->r = new double[7 * n];
  L->edot = L->r + n;
  L->tau = L->r + 2 * n;
  L->terms = L->r + 3 * n;  // 2 n
  L->acc = L->r + 5 * n;
  L->tau_ref = L->r + 6 * n;
  return L;
}

ARNS_API void arns_law_free(void* law) {
  Law* L = static_cast<Law*>(law);
  delete[] L->r;
  delete L;
}

ARNS_API int arns_law_slots() { return kSlots; }

// One call of AdaptiveRobustController.torque on the inputs in the kInput slot, control
// period dt [s]. out: [u or acc (n) | the applied ELM term g_0 h beta_hat (n)].
// actuate = 1: u = inertia_diag * acc (Eq. 47), its sum checked, then the adaptation and the
// gate's record (return 0), or nothing more if the torque is not finite (return 1).
// actuate = 0: out holds acc and nothing is committed until arns_law_commit (a subclass
// turns acc into a torque itself). Returns 2, having changed nothing, if the gate needs the
// weights of its previous period (the kWeights slot: a_K (n), a_Lambda (n), w, their dt).
ARNS_API int arns_law_torque(void* law, double dt, double* out, int actuate) {
  Law& L = *static_cast<Law*>(law);
  const int n = L.n;
  double* gain = L.at[kGain];
  if (gain != nullptr) {
    const double prev_dt = L.at[kScalars][1];
    if (prev_dt > 0.0) {
      if (prev_dt != L.at[kWeights][2 * n + 1]) return 2;
      gate_update(L, L.at[kInput] + n, prev_dt);
    }
  }
  elm_term(L);
  const double* in = L.at[kInput];
  const double *rqddot = in + 4 * n, *inertia = in + 5 * n;
  const double *K = L.at[kK], *lam = L.at[kLam], *E_max = L.at[kEmax];
  for (int i = 0; i < n; ++i) {
    const double s = L.phi > 0.0 ? clip_scalar(L.r[i] / L.phi, -1.0, 1.0) : sign(L.r[i]);
    double robust = E_max[i] * s;
    double tau = L.tau[i];
    if (gain != nullptr) {
      L.terms[i] = tau;
      L.terms[n + i] = robust;
      tau = gain[i] * tau;
      robust = gain[n + i] * robust;
    }
    L.acc[i] = (((rqddot[i] - lam[i] * L.edot[i]) - K[i] * L.r[i]) - tau) - robust;
    out[n + i] = tau;
  }
  if (actuate == 0) {
    std::memcpy(out, L.acc, sizeof(double) * n);
    return 0;
  }
  for (int i = 0; i < n; ++i) out[i] = inertia[i] * L.acc[i];
  if (!std::isfinite(row_sum(out, n))) return 1;
  commit(L, dt);
  return 0;
}

// The adaptation and the gate's record of the last arns_law_torque(actuate = 0).
ARNS_API void arns_law_commit(void* law, double dt) { commit(*static_cast<Law*>(law), dt); }

}  // extern "C"

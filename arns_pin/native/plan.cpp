// The planner's per-step algebra and the joint inertia diagonal, compiled (issue 13).
//
// Two kernels, each the same floating-point operations in the same order as its Python code:
//
//   arns_inertia_*: arns_pin.sim.closed_loop.joint_inertia_diagonal, M_ii of the free-floating
//     arm: pin.crba (the binding's: M zeroed, LOCAL convention; the upper triangle it reads is
//     crba's own), the closed-form inverse of data.Ycrb[1] (Pinocchio's inline code), numpy's
//     gemm of that C-ordered 6 x 6 with the C copy numpy makes of the strided M[:6, 6:], the
//     element-wise product and np.add.reduce(axis=0) over a C array (the rows added in order).
//
//   arns_rates_*: the common path of arns_pin.planning.base.rns_joint_rates (Eq. 19): the
//     damped pseudo-inverse (scipy's own LAPACK dgesdd, jobz 'S', with the lwork the f2py
//     wrapper computes), the products numpy computes with BLAS, with the arguments numpy's
//     cblas_matrixproduct passes (a strided operand is copied to C order first, so only an
//     F-contiguous one is column major; the caller says which), the null-space term, and
//     either bound_rates (Python's max() of the ratios, first of equals, NaN only if first) or
//     the within-bound test of far_from_limits_rates.
//
// numpy's ILP64 cblas_dgemm and cblas_dgemv and scipy's dgesdd are passed in by the loader
// (arns_pin/native/plan.py), so this file links to no BLAS. Built with -ffp-contract=off and
// no -ffast-math (no FMA contraction, no reassociation). C ABI only, loaded through ctypes.

#include <cmath>
#include <cstdint>
#include <cstring>
#include <exception>
#include <string>
#include <vector>

#include "pinocchio/algorithm/centroidal.hpp"
#include "pinocchio/algorithm/crba.hpp"
#include "pinocchio/algorithm/frames.hpp"
#include "pinocchio/algorithm/regressor.hpp"
#include "pinocchio/multibody.hpp"
#include "pinocchio/spatial.hpp"

namespace {

using Model = pinocchio::Model;
using Data = pinocchio::Data;
using RowMatrix6 = Eigen::Matrix<double, 6, 6, Eigen::RowMajor>;

using Gemv = void (*)(int, int, std::int64_t, std::int64_t, double, const double*,
                      std::int64_t, const double*, std::int64_t, double, double*, std::int64_t);
using Gemm = void (*)(int, int, int, std::int64_t, std::int64_t, std::int64_t, double,
                      const double*, std::int64_t, const double*, std::int64_t, double, double*,
                      std::int64_t);
// LAPACK dgesv as scipy.linalg.cython_lapack exports it (32-bit integers).
using Gesv = void (*)(int*, int*, double*, int*, int*, double*, int*, int*);
// LAPACK dgesdd as scipy.linalg.cython_lapack exports it (32-bit integers).
using Gesdd = void (*)(char*, int*, int*, double*, int*, double*, double*, int*, double*, int*,
                       double*, int*, int*, int*);

constexpr int kRowMajor = 101;
constexpr int kColMajor = 102;
constexpr int kNoTrans = 111;
constexpr int kTrans = 112;

struct Inertia {
  Model model;
  Data data;
  Gemm gemm;
  int n;
  std::vector<double> m_bm, x;
  Inertia(const Model& m, Gemm g) : model(m), data(m), gemm(g), n(m.nv - 6) {
    m_bm.resize(static_cast<std::size_t>(6 * n));
    x.resize(static_cast<std::size_t>(6 * n));
  }
};

// The flags of arns_rates_run.
constexpr int kFeedback = 1;   // omega_des is not ZERO_RATE: subtract H_w omega_des
constexpr int kHwCol = 2;      // H_w is F-contiguous (numpy: column-major gemv)
constexpr int kHwphiCol = 4;   // H_wphi is F-contiguous
constexpr int kLimits = 8;     // the within-bound test of far_from_limits_rates

struct Rates {
  int n, k, lwork;
  Gemm gemm;
  Gemv gemv;
  Gesdd gesdd;
  std::vector<double> in;  // the inputs, written by Python (see arns_rates_inputs)
  std::vector<double> a, s, u, vt, w, pinv, work;
  std::vector<int> iwork;
  Rates(int n_joints, Gemm g, Gemv v, Gesdd d)
      : n(n_joints), k(n_joints < 3 ? n_joints : 3), gemm(g), gemv(v), gesdd(d) {
    // f2py's default for compute_uv = 1: max(4 minmn^2 + max(m, n) + 9 minmn, 1).
    lwork = 4 * k * k + (n > 3 ? n : 3) + 9 * k;
    in.resize(static_cast<std::size_t>(18 + 6 * n + 3 + n + 3 + n));
    a.resize(static_cast<std::size_t>(3 * n));
    s.resize(static_cast<std::size_t>(k));
    u.resize(static_cast<std::size_t>(3 * k));
    vt.resize(static_cast<std::size_t>(k * n));
    w.resize(static_cast<std::size_t>(n * k));
    pinv.resize(static_cast<std::size_t>(3 * n));
    work.resize(static_cast<std::size_t>(lwork));
    iwork.resize(static_cast<std::size_t>(8 * k));
  }
  // Views of `in`, in this order.
  double* hw_c() { return in.data(); }
  double* hw_f() { return in.data() + 9; }
  double* hwphi_c() { return in.data() + 18; }
  double* hwphi_f() { return in.data() + 18 + 3 * n; }
  double* lg() { return in.data() + 18 + 6 * n; }
  double* xi() { return lg() + 3; }
  double* omega() { return xi() + n; }
  double* bound() { return omega() + 3; }
};

// numpy's gemv of a (rows x cols) matrix by a contiguous vector (cblas_matrixproduct).
void product(const Rates& r, bool column_major, int rows, int cols, const double* A,
             const double* x, double* y) {
  if (column_major) {
    r.gemv(kColMajor, kNoTrans, rows, cols, 1.0, A, rows > 1 ? rows : 1, x, 1, 0.0, y, 1);
  } else {
    r.gemv(kRowMajor, kNoTrans, rows, cols, 1.0, A, cols > 1 ? cols : 1, x, 1, 0.0, y, 1);
  }
}

// damped_pinv: dgesdd(A, 1, 0), inv = s / maximum(s, eps)**2, (Vt.T * inv).dot(U.T).
int damped_pinv(Rates& r, const double* hwphi_c, double eps) {
  const int n = r.n, k = r.k;
  for (int i = 0; i < 3; ++i) {  // f2py's Fortran-ordered copy of A
    for (int j = 0; j < n; ++j) r.a[static_cast<std::size_t>(i + 3 * j)] = hwphi_c[i * n + j];
  }
  char jobz = 'S';
  int m = 3, cols = n, lda = 3, ldu = 3, ldvt = k, lwork = r.lwork, info = 0;
  r.gesdd(&jobz, &m, &cols, r.a.data(), &lda, r.s.data(), r.u.data(), &ldu, r.vt.data(),
          &ldvt, r.work.data(), &lwork, r.iwork.data(), &info);
  if (info != 0) return info;
  double inv[3];
  for (int j = 0; j < k; ++j) {
    const double s = r.s[static_cast<std::size_t>(j)];
    const double big = (s >= eps || std::isnan(s)) ? s : eps;  // np.maximum
    inv[j] = s / (big * big);                                  // ** 2 is np.square
  }
  // Vt (k x n, Fortran) read as Vt.T (n x k, C): the same buffer.
  for (int i = 0; i < n; ++i) {
    for (int j = 0; j < k; ++j) {
      const std::size_t at = static_cast<std::size_t>(i * k + j);
      r.w[at] = r.vt[at] * inv[j];
    }
  }
  // W (n x k, C) . U.T (k x 3, C: U's Fortran buffer), row major, both untransposed.
  r.gemm(kRowMajor, kNoTrans, kNoTrans, n, 3, k, 1.0, r.w.data(), k > 1 ? k : 1, r.u.data(),
         3, 0.0, r.pinv.data(), 3);
  return 0;
}

// bound_rates: max(abs(a) / b) as Python's max() over floats; 2 if a bound is zero (Python
// raises ZeroDivisionError: the caller runs the Python code, which raises it).
int bound_rates(const double* bound, double* qdot, int n) {
  double ratio = 0.0;
  for (int i = 0; i < n; ++i) {
    if (bound[i] == 0.0) return 2;
    const double value = std::fabs(qdot[i]) / bound[i];
    if (i == 0 || value > ratio) ratio = value;
  }
  if (ratio <= 1.0) return 0;
  for (int i = 0; i < n; ++i) qdot[i] = qdot[i] / ratio;
  return 0;
}

// out (3 n) = particular, homogeneous, qdot. Returns 0 done (qdot is the command), 1 with
// kLimits: a rate breaks the bound (the caller continues from p and h), 2 a zero bound,
// 3 dgesdd failed (*info says how).
int run_rates(Rates& r, int flags, double eps, double* out, int* info) {
  const int n = r.n;
  const double* hwphi = (flags & kHwphiCol) ? r.hwphi_f() : r.hwphi_c();
  *info = damped_pinv(r, r.hwphi_c(), eps);
  if (*info != 0) return 3;
  double target[3];
  const double* lg = r.lg();
  if (flags & kFeedback) {
    double hw_omega[3];
    product(r, flags & kHwCol, 3, 3, (flags & kHwCol) ? r.hw_f() : r.hw_c(), r.omega(),
            hw_omega);
    for (int i = 0; i < 3; ++i) target[i] = lg[i] - hw_omega[i];
  } else {
    for (int i = 0; i < 3; ++i) target[i] = lg[i];
  }
  double* particular = out;
  double* homogeneous = out + n;
  double* qdot = out + 2 * n;
  product(r, false, n, 3, r.pinv.data(), target, particular);
  double h_xi[3];
  product(r, flags & kHwphiCol, 3, n, hwphi, r.xi(), h_xi);
  product(r, false, n, 3, r.pinv.data(), h_xi, homogeneous);
  const double* xi = r.xi();
  for (int i = 0; i < n; ++i) homogeneous[i] = xi[i] - homogeneous[i];
  for (int i = 0; i < n; ++i) qdot[i] = particular[i] + homogeneous[i];
  const double* bound = r.bound();
  if (flags & kLimits) {
    for (int i = 0; i < n; ++i) {
      if (!(std::fabs(qdot[i]) <= bound[i])) return 1;  // NaN fails, as numpy's <=
    }
    return 0;
  }
  return bound_rates(bound, qdot, n);
}

// AttitudeARNSPlanner.plan between estimator updates (arns_pin/planning/arns.py): the nominal
// A_g, attitude_map's dgesv, estimate, then rns_joint_rates on that coupling.
struct Attitude {
  Model model;
  Data data;
  Gesv gesv;
  Rates rates;
  int n, nv;
  // q (nq), ratio (n), omega_scale (1), the measured qdot (n): written by Python
  std::vector<double> in;
  std::vector<double> lu, x, a_hat, h_w, hwphi_c, weighted;
  Attitude(const Model& m, Gemm g, Gemv v, Gesdd d, Gesv s)
      : model(m), data(m), gesv(s), rates(m.nv - 6, g, v, d), n(m.nv - 6), nv(m.nv) {
    in.resize(static_cast<std::size_t>(m.nq + 2 * n + 1));
    lu.resize(9);
    x.resize(static_cast<std::size_t>(3 * n));
    a_hat.resize(static_cast<std::size_t>(3 * n));
    h_w.resize(9);
    hwphi_c.resize(static_cast<std::size_t>(3 * n));
    weighted.resize(static_cast<std::size_t>(n));
  }
};

// AttitudeARNSPlanner._prior_rate on the nominal A_g (C order, 6 x nv) of this step, from the
// a-priori theta (1 + n, 3): momentum_base_rate(H_w, H_wphi, 0, qdot) (numpy's gemv of the C
// copy of the strided H_wphi, 0 - that, scipy's dgesv of f2py's Fortran copy of H_w, one right
// side), + theta_A.dot(ratio * qdot) (theta_A = theta[1:].T, F-contiguous: a column-major
// gemv), + omega_scale * theta_b, added left to right. Returns dgesv's info (then NaN).
int prior_rate(Attitude& p, const double* ag, const double* theta, const double* ratio,
               double omega_scale, const double* qdot, double* out) {
  const int n = p.n, nv = p.nv;
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < n; ++j) p.hwphi_c[static_cast<std::size_t>(i * n + j)] = ag[(3 + i) * nv + 6 + j];
    for (int j = 0; j < 3; ++j) p.lu[static_cast<std::size_t>(i + 3 * j)] = ag[(3 + i) * nv + 3 + j];
  }
  double rhs[3], moment[3];
  product(p.rates, false, 3, n, p.hwphi_c.data(), qdot, moment);
  for (int i = 0; i < 3; ++i) rhs[i] = 0.0 - moment[i];
  int three = 3, one = 1, lda = 3, ldb = 3, pivots[3], info = 0;
  p.gesv(&three, &one, p.lu.data(), &lda, pivots, rhs, &ldb, &info);
  if (info != 0) {
    for (int i = 0; i < 3; ++i) out[i] = std::nan("");
    return info;
  }
  for (int j = 0; j < n; ++j) p.weighted[static_cast<std::size_t>(j)] = ratio[j] * qdot[j];
  double estimated[3];
  product(p.rates, true, 3, n, theta + 3, p.weighted.data(), estimated);
  for (int i = 0; i < 3; ++i) out[i] = rhs[i] + estimated[i] + omega_scale * theta[i];
  return 0;
}

// InertialARNSPlanner.plan between estimator updates once its ramp is done (planning/
// inertial.py): Pinocchio's A_g on the estimated model, L_g = H_w omega_b + H_wphi qdot with
// matmul's gemv, then rns_joint_rates on that coupling.
struct Measured {
  Model model;
  Data data;
  Rates rates;
  int n, nv;
  std::vector<double> in;  // q (nq), v (nv): written by Python
  Measured(const Model& m, Gemm g, Gemv v, Gesdd d)
      : model(m), data(m), rates(m.nv - 6, g, v, d), n(m.nv - 6), nv(m.nv) {
    in.resize(static_cast<std::size_t>(m.nq + m.nv));
  }
};

thread_local std::string last_error;

}  // namespace

bool arns_load_model(const std::string& text, pinocchio::Model& model, std::string& error);

#define ARNS_API __attribute__((visibility("default")))

extern "C" {

ARNS_API const char* arns_plan_error() { return last_error.c_str(); }

// --- joint inertia diagonal ------------------------------------------------------------------

ARNS_API void* arns_inertia_new(const char* text, std::int64_t length, void* gemm) {
  try {
    Model model;
    if (!arns_load_model(std::string(text, static_cast<std::size_t>(length)), model,
                         last_error)) {
      return nullptr;
    }
    if (model.nv < 8) {
      last_error = "the compiled M_ii needs at least two joints";
      return nullptr;
    }
    return new Inertia(model, reinterpret_cast<Gemm>(gemm));
  } catch (const std::exception& failure) {
    last_error = failure.what();
    return nullptr;
  }
}

ARNS_API void arns_inertia_free(void* handle) { delete static_cast<Inertia*>(handle); }

ARNS_API int arns_inertia_nq(void* handle) { return static_cast<Inertia*>(handle)->model.nq; }

// out (n) = diag(M)[6:] - add.reduce(M_bm * (Ycrb[1]^-1 M_bm), axis=0) at q (nq).
ARNS_API void arns_inertia_diag(void* handle, const double* q, double* out) {
  Inertia& p = *static_cast<Inertia*>(handle);
  const int n = p.n;
  p.data.M.fill(0.0);
  pinocchio::crba(p.model, p.data, Eigen::Map<const Eigen::VectorXd>(q, p.model.nq),
                  pinocchio::Convention::LOCAL);
  const RowMatrix6 y_inv = p.data.Ycrb[1].inverse();  // numpy holds it C-ordered
  for (int i = 0; i < 6; ++i) {  // the C copy numpy's matmul makes of M[:6, 6:]
    for (int j = 0; j < n; ++j) p.m_bm[static_cast<std::size_t>(i * n + j)] = p.data.M(i, 6 + j);
  }
  p.gemm(kRowMajor, kNoTrans, kNoTrans, 6, n, 6, 1.0, y_inv.data(), 6, p.m_bm.data(), n, 0.0,
         p.x.data(), n);
  for (int j = 0; j < n; ++j) {
    double sum = p.m_bm[static_cast<std::size_t>(j)] * p.x[static_cast<std::size_t>(j)];
    for (int i = 1; i < 6; ++i) {
      const std::size_t at = static_cast<std::size_t>(i * n + j);
      sum += p.m_bm[at] * p.x[at];
    }
    out[j] = p.data.M(6 + j, 6 + j) - sum;
  }
}

// --- rns_joint_rates ---------------------------------------------------------------------------

ARNS_API void* arns_rates_new(int n, void* gemm, void* gemv, void* gesdd) {
  if (n < 2) return nullptr;
  return new Rates(n, reinterpret_cast<Gemm>(gemm), reinterpret_cast<Gemv>(gemv),
                   reinterpret_cast<Gesdd>(gesdd));
}

ARNS_API void arns_rates_free(void* handle) { delete static_cast<Rates*>(handle); }

// The input block Python writes: H_w (3 x 3, C), H_w (F), H_wphi (3 x n, C), H_wphi (F),
// L_g (3), xi_dot (n), omega_des (3), the rate bound (n).
ARNS_API double* arns_rates_inputs(void* handle) { return static_cast<Rates*>(handle)->in.data(); }

ARNS_API int arns_rates_size(void* handle) {
  return static_cast<int>(static_cast<Rates*>(handle)->in.size());
}

ARNS_API int arns_rates_run(void* handle, int flags, double eps, double* out, int* info) {
  return run_rates(*static_cast<Rates*>(handle), flags, eps, out, info);
}

// --- AttitudeARNSPlanner.plan between updates ------------------------------------------------

ARNS_API void* arns_attitude_new(const char* text, std::int64_t length, void* gemm, void* gemv,
                                 void* gesdd, void* gesv) {
  try {
    Model model;
    if (!arns_load_model(std::string(text, static_cast<std::size_t>(length)), model,
                         last_error)) {
      return nullptr;
    }
    if (model.nv < 8) {
      last_error = "the compiled plan needs at least two joints";
      return nullptr;
    }
    return new Attitude(model, reinterpret_cast<Gemm>(gemm), reinterpret_cast<Gemv>(gemv),
                        reinterpret_cast<Gesdd>(gesdd), reinterpret_cast<Gesv>(gesv));
  } catch (const std::exception& failure) {
    last_error = failure.what();
    return nullptr;
  }
}

ARNS_API void arns_attitude_free(void* handle) { delete static_cast<Attitude*>(handle); }

// Its input block (q, ratio, omega_scale) and that of its rates kernel (xi_dot, omega_des and
// the bound are read from there; H_w, H_wphi and L_g are written here).
ARNS_API double* arns_attitude_inputs(void* handle) {
  return static_cast<Attitude*>(handle)->in.data();
}

ARNS_API double* arns_attitude_rates_inputs(void* handle) {
  return static_cast<Attitude*>(handle)->rates.in.data();
}

// out = A_g (6 nv, C order), H_wphi_hat (3 n, C), L_g_hat (3), then rns's p, h, qdot (n each),
// then the a-priori believed base rate (3, prior_rate), from theta (1 + n, 3), C order. Returns
// run_rates's code, or 4 if H_w is singular (dgesv).
ARNS_API int arns_attitude_run(void* handle, const double* theta, int flags, double eps,
                               double* out, int* info) {
  Attitude& p = *static_cast<Attitude*>(handle);
  const int n = p.n, nv = p.nv;
  const double* q = p.in.data();
  const double* ratio = q + p.model.nq;
  const double omega_scale = ratio[n];
  const auto& Ag = pinocchio::computeCentroidalMap(
      p.model, p.data, Eigen::Map<const Eigen::VectorXd>(q, p.model.nq));
  double* ag = out;
  Eigen::Map<Eigen::Matrix<double, 6, Eigen::Dynamic, Eigen::RowMajor>>(ag, 6, nv) = Ag;
  // attitude_map: dgesv on f2py's Fortran copies of H_w and H_wphi; A_nom = -X.
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) p.lu[static_cast<std::size_t>(i + 3 * j)] = ag[(3 + i) * nv + 3 + j];
    for (int j = 0; j < n; ++j) p.x[static_cast<std::size_t>(i + 3 * j)] = ag[(3 + i) * nv + 6 + j];
  }
  int three = 3, nrhs = n, lda = 3, ldb = 3, pivots[3];
  *info = 0;
  p.gesv(&three, &nrhs, p.lu.data(), &lda, pivots, p.x.data(), &ldb, info);
  if (*info != 0) return 4;
  prior_rate(p, ag, theta, ratio, omega_scale, ratio + n + 1, out + 6 * nv + 6 * n + 3);
  // estimate: A = A_nom + ratio * theta_A (both Fortran-ordered 3 x n, theta_A = theta[1:].T).
  for (int j = 0; j < n; ++j) {
    for (int i = 0; i < 3; ++i) {
      const std::size_t at = static_cast<std::size_t>(i + 3 * j);
      p.a_hat[at] = -p.x[at] + ratio[j] * theta[(1 + j) * 3 + i];
    }
  }
  double* h_wphi = out + 6 * nv;
  double* l_g = h_wphi + 3 * n;
  for (int i = 0; i < 3; ++i) {  // -nominal.H_w, C order
    for (int j = 0; j < 3; ++j) p.h_w[static_cast<std::size_t>(3 * i + j)] = -ag[(3 + i) * nv + 3 + j];
  }
  // (-H_w).dot(A): A is F-contiguous, so numpy's gemm transposes it.
  p.rates.gemm(kRowMajor, kNoTrans, kTrans, 3, n, 3, 1.0, p.h_w.data(), 3, p.a_hat.data(), 3,
               0.0, h_wphi, n);
  double b[3], h_w[9];
  for (int i = 0; i < 3; ++i) b[i] = omega_scale * theta[i];
  for (int i = 0; i < 3; ++i) {  // the C copy numpy's dot makes of the strided H_w
    for (int j = 0; j < 3; ++j) h_w[3 * i + j] = ag[(3 + i) * nv + 3 + j];
  }
  p.rates.gemv(kRowMajor, kNoTrans, 3, 3, 1.0, h_w, 3, b, 1, 0.0, l_g, 1);
  // rns_joint_rates on Coupling(H_w, H_wphi_hat), L_g_hat: H_w strided (a C copy, row major),
  // H_wphi_hat C-contiguous.
  std::memcpy(p.rates.hw_c(), h_w, sizeof(h_w));
  std::memcpy(p.rates.hwphi_c(), h_wphi, sizeof(double) * static_cast<std::size_t>(3 * n));
  std::memcpy(p.rates.lg(), l_g, sizeof(double) * 3);
  return run_rates(p.rates, flags & (kFeedback | kLimits), eps, l_g + 3, info);
}
// --- InertialARNSPlanner.plan after its ramp -----------------------------------------------

ARNS_API void* arns_measured_new(const char* text, std::int64_t length, void* gemm, void* gemv,
                                 void* gesdd) {
  try {
    Model model;
    if (!arns_load_model(std::string(text, static_cast<std::size_t>(length)), model,
                         last_error)) {
      return nullptr;
    }
    if (model.nv < 8) {
      last_error = "the compiled plan needs at least two joints";
      return nullptr;
    }
    return new Measured(model, reinterpret_cast<Gemm>(gemm), reinterpret_cast<Gemv>(gemv),
                        reinterpret_cast<Gesdd>(gesdd));
  } catch (const std::exception& failure) {
    last_error = failure.what();
    return nullptr;
  }
}

ARNS_API void arns_measured_free(void* handle) { delete static_cast<Measured*>(handle); }

ARNS_API double* arns_measured_inputs(void* handle) {
  return static_cast<Measured*>(handle)->in.data();
}

ARNS_API double* arns_measured_rates_inputs(void* handle) {
  return static_cast<Measured*>(handle)->rates.in.data();
}

// The body of joint `joint` (the estimated model's grasp body, after an estimator update):
// mass [kg], lever (3) [m], rotational inertia (3 x 3, row major) [kg m^2] about the CoM.
ARNS_API void arns_measured_set_inertia(void* handle, int joint, double mass,
                                        const double* lever, const double* inertia) {
  Measured& p = *static_cast<Measured*>(handle);
  const Eigen::Matrix3d I = Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(inertia);
  p.model.inertias[static_cast<std::size_t>(joint)] =
      pinocchio::Inertia(mass, Eigen::Map<const Eigen::Vector3d>(lever), pinocchio::Symmetric3(I));
}

// out = A_g (6 nv, C order), L_g (3), then rns's p, h, qdot (n each). Returns run_rates's code.
ARNS_API int arns_measured_run(void* handle, int flags, double eps, double* out, int* info) {
  Measured& p = *static_cast<Measured*>(handle);
  const int n = p.n, nv = p.nv;
  const double* q = p.in.data();
  const double* v = q + p.model.nq;
  const auto& Ag = pinocchio::computeCentroidalMap(
      p.model, p.data, Eigen::Map<const Eigen::VectorXd>(q, p.model.nq));
  double* ag = out;
  Eigen::Map<Eigen::Matrix<double, 6, Eigen::Dynamic, Eigen::RowMajor>>(ag, 6, nv) = Ag;
  // coupling.H_w @ v[3:6] + coupling.H_wphi @ v[6:]: matmul's gemv on the strided views
  // (column major, transposed, lda = nv).
  double* l_g = out + 6 * nv;
  double base[3], arm[3];
  p.rates.gemv(kColMajor, kTrans, 3, 3, 1.0, ag + 3 * nv + 3, nv, v + 3, 1, 0.0, base, 1);
  p.rates.gemv(kColMajor, kTrans, n, 3, 1.0, ag + 3 * nv + 6, nv, v + 6, 1, 0.0, arm, 1);
  for (int i = 0; i < 3; ++i) l_g[i] = base[i] + arm[i];
  // rns_joint_rates on the strided views: numpy's dot copies them to C order (row major).
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) p.rates.hw_c()[3 * i + j] = ag[(3 + i) * nv + 3 + j];
    for (int j = 0; j < n; ++j) p.rates.hwphi_c()[i * n + j] = ag[(3 + i) * nv + 6 + j];
  }
  std::memcpy(p.rates.lg(), l_g, sizeof(double) * 3);
  return run_rates(p.rates, flags & (kFeedback | kLimits), eps, l_g + 3, info);
}

}  // extern "C"

// --- StackedRLS.update and project_physical (the inertial estimator) -------------------------
//
// arns_pin/estimation/stacked_rls.py's StackedRLS.update and arns_pin/planning/inertial.py's
// project_physical, each numpy's operations in numpy's order: the products are matmul's
// (matmul.c.src: cblas_dgemm, RowMajor, a strided operand transposed, lda its long stride;
// matrix @ vector as cblas_dgemv ColMajor/RowMajor Trans), np.linalg.solve and np.linalg.eigh
// are _umath_linalg's (numpy's own ILP64 LAPACK dgesv, and dsyevd with jobz 'V', uplo 'L' and
// the workspace its query returns, on the Fortran copies numpy makes), sums are np.add.reduce's
// pairwise sum (eight accumulators up to 128 elements).

namespace {

// LAPACK of numpy's bundled OpenBLAS (scipy_openblas64: 64-bit integers).
using GesvI64 = void (*)(std::int64_t*, std::int64_t*, double*, std::int64_t*, std::int64_t*,
                         double*, std::int64_t*, std::int64_t*);
using Dot = double (*)(std::int64_t, const double*, std::int64_t, const double*, std::int64_t);
using SyevdI64 = void (*)(char*, char*, std::int64_t*, double*, std::int64_t*, double*,
                          double*, std::int64_t*, std::int64_t*, std::int64_t*, std::int64_t*);

// numpy's DOUBLE_pairwise_sum of n values `stride` apart.
double pairwise_sum(const double* a, std::int64_t n, std::int64_t stride) {
  if (n < 8) {
    double res = 0.0;
    for (std::int64_t i = 0; i < n; ++i) res += a[i * stride];
    return res;
  }
  if (n <= 128) {
    double r[8];
    for (int j = 0; j < 8; ++j) r[j] = a[j * stride];
    std::int64_t i = 8;
    for (; i < n - (n % 8); i += 8) {
      for (int j = 0; j < 8; ++j) r[j] += a[(i + j) * stride];
    }
    double res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
    for (; i < n; ++i) res += a[i * stride];
    return res;
  }
  std::int64_t n2 = n / 2;
  n2 -= n2 % 8;
  return pairwise_sum(a, n2, stride) + pairwise_sum(a + n2 * stride, n - n2, stride);
}

// np.add.reduce of a float64 array: the identity 0.0 plus the pairwise sum.
double numpy_sum(const double* a, std::int64_t n, std::int64_t stride) {
  return 0.0 + pairwise_sum(a, n, stride);
}

struct Rls {
  int m, p;
  Gemm gemm;
  Gemv gemv;
  GesvI64 gesv;
  std::vector<double> in;  // Phi (m p, C), y (m): written by Python
  std::vector<double> pphit, s, a, b, x, kp, tmp;
  std::vector<std::int64_t> ipiv;
  Rls(int rows, int params, Gemm g, Gemv v, GesvI64 s_)
      : m(rows), p(params), gemm(g), gemv(v), gesv(s_) {
    const auto mp = static_cast<std::size_t>(m * p);
    in.resize(mp + static_cast<std::size_t>(m));
    pphit.resize(mp);
    s.resize(static_cast<std::size_t>(m * m));
    a.resize(static_cast<std::size_t>(m * m));
    b.resize(mp);
    x.resize(mp);
    kp.resize(static_cast<std::size_t>(p * p));
    tmp.resize(static_cast<std::size_t>(p > m ? p : m));
    ipiv.resize(static_cast<std::size_t>(m));
  }
};

// K = solve(S, PPhiT.T).T: dgesv on the Fortran copy of S, B = PPhiT.T (whose Fortran buffer
// is PPhiT's C buffer); x = numpy's C-ordered result X (m x p), K = X.T. False if singular.
bool rls_gain(Rls& r) {
  const int m = r.m, p = r.p;
  for (int i = 0; i < m; ++i) {
    for (int j = 0; j < m; ++j) r.a[static_cast<std::size_t>(i + m * j)] = r.s[static_cast<std::size_t>(i * m + j)];
  }
  std::vector<double>& b = r.b;
  std::memcpy(b.data(), r.pphit.data(), sizeof(double) * static_cast<std::size_t>(m * p));
  std::int64_t n = m, nrhs = p, lda = m, ldb = m, info = 0;
  r.gesv(&n, &nrhs, r.a.data(), &lda, r.ipiv.data(), b.data(), &ldb, &info);
  if (info != 0) return false;
  for (int i = 0; i < m; ++i) {
    for (int j = 0; j < p; ++j) r.x[static_cast<std::size_t>(i * p + j)] = b[static_cast<std::size_t>(i + m * j)];
  }
  return true;
}

// P_out = sym((P - K PPhiT^T) / lam), the trace bounded by trace_max.
void rls_covariance(Rls& r, const double* P, double* P_out, double lam, double trace_max) {
  const int m = r.m, p = r.p;
  // K @ PPhiT.T: both F-contiguous views, so both transposed (lda p, ldb m).
  r.gemm(kRowMajor, kTrans, kTrans, p, p, m, 1.0, r.x.data(), p, r.pphit.data(), m, 0.0,
         r.kp.data(), p);
  const std::size_t pp = static_cast<std::size_t>(p * p);
  for (std::size_t i = 0; i < pp; ++i) r.kp[i] = P[i] - r.kp[i];
  if (lam != 1.0) {
    for (std::size_t i = 0; i < pp; ++i) r.kp[i] /= lam;
  }
  for (int i = 0; i < p; ++i) {
    for (int j = 0; j < p; ++j) {
      P_out[i * p + j] = 0.5 * (r.kp[static_cast<std::size_t>(i * p + j)] +
                                r.kp[static_cast<std::size_t>(j * p + i)]);
    }
  }
  const double trace = numpy_sum(P_out, p, p + 1);
  if (trace > trace_max) {
    const double scale = trace_max / trace;
    for (std::size_t i = 0; i < pp; ++i) P_out[i] *= scale;
  }
}

// One StackedRLS.update: theta (p) in place, P (p x p, C) read, out = P_out (p x p), error (m).
// Returns 0 done, 1 non-finite Phi or y, 2 a singular S (nothing written: the caller runs the
// Python code, which raises).
int rls_step(Rls& r, double* theta, const double* P, double* out, double lam,
             double trace_max) {
  const int m = r.m, p = r.p;
  const double* phi = r.in.data();
  const double* y = phi + m * p;
  if (!std::isfinite(numpy_sum(phi, m * p, 1) + numpy_sum(y, m, 1))) return 1;
  // P @ Phi.T: P C (no transpose, lda p), Phi.T a strided view (transposed, ldb p).
  r.gemm(kRowMajor, kNoTrans, kTrans, p, m, p, 1.0, P, p, phi, p, 0.0, r.pphit.data(), m);
  r.gemm(kRowMajor, kNoTrans, kNoTrans, m, m, p, 1.0, phi, p, r.pphit.data(), m, 0.0,
         r.s.data(), m);
  for (int i = 0; i < m; ++i) r.s[static_cast<std::size_t>(i * m + i)] += lam;
  if (!rls_gain(r)) return 2;
  double* P_out = out;
  double* error = out + p * p;
  double* tmp = r.tmp.data();
  // Phi @ theta: Phi C, so matmul's gemv is column major, transposed (lda p).
  r.gemv(kColMajor, kTrans, p, m, 1.0, phi, p, theta, 1, 0.0, tmp, 1);
  for (int i = 0; i < m; ++i) error[i] = y[i] - tmp[i];
  // K @ error: K = X.T is F-contiguous, so row major, transposed, on X (lda p).
  r.gemv(kRowMajor, kTrans, m, p, 1.0, r.x.data(), p, error, 1, 0.0, tmp, 1);
  for (int j = 0; j < p; ++j) theta[j] += tmp[j];
  rls_covariance(r, P, P_out, lam, trace_max);
  return 0;
}

// InertialARNSPlanner.update_estimate's regression (planning/inertial.py): y = h_O,nom / scale
// (_nominal_momentum_origin: computeCentroidalMomentum, h[3:6] += skew(c) @ h[:3] with
// matmul's gemv) and Phi = [I_6, -X_g^* Y(V_g)] * column_scales (_payload_regressor:
// updateFramePlacement, getFrameVelocity LOCAL, bodyRegressor, toDualActionMatrix, matmul's
// gemm on the C-ordered arrays eigenpy returns), then rls_step.
struct Regression {
  Model model;
  Data data;
  pinocchio::FrameIndex frame;
  Rls rls;
  Dot dot;
  std::vector<double> in;  // q (nq), v (nv), momentum scale (1), column scales (16)
  Regression(const Model& m, std::size_t f, Gemm g, Gemv v, GesvI64 s, Dot d)
      : model(m), data(m), frame(f), rls(6, 16, g, v, s), dot(d) {
    in.resize(static_cast<std::size_t>(m.nq + m.nv + 1 + 16));
  }
};

void regression(Regression& p) {
  const double* q = p.in.data();
  const double* v = q + p.model.nq;
  const double scale = v[p.model.nv];
  const double* columns = v + p.model.nv + 1;
  const auto& hg = pinocchio::computeCentroidalMomentum(
      p.model, p.data, Eigen::Map<const Eigen::VectorXd>(q, p.model.nq),
      Eigen::Map<const Eigen::VectorXd>(v, p.model.nv));
  double h[6], skew[9], cross[3];
  for (int i = 0; i < 3; ++i) {
    h[i] = hg.linear()[i];
    h[3 + i] = hg.angular()[i];
  }
  const Eigen::Matrix3d c_skew = pinocchio::skew(p.data.com[0]);
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) skew[3 * i + j] = c_skew(i, j);
  }
  p.rls.gemv(kColMajor, kTrans, 3, 3, 1.0, skew, 3, h, 1, 0.0, cross, 1);
  for (int i = 0; i < 3; ++i) h[3 + i] += cross[i];
  pinocchio::updateFramePlacement(p.model, p.data, p.frame);
  const pinocchio::Motion V_g =
      pinocchio::getFrameVelocity(p.model, p.data, p.frame, pinocchio::LOCAL);
  const Eigen::Matrix<double, 6, 10> Y = pinocchio::bodyRegressor(pinocchio::Motion::Zero(), V_g);
  const Eigen::Matrix<double, 6, 6> X = p.data.oMf[p.frame].toDualActionMatrix();
  double x_c[36], y_c[60], xy[60];
  for (int i = 0; i < 6; ++i) {
    for (int j = 0; j < 6; ++j) x_c[6 * i + j] = X(i, j);
    for (int j = 0; j < 10; ++j) y_c[10 * i + j] = Y(i, j);
  }
  p.rls.gemm(kRowMajor, kNoTrans, kNoTrans, 6, 10, 6, 1.0, x_c, 6, y_c, 10, 0.0, xy, 10);
  double* phi = p.rls.in.data();
  double* y = phi + 6 * 16;
  for (int i = 0; i < 6; ++i) {
    for (int j = 0; j < 16; ++j) {
      const double entry = j < 6 ? (i == j ? 1.0 : 0.0) : -xy[10 * i + j - 6];
      phi[16 * i + j] = entry * columns[j];
    }
    y[i] = h[i] / scale;
  }
}

struct Physical {
  SyevdI64 syevd;
  Gemm gemm;
  std::int64_t lwork = 0, liwork = 0;
  std::vector<double> work, a, v, scaled, j;
  std::vector<std::int64_t> iwork;
  double in[11];  // params (10), floor: written by Python
};

}  // namespace

extern "C" {

ARNS_API void* arns_rls_new(int m, int p, void* gemm, void* gemv, void* gesv) {
  if (m < 2 || p < 2) return nullptr;
  return new Rls(m, p, reinterpret_cast<Gemm>(gemm), reinterpret_cast<Gemv>(gemv),
                 reinterpret_cast<GesvI64>(gesv));
}

ARNS_API void arns_rls_free(void* handle) { delete static_cast<Rls*>(handle); }

// Its input block: Phi (m x p, C order), then y (m).
ARNS_API double* arns_rls_inputs(void* handle) { return static_cast<Rls*>(handle)->in.data(); }

// One StackedRLS.update: theta (p) in place, P (p x p, C) read, P_out (p x p) and error (m)
// written. Returns 0 done, 1 non-finite Phi or y, 2 a singular S (nothing written: the caller
// runs the Python code, which raises).
ARNS_API int arns_rls_update(void* handle, double* theta, const double* P, double* out,
                             double lam, double trace_max) {
  return rls_step(*static_cast<Rls*>(handle), theta, P, out, lam, trace_max);
}

ARNS_API void* arns_regression_new(const char* text, std::int64_t length, std::int64_t frame,
                                   void* gemm, void* gemv, void* gesv, void* dot) {
  try {
    Model model;
    if (!arns_load_model(std::string(text, static_cast<std::size_t>(length)), model,
                         last_error)) {
      return nullptr;
    }
    if (frame < 0 || static_cast<std::size_t>(frame) >= model.frames.size()) {
      last_error = "no such frame";
      return nullptr;
    }
    return new Regression(model, static_cast<std::size_t>(frame), reinterpret_cast<Gemm>(gemm),
                          reinterpret_cast<Gemv>(gemv), reinterpret_cast<GesvI64>(gesv),
                          reinterpret_cast<Dot>(dot));
  } catch (const std::exception& failure) {
    last_error = failure.what();
    return nullptr;
  }
}

ARNS_API void arns_regression_free(void* handle) { delete static_cast<Regression*>(handle); }

ARNS_API double* arns_regression_inputs(void* handle) {
  return static_cast<Regression*>(handle)->in.data();
}

// Its RLS's input block: Phi (6 x 16, C), y (6), as the last run wrote them.
ARNS_API double* arns_regression_rls_inputs(void* handle) {
  return static_cast<Regression*>(handle)->rls.in.data();
}

// The regression at (q, v), then rls_step (its codes); out = P_out (256), error (6), then
// update_estimate's statistics: np.trace(P_out), np.linalg.norm(error) (sqrt of ndarray.dot's
// 0.0 + cblas_ddot) and error @ error (the same ddot).
ARNS_API int arns_regression_run(void* handle, double* theta, const double* P, double* out,
                                 double lam, double trace_max) {
  Regression& p = *static_cast<Regression*>(handle);
  regression(p);
  const int code = rls_step(p.rls, theta, P, out, lam, trace_max);
  if (code != 0) return code;
  const double* error = out + 16 * 16;
  double* stats = out + 16 * 16 + 6;
  const double squares = 0.0 + p.dot(6, error, 1, error, 1);
  stats[0] = numpy_sum(out, 16, 17);
  stats[1] = std::sqrt(squares);
  stats[2] = squares;
  return 0;
}

ARNS_API void* arns_physical_new(void* syevd, void* gemm) {
  auto* k = new Physical();
  k->syevd = reinterpret_cast<SyevdI64>(syevd);
  k->gemm = reinterpret_cast<Gemm>(gemm);
  k->a.resize(16);
  k->v.resize(16);
  k->scaled.resize(16);
  k->j.resize(16);
  // _umath_linalg's init_evd: the workspace query, then buffers of the sizes it returns.
  char jobz = 'V', uplo = 'L';
  std::int64_t n = 4, lda = 4, lwork = -1, liwork = -1, info = 0, iwork_size = 0;
  double work_size = 0.0, w[4];
  k->syevd(&jobz, &uplo, &n, k->a.data(), &lda, w, &work_size, &lwork, &iwork_size, &liwork,
           &info);
  if (info != 0) {
    delete k;
    return nullptr;
  }
  k->lwork = static_cast<std::int64_t>(work_size);
  k->liwork = iwork_size;
  k->work.resize(static_cast<std::size_t>(k->lwork > 1 ? k->lwork : 1));
  k->iwork.resize(static_cast<std::size_t>(k->liwork > 1 ? k->liwork : 1));
  return k;
}

ARNS_API void arns_physical_free(void* handle) { delete static_cast<Physical*>(handle); }

ARNS_API double* arns_physical_inputs(void* handle) {
  return static_cast<Physical*>(handle)->in;
}

// project_physical(params, floor) into out (10). Returns 0, or 1 if dsyevd failed (the caller
// runs the Python code, which raises numpy's LinAlgError).
ARNS_API int arns_physical_run(void* handle, double* out) {
  Physical& k = *static_cast<Physical*>(handle);
  const double* params = k.in;
  const double floor = k.in[10];
  const double ixx = params[4], ixy = params[5], iyy = params[6], ixz = params[7],
               iyz = params[8], izz = params[9];
  const double I_O[3][3] = {{ixx, ixy, ixz}, {ixy, iyy, iyz}, {ixz, iyz, izz}};
  const double diag[3] = {ixx, iyy, izz};
  const double half = 0.5 * numpy_sum(diag, 3, 1);
  double J[4][4];
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) J[i][j] = half * (i == j ? 1.0 : 0.0) - I_O[i][j];
    J[i][3] = J[3][i] = params[1 + i];
  }
  J[3][3] = params[0];
  for (int i = 0; i < 4; ++i) {  // linearize_matrix: the Fortran copy
    for (int j = 0; j < 4; ++j) k.a[static_cast<std::size_t>(i + 4 * j)] = J[i][j];
  }
  char jobz = 'V', uplo = 'L';
  std::int64_t n = 4, lda = 4, info = 0;
  double w[4];
  k.syevd(&jobz, &uplo, &n, k.a.data(), &lda, w, k.work.data(), &k.lwork, k.iwork.data(),
          &k.liwork, &info);
  if (info != 0) return 1;
  double clipped[4];
  for (int j = 0; j < 4; ++j) {
    clipped[j] = (w[j] >= floor || std::isnan(w[j])) ? w[j] : floor;  // np.maximum
  }
  for (int i = 0; i < 4; ++i) {
    for (int j = 0; j < 4; ++j) {
      const double vij = k.a[static_cast<std::size_t>(i + 4 * j)];  // V = delinearized A
      k.v[static_cast<std::size_t>(4 * i + j)] = vij;
      k.scaled[static_cast<std::size_t>(4 * i + j)] = vij * clipped[j];
    }
  }
  // (V * w) @ V.T: the first C (no transpose), V.T strided (transposed, ldb 4).
  k.gemm(kRowMajor, kNoTrans, kTrans, 4, 4, 4, 1.0, k.scaled.data(), 4, k.v.data(), 4, 0.0,
         k.j.data(), 4);
  const double* Jp = k.j.data();
  const double trace = numpy_sum(Jp, 3, 5);
  double I[3][3];
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) I[i][j] = trace * (i == j ? 1.0 : 0.0) - Jp[4 * i + j];
  }
  out[0] = Jp[15];
  for (int i = 0; i < 3; ++i) out[1 + i] = Jp[4 * i + 3];
  out[4] = I[0][0];
  out[5] = I[0][1];
  out[6] = I[1][1];
  out[7] = I[0][2];
  out[8] = I[1][2];
  out[9] = I[2][2];
  return 0;
}

}  // extern "C"

// The RKMK4 plant step of arns_pin.sim.plant.Plant.step, compiled (issue 13).
//
// Same algorithm and the same floating-point operations, in the same order, as the Python
// step: the same Pinocchio instantiations (libpinocchio_default, as the Python bindings call),
// numpy's own BLAS dgemv for every matrix-vector product numpy computes with BLAS there
// (A_g v, J_r^{-1} v, R^T tau), scipy's LAPACK dgesv for the projection, element-wise
// arithmetic one IEEE operation at a time (build with -ffp-contract=off, no -ffast-math,
// no -march: x86-64's baseline has no FMA to contract into). The BLAS and LAPACK entry points
// are passed in by the Python loader, so this file links to neither.
//
// C ABI only (loaded through ctypes): no Python headers, no Boost.Python.

#include <cmath>
#include <cstdint>
#include <cstring>
#include <exception>
#include <string>
#include <vector>

#include "pinocchio/algorithm/aba.hpp"
#include "pinocchio/algorithm/centroidal.hpp"
#include "pinocchio/algorithm/joint-configuration.hpp"
#include "pinocchio/algorithm/kinematics.hpp"
#include "pinocchio/multibody.hpp"
#include "pinocchio/spatial.hpp"

namespace {

using Model = pinocchio::Model;
using Data = pinocchio::Data;
using Vector = Eigen::VectorXd;
using ConstRef = Eigen::Ref<const Eigen::VectorXd>;
using RowMatrix6 = Eigen::Matrix<double, 6, 6, Eigen::RowMajor>;

// cblas_dgemv of numpy's ILP64 OpenBLAS (layout 101 = row major, 102 = column major;
// trans 111 = no transpose, 112 = transpose).
using Gemv = void (*)(int, int, std::int64_t, std::int64_t, double, const double*,
                      std::int64_t, const double*, std::int64_t, double, double*, std::int64_t);
// LAPACK dgesv (Fortran ABI, 32-bit integers: scipy.linalg.cython_lapack).
using Gesv = void (*)(int*, int*, double*, int*, int*, double*, int*, int*);

constexpr int kRowMajor = 101;
constexpr int kColMajor = 102;
constexpr int kNoTrans = 111;
constexpr int kTrans = 112;

struct Plant {
  Model model;
  Data data;
  Gemv gemv;
  Gesv gesv;
  std::vector<pinocchio::Force> fext;  // the type of the instantiated aba
  // Stage buffers: reused, never returned.
  Vector u, rate, q_stage, a2, a3, a4, k2, k3, k4, sum;
  Plant(const Model& m, Gemv g, Gesv s) : model(m), data(m), gemv(g), gesv(s) {
    fext.assign(static_cast<std::size_t>(model.njoints), pinocchio::Force::Zero());
    const auto nv = model.nv;
    for (Vector* x : {&u, &rate, &a2, &a3, &a4, &k2, &k3, &k4, &sum}) x->resize(nv);
    q_stage.resize(model.nq);
  }
};

// The world-fixed couple at this configuration: R^T tau in the joint frame, then ABA with it
// (Plant._acceleration: forwardKinematics, oMi[j].rotation.T @ torque, aba with fext).
void acceleration(Plant& p, const Vector& q, const Vector& v, const Vector& tau,
                  const double* couple, int joint, double* out) {
  const Vector* a;
  if (couple != nullptr) {
    pinocchio::forwardKinematics(p.model, p.data, q);
    // Python's oMi[j].rotation is a view of Eigen's column-major R, so R.T is C-contiguous
    // and numpy's matmul calls gemv(column major, transposed) on R's own storage.
    const pinocchio::SE3::Matrix3& R = p.data.oMi[joint].rotation();
    double torque[3];
    p.gemv(kColMajor, kTrans, 3, 3, 1.0, R.data(), 3, couple, 1, 0.0, torque, 1);
    p.fext[static_cast<std::size_t>(joint)] =
        pinocchio::Force(Eigen::Vector3d::Zero(), Eigen::Map<Eigen::Vector3d>(torque));
    a = &pinocchio::aba(p.model, p.data, ConstRef(q), ConstRef(v), ConstRef(tau), p.fext);
  } else {
    a = &pinocchio::aba(p.model, p.data, ConstRef(q), ConstRef(v), ConstRef(tau));
  }
  std::memcpy(out, a->data(), sizeof(double) * static_cast<std::size_t>(p.model.nv));
}

// One RK stage (Plant._stage): u = h k, rate = v0 + h a, ABA at q0 (+) u, then the base block
// of the rate replaced by Jlog6(exp6(u_b)) rate_b.
void stage(Plant& p, const Vector& q0, const Vector& v0, const Vector& a, const Vector& k,
           double h, const Vector& tau, const double* couple, int joint, Vector& a_out,
           Vector& k_out) {
  const auto nv = p.model.nv;
  for (Eigen::Index i = 0; i < nv; ++i) p.u[i] = k[i] * h;
  for (Eigen::Index i = 0; i < nv; ++i) p.rate[i] = v0[i] + a[i] * h;
  pinocchio::integrate(p.model, q0, p.u, p.q_stage);
  acceleration(p, p.q_stage, p.rate, tau, couple, joint, a_out.data());
  Eigen::Matrix<double, 6, 1> u6 = p.u.head<6>();
  pinocchio::SE3::Matrix6 J;
  pinocchio::Jlog6(pinocchio::exp6(u6), J);
  const RowMatrix6 J_rows = J;  // numpy holds Jlog6's result row-major
  double base[6];
  p.gemv(kRowMajor, kNoTrans, 6, 6, 1.0, J_rows.data(), 6, p.rate.data(), 1, 0.0, base, 1);
  k_out = p.rate;
  for (int i = 0; i < 6; ++i) k_out[i] = base[i];
}

// The projection (Plant._project): v_b += A_b^{-1} (h_ref - A_g v); A_g is written row-major
// into Ag_out (numpy's layout). Returns dgesv's info; *size is the correction's largest entry
// by Python's max() (the first of equal values, NaN only if it comes first).
int project(Plant& p, const double* h_ref, double* v, double* Ag_out, double* size) {
  const auto nv = p.model.nv;
  // p.q_stage holds the new q: the step's last integrate wrote it there.
  const auto& Ag = pinocchio::computeCentroidalMap(p.model, p.data,
                                                   Eigen::Map<const Vector>(p.q_stage.data(),
                                                                            p.model.nq));
  Eigen::Map<Eigen::Matrix<double, 6, Eigen::Dynamic, Eigen::RowMajor>>(Ag_out, 6, nv) = Ag;
  double Av[6], residual[6], base[36];
  p.gemv(kRowMajor, kNoTrans, 6, nv, 1.0, Ag_out, nv, v, 1, 0.0, Av, 1);
  for (int i = 0; i < 6; ++i) residual[i] = h_ref[i] - Av[i];
  std::memcpy(base, Ag.data(), sizeof(base));  // the first six columns, column-major
  int n = 6, nrhs = 1, lda = 6, ldb = 6, info = 0, pivots[6];
  p.gesv(&n, &nrhs, base, &lda, pivots, residual, &ldb, &info);
  double largest = std::fabs(residual[0]);
  for (int i = 1; i < 6; ++i) {
    if (std::fabs(residual[i]) > largest) largest = std::fabs(residual[i]);
  }
  // As Plant._project: a singular base block with a finite correction is raised before the
  // correction is applied.
  if (info == 0 || !std::isfinite(largest)) {
    for (int i = 0; i < 6; ++i) v[i] += residual[i];
  }
  *size = largest;
  return info;
}

thread_local std::string last_error;

}  // namespace

// model_io.cpp: Boost.Serialization of the model, in its own translation unit (it compiles as
// long as the rest, so the two build in parallel).
bool arns_load_model(const std::string& text, pinocchio::Model& model, std::string& error);

#define ARNS_API __attribute__((visibility("default")))

extern "C" {

// The plant of a serialized pin.Model (model.saveToString()); nullptr on failure (see
// arns_plant_error).
ARNS_API void* arns_plant_new(const char* text, std::int64_t length, void* gemv, void* gesv) {
  Model model;
  if (!arns_load_model(std::string(text, static_cast<std::size_t>(length)), model, last_error)) {
    return nullptr;
  }
  return new Plant(model, reinterpret_cast<Gemv>(gemv), reinterpret_cast<Gesv>(gesv));
}

ARNS_API const char* arns_plant_error() { return last_error.c_str(); }

ARNS_API void arns_plant_free(void* plant) { delete static_cast<Plant*>(plant); }

ARNS_API int arns_plant_nq(void* plant) { return static_cast<Plant*>(plant)->model.nq; }

ARNS_API int arns_plant_nv(void* plant) { return static_cast<Plant*>(plant)->model.nv; }

// One RKMK4 step of dt [s] from (q0, v0) with the generalized torque tau (nv; base entries 0).
// couple: (3,) world-axes couple on the body of couple_joint, or nullptr. h_ref: (6,) reference
// momentum for the projection, or nullptr for none. Writes one block `out`:
// [q (nq) | v (nv) | vdot at the start (nv) | A_g (6 x nv, row major; with the projection) |
// check (1): the correction's largest entry with the projection, else v.v].
// Returns dgesv's info (0 without projection).
ARNS_API int arns_plant_step(void* handle, const double* q0_in, const double* v0_in,
                             const double* tau_in, double dt, const double* couple,
                             int couple_joint, const double* h_ref, double* out) {
  Plant& p = *static_cast<Plant*>(handle);
  const auto nq = p.model.nq, nv = p.model.nv;
  double* q_out = out;
  double* v_out = q_out + nq;
  double* a1_out = v_out + nv;
  double* Ag_out = a1_out + nv;
  double* check = Ag_out + 6 * nv;
  const Vector q0 = Eigen::Map<const Vector>(q0_in, nq);
  const Vector v0 = Eigen::Map<const Vector>(v0_in, nv);
  const Vector tau = Eigen::Map<const Vector>(tau_in, nv);
  const double half = 0.5 * dt;
  acceleration(p, q0, v0, tau, couple, couple_joint, a1_out);
  const Vector a1 = Eigen::Map<const Vector>(a1_out, nv);
  stage(p, q0, v0, a1, v0, half, tau, couple, couple_joint, p.a2, p.k2);
  stage(p, q0, v0, p.a2, p.k2, half, tau, couple, couple_joint, p.a3, p.k3);
  stage(p, q0, v0, p.a3, p.k3, dt, tau, couple, couple_joint, p.a4, p.k4);
  const double sixth = dt / 6.0;
  // The textbook sums in numpy's order: ((x1 + 2 x2) + 2 x3) + x4, then times dt / 6.
  for (Eigen::Index i = 0; i < nv; ++i) {
    p.sum[i] = (((v0[i] + 2.0 * p.k2[i]) + 2.0 * p.k3[i]) + p.k4[i]) * sixth;
  }
  pinocchio::integrate(p.model, q0, p.sum, p.q_stage);
  std::memcpy(q_out, p.q_stage.data(), sizeof(double) * static_cast<std::size_t>(nq));
  for (Eigen::Index i = 0; i < nv; ++i) {
    v_out[i] = v0[i] + (((a1[i] + 2.0 * p.a2[i]) + 2.0 * p.a3[i]) + p.a4[i]) * sixth;
  }
  if (h_ref != nullptr) return project(p, h_ref, v_out, Ag_out, check);
  double vv = 0.0;
  for (Eigen::Index i = 0; i < nv; ++i) vv += v_out[i] * v_out[i];
  *check = vv;
  return 0;
}

}  // extern "C"

#include "solvers/inversion/servo_inverse.hpp"

#include <Eigen/Eigenvalues>
#include <Eigen/QR>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <exception>
#include <limits>
#include <sstream>

#include "problems/errors.hpp"
#include "problems/path.hpp"
#include "problems/text.hpp"
#include "solvers/inversion/transcription.hpp"
#include "solvers/numerics/hermite.hpp"
#include "solvers/simulation/replay.hpp"

namespace flexinv {

namespace {

std::string eigen_text(const std::complex<double>& z) {
  if (std::abs(z.imag()) <= 1e-9 * std::abs(z)) return num_text(z.real(), 5);
  return num_text(z.real(), 5) + (z.imag() < 0 ? " - " : " + ") + num_text(std::abs(z.imag()), 5) +
         "i";
}

// Forward differences of F (eval(F)) in the scalars entry(c), c < cols: store(c, ∂F/∂entry(c))
// from a √ε-relative step of each (the step actually taken), entry(c) restored. False (and
// stops) if a value is not finite.
template <class Entry, class Eval, class Store>
bool forward_differences(int cols, Entry&& entry, Eval&& eval, Store&& store) {
  Vec F0, F1;
  eval(F0);
  if (!F0.allFinite()) return false;
  F1.resize(F0.size());
  for (int c = 0; c < cols; ++c) {
    double& w = entry(c);
    const double w0 = w;
    w = w0 + 1.5e-8 * std::max(1.0, std::abs(w0));  // √ε relative
    const double h = w - w0;                        // the step actually taken
    eval(F1);
    w = w0;
    if (!F1.allFinite()) return false;
    F1 = (F1 - F0) / h;
    store(c, F1);
  }
  return true;
}

std::string output_names(const Model& m, const std::vector<int>& out) {
  std::string s;
  for (size_t i = 0; i < out.size(); ++i) s += (i ? ", " : "") + m.sensors()[out[i]].name;
  return s;
}

}  // namespace

ServoInverse::ServoInverse(std::shared_ptr<const Model> model, std::vector<int> outputs,
                           std::shared_ptr<const Path> path, double t0, const std::string& origin)
    : model_(std::move(model)), out_(std::move(outputs)), path_(std::move(path)) {
  const Model& M = *model_;
  const int n = M.nq(), nx = 2 * n;
  Mat Yd;
  path_->eval(t0, 0, Yd);
  RestState rest = rest_state(M, out_, t0, Yd.col(0), M.initial_q());
  x0_ = Vec::Zero(nx);
  x0_.head(n) = rest.q;
  u0_ = rest.u;
  servo_ = std::make_unique<ServoConstraints>(model_, out_, x0_, u0_);
  const ServoConstraints& sv = *servo_;
  std::string rd;
  for (int i = 0; i < sv.m(); ++i) rd += (i ? ", " : "") + std::to_string(sv.relative_degrees()[i]);
  require_continuity(*path_, sv.max_relative_degree(), origin + ": path",
                     "dae inversion of " + M.name() + " with output " + output_names(M, out_) +
                         " (relative degree " + rd + ")");
  // Partition: the p best-conditioned state components of ∂φ/∂x become algebraic.
  const int p = sv.p();
  S_.clear();
  N_.clear();
  if (p > 0) {
    // Rigid coordinates (and their velocities) are preferred as algebraic ones: elastic
    // coordinates are small, and making them carry the large motion (a modal coordinate solving
    // the tip constraint while the hub angle is internal) is legal but badly scaled.
    Mat Phi = sv.jacobian(x0_, u0_).topLeftCorner(p, nx);
    const Mat T = M.rigid_embedding();
    for (int i = 0; i < n; ++i) {
      const double w = T.row(i).cwiseAbs().maxCoeff() > 0 ? 1.0 : 1e-3;
      Phi.col(i) *= w;
      Phi.col(n + i) *= w;
    }
    Eigen::ColPivHouseholderQR<Mat> qr(Phi);
    qr.setThreshold(1e-10);
    if (qr.rank() < p)
      throw InfeasibleError("the servo constraints of output " + output_names(M, out_) +
                            " are dependent at the start of the path (rank " +
                            std::to_string(qr.rank()) + " of " + std::to_string(p) + ")");
    for (int j = 0; j < p; ++j) S_.push_back(qr.colsPermutation().indices()[j]);
    std::sort(S_.begin(), S_.end());
  }
  for (int i = 0; i < nx; ++i)
    if (!std::binary_search(S_.begin(), S_.end(), i)) N_.push_back(i);
  setup_linear(t0);
  // The joint form for flat outputs, whose samples start from an extrapolation of the last
  // ones, α's included. Not with internal dynamics: the Sawyer's samples, started from IDAS's
  // algebraic components, took 2.7 evaluations each in the joint form (1.2 eliminating α).
  joint_ = !linear_ && sv.depth() > 0 && N_.empty();
  if (N_.empty()) return;
  // Zero dynamics, linearised at the rest state.
  const int nz = this->nz();
  Vec z0 = Vec::Zero(nz);
  z0.head(nx) = x0_;
  z0.tail(sv.m()) = u0_;
  Azd_ = internal_jacobian(t0, z0, &rest_dz_);
  zd_ = Eigen::EigenSolver<Mat>(Azd_, false).eigenvalues();
}

void ServoInverse::setup_linear(double t0) {
  const Model& M = *model_;
  if (!M.is_linear() || !outputs_linear(M, out_)) return;
  const ServoConstraints& sv = *servo_;
  const int nx = 2 * M.nq(), m = sv.m(), nF = sv.p() + m, K = sv.max_relative_degree() + 1;
  auto A = std::make_unique<Affine>();
  const Vec x0 = Vec::Zero(nx), u0 = Vec::Zero(m);
  const Mat Y0 = Mat::Zero(m, K);
  A->F0 = sv.residual(Y0, x0, u0);
  A->J = sv.jacobian(x0_, u0_);
  A->P.resize(nF, m * K);
  for (int k = 0; k < K; ++k)
    for (int i = 0; i < m; ++i) {
      Mat Y = Y0;
      Y(i, k) = 1;
      A->P.col(k * m + i) = sv.residual(Y, x0, u0) - A->F0;
    }
  // The affine form must reproduce the constraints elsewhere (else: the general solve).
  Mat Yd;
  path_->eval(t0 + 0.37, sv.max_relative_degree(), Yd);
  Vec x1 = x0_, u1 = u0_;
  for (int i = 0; i < nx; ++i) x1[i] += 0.1 * (i + 1);
  u1.array() += 0.3;
  const Vec F1 = sv.residual(Yd, x1, u1);
  Vec z1(nx + m);
  z1 << x1, u1;
  const Vec Yv = Eigen::Map<const Vec>(Yd.data(), m * K);
  const Vec F1_affine = A->F0 + A->J * z1 + A->P * Yv;
  if (!((F1 - F1_affine).cwiseAbs().maxCoeff() <= 1e-9 * (1 + F1.cwiseAbs().maxCoeff()))) return;
  Mat B(nF, nF);
  for (int c = 0; c < sv.p(); ++c) B.col(c) = A->J.col(S_[c]);
  B.rightCols(m) = A->J.rightCols(m);
  Eigen::FullPivLU<Mat> lu(B);
  if (!lu.isInvertible()) return;
  A->H = lu.inverse();
  linear_ = std::move(A);
}

Mat ServoInverse::internal_jacobian(double t, const Vec& z, Mat* dz, Mat* H) const {
  // Rows/columns of ẋ_N against the algebraic rest: ẋ_N = −(G_NN x_N + G_NW w) with
  // G_AN x_N + G_AW w = 0.
  const int nz = this->nz(), nN = static_cast<int>(N_.size()), nW = nz - nN;
  Mat G;
  dae_jacobian(t, z, 0.0, G, ServoRows::consistent);
  std::vector<int> W;
  for (int c = 0; c < nz; ++c)
    if (std::find(N_.begin(), N_.end(), c) == N_.end()) W.push_back(c);
  Mat GNN(nN, nN), GNW(nN, nW), GAN(nW, nN), GAW(nW, nW);
  for (int r = 0; r < nN; ++r) {
    for (int c = 0; c < nN; ++c) GNN(r, c) = G(r, N_[c]);
    for (int c = 0; c < nW; ++c) GNW(r, c) = G(r, W[c]);
  }
  for (int r = 0; r < nW; ++r) {
    for (int c = 0; c < nN; ++c) GAN(r, c) = G(nN + r, N_[c]);
    for (int c = 0; c < nW; ++c) GAW(r, c) = G(nN + r, W[c]);
  }
  const Mat dW = -GAW.fullPivLu().solve(GAN);  // ∂w/∂x_N
  if (dz) {
    dz->setZero(nz, nN);
    for (int c = 0; c < nN; ++c) (*dz)(N_[c], c) = 1.0;
    for (int r = 0; r < nW; ++r) dz->row(W[r]) = dW.row(r);
  }
  if (H) {
    const int n = model_->nq(), nS = servo_->p(), m = servo_->m(), r0 = nN + n;
    Mat A(nS + m, nS + m);
    for (int c = 0; c < nS; ++c) A.col(c) = G.block(r0, S_[c], nS + m, 1);
    A.rightCols(m) = G.block(r0, 3 * n, nS + m, m);
    *H = A.fullPivLu().inverse();
  }
  return -(GNN + GNW * dW);
}

std::vector<std::complex<double>> ServoInverse::unstable_zero_dynamics() const {
  std::vector<std::complex<double>> unstable;
  double rho = 0;
  for (Eigen::Index i = 0; i < zd_.size(); ++i) rho = std::max(rho, std::abs(zd_[i]));
  for (Eigen::Index i = 0; i < zd_.size(); ++i)
    if (zd_[i].real() > 1e-6 * std::abs(zd_[i]) + 1e-9 * rho) unstable.push_back(zd_[i]);
  std::sort(unstable.begin(), unstable.end(), [](auto a, auto b) { return a.real() < b.real(); });
  return unstable;
}

void ServoInverse::require_minimum_phase() const {
  const auto unstable = unstable_zero_dynamics();
  if (unstable.empty()) return;
  const Model& M = *model_;
  std::string ev;
  for (size_t i = 0; i < unstable.size(); ++i) ev += (i ? ", " : "") + eigen_text(unstable[i]);
  throw InfeasibleError(
      "output " + output_names(M, out_) + " of " + M.name() + " is non-minimum phase: its " +
      "zero dynamics (the internal dynamics while the output follows the path) have " +
      std::to_string(unstable.size()) + " unstable eigenvalue" +
      (unstable.size() > 1 ? "s " : " ") + ev + " [1/s], so integrating them forward in time " +
      "diverges; use method: bvp (stable inversion: the input starts before the motion)");
}

int ServoInverse::derivative_column(int i) const {
  const int n = model_->nq();
  return i < n ? n + i : 2 * n + (i - n);
}

void ServoInverse::dae_residual(double t, const Vec& z, const Vec& zp, Vec& F) const {
  const Model& M = *model_;
  const int n = M.nq(), m = M.nu(), nx = 2 * n, nN = static_cast<int>(N_.size());
  F.resize(nz());
  for (int j = 0; j < nN; ++j) F[j] = zp[N_[j]] - z[derivative_column(N_[j])];
  M.residual(t, z.data(), z.data() + n, z.data() + nx, z.data() + 3 * n, F.data() + nN);
  thread_local Mat Yd;
  path_->eval(t, servo_->max_relative_degree(), Yd);
  servo_->residual(Yd, z.head(nx), z.tail(m), F.tail(servo_->p() + m));
}

void ServoInverse::dae_jacobian(double t, const Vec& z, double cj, Mat& J, ServoRows rows) const {
  const Model& M = *model_;
  const int n = M.nq(), m = M.nu(), nx = 2 * n, nN = static_cast<int>(N_.size());
  J.setZero(nz(), nz());
  for (int j = 0; j < nN; ++j) {
    J(j, N_[j]) = cj;
    J(j, derivative_column(N_[j])) = -1.0;
  }
  Vec q = z.head(n), v = z.segment(n, n), a = z.segment(nx, n), u = z.tail(m);
  Mat Rq, Rv, Ra, Ru;
  M.residual_jacobians(t, q, v, a, u, &Rq, &Rv, &Ra, &Ru);
  J.block(nN, 0, n, n) = Rq;
  J.block(nN, n, n, n) = Rv;
  J.block(nN, nx, n, n) = Ra;
  J.block(nN, 3 * n, n, m) = Ru;
  const int ns = servo_->p() + m;
  if (linear_) {  // affine constraints: their Jacobian is a constant, exact
    J.block(nN + n, 0, ns, nx) = linear_->J.leftCols(nx);
    J.block(nN + n, 3 * n, ns, m) = linear_->J.rightCols(m);
    return;
  }
  if (rows == ServoRows::differences && difference_servo_rows(t, z, J.block(nN + n, 0, ns, nz())))
    return;
  Mat Js;
  if (rows == ServoRows::consistent) Js = servo_->jacobian(z.head(nx), a, Rq, Rv, Ra, Ru);
  if (Js.size() == 0) Js = servo_->jacobian(z.head(nx), u);
  J.block(nN + n, 0, ns, nx) = Js.leftCols(nx);
  J.block(nN + n, 3 * n, ns, m) = Js.rightCols(m);
}

bool ServoInverse::difference_servo_rows(double t, const Vec& z, Eigen::Block<Mat> rows) const {
  const int n = model_->nq(), nx = 2 * n, m = model_->nu();
  thread_local Mat Yd;
  path_->eval(t, servo_->max_relative_degree(), Yd);
  Vec x = z.head(nx), u = z.tail(m);
  return forward_differences(
      nx + m, [&](int c) -> double& { return c < nx ? x[c] : u[c - nx]; },
      [&](Vec& F) {
        F.resize(servo_->p() + servo_->m());
        servo_->residual(Yd, x, u, F);
      },
      [&](int c, const Vec& dF) { rows.col(c < nx ? c : 3 * n + (c - nx)) = dF; });
}

void ServoInverse::solve_algebraic(double t, Vec& x, Vec& u, Work& w, Vec* Fout,
                                   ServoConstraints::Instant* at) const {
  path_->eval(t, servo_->max_relative_degree(), w.Yd);
  solve_algebraic_for(w.Yd, t, x, u, w, Fout, at);
}

void ServoInverse::solve_algebraic_for(const Mat& Yd, double t, Vec& x, Vec& u, Work& w, Vec* Fout,
                                       ServoConstraints::Instant* at) const {
  const int m = servo_->m(), nS = servo_->p();
  if (linear_ && Yd.rows() == m && Yd.cols() * m == linear_->P.cols()) {
    // Affine constraints: x_S and u in one solve, then the residual there (round-off).
    const Affine& A = *linear_;
    const int nx = static_cast<int>(x.size());
    const Eigen::Map<const Vec> yd(Yd.data(), Yd.size());
    w.z.resize(nx + m);
    w.z << x, u;
    // (plain loops: at these sizes Eigen's general kernels spend more on set-up than arithmetic)
    const auto affine = [&] {  // w.F = F0 + J z + P yd
      w.F = A.F0;
      for (Eigen::Index c = 0; c < A.J.cols(); ++c)
        for (Eigen::Index r = 0; r < A.J.rows(); ++r) w.F[r] += A.J(r, c) * w.z[c];
      for (Eigen::Index c = 0; c < A.P.cols(); ++c)
        if (yd[c] != 0)
          for (Eigen::Index r = 0; r < A.P.rows(); ++r) w.F[r] += A.P(r, c) * yd[c];
    };
    affine();
    w.d.setZero(nS + m);
    for (Eigen::Index c = 0; c < A.H.cols(); ++c)
      for (Eigen::Index r = 0; r < A.H.rows(); ++r) w.d[r] -= A.H(r, c) * w.F[c];
    for (int c = 0; c < nS; ++c) w.z[S_[c]] += w.d[c];
    w.z.tail(m) += w.d.tail(m);
    affine();
    double pos = 0;
    for (int i = 0, row = 0; i < m; row += servo_->relative_degrees()[i], ++i)
      pos = std::max(pos, std::abs(servo_->relative_degrees()[i] > 0 ? w.F[row] : w.F[nS + i]) /
                              (1 + std::abs(Yd(i, 0))));
    if (w.z.allFinite() && pos <= 1e-9) {
      x = w.z.head(nx);
      u = w.z.tail(m);
      if (Fout) *Fout = w.F;
      if (at) {  // a = 0 − M⁻¹ r(t, q, v, 0, u): exact for a linear model, M constant
        const int n = model_->nq();
        if (at->a.size() != n) {
          at->M.compute(model_->mass_matrix(x.head(n)));
          at->qM = x.head(n);  // where these factors are from (ServoConstraints::Instant)
        }
        at->a.setZero(n);
      }
      return;
    }
    // not at round-off (cannot happen for affine constraints): the general solve reports it
  }
  // The unknowns [x_S; u] — and in the joint form the acceleration coefficients α too.
  const int n = model_->nq();
  const bool joint = w.joint && joint_;
  const int na = joint ? n * servo_->depth() : 0, nF = nS + m + na;
  if (joint && w.alpha.size() != na) {
    w.alpha = servo_->motion_coefficients(x, u);
    ++w.evaluations;
  }
  if (w.have && w.H.rows() != nF) w.have = false;
  auto refresh = [&] {
    Mat A(nF, nF);
    if (joint) {
      A = joint_jacobian(Yd, x, u, w.alpha);
    } else {
      const Mat J = servo_->jacobian(x, u);
      for (int c = 0; c < nS; ++c) A.col(c) = J.col(S_[c]);
      A.rightCols(m) = J.rightCols(m);
    }
    w.H = A.fullPivLu().inverse();
    ++w.jacobians;
    w.have = w.H.allFinite();
  };
  auto apply = [&](const Vec& d) {
    for (int c = 0; c < nS; ++c) x[S_[c]] += d[c];
    u += d.segment(nS, m);
    if (joint) w.alpha += d.tail(na);
  };
  auto evaluate = [&](Vec& G) {
    if (joint)
      servo_->joint_residual(Yd, x, u, w.alpha, G);
    else
      servo_->residual(Yd, x, u, G, at);
    ++w.evaluations;
  };
  // Quasi-Newton (Broyden's update of the inverse Jacobian, carried from sample to sample): the
  // exact Jacobian is computed only when the steps stop contracting. The high derivative rows
  // (e.g. the 4th derivative of a flexible-joint arm's tip, sums of terms of size k/J_m) carry
  // round-off far above the others, so convergence is judged on the steps: a step below 1e-11
  // relative is taken without another evaluation (the next one would be at the iteration's
  // round-off floor, 1e-14 to 1e-13 relative on the flexible-joint arm, or below 1e-2 of this
  // one; a sample then costs a single evaluation when the extrapolated guess is good), or the
  // steps no longer contract at a size below 1e-10 relative (1e-8 with a fresh Jacobian): the
  // residual is at its round-off floor. (The joint form claims that floor with a fresh Jacobian
  // only, else it takes one — nF + 1 evaluations, counted in `jacobians`: there a stale Broyden
  // matrix stalled near 1e-10 with the equations of motion off by 7e-11 N·m on the Spong arm.)
  Vec& F = w.Fa;
  F.resize(nF);
  w.Fb.resize(nF);
  evaluate(F);
  // The joint form accepts a larger step where the contraction measured lately says its
  // remaining error is as small: after a step of size s the error is about κ s, and the fixed
  // acceptance (s ≤ step_tol) assumes κ = 1e-2. κ measured as a sample's second step over its
  // first is an upper bound (the second is mostly at round-off); with one measured at most 16
  // samples ago, s ≤ 1e-2 step_tol / κ leaves the same 1e-2 step_tol, up to s = 100 step_tol.
  // (The Spong arm: κ ≈ 1e-5 to 4e-4; 1.25 → 1.17 evaluations per sample.)
  double accept = w.step_tol;
  if (joint && w.contraction > 0 && w.contraction_age < 16)
    accept = std::clamp(1e-2 * w.step_tol / w.contraction, w.step_tol, 100 * w.step_tol);
  ++w.contraction_age;
  bool fresh = false, converged = false, floor = false;
  double prev = std::numeric_limits<double>::infinity();
  Vec& d = w.d;
  for (int it = 0; it < 40 && F.allFinite(); ++it) {
    if (!w.have) refresh(), fresh = true;
    d.noalias() = -w.H * F;
    if (!d.allFinite()) break;
    apply(d);
    double size = 0;
    for (int c = 0; c < nS; ++c) size = std::max(size, std::abs(d[c]) / (1 + std::abs(x[S_[c]])));
    size = std::max(size, d.segment(nS, m).cwiseAbs().maxCoeff() / (1 + u.cwiseAbs().maxCoeff()));
    // The acceleration coefficients, relative to their order's largest: α_0 (the sample's
    // accelerations) like x and u; the higher ones, the solve's intermediates, at a thousand
    // times the tolerance: the step just taken corrected x, u and α_0 for their error too, to
    // within the inverse Jacobian's error times theirs.
    for (int k = 0; k < na / n; ++k) {
      const auto ak = w.alpha.segment(k * n, n), dk = d.segment(nS + m + k * n, n);
      const double rel = dk.cwiseAbs().maxCoeff() / (1 + ak.cwiseAbs().maxCoeff());
      size = std::max(size, k == 0 ? rel : 1e-3 * rel);
    }
    // (a step after an evaluation: this step over the last, the contraction the acceptance
    // above uses — the last such pair of any solve — if the last was above round-off)
    if (joint && it > 0 && std::isfinite(prev) && prev >= 1e-13) {
      w.contraction = size / prev;
      w.contraction_age = 0;
    }
    if (size <= accept) {  // see above
      converged = true;
      break;
    }
    if (size > 0.5 * prev) {
      if ((size <= 1e-10 && !joint) || (fresh && size <= 1e-8)) {  // at the round-off floor
        floor = true;
        break;
      }
      if (!fresh) {
        apply(-d);  // back to the last point, with an exact Jacobian there
        w.have = false;
        prev = std::numeric_limits<double>::infinity();
        continue;
      }
    }
    prev = size;
    Vec& Fn = w.Fb;
    evaluate(Fn);
    F -= Fn;  // −ΔF (F is replaced by Fn next)
    w.Hy.noalias() = -w.H * F;
    const double den = d.dot(w.Hy);
    if (std::abs(den) > 1e-300) {  // H += (d − Hy) dᵀH / dᵀHy
      w.dH.noalias() = d.transpose() * w.H;
      w.Hy = (d - w.Hy) / den;
      w.H.noalias() += w.Hy * w.dH;
    }
    F.swap(Fn);
    fresh = false;
  }
  // Whatever the iteration did, the result must satisfy the position-level constraint (a path
  // out of reach ends with steps that no longer contract but a residual that does not vanish).
  if (!converged) evaluate(F);
  if (joint && at) at->a.resize(0);  // (no mass matrix: the accelerations are w.alpha's head)
  double pos = 0;
  for (int i = 0, row = 0; i < m; row += servo_->relative_degrees()[i], ++i)
    pos = std::max(pos, std::abs(servo_->relative_degrees()[i] > 0 ? F[row] : F[nS + i]) /
                            (1 + std::abs(Yd(i, 0))));
  if ((converged || floor) && F.allFinite() && pos <= std::max(1e-9, 100 * w.step_tol)) {
    if (Fout) *Fout = F;
    return;
  }
  w.have = false;
  if (joint) w.alpha.resize(0);  // the next solve starts from the motion's own coefficients
  std::ostringstream os;
  os.precision(6);
  os << "the servo constraints have no solution near the previous sample at t = " << t
     << " s (the path leaves the workspace, passes a singular configuration, or needs more "
        "than the actuators can deliver there; constraint residual "
     << F.head(nS + m).cwiseAbs().maxCoeff() << ")";
  throw InfeasibleError(os.str());
}

Mat ServoInverse::joint_jacobian(const Mat& Yd, const Vec& x, const Vec& u,
                                 const Vec& alpha) const {
  const int nS = servo_->p(), m = servo_->m(), na = static_cast<int>(alpha.size());
  const int nF = nS + m + na;
  Vec xc = x, uc = u, ac = alpha;
  Mat A(nF, nF);
  // (not finite: the iteration finds its inverse not finite and reports the sample)
  if (!forward_differences(
          nF,
          [&](int c) -> double& {
            return c < nS ? xc[S_[c]] : c < nS + m ? uc[c - nS] : ac[c - nS - m];
          },
          [&](Vec& G) {
            G.resize(nF);
            servo_->joint_residual(Yd, xc, uc, ac, G);
          },
          [&](int c, const Vec& dG) { A.col(c) = dG; }))
    A.setConstant(std::numeric_limits<double>::quiet_NaN());
  return A;
}

ServoSampler::ServoSampler(GridDriver& grid, const ServoInverse& inv) : grid_(grid), inv_(inv) {
  dXN.resize(grid.samples(), static_cast<Eigen::Index>(inv.differential().size()));
  servo_max_.assign(inv.servo().max_relative_degree() + 1, 0.0);
  work_.joint = inv.joint_form();
  if (work_.joint) alpha_last_.resize(grid.request().model->nq() * inv.servo().depth(), 5);
}

namespace {
// The next value predicted from the `have` (>= 1) values before, back(j) the j-th most recent
// (see ServoSampler::extrapolate).
template <class Back, class Out>
void extrapolate_from(Eigen::Index have, Back&& back, Out&& out) {
  if (have >= 5)
    out = 5 * back(1) - 10 * back(2) + 10 * back(3) - 5 * back(4) + back(5);
  else if (have >= 4)
    out = 4 * back(1) - 6 * back(2) + 4 * back(3) - back(4);
  else
    out = back(1);
}
// Row k of R predicted from the rows before.
template <class Out>
void extrapolate_row(const Mat& R, Eigen::Index k, Out&& out) {
  extrapolate_from(
      k, [&](Eigen::Index j) { return R.row(k - j); }, out);
}
}  // namespace

void ServoSampler::extrapolate(Eigen::Index k, Vec& x, Vec& u) const {
  const Trajectory& tr = grid_.trajectory();
  const Eigen::Index n = tr.q.cols();
  x.resize(2 * n);
  u.resize(tr.u.cols());
  extrapolate_row(tr.q, k, x.head(n).transpose());
  extrapolate_row(tr.v, k, x.tail(n).transpose());
  extrapolate_row(tr.u, k, u.transpose());
}

Vec ServoSampler::state(Eigen::Index k) const {
  const Trajectory& tr = grid_.trajectory();
  Vec x(2 * tr.q.cols());
  x << tr.q.row(k).transpose(), tr.v.row(k).transpose();
  return x;
}

void ServoSampler::record(Eigen::Index k, double t, Vec& x, Vec& u) {
  const Model& M = *grid_.request().model;
  const int n = M.nq(), m = M.nu();
  const std::vector<int>& Nd = inv_.differential();
  const ServoConstraints& sv = inv_.servo();
  if (work_.joint) {
    // The acceleration coefficients' guess: extrapolated from the last samples like x and u
    // (none yet, or not the next sample: the motion's own at x, u).
    if (k != last_k_ + 1) alpha_count_ = 0;
    if (alpha_count_ >= 1)
      extrapolate_from(
          alpha_count_, [&](Eigen::Index j) { return alpha_last_.col(j - 1); }, work_.alpha);
    else
      work_.alpha.resize(0);
  }
  inv_.solve_algebraic(t, x, u, work_, &F_, &at_);
  q_ = x.head(n);
  v_ = x.tail(n);
  if (work_.joint) {
    for (int j = 4; j > 0; --j) alpha_last_.col(j) = alpha_last_.col(j - 1);
    alpha_last_.col(0) = work_.alpha;
    alpha_count_ = std::min(alpha_count_ + 1, 5);
    last_k_ = k;
  }
  // The accelerations at the returned point. The joint form solved for them with the rest (its
  // last step, accepted without another evaluation, moved them with x and u); else one Newton step
  // on r(q, v, a, u) = 0 (linear in a) from those of the last evaluation (at most a 1e-11 relative
  // step away), with its mass matrix.
  if (work_.joint) {
    a_ = work_.alpha.head(n);
  } else if (at_.a.size() == n) {
    a_ = at_.a;
    r_.resize(n);
    M.residual(t, q_.data(), v_.data(), a_.data(), u.data(), r_.data());
    at_.M.solve_in_place(r_);
    a_ -= r_;
  } else {
    a_ = M.accelerations(t, q_, v_, u);
  }
  // The proof of the sample: the equations of motion at (q, v, a, u), the path error (at the
  // path derivatives of the last evaluation), and the servo constraint order by order (F_).
  r_.resize(n);
  M.residual(t, q_.data(), v_.data(), a_.data(), u.data(), r_.data());
  grid_.record(k, t, q_, v_, a_, u, r_.cwiseAbs().maxCoeff(), work_.Yd);
  for (size_t j = 0; j < Nd.size(); ++j) dXN(k, j) = Nd[j] < n ? v_[Nd[j]] : a_[Nd[j] - n];
  for (int i = 0, row = 0; i < m; ++i) {
    const int r = sv.relative_degrees()[i];
    for (int o = 0; o < r; ++o, ++row) servo_max_[o] = std::max(servo_max_[o], std::abs(F_[row]));
    servo_max_[r] = std::max(servo_max_[r], std::abs(F_[sv.p() + i]));
  }
  // The joint form's equations of the motion, r_0..r_{d−1} after [φ; ψ] (the accelerations'
  // coefficients that the servo rows of orders above 2 rest on).
  if (work_.joint) {
    motion_max_.resize(static_cast<size_t>(sv.depth()), 0.0);
    for (int k = 0; k < sv.depth(); ++k)
      motion_max_[k] =
          std::max(motion_max_[k], F_.segment(sv.p() + m + k * n, n).cwiseAbs().maxCoeff());
  }
}

InversionResult ServoSampler::finish(const SolveControl& control) {
  const Request& req = grid_.request();
  const ServoInverse& inv = inv_;
  const Model& M = *req.model;
  const int n = M.nq(), m = M.nu();
  const std::vector<int>& Nd = inv.differential();
  const int nN = static_cast<int>(Nd.size());
  const Eigen::Index N = grid_.samples();
  const double t0 = req.t_start(), h = 1.0 / req.sample_rate;
  const Trajectory& tr = grid_.trajectory();
  Summary& s = grid_.summary();
  // Residuals of the servo constraint and its derivatives, per order k in output units / s^k.
  for (size_t o = 0; o < servo_max_.size(); ++o)
    s.extra["servo_residual_d" + std::to_string(o)] = servo_max_[o];
  for (size_t o = 0; o < motion_max_.size(); ++o)  // (joint form only)
    s.extra["motion_residual_d" + std::to_string(o)] = motion_max_[o];
  s.extra["relative_degree"] = inv.servo().max_relative_degree();
  // Work of the algebraic solves on the grid (quasi-Newton: evaluations of the servo
  // constraints, exact Jacobians), per sample.
  s.extra["servo_evaluations_per_sample"] =
      static_cast<double>(work_.evaluations) / static_cast<double>(std::max<Eigen::Index>(N, 1));
  s.extra["servo_jacobians"] = static_cast<double>(work_.jacobians);
  s.extra["servo_affine"] = inv.linear() ? 1 : 0;  // samples by one fixed solve (linear model)
  s.extra["internal_dynamics_dim"] = nN;
  ReplayInput replay;
  replay.model = &M;
  // The exact input at any t: x_N by cubic Hermite interpolation of the samples (flat: none),
  // then the algebraic equations solved for x_S and u.
  ServoInverse::Work rw;
  double cached_t = NAN;
  Vec cached_u(m);
  replay.input = [&](double t, double* out) {
    if (t != cached_t) {
      Eigen::Index k = static_cast<Eigen::Index>(std::floor((t - t0) / h));
      k = std::clamp<Eigen::Index>(k, 0, std::max<Eigen::Index>(N - 2, 0));
      const double th = N > 1 ? std::clamp((t - tr.t[k]) / h, 0.0, 1.0) : 0.0;
      const Eigen::Index k1 = std::min(k + 1, N - 1);
      // Newton's starting point: 6-point Lagrange interpolation of the samples (k−2 … k+3)
      // where they exist — close enough that one step usually converges — else linear.
      Vec xg, ug;
      if (k >= 2 && k + 3 < N) {
        xg = Vec::Zero(2 * n);
        ug = Vec::Zero(m);
        for (int j = -2; j <= 3; ++j) {
          double w = 1.0;
          for (int i = -2; i <= 3; ++i)
            if (i != j) w *= (th - i) / static_cast<double>(j - i);
          xg.head(n) += w * tr.q.row(k + j).transpose();
          xg.tail(n) += w * tr.v.row(k + j).transpose();
          ug += w * tr.u.row(k + j).transpose();
        }
      } else {
        xg.resize(2 * n);
        xg.head(n) = (1 - th) * tr.q.row(k).transpose() + th * tr.q.row(k1).transpose();
        xg.tail(n) = (1 - th) * tr.v.row(k).transpose() + th * tr.v.row(k1).transpose();
        ug = (1 - th) * tr.u.row(k).transpose() + th * tr.u.row(k1).transpose();
      }
      if (nN > 0) {
        auto xc = [&](Eigen::Index row, int c) { return c < n ? tr.q(row, c) : tr.v(row, c - n); };
        Vec y0(nN), y1(nN);
        for (int j = 0; j < nN; ++j) y0[j] = xc(k, Nd[j]), y1[j] = xc(k1, Nd[j]);
        Vec xn;
        cubic_hermite(y0, dXN.row(k).transpose(), y1, dXN.row(k1).transpose(), h, th, xn);
        for (int j = 0; j < nN; ++j) xg[Nd[j]] = xn[j];
      }
      inv.solve_algebraic(t, xg, ug, rw);
      cached_t = t;
      cached_u = ug;
    }
    for (int i = 0; i < m; ++i) out[i] = cached_u[i];
  };
  // From the computed initial state (for bvp: on the unstable manifold, not at rest).
  const Vec x0 = state(0);
  replay.q0 = x0.head(n);
  replay.v0 = x0.tail(n);
  return grid_.finish(control, replay);
}

}  // namespace flexinv

#include "solvers/estimation/estimator.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

#include "problems/effects.hpp"
#include "problems/errors.hpp"
#include "problems/text.hpp"

namespace flexinv {

EstimatorMethod parse_estimator_method(const std::string& text, const std::string& what) {
  if (text == "ekf") return EstimatorMethod::ekf;
  if (text == "high_gain") return EstimatorMethod::high_gain;
  throw InputError(what + ": unknown estimator '" + text + "' (expected ekf or high_gain)");
}

const char* estimator_method_name(EstimatorMethod m) {
  return m == EstimatorMethod::ekf ? "ekf" : "high_gain";
}

namespace {

/// X^{1/2} and X^{-1/2} of a symmetric positive semi-definite X (eigenvalues floored).
std::pair<Mat, Mat> sqrt_and_inverse(const Mat& X) {
  Eigen::SelfAdjointEigenSolver<Mat> ex(0.5 * (X + X.transpose()));
  const double top = ex.eigenvalues().cwiseAbs().maxCoeff();
  const Vec lam = ex.eigenvalues().cwiseMax(1e-300 + 1e-30 * top);
  const Mat& V = ex.eigenvectors();
  return {V * lam.cwiseSqrt().asDiagonal() * V.transpose(),
          V * lam.cwiseSqrt().cwiseInverse().asDiagonal() * V.transpose()};
}

/// Spectral radius of G in the state normalised by X (EigenSolver does not balance, and the raw
/// matrix mixes rad, m and their rates over many orders of magnitude); NaN if it fails.
double normalised_radius(const Mat& G, const Mat& X) {
  const auto [s, si] = sqrt_and_inverse(X);
  Eigen::EigenSolver<Mat> eig(si * G * s, false);
  return eig.info() == Eigen::Success ? eig.eigenvalues().cwiseAbs().maxCoeff()
                                      : std::numeric_limits<double>::quiet_NaN();
}

}  // namespace

Mat solve_filter_dare(const Mat& F, const Mat& H, const Mat& Q, const Mat& R,
                      const std::string& what) {
  // Structure-preserving doubling (Chu, Fan, Lin 2005) on the control-form equation
  // X = Aᵀ X (I + G X)⁻¹ A + Q with A = Fᵀ, G = Hᵀ R⁻¹ H, which is the filter's equation.
  const Eigen::Index n = F.rows();
  const Mat I = Mat::Identity(n, n);
  Mat A = F.transpose();
  Mat G = H.transpose() * R.llt().solve(H);
  Mat X = 0.5 * (Q + Q.transpose());
  bool converged = false;
  for (int it = 0; it < 200 && !converged; ++it) {
    Eigen::PartialPivLU<Mat> lu(I + G * X);
    const Mat WA = lu.solve(A), WG = lu.solve(G);
    Mat Xn = X + A.transpose() * X * WA;
    Mat Gn = G + A * WG * A.transpose();
    A = A * WA;
    if (!Xn.allFinite() || !Gn.allFinite() || !A.allFinite()) break;
    // (A_k = the closed loop to the power 2^k: it vanishes only on the stabilising solution)
    converged = (Xn - X).norm() <= 1e-13 * Xn.norm() && A.norm() <= 1e-12;
    X = 0.5 * (Xn + Xn.transpose());
    G = 0.5 * (Gn + Gn.transpose());
  }
  if (converged) {
    // the stabilising solution: F (I − K H) inside the unit circle
    const Mat S = H * X * H.transpose() + R;
    const Mat K = X * H.transpose() * S.inverse();
    converged = normalised_radius(F * (Mat::Identity(n, n) - K * H), X) < 1.0;
  }
  if (!converged || !X.allFinite())
    throw InputError(what +
                     ": the measured sensors do not observe every unstable or undamped motion of "
                     "the model (the filter's Riccati equation has no solution); measure more, or "
                     "a coordinate that sees the rigid motion");
  return X;
}

namespace {

void check_positive(double x, const std::string& what, const std::string& expected) {
  if (!(std::isfinite(x) && x > 0))
    throw InputError(what + " = " + num_text(x) + ": expected " + expected);
}

}  // namespace

Estimator::Estimator(std::shared_ptr<const Model> model, const EstimatorConfig& config)
    : model_(std::move(model)), cfg_(config) {
  const Model& md = *model_;
  nq_ = md.nq(), nu_ = md.nu(), ny_ = md.ny(), m_ = static_cast<int>(cfg_.use.size());
  const int N = 2 * nq_;
  if (m_ == 0) throw InputError("estimator: no measured sensor (--use lists the measured ones)");
  for (int i = 0; i < m_; ++i) {
    const int s = cfg_.use[i];
    if (s < 0 || s >= ny_)
      throw InputError("estimator: sensor index " + std::to_string(s) + " is not a sensor of " +
                       md.name());
    for (int j = 0; j < i; ++j)
      if (cfg_.use[j] == s)
        throw InputError("estimator: sensor '" + md.sensors()[s].name + "' is listed twice");
    needs_accel_ = needs_accel_ || md.sensors()[s].level == Level::acceleration;
  }
  if (static_cast<int>(cfg_.sigma.size()) != m_)
    throw InputError("estimator: " + std::to_string(cfg_.sigma.size()) +
                     " measurement noise values for " + std::to_string(m_) + " sensors");
  for (int i = 0; i < m_; ++i)
    check_positive(cfg_.sigma[i], "measurement noise of '" + md.sensors()[cfg_.use[i]].name + "'",
                   "a finite σ > 0 in the sensor's unit");
  check_positive(cfg_.rate_hz, "estimator rate", "a finite rate > 0 [Hz]");
  if (!(std::isfinite(cfg_.process_noise) && cfg_.process_noise > 0))
    throw InputError("process noise = " + num_text(cfg_.process_noise) +
                     ": expected a finite γ > 0 [W] (without process noise the filter would "
                     "trust its model alone and ignore the measurements)");
  if (cfg_.method == EstimatorMethod::high_gain)
    check_positive(cfg_.decay_rate, "high-gain decay rate", "a finite α > 0 [1/s]");
  check_positive(cfg_.initial_sigma_scale, "initial σ scale", "a finite factor > 0");
  if (cfg_.substeps < 0 || cfg_.substeps > 1000)
    throw InputError("estimator substeps = " + std::to_string(cfg_.substeps) +
                     ": expected 0 (automatic) .. 1000");
  if (cfg_.q0.size() == 0) cfg_.q0 = md.initial_q();
  if (cfg_.v0.size() == 0) cfg_.v0 = md.initial_v();
  if (cfg_.q0.size() != nq_ || cfg_.v0.size() != nq_)
    throw InputError("estimator: the initial estimate has " + std::to_string(cfg_.q0.size()) +
                     " coordinates and " + std::to_string(cfg_.v0.size()) + " velocities; " +
                     md.name() + " has " + std::to_string(nq_));
  if (!cfg_.q0.allFinite() || !cfg_.v0.allFinite())
    throw InputError("estimator: the initial estimate is not finite");

  auto vec = [](Vec& v, int n) { v = Vec::Zero(n); };
  auto mat = [](Mat& m, int r, int c) { m = Mat::Zero(r, c); };
  vec(xp_, N), vec(xc_, N), vec(x0_, N), vec(innov_, m_), vec(sv_, m_);
  vec(zero_, nq_), vec(r0_, nq_), vec(col_, nq_), vec(a_, nq_);
  vec(k1_, N), vec(k2_, N), vec(k3_, N), vec(k4_, N), vec(xt_, N), vec(yall_, ny_), vec(yuse_, m_);
  mat(M_, nq_, nq_), mat(Minv_, nq_, nq_), mat(Rq_, nq_, nq_), mat(Rv_, nq_, nq_);
  mat(Hx_, m_, N), mat(Hall_, ny_, N);
  mat(HP_, ny_, N), mat(A_, N, N), mat(G_, N, N), mat(Qs_, N, N), mat(Qc_, N, N), mat(T_, N, N),
      mat(T2_, N, N), mat(R_, m_, m_), mat(S_, m_, m_), mat(K_, N, m_), mat(IKH_, N, N),
      mat(W_, m_, N), mat(PH_, N, m_), mat(KR_, N, m_), mat(Pp_, N, N), mat(Pc_, N, N);
  ldlt_ = Eigen::LDLT<Mat>(nq_);
  llt_ = Eigen::LLT<Mat>(m_);
  dq_.assign(nq_, Dual1(0.0)), dv_.assign(nq_, Dual1(0.0)), da_.assign(nq_, Dual1(0.0));
  du_.assign(std::max(1, nu_), Dual1(0.0)), dr_.assign(nq_, Dual1(0.0));
  dy_.assign(std::max(1, ny_), Dual1(0.0));
  for (int i = 0; i < m_; ++i) R_(i, i) = cfg_.sigma[i] * cfg_.sigma[i];
  x0_ << cfg_.q0, cfg_.v0;

  // The linearisation at the initial state (input zero): substeps, the steady-state covariance
  // that scales P₀, and the high-gain design.
  const Vec u0 = Vec::Zero(std::max(1, nu_));
  const double h = 1.0 / cfg_.rate_hz;
  dynamics(0.0, x0_.data(), x0_.data() + nq_, u0.data());
  linearise(0.0, x0_, u0.data(), 1);
  if (!A_.allFinite())
    throw InputError("estimator: the model's linearisation at the initial state is not finite");
  substeps_ = cfg_.substeps;
  if (substeps_ == 0) {
    // RK4 at |λ| h_s ≤ 0.5 on the fastest eigenvalue: amplitude and phase errors ~1e-4 per step.
    const double lmax = A_.eigenvalues().cwiseAbs().maxCoeff();
    const double s = std::ceil(lmax * h / 0.5);
    if (!(s <= 1000))
      throw InputError("estimator: the model's fastest motion (|λ| = " + num_text(lmax) +
                       " 1/s) needs more than 1000 integration steps per sample at " +
                       num_text(cfg_.rate_hz) + " Hz");
    substeps_ = std::max(1, static_cast<int>(s));
  }
  substep_matrices(h / substeps_);
  Mat F = Mat::Identity(N, N), Qd = Mat::Zero(N, N);
  for (int i = 0; i < substeps_; ++i) {
    F = G_ * F;
    Qd = G_ * Qd * G_.transpose() + Qs_;
  }
  const Mat H0 = Hx_;
  std::string names;
  for (int s : cfg_.use) names += (names.empty() ? "" : ", ") + md.sensors()[s].name;
  const std::string what = "estimator on " + md.name() + " measuring " + names;
  Mat X;
  try {
    X = solve_filter_dare(F, H0, Qd, R_, what);
  } catch (const InputError&) {
    // A coordinate that enters nothing but through its rate (motor_electrical's charge, whose
    // rate is the current) is a pure integrator no sensor can see: no steady-state filter
    // exists. Said so by name, rather than sending the user to measure more.
    std::string ignorable;
    for (const ActuatorState& s : actuator_states(md)) {
      if (s.kind != ActuatorState::charge) continue;
      Vec e = Vec::Zero(N);
      e(s.coord) = 1;
      if ((F.col(s.coord) - e).cwiseAbs().maxCoeff() <= 1e-12 &&
          H0.col(s.coord).cwiseAbs().maxCoeff() == 0)
        ignorable +=
            (ignorable.empty() ? "" : ", ") + md.coordinates()[static_cast<size_t>(s.coord)];
    }
    if (ignorable.empty()) throw;
    throw InputError(what + ": " + ignorable +
                     ", the armature charge of motor_electrical, enters the model only through "
                     "its rate (the current): no sensor can see its value, and the filter has no "
                     "steady state; estimate on the model without that effect (its current's "
                     "torque then counts as process noise)");
  }
  P0_ = cfg_.initial_sigma_scale * cfg_.initial_sigma_scale * X;
  if (cfg_.initial_sigma.size() != 0 && cfg_.initial_sigma.size() != N)
    throw InputError("estimator: " + std::to_string(cfg_.initial_sigma.size()) + " initial σ for " +
                     std::to_string(N) + " state entries");
  for (Eigen::Index i = 0; i < cfg_.initial_sigma.size(); ++i) {
    const double s = cfg_.initial_sigma(i);
    if (!std::isfinite(s) || s < 0)
      throw InputError("estimator: initial σ " + num_text(s) + ": expected >= 0");
    if (s == 0) continue;
    P0_.row(i).setZero();
    P0_.col(i).setZero();
    P0_(i, i) = s * s;
  }

  if (cfg_.method == EstimatorMethod::high_gain) {
    // Steady-state gain of the dynamics scaled by e^{αh}: Φ₀(I − K H₀) then has spectral radius
    // ≤ e^{−αh}.
    const double grow = std::exp(cfg_.decay_rate * h);
    Mat Xh;
    try {
      Xh = solve_filter_dare(F * grow, H0, Qd, R_, what);
    } catch (const InputError&) {
      throw InputError(what + ": no gain gives the decay rate α = " + num_text(cfg_.decay_rate) +
                       " 1/s: a motion the measured sensors do not observe decays slower than "
                       "that (lower --decay-rate, or measure it)");
    }
    const Mat Sh = H0 * Xh * H0.transpose() + R_;
    Kfix_ = (Sh.partialPivLu().solve(H0 * Xh)).transpose();
    const Mat Gx = F * (Mat::Identity(N, N) - Kfix_ * H0);
    // in the normalised state z = X^{-1/2} e
    rho_ = normalised_radius(Gx, X);
    const auto [Xh12, Xmh12] = sqrt_and_inverse(X);
    const Mat Gc = Xmh12 * Gx * Xh12;
    // Lyapunov: Gcᵀ X_L Gc − X_L = −I by Smith's doubling; then V = eᵀ X_L e decreases under a
    // per-step perturbation ‖Δ‖ ≤ g ‖e‖ while g² p + 2 g c < 1 (p = ‖X_L‖, c = ‖X_L Gc‖).
    Mat XL = Mat::Identity(N, N), Ak = Gc;
    for (int it = 0; it < 64 && Ak.norm() > 1e-15; ++it) {
      XL += Ak.transpose() * XL * Ak;
      Ak = Ak * Ak;
    }
    const double p = Eigen::SelfAdjointEigenSolver<Mat>(0.5 * (XL + XL.transpose()))
                         .eigenvalues()
                         .cwiseAbs()
                         .maxCoeff();
    const double c = Eigen::JacobiSVD<Mat>(XL * Gc).singularValues()(0);
    lipschitz_ = (-c + std::sqrt(c * c + p)) / p * cfg_.rate_hz;
  }
  reset();
}

void Estimator::reset() {
  xc_ = x0_;
  xp_ = x0_;
  Pp_ = P0_;
  Pc_ = P0_;
  innov_.setZero();
  nis_ = 0;
}

void Estimator::accel(double t, const double* q, const double* v, const double* u, double* a) {
  // a = M(q)⁻¹ (−r(q, v, 0, u)); column j of M = r(q, v, e_j, u) − r(q, v, 0, u) (r is affine
  // in the accelerations)
  model_->residual(t, q, v, zero_.data(), u, r0_.data());
  for (int j = 0; j < nq_; ++j) {
    zero_[j] = 1.0;
    model_->residual(t, q, v, zero_.data(), u, col_.data());
    zero_[j] = 0.0;
    M_.col(j) = col_ - r0_;
  }
  ldlt_.compute(M_);
  Eigen::Map<Vec> out(a, nq_);
  out = -r0_;
  ldlt_.solveInPlace(out);
}

void Estimator::dynamics(double t, const double* q, const double* v, const double* u) {
  accel(t, q, v, u, a_.data());
  Minv_.setIdentity();
  ldlt_.solveInPlace(Minv_);
  for (int i = 0; i < nq_; ++i) dq_[i] = Dual1(q[i]), dv_[i] = Dual1(v[i]), da_[i] = Dual1(a_[i]);
  for (int i = 0; i < nu_; ++i) du_[i] = Dual1(u[i]);
  auto sweep = [&](std::vector<Dual1>& X, Mat& J) {
    for (int j = 0; j < nq_; ++j) {
      X[j].d = 1.0;
      model_->residual(t, dq_.data(), dv_.data(), da_.data(), du_.data(), dr_.data());
      X[j].d = 0.0;
      for (int i = 0; i < nq_; ++i) J(i, j) = dr_[i].d;
    }
  };
  sweep(dq_, Rq_);
  sweep(dv_, Rv_);
  A_.setZero();
  A_.topRightCorner(nq_, nq_).setIdentity();
  A_.bottomLeftCorner(nq_, nq_).noalias() -= Minv_ * Rq_;
  A_.bottomRightCorner(nq_, nq_).noalias() -= Minv_ * Rv_;
}

void Estimator::linearise(double t, const Vec& x, const double* u, int sensors) {
  const double* q = x.data();
  const double* v = x.data() + nq_;
  if (sensors == 1 && !needs_accel_) {
    // the used sensors' Jacobian only: none of them depends on the accelerations (or on A)
    for (int i = 0; i < nq_; ++i) dq_[i] = Dual1(q[i]), dv_[i] = Dual1(v[i]), da_[i] = Dual1(0.0);
  } else {
    dynamics(t, q, v, u);
  }
  if (sensors == 0) return;
  // Sensor Jacobians: ∂y/∂q, ∂y/∂v and, through the accelerations, ∂y/∂a ∂a/∂x.
  const bool all = sensors == 2;
  Mat& H = all ? Hall_ : Hx_;
  const int rows = all ? ny_ : m_;
  auto row_of = [&](int i) { return all ? i : cfg_.use[i]; };
  bool with_a = all || needs_accel_;
  H.setZero();
  for (int pass = 0; pass < (with_a ? 3 : 2); ++pass) {
    std::vector<Dual1>& X = pass == 0 ? dq_ : pass == 1 ? dv_ : da_;
    for (int j = 0; j < nq_; ++j) {
      X[j].d = 1.0;
      model_->outputs(dq_.data(), dv_.data(), da_.data(), dy_.data());
      X[j].d = 0.0;
      for (int i = 0; i < rows; ++i) {
        const double d = dy_[row_of(i)].d;
        if (pass < 2)
          H(i, pass * nq_ + j) = d;
        else
          for (int c = 0; c < 2 * nq_; ++c) H(i, c) += d * A_(nq_ + j, c);
      }
    }
  }
  // (values at the point, from the last pass)
  for (int i = 0; i < ny_; ++i) yall_[i] = dy_[i].v;
  for (int i = 0; i < m_; ++i) yuse_[i] = dy_[cfg_.use[i]].v;
}

void Estimator::substep_matrices(double hs) {
  // One RK4 step of ẋ = A x: G = I + hA + (hA)²/2 + (hA)³/6 + (hA)⁴/24, by Horner.
  T_.setIdentity();
  T_ += (hs / 4) * A_;
  T2_.setIdentity();
  T2_.noalias() += (hs / 3) * A_ * T_;
  T_.setIdentity();
  T_.noalias() += (hs / 2) * A_ * T2_;
  G_.setIdentity();
  G_.noalias() += hs * A_ * T_;
  // Its process noise: Qc = [0 0; 0 γ M⁻¹], ∫₀ʰ (I + Aτ) Qc (I + Aτ)ᵀ dτ over the substep
  // (first order in the transition, positive semi-definite by construction).
  Qc_.setZero();
  Qc_.bottomRightCorner(nq_, nq_) = cfg_.process_noise * Minv_;
  T_.noalias() = A_ * Qc_;
  Qs_ = hs * Qc_;
  Qs_ += (0.5 * hs * hs) * T_;
  Qs_ += (0.5 * hs * hs) * T_.transpose();
  Qs_.noalias() += (hs * hs * hs / 3) * T_ * A_.transpose();
}

void Estimator::predict_mean(double t, const double* u) {
  const double hs = 1.0 / (cfg_.rate_hz * substeps_);
  auto f = [&](double tt, const Vec& x, Vec& k) {
    k.head(nq_) = x.tail(nq_);
    accel(tt, x.data(), x.data() + nq_, u, k.data() + nq_);
  };
  xp_ = xc_;
  for (int s = 0; s < substeps_; ++s) {
    const double ts = t + s * hs;
    f(ts, xp_, k1_);
    xt_ = xp_ + (0.5 * hs) * k1_;
    f(ts + 0.5 * hs, xt_, k2_);
    xt_ = xp_ + (0.5 * hs) * k2_;
    f(ts + 0.5 * hs, xt_, k3_);
    xt_ = xp_ + hs * k3_;
    f(ts + hs, xt_, k4_);
    xp_ += (hs / 6) * (k1_ + 2 * k2_ + 2 * k3_ + k4_);
  }
}

void Estimator::measure(double t, const Vec& x, const double* u, Vec& y_use) {
  const double* q = x.data();
  const double* v = x.data() + nq_;
  if (needs_accel_) accel(t, q, v, u, a_.data());
  model_->outputs(q, v, needs_accel_ ? a_.data() : zero_.data(), yall_.data());
  for (int i = 0; i < m_; ++i) y_use[i] = yall_[cfg_.use[i]];
}

void Estimator::step(double t, const double* u, const double* y) {
  if (cfg_.method == EstimatorMethod::ekf) {
    // correct, with the sensor Jacobian at the prediction
    linearise(t, xp_, u, 1);
    for (int i = 0; i < m_; ++i) innov_[i] = y[i] - yuse_[i];
    PH_.noalias() = Pp_ * Hx_.transpose();
    S_ = R_;
    S_.noalias() += Hx_ * PH_;
    llt_.compute(S_);
    W_ = PH_.transpose();
    llt_.solveInPlace(W_);
    K_ = W_.transpose();
    sv_ = innov_;
    llt_.solveInPlace(sv_);
    nis_ = innov_.dot(sv_);
    xc_ = xp_;
    xc_.noalias() += K_ * innov_;
    // Joseph form: P = (I − K H) P (I − K H)ᵀ + K R Kᵀ
    IKH_.setIdentity();
    IKH_.noalias() -= K_ * Hx_;
    T_.noalias() = IKH_ * Pp_;
    Pc_.noalias() = T_ * IKH_.transpose();
    KR_.noalias() = K_ * R_;
    Pc_.noalias() += KR_ * K_.transpose();
    // predict: the covariance through the Jacobian at the corrected estimate, substep by substep
    linearise(t, xc_, u, 0);
    substep_matrices(1.0 / (cfg_.rate_hz * substeps_));
    Pp_ = Pc_;
    for (int s = 0; s < substeps_; ++s) {
      T_.noalias() = G_ * Pp_;
      Pp_.noalias() = T_ * G_.transpose();
      Pp_ += Qs_;
    }
    T_ = Pp_.transpose();
    Pp_ += T_;
    Pp_ *= 0.5;
  } else {
    measure(t, xp_, u, yuse_);
    for (int i = 0; i < m_; ++i) innov_[i] = y[i] - yuse_[i];
    xc_ = xp_;
    xc_.noalias() += Kfix_ * innov_;
    nis_ = 0;
  }
  predict_mean(t, u);
}

void Estimator::sensors(double t, const double* u, Vec& y, Vec& sigma_y) {
  if (y.size() != ny_ || sigma_y.size() != ny_)
    throw std::invalid_argument("Estimator::sensors: y and sigma_y need the model's " +
                                std::to_string(ny_) + " entries");
  if (cfg_.method == EstimatorMethod::ekf) {
    linearise(t, xc_, u, 2);
    HP_.noalias() = Hall_ * Pc_;
    for (int i = 0; i < ny_; ++i) {
      y[i] = yall_[i];
      sigma_y[i] = std::sqrt(std::max(0.0, HP_.row(i).dot(Hall_.row(i))));
    }
  } else {
    accel(t, xc_.data(), xc_.data() + nq_, u, a_.data());
    model_->outputs(xc_.data(), xc_.data() + nq_, a_.data(), yall_.data());
    y.noalias() = yall_;
    sigma_y.setZero();
  }
}

}  // namespace flexinv

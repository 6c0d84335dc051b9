// State estimation over any flexinv model: what the lab cannot measure (elastic coordinates,
// passive joints, the end-effector) from what it can (drive angles, a strain gauge).
//
// The state is x = (q, v) of the model, the input u is known (the recorded or commanded one,
// held over each sample period), and the measured sensors y = h(q, v, a(q, v, u)) are any of the
// model's sensors (acceleration-level ones through the accelerations the input causes). Both
// estimators run the same discrete loop at the sample rate, on the nonlinear model:
//
//   correct:  x̂_k = x̂_k⁻ + K_k (y_k − h(x̂_k⁻, u_k))
//   predict:  x̂_{k+1}⁻ = Φ(x̂_k, u_k)     (classical RK4 in `substeps` steps of the period)
//
// * ekf — extended Kalman filter: K_k from the covariance P, propagated with the exact AD
//   Jacobians of the model at x̂_k (F = the RK4 step's polynomial in A h/s, applied s times).
//   Process noise: random generalised forces with covariance γ M(q) per unit time, i.e. the
//   accelerations receive white noise of spectral density γ M⁻¹ (unit-free: every mode is given
//   the same power, γ [W]); measurement noise R = diag(σ_j²). The ±σ of every coordinate and
//   every sensor come from P.
// * high_gain — seed 000's observer x̂̇ = f(x̂, u) + L (y − ŷ), in its sampled form: one constant
//   gain K designed on the linearisation (Φ₀, H₀) at the initial state so that every eigenvalue
//   of the error dynamics Φ₀ (I − K H₀) has modulus ≤ e^{−α h}, i.e. the linearised error
//   decays at least as e^{−α t} (α the prescribed decay rate, the "high gain"): K is the
//   steady-state Kalman gain of (Φ₀ e^{α h}, H₀) with the same Q and R, from the discrete Riccati
//   equation (structure-preserving doubling). The nonlinearity is then tolerated up to the
//   Lipschitz bound of the Lyapunov argument of seed 000 §4 (Eqs. 8–13), in its sampled form:
//   with P_L solving G_cᵀ P_L G_c − P_L = −I for the closed loop G_c = Φ₀ (I − K H₀), a
//   perturbation of each step with ‖Δ‖ ≤ g ‖e‖ keeps V = eᵀ P_L e decreasing while
//   g² ‖P_L‖ + 2 g ‖P_L G_c‖ < 1; lipschitz_margin is that g per unit time [1/s]. Norms are taken
//   in the state normalised by the design's steady-state covariance X (z = X^{-1/2} e), so that
//   coordinates in rad and m and their rates weigh alike.
//
// Everything step() touches is allocated by the constructor: it can run in a real-time loop.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "problems/model.hpp"

namespace flexinv {

enum class EstimatorMethod { ekf, high_gain };
/// "ekf" / "high_gain"; InputError naming `what` for anything else.
EstimatorMethod parse_estimator_method(const std::string& text, const std::string& what);
const char* estimator_method_name(EstimatorMethod m);

struct EstimatorConfig {
  EstimatorMethod method = EstimatorMethod::ekf;
  std::vector<int> use;             ///< measured sensors (model indices)
  std::vector<double> sigma;        ///< their noise σ (same order), each > 0
  double rate_hz = 1000;            ///< sample rate of u and y
  int substeps = 0;                 ///< RK4 steps per period; 0: from the fastest mode
  double process_noise = 1e-6;      ///< γ [W]: generalised-force noise covariance γ M per second
  double decay_rate = 20;           ///< high_gain: α [1/s]
  Vec q0, v0;                       ///< initial estimate (empty: the model's initial state)
  double initial_sigma_scale = 10;  ///< P₀ = scale² × the steady-state covariance at the start
  /// σ of the initial estimate per state entry (q then v; size 0 or 2 nq): entries > 0 replace
  /// that row and column of P₀ by σ² on the diagonal (a known initial uncertainty).
  Vec initial_sigma;
};

/// The discrete Riccati equation of the filter, P = F P Fᵀ − F P Hᵀ (H P Hᵀ + R)⁻¹ H P Fᵀ + Q
/// (a priori covariance), by structure-preserving doubling. InputError (with `what`) if it does
/// not converge (the measured sensors do not observe an unstable part of the model).
Mat solve_filter_dare(const Mat& F, const Mat& H, const Mat& Q, const Mat& R,
                      const std::string& what);

class Estimator {
 public:
  /// Checks the configuration (sizes, σ > 0, rates) with InputError naming the field.
  Estimator(std::shared_ptr<const Model> model, const EstimatorConfig& config);

  const Model& model() const { return *model_; }
  const EstimatorConfig& config() const { return cfg_; }
  int substeps() const { return substeps_; }
  int n() const { return 2 * nq_; }

  /// Back to the initial estimate and covariance.
  void reset();
  /// One sample at time t: correct with y (the measured sensors, config().use order) at input
  /// u, then predict to t + 1/rate with u held. Allocation-free.
  void step(double t, const double* u, const double* y);

  /// The corrected estimate of the last step (before the first: the initial one).
  const Vec& x() const { return xc_; }
  /// Its covariance (EKF; for high_gain, which has none, P₀ = the EKF's initial one, constant).
  const Mat& P() const { return Pc_; }
  /// Innovation y − ŷ⁻ of the last step and its normalised square eᵀ S⁻¹ e (NIS).
  const Vec& innovation() const { return innov_; }
  double nis() const { return nis_; }

  /// Every sensor of the model at the corrected estimate (with the accelerations of input u) and
  /// its σ from P (zero for high_gain). y and sigma_y must have the model's ny entries (then
  /// allocation-free).
  void sensors(double t, const double* u, Vec& y, Vec& sigma_y);

  // --- the high-gain design ---------------------------------------------------------------
  /// Spectral radius of the linearised error dynamics Φ₀ (I − K H₀) (≤ e^{−α h} by design).
  double error_spectral_radius() const { return rho_; }
  /// The Lipschitz margin G of the Lyapunov argument (see above).
  double lipschitz_margin() const { return lipschitz_; }
  const Mat& gain() const { return Kfix_; }

 private:
  void accel(double t, const double* q, const double* v, const double* u, double* a);
  /// A_ (and M_, Minv_, a_, the duals at the point) at (q, v, u).
  void dynamics(double t, const double* q, const double* v, const double* u);
  /// sensors 0: dynamics() at x; 1: Hx_ of the used sensors (and dynamics() only if one of them
  /// needs the accelerations); 2: dynamics() and Hall_ of every sensor.
  void linearise(double t, const Vec& x, const double* u, int sensors);
  void substep_matrices(double hs);  ///< G_ (one RK4 substep of A_) and Qs_ (its noise)
  void predict_mean(double t, const double* u);
  void measure(double t, const Vec& x, const double* u, Vec& y_use);  ///< used sensors at x

  std::shared_ptr<const Model> model_;
  EstimatorConfig cfg_;
  int nq_ = 0, nu_ = 0, m_ = 0, ny_ = 0, substeps_ = 1;
  bool needs_accel_ = false;  ///< a used sensor depends on the accelerations
  // state and covariance
  Vec xp_, xc_, x0_;
  Mat Pp_, Pc_, P0_;
  Vec innov_;
  double nis_ = 0;
  // workspaces (all sized by the constructor)
  Vec zero_, r0_, col_, a_, k1_, k2_, k3_, k4_, xt_, yall_, yuse_, sv_;
  Mat M_, Minv_, Rq_, Rv_, A_, Hx_, Hall_, HP_, G_, Qs_, Qc_, T_, T2_, R_, S_, K_, IKH_, W_, PH_,
      KR_;
  Eigen::LDLT<Mat> ldlt_;
  Eigen::LLT<Mat> llt_;
  std::vector<Dual1> dq_, dv_, da_, du_, dr_, dy_;
  // high gain
  Mat Kfix_;
  double rho_ = 0, lipschitz_ = 0;
};

}  // namespace flexinv

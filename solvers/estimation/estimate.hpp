// `flexinv estimate`: an estimator (estimator.hpp) run over a recording, writing the estimated
// coordinates, velocities and every sensor of the model (the end-effector too, though it was not
// measured), with ±σ for the EKF.
//
// Noise from the data where the request does not give it:
//  * measurement noise σ_j of each used column: its white-noise floor (noise_floor.hpp, fourth
//    differences, robust), at least q/√12 for a quantised column (an encoder's step q);
//  * process noise γ [W] (EKF): the smallest value at which the filter is consistent — the mean
//    of eᵀ S⁻¹ e over the record after the burn-in is at most the number of used sensors (as for
//    a filter whose model and noise are right: innovation consistency), and the measured sensors
//    the estimator does not use (held out) lie within their predicted spread: mean of
//    e² / (σ_ŷ² + σ²) at most 1. The second catches model error that the used sensors' noise
//    hides (a truncated model is not perfect, however quiet it looks). Bisection in log γ over
//    1e-16 … 1e4 W. No model is exact, whatever the data can show: γ is at least that of a
//    force error of `model_error` (1 %) of each input's RMS — the smallest γ with γ M ⪰ the
//    covariance rate (ε u_rms)² b bᵀ / rate of that white force error, Σ_i (ε u_rms,i)² bᵢᵀ M⁻¹ bᵢ
//    / rate, b the input's column of the equations (invariant to how an input is scaled). The
//    high-gain observer uses the same γ and σ to shape its gain.
#pragma once

#include <functional>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "solvers/estimation/estimator.hpp"
#include "solvers/identification/measurement.hpp"

namespace flexinv {

struct EstimateOptions {
  EstimatorMethod method = EstimatorMethod::ekf;
  std::vector<std::string> use;                       ///< measured sensors, by name
  std::vector<std::pair<std::string, double>> sigma;  ///< σ overrides, by sensor name
  double process_noise = -1;                          ///< γ [W]; < 0: from the data
  double model_error = 0.01;  ///< relative force error that sets γ's floor (data-derived γ only)
  double decay_rate = 20;     ///< high_gain α [1/s]
  int substeps = 0;           ///< 0: automatic
  Vec q0, v0;                 ///< initial estimate; empty: model's
  Vec initial_sigma;          ///< its σ per state entry (q then v), 0: from the steady state
                              ///< (estimator.hpp)
  double burn_in = 1.0;       ///< [s] left out of the consistency
  /// Called after each run of the process-noise search (each runs the filter over the record).
  std::function<void(const std::string&)> progress;
};

struct EstimateResult {
  std::string method;
  Vec t;
  Mat u;           ///< samples × nu: the inputs the estimator was given
  Mat x, sigma_x;  ///< samples × 2 nq: q then v (σ zero for high_gain, which has no covariance)
  Mat y, sigma_y;  ///< samples × ny: every sensor of the model
  Vec nis;         ///< normalised innovation squared per sample (EKF)
  std::vector<std::string> use;
  std::vector<double> sigma;              ///< σ of each used sensor
  std::vector<std::string> sigma_source;  ///< "data", "data (quantisation q/√12)", "given"
  double process_noise = 0;
  bool process_noise_estimated = false;
  double process_noise_floor = 0;         ///< from model_error
  bool process_noise_from_floor = false;  ///< the floor was above the consistent value
  /// "" or why the search ended at a bound: "upper" (even 1e4 W leaves the filter inconsistent:
  /// the model misses something large) or "lower" (consistent without any process noise)
  std::string process_noise_bound;
  double mean_nis = 0;  ///< after the burn-in (EKF)
  /// Measured sensors the estimator did not use, and the mean over them of e² / (σ_ŷ² + σ²)
  /// after the burn-in (1 for a consistent estimate; EKF).
  std::vector<std::string> held_out;
  double held_out_ratio = 0;
  int substeps = 0;
  std::vector<double> innovation_rms;  ///< per used sensor
  // high gain
  double decay_rate = 0, error_spectral_radius = 0, lipschitz_margin = 0;
};

/// InputError naming the sensor, the column, the data file for a sensor the model lacks or the
/// file does not hold, a σ override for a sensor not used, or a non-finite estimate.
EstimateResult estimate(std::shared_ptr<const Model> model, const Measurement& data,
                        const EstimateOptions& opt);

/// Column names of write_estimate_csv: t, the inputs, each coordinate c and c_dot (as in
/// trajectories), every sensor by name (sensor_<name> if it collides with an input or coordinate
/// column), then for the EKF sigma_<column> for each coordinate, velocity and sensor, and nis.
/// With its inputs and sensors by name, the file is itself a data file (validate reads it).
std::vector<std::string> estimate_columns(const Model& model, const EstimateResult& r);
void write_estimate_csv(const std::string& path, const Model& model, const EstimateResult& r);

}  // namespace flexinv

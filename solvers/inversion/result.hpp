// The result every inversion method returns: a trajectory on a uniform grid with all signals a
// controller needs, and a summary that proves it (equation residuals, replay error, timings).
//
// CSV/table layout (users rely on it): t, one column per input, per coordinate, per velocity
// (`<coordinate>_dot`), per sensor; t = 0 at the start of the path, pre-actuation negative.
#pragma once

#include <map>
#include <string>
#include <vector>

#include "problems/model.hpp"

namespace flexinv {

struct Trajectory {
  Vec t;
  Mat u, q, v, y;  ///< one row per sample
  std::vector<std::string> input_names, input_units, coordinate_names, coordinate_units;
  std::vector<std::string> sensor_names, sensor_units;

  /// Empty trajectory with names and units from the model, sized for N samples.
  static Trajectory for_model(const Model& model, Eigen::Index N);
  Eigen::Index samples() const { return t.size(); }
  std::vector<std::string> columns() const;
  std::vector<std::string> units() const;
  Mat table() const;
};

/// "q1_dot = nan at t = 0.25 s (sample 750)" for the first non-finite value, or "".
std::string first_non_finite(const Trajectory& tr);

/// How a solve ended. Only `converged` is usable; every other value names a numerical failure
/// (bad input and paths without a solution are not terminations: they throw InputError and
/// InfeasibleError before or while solving).
enum class Termination {
  not_solved,          ///< the summary of a solve that did not run
  converged,           ///< every sample solved, and the replay (if asked for) passed
  no_convergence,      ///< Newton or the BVP's iteration did not converge
  singular,            ///< a singular Jacobian stopped the iteration
  step_limit,          ///< an iteration, step or mesh budget ran out
  integrator_failure,  ///< the integrator stopped (error test or corrector failures)
  replay_failed,       ///< the trajectory was computed, but its replay did not run through
  non_finite,          ///< the result has a NaN or infinite value (the message says where)
};
/// "converged", "no_convergence", ... (the JSON and the store use these names).
const char* termination_name(Termination t);
Termination termination_from_name(const std::string& name);

/// What every solver reports (Ceres' Summary): the termination, whether the result is usable,
/// the proof (equation residual, path error, replay error) and the work.
struct Summary {
  std::string method;
  Termination termination = Termination::not_solved;
  std::string message;               ///< why it failed, or notes
  std::vector<std::string> outputs;  ///< sensors the path prescribes
  double t_start = 0, t_end = 0;     ///< grid range [s]
  double sample_rate_hz = 0;
  Eigen::Index samples = 0;
  double solve_time_s = 0, replay_time_s = 0;
  double residual_max = 0;          ///< max |equation residual| on the grid [N m or N]
  double path_error_max = 0;        ///< max |y_sel − y_d| on the grid
  double replay_error_max = -1;     ///< max |y_replay − y_d| on the grid, −1 if not replayed
  std::vector<double> peak_inputs;  ///< max |u_i|
  std::vector<double> rms_inputs;
  std::map<std::string, double> extra;  ///< method-specific numbers (iterations, ...)
  /// The trajectory may be played: every sample solved, and the replay passed if it ran.
  bool usable() const { return termination == Termination::converged; }
  /// "ok" when usable, else "failed" (the one-word status of the CLI, the store and the DDS reply).
  const char* status() const { return usable() ? "ok" : "failed"; }
  /// peak_inputs and rms_inputs from the input samples (one column per input).
  void set_input_stats(const Mat& u);
};

struct InversionResult {
  Trajectory trajectory;
  Summary summary;
};

}  // namespace flexinv

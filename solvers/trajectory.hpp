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

struct Summary {
  std::string method;
  std::string status = "failed";     ///< "ok" or "failed"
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
  bool ok() const { return status == "ok"; }
  /// peak_inputs and rms_inputs from the input samples (one column per input).
  void set_input_stats(const Mat& u);
};

struct InversionResult {
  Trajectory trajectory;
  Summary summary;
};

}  // namespace flexinv

// Replay: every inversion carries its own proof. The model is simulated forward under the computed
// input from the computed initial state, and the deviation of the prescribed sensors from the
// path is measured on the grid.
#pragma once

#include "problems/path.hpp"
#include "solvers/simulation/simulate.hpp"

namespace flexinv {

struct ReplayReport {
  bool ok = false;
  std::string message;
  double error_max = 0;  ///< max over the grid and the prescribed sensors of |y − y_d|
  double wall_time_s = 0;
  SimulationResult sim;
};

ReplayReport replay(const Model& model, const InputFunction& input, const Vec& q0, const Vec& v0,
                    const Vec& t, const Path& path, const std::vector<int>& outputs, double rtol,
                    const SolveControl* control = nullptr, long max_steps = 500000);

}  // namespace flexinv

// Side-by-side comparison of inversion methods (`flexinv compare`): every method inverts the same
// request, then the flexible model — or a second "truth" model, the plant — is driven by each
// feedforward input alone (no feedback) and what a lab would measure is reported:
//   * peak and RMS input per input;
//   * tracking error |y_sel − y_d| up to the end of the latest method's grid (max and RMS of the
//     error vector's norm);
//   * residual vibration: max |y_sel(t) − y_d(T)| after the path ends (t > T, through the
//     post-actuation interval and a settling window with the last input held);
//   * elastic energy of the plant (peak, and mean over the request grid).
// The plant starts at rest on the path's start (rest_state), as the arm does in the lab; inputs
// between samples are cubic Hermite interpolants of the returned samples.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "problems/request.hpp"
#include "solvers/inversion/result.hpp"
#include "solvers/simulation/control.hpp"
#include "solvers/simulation/simulate.hpp"

namespace flexinv {

struct CompareOptions {
  std::vector<std::string> methods{"rigid", "dae"};
  std::shared_ptr<const Model> plant;  ///< null: the request's model
  std::string plant_origin;            ///< for messages
  double settle = 1.0;                 ///< [s] simulated after the grid ends, last input held
  double rtol = 1e-10;                 ///< plant simulation tolerance
};

struct MethodComparison {
  std::string method;
  bool ok = false;
  std::string message;  ///< why the method or its plant run failed
  Summary summary;      ///< of the inversion
  std::vector<double> peak_input, rms_input;
  double track_max = 0, track_rms = 0;        ///< [output units]
  double residual_vibration = 0;              ///< [output units]
  double elastic_peak = 0, elastic_mean = 0;  ///< [J]
  Trajectory inversion;
  SimulationResult plant_run;  ///< on the extended grid
  Mat y_plant;                 ///< prescribed sensors of the plant, one row per sample
  Vec elastic;                 ///< elastic energy of the plant per sample [J]
  Mat input;                   ///< the input played on the comparison grid (request's order)
};

struct Comparison {
  std::string plant_name;
  std::vector<std::string> outputs, inputs;
  Vec t;   ///< one grid for all: from the earliest method's start (bvp may choose its own
           ///< pre-actuation) to the latest end, plus the settling window
  Mat yd;  ///< path on t, one column per output
  double path_end = 0;  ///< T, the end of the path [s]
  std::vector<MethodComparison> methods;
};

/// Runs every method (a method that fails is reported in its row, the others still run).
Comparison compare(const Request& req, const CompareOptions& opt, const SolveControl& control = {});

}  // namespace flexinv

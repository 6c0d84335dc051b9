// The candidates of a diagnosis: every effect (problems/effects.hpp) and every searched physical
// parameter of the model (Model::parameters) that the residual signatures of the baseline
// comparison point at, each with its parameters' start, bounds and the evidence in words.
//
// One proposer per effect; a candidate says what it changes in the model (effects added,
// parameters set) as a function of its parameters, so the fit builds each trial model directly
// (Model::with_parameters, with_effects) and the finding's model file is written once.
#pragma once

#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "problems/effects.hpp"
#include "solvers/identification/validate.hpp"

namespace flexinv {

/// What a candidate changes in the model.
struct ModelChange {
  std::vector<EffectSpec> add;                      ///< effects added to the model's list
  std::vector<std::pair<std::string, double>> set;  ///< parameters by name
  std::vector<EffectSpec> existing;  ///< if not empty: the model's own effects, refitted
};

struct Candidate {
  std::string effect;  ///< effect identifier, or parameter:<name>
  std::vector<std::string> names;
  std::vector<double> x0, lo, hi;
  std::function<ModelChange(const std::vector<double>&)> change;
  std::string evidence;
  std::string target;  ///< sensor (sensor_offset) or input (several inputs) it acts on
  std::vector<std::string> fixed;
  /// Optional closed-form post step (extra_mode gains): given the comparison of the built model,
  /// returns the cost on the fit part and may add parameters and amend the change.
  std::function<double(const std::vector<double>&, const DataComparison&,
                       std::vector<std::pair<std::string, double>>*, ModelChange*)>
      refine;
};

/// What the proposers read: the model, the recording, the baseline comparison and the fit part.
struct DiagnosisEvidence {
  const Model& model;
  const Measurement& data;
  const Validation& baseline;
  const std::vector<char>& fit;  ///< samples of the fit part
  double rate_hz;
};

/// Every candidate the baseline's signatures suggest, in a fixed order: the actuator effects of
/// each torque-balance channel, the unexplained resonances and the amplitude-dependent
/// stiffness, the model's searched parameters, one sensor offset per sensor.
std::vector<Candidate> propose_candidates(const DiagnosisEvidence& ev);

/// The entries of x where mask != 0.
Vec masked(const Vec& x, const std::vector<char>& mask);

}  // namespace flexinv

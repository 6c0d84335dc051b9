// Which physical effect is the model missing? (flexinv diagnose)
//
// 1. The model is compared with the recording (solvers/identification/validate.hpp): per channel
// NRMSE on the
//    *score* part of the record, and the residual signatures that
//    point at effects (residual hub torque against sign(velocity), velocity, acceleration; the lag
//    of the torque cross-correlation; residual spectral peaks with or without a model mode near
//    them; the mean of each sensor residual).
// 2. Every candidate effect (problems/effects.hpp) and every searched physical parameter of the
//    model (Model::parameters; candidates.hpp) is fitted — bounded NLopt (Subplex) from a start the
//    signatures give — on the *fit* part only (even blocks of the record), then scored on the score
//    part (odd blocks): no credit for overfitting. Interleaved blocks give both parts the same
//    excitation (a chirp would otherwise put its high frequencies in one part only).
// 3. Candidates are ranked by their relative improvement of the score minus a penalty per fitted
//    parameter. The verdict is the top candidate if that penalised improvement reaches
//    `min_improvement`, else "none": what is left is noise and what the model already has.
#pragma once

#include <functional>
#include <string>
#include <vector>

#include "problems/effects.hpp"
#include "solvers/identification/validate.hpp"

namespace flexinv {

struct Finding {
  std::string effect;  ///< effect identifier, or parameter:<name>
  std::string target;  ///< the sensor of a sensor_offset; the input of an actuator effect when the
                       ///< model has several
  std::vector<std::pair<std::string, double>> parameters, uncertainty;
  std::vector<std::string> fixed;  ///< parameters held (not identifiable), with their value text
  double score_fit = 0;            ///< mean NRMSE on the fit part after fitting
  double score_after = 0;          ///< mean NRMSE on the score part
  double improvement = 0;          ///< (baseline − after) / baseline on the score part
  double ranked = 0;               ///< improvement − penalty · parameters
  int evaluations = 0;
  std::string evidence;
  std::string model_yaml;  ///< the model file with this finding applied
};

struct DiagnoseOptions {
  ValidateOptions validate;
  /// Fit and score parts interleave in blocks of this length [s] (even blocks fit, odd ones
  /// score), so that both see the same kind of excitation; 0: max(1 s, record / 10).
  double block = 0;
  double penalty_per_parameter = 0.01;  ///< subtracted from the relative improvement
  double min_improvement = 0.2;         ///< the verdict needs at least this (see docs/diagnose.md)
  int max_evaluations = 60;             ///< per candidate
  std::function<void(const std::string&)> progress;  ///< one line per step, may be empty
};

struct Diagnosis {
  Validation baseline;
  std::vector<Finding> findings;  ///< ranked, best first
  std::string verdict = "none";
  std::string verdict_reason;
  std::vector<std::pair<double, double>> fit_blocks, score_blocks;  ///< [s]
  /// Series of the model after each of the first findings (same channels as the baseline).
  std::vector<std::pair<std::string, DataComparison>> after;
};

/// `model_yaml` is the model file's text (each finding's model file is written from it),
/// `origin` its name for messages.
Diagnosis diagnose(const std::string& model_yaml, const std::string& origin,
                   const Measurement& data, const DiagnoseOptions& opt);

}  // namespace flexinv

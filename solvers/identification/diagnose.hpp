// Which physical effect is the model missing? (flexinv diagnose)
//
// 1. The model is compared with the recording (solvers/identification/validate.hpp), and the
//    noise floor of every channel is estimated from the recording (noise_floor.hpp): the
//    residual a perfect model would still leave.
// 2. Every candidate effect (problems/effects.hpp) and every searched physical parameter of the
//    model (Model::parameters; candidates.hpp) is fitted — bounded NLopt (Subplex) from a start the
//    residual signatures give — on the whole record, and screened by what it removes of each
//    channel's residual above that channel's floor.
// 3. The best screened candidates are cross-validated: the record is cut into short blocks, block
//    b in fold b mod K; each fold is predicted by a refit on the other folds, so every block is
//    held out once and an excitation window (a chirp passage) is in the scored data.
// 4. Per channel, the share of the systematic residual (above the floor) that the held-out
//    predictions remove is the evidence. The verdict is the best candidate that removes enough of
//    it in some channel, consistently over the folds, and harms no channel; it names the
//    channels that carry the evidence. Otherwise "none": what is left is noise, what the model
//    already has, or something no candidate describes.
#pragma once

#include <functional>
#include <string>
#include <vector>

#include "problems/effects.hpp"
#include "solvers/identification/validate.hpp"

namespace flexinv {

/// What a finding does to one compared channel: mean squares of the residual (model − measured)
/// over the whole record, before (the model as given: nothing fitted, so nothing to hold out)
/// and after (cross-validated: each block predicted by the fit that did not see it), against
/// the channel's noise floor (noise_floor.hpp).
struct ChannelEvidence {
  std::string channel, unit;
  double floor = 0;       ///< noise floor [unit²]
  double before = 0;      ///< baseline [unit²]
  double after = 0;       ///< with the finding [unit²]
  double explained = 0;   ///< (before − after) / (before − floor): share of the systematic
                          ///< residual removed (0 where before is not above the floor)
  int folds_better = 0;   ///< folds in which this channel's held-out residual fell
  bool evidence = false;  ///< this channel carries the verdict's evidence
  bool harmed = false;    ///< this channel got worse beyond the rule's tolerance
};

struct Finding {
  std::string effect;  ///< effect identifier, or parameter:<name>
  std::string target;  ///< the sensor of a sensor effect; the input of an actuator effect when the
                       ///< model has several
  std::vector<std::pair<std::string, double>> parameters, uncertainty;
  std::vector<std::string> fixed;  ///< parameters held (not identifiable), with their value text
  std::vector<std::string> flags;  ///< a fit at its search bound, a physically implausible value
  /// The verdict only: the parameters of the model's own effects, refitted together with it
  /// ("viscous_friction(tau).b").
  std::vector<std::pair<std::string, double>> refitted;
  double score_fit = 0;    ///< mean NRMSE over the record after fitting on all of it
  double score_after = 0;  ///< mean NRMSE, cross-validated (in-sample if not cross-validated)
  double improvement = 0;  ///< (baseline − score_after) / baseline
  double explained = 0;    ///< best channel's ChannelEvidence::explained
  double ranked = 0;       ///< Σ_c ln(before_c / after_c) − penalty · parameters
  bool cross_validated = false;
  std::vector<ChannelEvidence> channels;
  std::vector<double> fold_explained;  ///< per fold, the best channel's explained share (spread)
  int evaluations = 0;
  std::string evidence;
  std::string model_yaml;  ///< the model file with this finding applied (fitted on all data)
  int candidate = -1;      ///< index of its candidate in the diagnosis (internal)
};

struct DiagnoseOptions {
  ValidateOptions validate;
  /// Length of the blocks the record is cut into [s]; block b belongs to fold b mod `folds`.
  /// 0: record / 50, at least 0.2 s (short blocks put every excitation window, e.g. one chirp
  /// passage, into several folds).
  double block = 0;
  int folds = 5;            ///< K of the K-fold cross-validation (every block is held out once)
  int cross_validate = 3;   ///< how many of the best screened candidates are cross-validated
  int cv_evaluations = 25;  ///< cost evaluations per fold refit
  double penalty_per_parameter = 0.01;  ///< subtracted from the rank (log-likelihood gain)
  /// The verdict's rule (docs/diagnose.md): in some channel whose baseline residual exceeds its
  /// noise floor by `min_excess` (mean squares, relative), the held-out predictions remove at
  /// least `min_explained` of the residual above the floor, and the channel's residual falls in
  /// at least `min_folds` folds (−1: all but one); no channel gets worse by more than `max_harm`
  /// of its baseline mean square.
  double min_explained = 0.3;
  double min_excess = 0.25;
  int min_folds = -1;
  double max_harm = 0.1;
  int max_evaluations = 60;  ///< per candidate, for the fit on the whole record
  /// Threads screening the candidates (each fitted on its own; the diagnosis does not depend on
  /// the count); 0: one per core.
  int threads = 0;
  std::function<void(const std::string&)> progress;  ///< one line per step, may be empty
};

struct Block {
  double from = 0, to = 0;  ///< [s]
  int fold = 0;
};

struct Diagnosis {
  Validation baseline;
  std::vector<double> noise_floor;  ///< per baseline channel [unit²]
  std::vector<Finding> findings;    ///< ranked, best first
  std::string verdict = "none";
  std::string verdict_reason;
  std::vector<std::string> evidence_channels;  ///< the channels that carry the verdict
  std::vector<Block> blocks;
  int folds = 0;
  /// Series of the model after each of the first findings (same channels as the baseline), by
  /// finding_label.
  std::vector<std::pair<std::string, DataComparison>> after;
};

/// "effect (target)", or the effect alone: what the report and the tables call a finding.
std::string finding_label(const Finding& f);

/// `model_yaml` is the model file's text (each finding's model file is written from it),
/// `origin` its name for messages.
Diagnosis diagnose(const std::string& model_yaml, const std::string& origin,
                   const Measurement& data, const DiagnoseOptions& opt);

}  // namespace flexinv

// A model validated against a recording (`flexinv validate`): the comparison of
// solvers/identification/data_comparison.hpp scored per channel, with the resonances of the
// measured and the model channels, and the exact modes of the free coordinates.
#pragma once

#include <string>
#include <vector>

#include "problems/model.hpp"
#include "solvers/identification/data_comparison.hpp"
#include "solvers/numerics/spectra.hpp"

namespace flexinv {

/// Error metrics of one channel on a window.
struct ChannelError {
  double nrmse = 0;
  double max_error = 0, t_max_error = 0;
};
ChannelError channel_error(const Vec& t, const Vec& measured, const Vec& model, double t_from,
                           double t_to);
/// The same on the samples where mask[k] != 0.
ChannelError channel_error(const Vec& t, const Vec& measured, const Vec& model,
                           const std::vector<char>& mask);

/// Peaks of a residual's spectrum that the diagnosis and the report mark: segments of at most
/// 2 s (0.5 Hz resolution), 4x above the running median, above 1 Hz, the 6 strongest.
std::vector<Peak> residual_peaks(const Vec& residual, double rate_hz);

/// Modes of the free coordinates with the driven ones held (what the comparison excites):
/// frequency [Hz] and damping ratio, from the linearisation at rest.
std::vector<Peak> held_modes(const Model& model, const std::vector<int>& driven);
/// All eigenvalues of that linearisation (real ones too: an armature's −R/L) [1/s].
Eigen::VectorXcd held_eigenvalues(const Model& model, const std::vector<int>& driven);

struct ChannelReport {
  std::string name, unit, kind;
  ChannelError error;                ///< on the scored window
  std::vector<Peak> measured_modes;  ///< resonances of the measured channel (Welch transfer)
  std::vector<Peak> model_modes;     ///< the same estimator on the model channel
};

/// A model compared with a recording.
struct Validation {
  DataComparison comparison;
  std::vector<ChannelReport> channels;
  std::vector<Peak> held_modes;  ///< exact modes of the free coordinates (driven ones held)
  double t_from = 0, t_to = 0;   ///< the record's span
  double score = 0;              ///< mean NRMSE over the compared channels
};

Validation validate(const Model& model, const Measurement& data, const ValidateOptions& opt);

}  // namespace flexinv

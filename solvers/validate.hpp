// Model versus measurement (flexinv validate), the basis of the diagnosis.
//
// A pinned arm has a free rigid-body mode, so a simulation driven by the measured torque drifts
// away from the recording within seconds. The comparison therefore splits the coordinates:
//
//  * driven coordinates — the ones a position sensor measures directly (the hub angle of a
//    flexible link, joint or motor angles of an arm). They follow the measurement, smoothed and
//    differentiated twice by a Savitzky–Golay filter (order 4, default window 31 samples).
//  * free coordinates — everything else (beam modes, unmeasured springs, the current of a
//    motor_electrical effect, an extra_mode). They are integrated from rest through their own
//    equations of motion, driven by the measured motion of the driven ones and by the recorded
//    input (implicit trapezoidal rule with the exact Jacobian, substeps so that the fastest
//    model mode has ω·h ≤ 0.25).
//
// Two kinds of channel are compared then: every sensor of the data file that is not a driving
// sensor (strain, tip acceleration, …), and the *torque balance* of each driven coordinate an
// input acts on: the generalized force the actuator model delivers from the recorded command
// (through delay, saturation, motor electrics) against the force the mechanics need for the
// measured motion (inertia, springs, friction). Both torque series are smoothed by the same
// filter, so the comparison sees the same bandwidth on both sides. Channel errors are NRMSE:
// RMS(model − measured) / RMS(measured − its mean), on a chosen time window.
#pragma once

#include <string>
#include <vector>

#include "problems/model.hpp"

namespace flexinv {

/// A measured run: the model's inputs and the sensors the file has, on a uniform time grid.
struct Measurement {
  std::string origin;
  Vec t;
  Mat u;                          ///< samples × nu, in the model's input order
  std::vector<int> sensor_index;  ///< model sensor indices of the measured columns
  Mat y;                          ///< samples × measured sensors
  double rate_hz() const { return t.size() > 1 ? (t.size() - 1) / (t(t.size() - 1) - t(0)) : 0; }
};

/// Reads a data CSV (DESIGN.md): `t`, one column per model input, one per measured sensor; other
/// columns are ignored. Errors name the file, column, row and value.
Measurement load_measurement(const std::string& csv_path, const Model& model);

struct ValidateOptions {
  int smoothing_window = 31;  ///< Savitzky–Golay window [samples], odd
  /// How the recorded command acted between samples: held (a digital controller's output, the
  /// default) or linear.
  bool input_hold = true;
  double t_from = -1e300, t_to = 1e300;  ///< window the errors are computed on
  std::vector<char> score_mask;  ///< if not empty: the samples errors are computed on instead
  /// Savitzky–Golay window for the joint angle a backlash gap is estimated against [samples].
  int gap_window = 11;
};

/// One compared series.
struct Channel {
  std::string name, unit;
  std::string kind;  ///< "sensor" or "torque_balance"
  Vec measured, model;
  int coord = -1;     ///< torque_balance: the driven coordinate
  std::string input;  ///< torque_balance: the input acting on it
};

struct DataComparison {
  Vec t;
  std::vector<Channel> channels;
  std::vector<std::string> driving_sensors;  ///< measured sensors that drive coordinates
  std::vector<int> driven;                   ///< driven coordinate indices
  Mat q, v, a;                               ///< full motion, samples × nq
  std::string approach;                      ///< the paragraph the report shows
};

/// Drives the model by the measured motion of the directly measured coordinates and compares.
/// Throws InputError if no sensor measures a coordinate directly.
DataComparison compare_to_measurement(const Model& model, const Measurement& data,
                                      const ValidateOptions& opt = {});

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

/// The Welch segment used for a record: a power of two, at most a quarter of the samples and
/// 8 s of data, at least 256.
int welch_segment(Eigen::Index samples, double rate_hz);

/// Amplitude spectrum (Welch, Hann windows, 50 % overlap) of a uniformly sampled signal with its
/// mean removed; `segment` samples per window (a power of two is fastest).
struct Spectrum {
  Vec f, amplitude;  ///< [Hz], √PSD
};
Spectrum welch(const Vec& x, double rate_hz, int segment);
/// Frequency response |S_xy/S_xx| of y to x by Welch cross spectra, with the same frequency grid.
Spectrum transfer(const Vec& x, const Vec& y, double rate_hz, int segment);

/// A resonance: frequency and damping ratio from the half-power bandwidth of a spectral peak.
struct Peak {
  double f_hz = 0, zeta = 0, amplitude = 0, prominence = 0;
};
/// Peaks standing `min_prominence` times above the running median of the spectrum, strongest
/// first, at most `max_peaks`.
std::vector<Peak> find_peaks(const Spectrum& s, double min_prominence, int max_peaks,
                             double f_min = 0);

/// Peaks of a residual's spectrum that the diagnosis and the report mark: segments of at most
/// 2 s (0.5 Hz resolution), 4x above the running median, above 1 Hz, the 6 strongest.
std::vector<Peak> residual_peaks(const Vec& residual, double rate_hz);

/// Modes of the free coordinates with the driven ones held (what the comparison excites):
/// frequency [Hz] and damping ratio, from the linearisation at rest.
std::vector<Peak> held_modes(const Model& model, const std::vector<int>& driven);
/// All eigenvalues of that linearisation (real ones too: an armature's −R/L) [1/s].
Eigen::VectorXcd held_eigenvalues(const Model& model, const std::vector<int>& driven);

/// Savitzky–Golay smoothing (order 4) of uniformly sampled x: derivative `deriv` (0, 1, 2).
Vec savitzky_golay(const Vec& x, double dt, int window, int deriv);
/// The filter K that the Savitzky–Golay second derivative applies to the accelerations:
/// savitzky_golay(x, dt, window, 2) ≈ acceleration_filter(ẍ, window) away from the ends.
Vec acceleration_filter(const Vec& g, int window);

}  // namespace flexinv

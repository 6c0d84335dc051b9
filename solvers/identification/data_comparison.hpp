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
#include "solvers/identification/measurement.hpp"

namespace flexinv {

struct ValidateOptions {
  int smoothing_window = 31;  ///< Savitzky–Golay window [samples], odd
  /// How the recorded command acted between samples: held (a digital controller's output, the
  /// default) or linear.
  bool input_hold = true;
  std::vector<char> score_mask;  ///< if not empty: the samples errors are computed on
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

}  // namespace flexinv

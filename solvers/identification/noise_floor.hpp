// The noise floor of each compared channel: the mean-square residual that a perfect model would
// still leave, estimated from the recording itself (no repeated runs needed).
//
//  * White noise of a recorded column: from its fourth differences, which remove any motion
//    slower than about a tenth of the sample rate (for white noise n, Var Δ⁴n = 70 σ²), taken
//    robustly (median absolute deviation, so impacts and steps do not count as noise); a
//    quantised column (an encoder) has at least the quantisation noise q²/12 (q its step) on the
//    share of samples where its count changes (a resting encoder's error is constant).
//  * A sensor channel's floor: its own white noise, plus what the noise of the driving sensors
//    does to the model side (the model is driven by the measured hub motion, so encoder noise
//    reaches the strain and acceleration channels through the beam).
//  * A torque-balance channel's floor: what the driving sensors' noise does to the needed torque
//    (the second derivative of a quantised angle is the noisiest signal of the comparison).
// The propagation is measured, not modelled: the comparison is run once more with the driving
// columns perturbed by white noise of their estimated σ (fixed seed), and the mean-square change
// of each channel's residual is its propagated part.
#pragma once

#include <vector>

#include "solvers/identification/data_comparison.hpp"

namespace flexinv {

/// The step of a quantised signal (an encoder's count), or 0 if it is not quantised: the
/// smallest change between samples, of which (nearly) every change is a multiple.
double quantisation_step(const Vec& y);

/// σ of the white noise in a sampled signal (see above); 0 for a signal without any.
double white_noise_sigma(const Vec& y);

/// Per channel of `baseline` (same order): the noise floor as a mean square [unit²].
std::vector<double> noise_floor(const Model& model, const Measurement& data,
                                const ValidateOptions& opt, const DataComparison& baseline);

}  // namespace flexinv

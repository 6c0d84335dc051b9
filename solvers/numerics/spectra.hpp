// Spectra of uniformly sampled signals: Welch amplitude spectra and transfer estimates, and the
// resonances (frequency and damping ratio) of their peaks.
#pragma once

#include <vector>

#include "solvers/numerics/types.hpp"

namespace flexinv {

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

}  // namespace flexinv

#include "solvers/identification/validate.hpp"

#include <algorithm>
#include <cmath>
#include <complex>
#include <cstdio>
#include <cstdlib>
#include <unsupported/Eigen/FFT>

#include "problems/effects.hpp"
#include "problems/errors.hpp"
#include "problems/signal.hpp"
#include "problems/text.hpp"

namespace flexinv {

ChannelError channel_error(const Vec& t, const Vec& measured, const Vec& model, double t_from,
                           double t_to) {
  std::vector<char> mask(static_cast<size_t>(t.size()));
  for (Eigen::Index k = 0; k < t.size(); ++k) mask[k] = t(k) >= t_from && t(k) <= t_to;
  return channel_error(t, measured, model, mask);
}

ChannelError channel_error(const Vec& t, const Vec& measured, const Vec& model,
                           const std::vector<char>& mask) {
  ChannelError e;
  double se = 0, sm = 0, sm2 = 0;
  long n = 0;
  for (Eigen::Index k = 0; k < t.size(); ++k) {
    if (!mask[k]) continue;
    const double d = model(k) - measured(k);
    se += d * d;
    sm += measured(k);
    sm2 += measured(k) * measured(k);
    ++n;
    if (std::abs(d) > e.max_error) {
      e.max_error = std::abs(d);
      e.t_max_error = t(k);
    }
  }
  if (n == 0) return e;
  const double var = std::max(sm2 / n - (sm / n) * (sm / n), 0.0);
  const double ref = var > 0 ? std::sqrt(var) : std::max(std::sqrt(sm2 / n), 1e-300);
  e.nrmse = std::sqrt(se / n) / ref;
  return e;
}

std::vector<Peak> residual_peaks(const Vec& residual, double rate_hz) {
  const int seg = std::min(welch_segment(residual.size(), rate_hz), static_cast<int>(2 * rate_hz));
  return find_peaks(welch(residual, rate_hz, seg), 4.0, 6, 1.0);
}

Eigen::VectorXcd held_eigenvalues(const Model& model, const std::vector<int>& driven) {
  const int nq = model.nq();
  std::vector<int> F;
  for (int j = 0; j < nq; ++j)
    if (std::find(driven.begin(), driven.end(), j) == driven.end()) F.push_back(j);
  const int nf = static_cast<int>(F.size());
  if (nf == 0) return Eigen::VectorXcd();
  Mat dq, dv, da;
  Vec z = Vec::Zero(nq);
  model.residual_jacobians(0.0, model.initial_q(), z, z, Vec::Zero(model.nu()), &dq, &dv, &da,
                           nullptr);
  Mat K(nf, nf), D(nf, nf), M(nf, nf);
  for (int i = 0; i < nf; ++i)
    for (int j = 0; j < nf; ++j) {
      K(i, j) = dq(F[i], F[j]);
      D(i, j) = dv(F[i], F[j]);
      M(i, j) = da(F[i], F[j]);
    }
  Mat A = Mat::Zero(2 * nf, 2 * nf);
  A.topRightCorner(nf, nf).setIdentity();
  Eigen::PartialPivLU<Mat> lu(M);
  A.bottomLeftCorner(nf, nf) = -lu.solve(K);
  A.bottomRightCorner(nf, nf) = -lu.solve(D);
  return Eigen::EigenSolver<Mat>(A).eigenvalues();
}

std::vector<Peak> held_modes(const Model& model, const std::vector<int>& driven) {
  std::vector<Peak> out;
  const Eigen::VectorXcd ev = held_eigenvalues(model, driven);
  for (Eigen::Index i = 0; i < ev.size(); ++i) {
    const std::complex<double> l = ev(i);
    if (l.imag() <= 1e-9 * std::abs(l)) continue;  // one of each pair; real ones are not modes
    Peak p;
    p.f_hz = std::abs(l) / (2 * M_PI);
    p.zeta = -l.real() / std::abs(l);
    out.push_back(p);
  }
  std::sort(out.begin(), out.end(), [](const Peak& a, const Peak& b) { return a.f_hz < b.f_hz; });
  return out;
}

Validation validate(const Model& model, const Measurement& data, const ValidateOptions& opt) {
  Validation V;
  V.comparison = compare_to_measurement(model, data, opt);
  const DataComparison& c = V.comparison;
  V.t_from = data.t(0);
  V.t_to = data.t(data.t.size() - 1);
  V.held_modes = held_modes(model, c.driven);
  const double rate = data.rate_hz();
  const int seg = welch_segment(data.t.size(), rate);
  double s = 0;
  for (const Channel& ch : c.channels) {
    ChannelReport r{ch.name,
                    ch.unit,
                    ch.kind,
                    opt.score_mask.empty()
                        ? channel_error(c.t, ch.measured, ch.model, V.t_from, V.t_to)
                        : channel_error(c.t, ch.measured, ch.model, opt.score_mask),
                    {},
                    {}};
    if (ch.kind == "sensor") {
      // Only where the smoothed joint accelerations have content (the filter's pass band).
      const double f_max = 2.5 * rate / opt.smoothing_window;
      for (auto* modes : {&r.measured_modes, &r.model_modes}) {
        const Vec& y = modes == &r.measured_modes ? ch.measured : ch.model;
        // From three frequency bins up: the lowest mode the record length resolves (0.375 Hz
        // with the longest, 8 s segments).
        // The transfer from every driven coordinate's acceleration (each joint of an arm
        // excites its own modes); a peak seen from several counts once, the most prominent.
        std::vector<Peak> all;
        for (int j : c.driven)
          for (const Peak& p :
               find_peaks(transfer(Vec(c.a.col(j)), y, rate, seg), 3.0, 8, 3.0 * rate / seg))
            if (p.f_hz <= f_max) all.push_back(p);
        std::sort(all.begin(), all.end(),
                  [](const Peak& a, const Peak& b) { return a.prominence > b.prominence; });
        for (const Peak& p : all) {
          bool seen = false;
          for (const Peak& q : *modes) seen = seen || std::abs(q.f_hz - p.f_hz) < 0.05 * p.f_hz;
          if (!seen && modes->size() < 8) modes->push_back(p);
        }
        std::sort(modes->begin(), modes->end(),
                  [](const Peak& a, const Peak& b) { return a.f_hz < b.f_hz; });
      }
    }
    if (!std::isfinite(r.error.nrmse))
      throw InputError(data.origin + ": the score of channel " + ch.name + " is not finite (" +
                       num_text(r.error.nrmse) +
                       "): the model's response or the data leave double precision's range");
    s += r.error.nrmse;
    V.channels.push_back(std::move(r));
  }
  V.score = V.channels.empty() ? 0 : s / static_cast<double>(V.channels.size());
  return V;
}

}  // namespace flexinv

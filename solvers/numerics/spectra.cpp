#include "solvers/numerics/spectra.hpp"

#include <algorithm>
#include <cmath>
#include <complex>
#include <unsupported/Eigen/FFT>
#include <vector>

namespace flexinv {

namespace {
struct WelchSums {
  Vec f;
  Eigen::VectorXcd sxy;
  Vec sxx, syy;
};
WelchSums welch_sums(const Vec& x, const Vec& y, double rate, int seg) {
  const int n = static_cast<int>(x.size());
  seg = std::max(16, std::min(seg, n));
  const int hop = seg / 2, nf = seg / 2 + 1;
  Vec w(seg);
  for (int i = 0; i < seg; ++i) w(i) = 0.5 - 0.5 * std::cos(2 * M_PI * i / seg);
  const double wn = w.squaredNorm();
  WelchSums S{Vec(nf), Eigen::VectorXcd::Zero(nf), Vec::Zero(nf), Vec::Zero(nf)};
  for (int i = 0; i < nf; ++i) S.f(i) = i * rate / seg;
  Eigen::FFT<double> fft;
  const double mx = x.mean(), my = y.mean();
  int count = 0;
  std::vector<double> bx(seg), by(seg);
  std::vector<std::complex<double>> X, Y;
  for (int s0 = 0; s0 + seg <= n; s0 += hop, ++count) {
    for (int i = 0; i < seg; ++i) {
      bx[i] = (x(s0 + i) - mx) * w(i);
      by[i] = (y(s0 + i) - my) * w(i);
    }
    fft.fwd(X, bx);
    fft.fwd(Y, by);
    for (int i = 0; i < nf; ++i) {
      S.sxx(i) += std::norm(X[i]);
      S.syy(i) += std::norm(Y[i]);
      S.sxy(i) += std::conj(X[i]) * Y[i];
    }
  }
  const double scale = 2.0 / (rate * wn * std::max(count, 1));
  S.sxx *= scale;
  S.syy *= scale;
  S.sxy *= scale;
  return S;
}
}  // namespace

int welch_segment(Eigen::Index n, double rate) {
  int seg = 256;
  while (seg * 2 <= n / 4 && seg * 2 <= 8 * rate) seg *= 2;
  return seg;
}

Spectrum welch(const Vec& x, double rate_hz, int segment) {
  WelchSums S = welch_sums(x, x, rate_hz, segment);
  return {S.f, S.sxx.cwiseSqrt()};
}

Spectrum transfer(const Vec& x, const Vec& y, double rate_hz, int segment) {
  WelchSums S = welch_sums(x, y, rate_hz, segment);
  Vec h(S.f.size());
  for (Eigen::Index i = 0; i < h.size(); ++i)
    h(i) = S.sxx(i) > 0 ? std::abs(S.sxy(i)) / S.sxx(i) : 0.0;
  return {S.f, h};
}

std::vector<Peak> find_peaks(const Spectrum& s, double min_prominence, int max_peaks,
                             double f_min) {
  const int n = static_cast<int>(s.f.size());
  std::vector<Peak> out;
  if (n < 8) return out;
  const double df = s.f(1) - s.f(0);
  for (int i = 2; i + 2 < n; ++i) {
    const double A = s.amplitude(i);
    if (s.f(i) < f_min || !(A > s.amplitude(i - 1) && A >= s.amplitude(i + 1) &&
                            A > s.amplitude(i - 2) && A >= s.amplitude(i + 2)))
      continue;
    // Running median over ±30 % of the frequency (at least ±8 bins), the peak excluded.
    const int half = std::max(8, static_cast<int>(0.3 * s.f(i) / df));
    std::vector<double> around;
    for (int j = std::max(0, i - half); j <= std::min(n - 1, i + half); ++j)
      if (std::abs(j - i) > 2) around.push_back(s.amplitude(j));
    if (around.empty()) continue;
    std::nth_element(around.begin(), around.begin() + around.size() / 2, around.end());
    const double med = around[around.size() / 2];
    if (!(med > 0) || A < min_prominence * med) continue;
    Peak p;
    p.amplitude = A;
    p.prominence = A / med;
    // Parabolic interpolation of the peak, then the half-power points.
    const double l = s.amplitude(i - 1), r = s.amplitude(i + 1);
    const double den = l - 2 * A + r;
    p.f_hz = s.f(i) + (den != 0 ? 0.5 * (l - r) / den : 0.0) * df;
    const double hp = A / std::sqrt(2.0);
    double f1 = s.f(i), f2 = s.f(i);
    for (int j = i; j > 0; --j)
      if (s.amplitude(j - 1) < hp) {
        f1 = s.f(j - 1) + (hp - s.amplitude(j - 1)) / (s.amplitude(j) - s.amplitude(j - 1)) * df;
        break;
      }
    for (int j = i; j + 1 < n; ++j)
      if (s.amplitude(j + 1) < hp) {
        f2 = s.f(j) + (s.amplitude(j) - hp) / (s.amplitude(j) - s.amplitude(j + 1)) * df;
        break;
      }
    p.zeta = p.f_hz > 0 ? (f2 - f1) / (2 * p.f_hz) : 0;
    out.push_back(p);
  }
  std::sort(out.begin(), out.end(),
            [](const Peak& a, const Peak& b) { return a.prominence > b.prominence; });
  if (static_cast<int>(out.size()) > max_peaks) out.resize(max_peaks);
  return out;
}

}  // namespace flexinv

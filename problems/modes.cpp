#include "problems/modes.hpp"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <complex>
#include <limits>
#include <stdexcept>
#include <string>

#include "problems/errors.hpp"

namespace flexinv {

std::vector<ModeInfo> modal_analysis(const Model& model, const Vec& q,
                                     const std::vector<int>& held) {
  const int nfull = model.nq();
  Vec z = Vec::Zero(nfull), uz = Vec::Zero(model.nu());
  Mat Kf, Df, Mf;
  model.residual_jacobians(0.0, q, z, z, uz, &Kf, &Df, &Mf, nullptr);
  std::vector<int> free;
  for (int i = 0; i < nfull; ++i)
    if (std::find(held.begin(), held.end(), i) == held.end()) free.push_back(i);
  for (int h : held)
    if (h < 0 || h >= nfull)
      throw std::invalid_argument("modal_analysis: held coordinate " + std::to_string(h) +
                                  " of a model with " + std::to_string(nfull) + " coordinates");
  const int n = static_cast<int>(free.size());
  if (n == 0)
    throw InputError(model.name() + ": every coordinate is held: no motion is left to analyse");
  Mat K(n, n), D(n, n), M(n, n), P = Mat::Zero(nfull, n);  // P: free → all coordinates
  for (int i = 0; i < n; ++i) {
    P(free[i], i) = 1;
    for (int j = 0; j < n; ++j) {
      K(i, j) = Kf(free[i], free[j]);
      D(i, j) = Df(free[i], free[j]);
      M(i, j) = Mf(free[i], free[j]);
    }
  }
  K = 0.5 * (K + K.transpose());
  M = 0.5 * (M + M.transpose());
  Eigen::GeneralizedSelfAdjointEigenSolver<Mat> es(K, M);
  const Vec lam = es.eigenvalues();
  const double scale = std::sqrt(std::max(lam.cwiseAbs().maxCoeff(), 1e-300));
  Mat Yq;
  model.output_jacobians(q, z, z, &Yq, nullptr, nullptr);
  Yq = (Yq * P).eval();
  // The damped system's oscillating eigenvalues (one of each pair): a mode's damping ratio is
  // that of the pair nearest its undamped frequency, −Re λ / |λ| (φᵀDφ / 2ω is exact only for
  // modally damped models, and exceeds 1 where a damper on a motor meets a lightly damped link).
  Mat A = Mat::Zero(2 * n, 2 * n);
  A.topRightCorner(n, n).setIdentity();
  Eigen::PartialPivLU<Mat> lu(M);
  A.bottomLeftCorner(n, n) = -lu.solve(K);
  A.bottomRightCorner(n, n) = -lu.solve(D);
  std::vector<std::complex<double>> pairs;
  if (D.norm() > 0) {
    const Eigen::VectorXcd ev = Eigen::EigenSolver<Mat>(A, false).eigenvalues();
    for (Eigen::Index i = 0; i < ev.size(); ++i)
      if (ev(i).imag() > 1e-9 * std::abs(ev(i))) pairs.push_back(ev(i));
  }
  std::vector<bool> used(pairs.size(), false);
  std::vector<ModeInfo> out;
  for (int i = 0; i < n; ++i) {
    ModeInfo m;
    const double w = std::sqrt(std::max(lam[i], 0.0));
    m.unstable = lam[i] < -1e-12 * scale * scale;
    m.rigid = !m.unstable && w < 1e-6 * scale;
    if (m.unstable) m.growth_rate = std::sqrt(-lam[i]);
    m.freq_hz = (m.rigid || m.unstable) ? 0.0 : w / (2 * M_PI);
    m.shape = es.eigenvectors().col(i);
    Eigen::Index k;
    m.shape.cwiseAbs().maxCoeff(&k);
    if (m.shape[k] < 0) m.shape = -m.shape;
    if (!m.rigid && !m.unstable && D.norm() > 0) {
      int best = -1;
      for (size_t k = 0; k < pairs.size(); ++k)
        if (!used[k] && (best < 0 || std::abs(std::log(std::abs(pairs[k]) / w)) <
                                         std::abs(std::log(std::abs(pairs[best]) / w))))
          best = static_cast<int>(k);
      if (best >= 0 && std::abs(std::log(std::abs(pairs[best]) / w)) < std::log(2.0)) {
        used[best] = true;
        m.damping_ratio = -pairs[best].real() / std::abs(pairs[best]);
      } else {
        m.overdamped = true;  // no oscillating pair near it: the damping suppresses the mode
        m.damping_ratio = 1.0;
      }
    }
    m.sensor_values = Yq * m.shape;
    m.shape = (P * m.shape).eval();
    for (int s = 0; s < model.ny(); ++s)
      if (model.sensors()[s].level != Level::position)
        m.sensor_values[s] = std::numeric_limits<double>::quiet_NaN();
    out.push_back(std::move(m));
  }
  return out;
}

}  // namespace flexinv

#include "problems/modes.hpp"

#include <Eigen/Eigenvalues>
#include <cmath>
#include <limits>

namespace flexinv {

std::vector<ModeInfo> modal_analysis(const Model& model, const Vec& q) {
  const int n = model.nq();
  Vec z = Vec::Zero(n), uz = Vec::Zero(model.nu());
  Mat K, D, M;
  model.residual_jacobians(0.0, q, z, z, uz, &K, &D, &M, nullptr);
  K = 0.5 * (K + K.transpose());
  M = 0.5 * (M + M.transpose());
  Eigen::GeneralizedSelfAdjointEigenSolver<Mat> es(K, M);
  const Vec lam = es.eigenvalues();
  const double scale = std::sqrt(std::max(lam.cwiseAbs().maxCoeff(), 1e-300));
  Mat Yq;
  model.output_jacobians(q, z, z, &Yq, nullptr, nullptr);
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
    m.damping_ratio = (m.rigid || m.unstable) ? 0.0 : m.shape.dot(D * m.shape) / (2 * w);
    m.sensor_values = Yq * m.shape;
    for (int s = 0; s < model.ny(); ++s)
      if (model.sensors()[s].level != Level::position)
        m.sensor_values[s] = std::numeric_limits<double>::quiet_NaN();
    out.push_back(std::move(m));
  }
  return out;
}

}  // namespace flexinv

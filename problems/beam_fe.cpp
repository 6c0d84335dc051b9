#include "problems/beam_fe.hpp"

#include <Eigen/Eigenvalues>
#include <cmath>
#include <stdexcept>

namespace flexinv {

namespace {

// Cubic Hermite shape functions on ξ ∈ [0, 1] of an element of length h, k-th x-derivative.
Eigen::Vector4d hermite(double xi, double h, int k) {
  switch (k) {
    case 0:
      return {1 - 3 * xi * xi + 2 * xi * xi * xi, h * (xi - 2 * xi * xi + xi * xi * xi),
              3 * xi * xi - 2 * xi * xi * xi, h * (-xi * xi + xi * xi * xi)};
    case 1:
      return {(-6 * xi + 6 * xi * xi) / h, 1 - 4 * xi + 3 * xi * xi, (6 * xi - 6 * xi * xi) / h,
              -2 * xi + 3 * xi * xi};
    case 2:
      return {(-6 + 12 * xi) / (h * h), (-4 + 6 * xi) / h, (6 - 12 * xi) / (h * h),
              (-2 + 6 * xi) / h};
    case 3:
      return {12 / (h * h * h), 6 / (h * h), -12 / (h * h * h), 6 / (h * h)};
    default:
      throw std::invalid_argument("hermite: derivative order must be 0..3");
  }
}

// Four-point Gauss–Legendre rule mapped to [0, 1]: exact for the degree-6 mass integrand.
constexpr double kGaussX[4] = {0.5 * (1 - 0.8611363115940526), 0.5 * (1 - 0.3399810435848563),
                               0.5 * (1 + 0.3399810435848563), 0.5 * (1 + 0.8611363115940526)};
constexpr double kGaussW[4] = {0.5 * 0.3478548451374538, 0.5 * 0.6521451548625461,
                               0.5 * 0.6521451548625461, 0.5 * 0.3478548451374538};

}  // namespace

BeamFE::BeamFE(const BeamProperties& p) : p_(p) {
  if (!(p.E > 0 && p.I > 0 && p.rho > 0 && p.L > 0) || p.elements < 1)
    throw std::invalid_argument("BeamFE: E, I, rho, L must be > 0 and elements >= 1");
  const int n = ndof();
  const double h = p.L / p.elements;
  const double EI = p.E * p.I;
  Mww_ = Eigen::MatrixXd::Zero(n, n);
  Kww_ = Eigen::MatrixXd::Zero(n, n);
  a_ = Eigen::VectorXd::Zero(n);
  b_ = Eigen::VectorXd::Zero(n);
  for (int e = 0; e < p.elements; ++e) {
    // Global DOF of the element's four local unknowns; node 0 (the clamp) has none.
    int dof[4] = {2 * e - 2, 2 * e - 1, 2 * e, 2 * e + 1};
    for (int g = 0; g < 4; ++g) {
      const double xi = kGaussX[g], w = kGaussW[g] * h;
      const double x = (e + xi) * h;
      Eigen::Vector4d N = hermite(xi, h, 0), N2 = hermite(xi, h, 2);
      for (int i = 0; i < 4; ++i) {
        if (dof[i] < 0) continue;
        a_(dof[i]) += w * p.rho * N(i);
        b_(dof[i]) += w * p.rho * x * N(i);
        for (int j = 0; j < 4; ++j) {
          if (dof[j] < 0) continue;
          Mww_(dof[i], dof[j]) += w * p.rho * N(i) * N(j);
          Kww_(dof[i], dof[j]) += w * EI * N2(i) * N2(j);
        }
      }
    }
  }
}

Eigen::RowVectorXd BeamFE::shape(double x, int k) const {
  const double h = p_.L / p_.elements;
  Eigen::RowVectorXd s = Eigen::RowVectorXd::Zero(ndof());
  double xc = std::min(std::max(x, 0.0), p_.L);
  int e = std::min(static_cast<int>(xc / h), p_.elements - 1);
  Eigen::Vector4d N = hermite(xc / h - e, h, k);
  int dof[4] = {2 * e - 2, 2 * e - 1, 2 * e, 2 * e + 1};
  for (int i = 0; i < 4; ++i)
    if (dof[i] >= 0) s(dof[i]) = N(i);
  return s;
}

void BeamFE::pinned_matrices(const BeamAttachments& att, Eigen::MatrixXd& M,
                             Eigen::MatrixXd& K) const {
  const int n = ndof();
  const double L = p_.L;
  Eigen::RowVectorXd NL = shape(L, 0), dNL = shape(L, 1);
  M = Eigen::MatrixXd::Zero(n + 1, n + 1);
  K = Eigen::MatrixXd::Zero(n + 1, n + 1);
  M(0, 0) = att.J_hub + J0() + att.m_tip * L * L + att.J_tip;
  Eigen::VectorXd c = b_ + att.m_tip * L * NL.transpose() + att.J_tip * dNL.transpose();
  M.block(0, 1, 1, n) = c.transpose();
  M.block(1, 0, n, 1) = c;
  M.block(1, 1, n, n) = Mww_ + att.m_tip * NL.transpose() * NL + att.J_tip * dNL.transpose() * dNL;
  K.block(1, 1, n, n) = Kww_;
}

Eigen::VectorXd BeamFE::pinned_frequencies(const BeamAttachments& att) const {
  Eigen::MatrixXd M, K;
  pinned_matrices(att, M, K);
  Eigen::GeneralizedSelfAdjointEigenSolver<Eigen::MatrixXd> es(K, M);
  return es.eigenvalues().cwiseMax(0.0).cwiseSqrt();
}

Eigen::VectorXd BeamFE::clamped_frequencies(const BeamAttachments& att) const {
  Eigen::MatrixXd M, K;
  pinned_matrices(att, M, K);
  const int n = ndof();
  Eigen::GeneralizedSelfAdjointEigenSolver<Eigen::MatrixXd> es(K.bottomRightCorner(n, n),
                                                               M.bottomRightCorner(n, n));
  return es.eigenvalues().cwiseMax(0.0).cwiseSqrt();
}

namespace {
/// Columns i of the eigenvectors `first`.. normalised to φᵀ M_ww φ = ρL, tip deflection positive.
Eigen::MatrixXd normalised_shapes(const Eigen::MatrixXd& vectors, int first, int nm, int n,
                                  const Eigen::MatrixXd& Mww, const Eigen::RowVectorXd& NL,
                                  double rhoL) {
  Eigen::MatrixXd shapes(n, nm);
  for (int i = 0; i < nm; ++i) {
    Eigen::VectorXd phi = vectors.col(first + i).tail(n);
    double s = std::sqrt(rhoL / phi.dot(Mww * phi));
    if (NL.dot(phi) < 0) s = -s;
    shapes.col(i) = s * phi;
  }
  return shapes;
}
}  // namespace

Eigen::MatrixXd BeamFE::pinned_mode_shapes(const BeamAttachments& att, int nm,
                                           Eigen::VectorXd* omega) const {
  const int n = ndof();
  if (nm < 1 || nm > n) throw std::invalid_argument("pinned_mode_shapes: bad mode count");
  Eigen::MatrixXd M, K;
  pinned_matrices(att, M, K);
  Eigen::GeneralizedSelfAdjointEigenSolver<Eigen::MatrixXd> es(K, M);
  if (omega) *omega = es.eigenvalues().segment(1, nm).cwiseMax(0.0).cwiseSqrt();
  return normalised_shapes(es.eigenvectors(), 1, nm, n, Mww_, shape(p_.L, 0), p_.rho * p_.L);
}

Eigen::MatrixXd BeamFE::clamped_mode_shapes(const BeamAttachments& att, int nm,
                                            Eigen::VectorXd* omega) const {
  const int n = ndof();
  if (nm < 1 || nm > n) throw std::invalid_argument("clamped_mode_shapes: bad mode count");
  Eigen::MatrixXd M, K;
  pinned_matrices(att, M, K);
  Eigen::GeneralizedSelfAdjointEigenSolver<Eigen::MatrixXd> es(K.bottomRightCorner(n, n),
                                                               M.bottomRightCorner(n, n));
  if (omega) *omega = es.eigenvalues().head(nm).cwiseMax(0.0).cwiseSqrt();
  return normalised_shapes(es.eigenvectors(), 0, nm, n, Mww_, shape(p_.L, 0), p_.rho * p_.L);
}

}  // namespace flexinv

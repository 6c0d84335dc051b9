// LU factorisation with partial pivoting of the small dense systems solved once per model
// evaluation (the servo constraints' mass matrix: a few coordinates). Plain loops on storage
// kept between factorisations: at these sizes Eigen's general dynamic-size kernels spend more
// on set-up than on arithmetic.
#pragma once

#include <Eigen/Core>
#include <cmath>
#include <utility>
#include <vector>

namespace flexinv {

class SmallLU {
 public:
  SmallLU() = default;
  /// Factorises A (square) in place of the previous factors.
  void compute(const Eigen::MatrixXd& A) {
    const Eigen::Index n = A.rows();
    lu_ = A;
    perm_.resize(static_cast<size_t>(n));
    for (Eigen::Index k = 0; k < n; ++k) {
      Eigen::Index p = k;
      for (Eigen::Index i = k + 1; i < n; ++i)
        if (std::abs(lu_(i, k)) > std::abs(lu_(p, k))) p = i;
      perm_[static_cast<size_t>(k)] = static_cast<int>(p);
      if (p != k) lu_.row(k).swap(lu_.row(p));
      const double d = lu_(k, k);
      for (Eigen::Index i = k + 1; i < n; ++i) {
        const double l = lu_(i, k) /= d;
        for (Eigen::Index j = k + 1; j < n; ++j) lu_(i, j) -= l * lu_(k, j);
      }
    }
    inv_diag_.resize(n);  // (a solve multiplies: three solves per evaluation, a division each row)
    for (Eigen::Index k = 0; k < n; ++k) inv_diag_[k] = 1.0 / lu_(k, k);
  }
  /// Overwrites b with A⁻¹ b (non-finite if A was singular).
  template <class V>
  void solve_in_place(V& b) const {
    const Eigen::Index n = lu_.rows();
    for (Eigen::Index k = 0; k < n; ++k) std::swap(b[k], b[perm_[static_cast<size_t>(k)]]);
    for (Eigen::Index i = 1; i < n; ++i) {
      double s = b[i];
      for (Eigen::Index j = 0; j < i; ++j) s -= lu_(i, j) * b[j];
      b[i] = s;
    }
    for (Eigen::Index i = n - 1; i >= 0; --i) {
      double s = b[i];
      for (Eigen::Index j = i + 1; j < n; ++j) s -= lu_(i, j) * b[j];
      b[i] = s * inv_diag_[i];
    }
  }
  Eigen::VectorXd solve(Eigen::VectorXd b) const {
    solve_in_place(b);
    return b;
  }

 private:
  Eigen::MatrixXd lu_;
  Eigen::VectorXd inv_diag_;  // 1 / U(k, k)
  std::vector<int> perm_;     // row k was swapped with row perm_[k] at step k
};

}  // namespace flexinv

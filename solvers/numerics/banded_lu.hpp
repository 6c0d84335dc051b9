// LU factorisation with partial pivoting of banded matrices given as triplets (the collocation
// matrices of solvers/numerics/bvp_collocation.hpp).
#pragma once

#include <Eigen/SparseCore>
#include <algorithm>
#include <cmath>
#include <utility>
#include <vector>

#include "solvers/numerics/types.hpp"

namespace flexinv {

// LU with partial pivoting of a banded matrix (kl below, ku above the diagonal), rows stored as
// windows [i − kl, i + ku + kl] (room for the fill that pivoting brings, as in LAPACK's dgbtrf).
// For separated boundary conditions the collocation matrix, with the start conditions first and
// the end conditions last, is banded with kl + ku < 2n + 1: O(N n²) instead of a general sparse
// factorisation.
class BandedLU {
 public:
  bool factor(const std::vector<Eigen::Triplet<double>>& T, const std::vector<int>& perm, int N,
              int kl, int ku) {
    N_ = N, kl_ = kl, ku_ = ku, W_ = 2 * kl + ku + 1;
    band_.assign(static_cast<size_t>(N) * W_, 0.0);  // capacity kept: see storage()
    for (const auto& e : T) at(perm[e.row()], e.col()) += e.value();
    piv_.resize(N);
    for (int j = 0; j < N; ++j) {
      const int last = std::min(N - 1, j + kl);
      int p = j;
      for (int i = j + 1; i <= last; ++i)
        if (std::abs(at(i, j)) > std::abs(at(p, j))) p = i;
      piv_[j] = p;
      if (at(p, j) == 0.0) return false;
      const int cmax = std::min(N - 1, j + ku + kl);
      if (p != j)
        for (int c = j; c <= cmax; ++c) std::swap(at(j, c), at(p, c));
      const double inv = 1.0 / at(j, j);
      for (int i = j + 1; i <= last; ++i) {
        const double l = at(i, j) * inv;
        at(i, j) = l;
        if (l == 0.0) continue;
        for (int c = j + 1; c <= cmax; ++c) at(i, c) -= l * at(j, c);
      }
    }
    return true;
  }
  /// Solves A x = b for the rows in their original order (b indexed like the triplets' rows).
  Vec solve(const Vec& b_orig, const std::vector<int>& perm) const {
    Vec x(N_);
    for (int r = 0; r < N_; ++r) x[perm[r]] = b_orig[r];
    for (int j = 0; j < N_; ++j) {
      std::swap(x[j], x[piv_[j]]);
      const int last = std::min(N_ - 1, j + kl_);
      for (int i = j + 1; i <= last; ++i) x[i] -= at(i, j) * x[j];
    }
    for (int j = N_ - 1; j >= 0; --j) {
      const int cmax = std::min(N_ - 1, j + ku_ + kl_);
      double s = x[j];
      for (int c = j + 1; c <= cmax; ++c) s -= at(j, c) * x[c];
      x[j] = s / at(j, j);
    }
    return x;
  }

 private:
  double& at(int i, int j) { return band_[static_cast<size_t>(i) * W_ + (j - i + kl_)]; }
  double at(int i, int j) const { return band_[static_cast<size_t>(i) * W_ + (j - i + kl_)]; }
  // One buffer per thread, reused by every factorisation: a fresh one per mesh costs more in
  // page faults than the factorisation itself.
  static std::vector<double>& storage() {
    thread_local std::vector<double> buffer;
    return buffer;
  }

 public:
  /// Frees the thread's buffer if a large problem left it big (long-lived service threads).
  static void release_large() {
    if (storage().capacity() > (size_t{1} << 22)) std::vector<double>().swap(storage());
  }

 private:
  int N_ = 0, kl_ = 0, ku_ = 0, W_ = 0;
  std::vector<double>& band_ = storage();
  std::vector<int> piv_;
};

}  // namespace flexinv

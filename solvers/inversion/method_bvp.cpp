#include "solvers/inversion/method_bvp.hpp"

#include <Eigen/Eigenvalues>
#include <chrono>
#include <cmath>
#include <complex>
#include <map>
#include <sstream>
#include <stdexcept>
#include <tuple>

#include "problems/effects.hpp"
#include "problems/errors.hpp"
#include "problems/limits.hpp"
#include "problems/text.hpp"
#include "solvers/inversion/grid.hpp"
#include "solvers/inversion/method_dae.hpp"
#include "solvers/numerics/bvp_collocation.hpp"

namespace flexinv {

namespace {

// Rows of V⁻¹ for the eigenvalues on one side of the imaginary axis, as real rows (real and
// imaginary part of a complex pair's row). Throws for eigenvalues on the axis.
Mat side_rows(const Mat& A, bool stable, const std::string& where, int* count_other,
              double* slowest) {
  Eigen::EigenSolver<Mat> es(A);
  const Eigen::VectorXcd lam = es.eigenvalues();
  const Eigen::MatrixXcd W = es.eigenvectors().inverse();
  double rho = 0;
  for (Eigen::Index i = 0; i < lam.size(); ++i) rho = std::max(rho, std::abs(lam[i]));
  std::vector<Eigen::RowVectorXd> rows;
  *count_other = 0;
  *slowest = INFINITY;
  for (Eigen::Index i = 0; i < lam.size(); ++i) {
    const double re = lam[i].real();
    if (std::abs(re) <= 1e-9 * std::max(rho, 1.0)) {
      std::ostringstream os;
      os.precision(5);
      os << "the zero dynamics at the " << where << " have an eigenvalue on the imaginary axis ("
         << lam[i].real() << (lam[i].imag() < 0 ? " - " : " + ") << std::abs(lam[i].imag())
         << "i 1/s): stable inversion needs them hyperbolic (give the modes damping)";
      throw InfeasibleError(os.str());
    }
    if ((re < 0) != stable) {
      ++*count_other;
      continue;
    }
    *slowest = std::min(*slowest, std::abs(re));
    if (std::abs(lam[i].imag()) <= 1e-12 * std::abs(lam[i])) {
      rows.push_back(W.row(i).real());
    } else if (lam[i].imag() > 0) {
      rows.push_back(W.row(i).real());
      rows.push_back(W.row(i).imag());
    }
  }
  Mat R(static_cast<Eigen::Index>(rows.size()), A.cols());
  for (size_t r = 0; r < rows.size(); ++r) R.row(static_cast<Eigen::Index>(r)) = rows[r];
  return R;
}

double round_up(double T, double rate) { return std::ceil(T * rate - 1e-9) / rate; }

/// The path shrunk towards its start by s: y(t) = y(start) + s (y_path(t) − y(start)) (the
/// continuation of a nonlinear stable inversion in the size of the motion).
class ScaledPath : public Path {
 public:
  ScaledPath(std::shared_ptr<const Path> p, double s) : p_(std::move(p)), s_(s) {
    Mat Y;
    p_->eval(-1.0, 0, Y);
    start_ = Y.col(0);
  }
  int dim() const override { return p_->dim(); }
  double duration() const override { return p_->duration(); }
  void eval(double t, int max_order, Eigen::MatrixXd& out) const override {
    p_->eval(t, max_order, out);
    out *= s_;
    out.col(0) += (1 - s_) * start_;
  }
  int continuity() const override { return p_->continuity(); }
  std::string describe() const override { return p_->describe(); }

 private:
  std::shared_ptr<const Path> p_;
  double s_;
  Vec start_;
};

}  // namespace

std::unique_ptr<StableInversionBvp> stable_inversion_bvp(const Request& req_in) {
  const Model& M = *req_in.model;
  const double T = req_in.path->duration();
  auto S = std::make_unique<StableInversionBvp>();
  S->req = req_in;
  // Zero dynamics at the rest before the motion and at the rest after it.
  S->inv = std::make_unique<ServoInverse>(req_in.model, req_in.output_index, req_in.path, 0.0,
                                          req_in.origin);
  const ServoInverse& inv = *S->inv;
  const std::vector<int>& Nd = inv.differential();
  const int d = static_cast<int>(Nd.size());
  S->d = d;
  if (d == 0) return S;
  ServoInverse end(req_in.model, req_in.output_index, req_in.path, T, req_in.origin);
  if (end.differential() != Nd)
    throw InfeasibleError(
        "bvp: the partition of the state into internal and algebraic parts "
        "differs between the start and the end of the path");
  auto side = [](const Mat& A, bool stable, const std::string& where) {
    int other = 0;
    double slowest = INFINITY;
    Mat R = side_rows(A, stable, where, &other, &slowest);
    return std::pair<Mat, double>(R, slowest);
  };
  double slow;
  std::tie(S->Ws, slow) = side(inv.zero_dynamics_matrix(), true, "start");
  Mat Us;
  std::tie(Us, S->slow_unstable) = side(inv.zero_dynamics_matrix(), false, "start");
  std::tie(S->Wu, slow) = side(end.zero_dynamics_matrix(), false, "end");
  Mat Ss;
  std::tie(Ss, S->slow_stable) = side(end.zero_dynamics_matrix(), true, "end");
  S->unstable = static_cast<int>(Us.rows());
  if (S->Ws.rows() + S->Wu.rows() != d)
    throw InfeasibleError("bvp: " + std::to_string(S->Ws.rows()) +
                          " stable directions at the start "
                          "and " +
                          std::to_string(S->Wu.rows()) +
                          " unstable ones at the end do not "
                          "add up to the " +
                          std::to_string(d) +
                          " internal states (the zero "
                          "dynamics change type along the path)");
  // Pre/post-actuation: given, or long enough for the slowest mode to decay to 1e-8.
  Request& req = S->req;
  const double decay = std::log(1e8);
  S->auto_pre = req.pre_actuation == 0 && std::isfinite(S->slow_unstable);
  S->auto_post = req.post_actuation == 0 && std::isfinite(S->slow_stable);
  if (S->auto_pre) req.pre_actuation = round_up(decay / S->slow_unstable, req.sample_rate);
  if (S->auto_post) req.post_actuation = round_up(decay / S->slow_stable, req.sample_rate);
  if (!(req.sample_count() <= resource_limits().max_samples))
    throw InfeasibleError("bvp: the zero dynamics decay too slowly (slowest rates " +
                          std::to_string(S->slow_unstable) + " and " +
                          std::to_string(S->slow_stable) +
                          " 1/s): the chosen pre/post-actuation "
                          "would need more than " +
                          num_text(resource_limits().max_samples) +
                          " samples; give pre_actuation and "
                          "post_actuation explicitly");
  S->t0 = req.t_start();
  S->t1 = S->t0 + static_cast<double>(req.samples() - 1) / req.sample_rate;
  S->xr0.resize(d);
  S->xr1.resize(d);
  for (int j = 0; j < d; ++j) S->xr0[j] = inv.x0()[Nd[j]], S->xr1[j] = end.x0()[Nd[j]];
  S->A = inv.zero_dynamics_matrix();
  S->linear = M.is_linear();
  // For a linear model g(t) is affine in the path derivatives Yd(t): g = g0 + E vec(Yd), one
  // algebraic solve per column, once. A nonlinear model is linearised about the start rest
  // (central differences in Yd around the path's values there).
  {
    const int r = inv.servo().max_relative_degree();
    Mat Yd = Mat::Zero(static_cast<Eigen::Index>(req.output_index.size()), r + 1);
    if (!S->linear) req.path->eval(S->t0, r, Yd);
    S->Yd0_ = Yd;
    S->g0_ = S->forcing_for(Yd);
    S->E_.resize(d, Yd.size());
    for (Eigen::Index j = 0; j < Yd.size(); ++j) {
      if (S->linear) {
        Yd.data()[j] = 1.0;
        S->E_.col(j) = S->forcing_for(Yd) - S->g0_;
      } else {
        const double h = 1e-6 * std::max(1.0, std::abs(S->Yd0_.data()[j]));
        Yd.data()[j] = S->Yd0_.data()[j] + h;
        const Vec gp = S->forcing_for(Yd);
        Yd.data()[j] = S->Yd0_.data()[j] - h;
        S->E_.col(j) = (gp - S->forcing_for(Yd)) / (2 * h);
      }
      Yd.data()[j] = S->Yd0_.data()[j];
    }
  }
  // Initial mesh at 100 Hz (at least 11 nodes), guess: the rest values, blended over the motion.
  const int m0 = std::max(11, static_cast<int>(std::ceil((S->t1 - S->t0) * 100)) + 1);
  S->mesh = Vec::LinSpaced(m0, S->t0, S->t1);
  S->guess.resize(d, m0);
  for (int i = 0; i < m0; ++i) {
    const double s = std::clamp(S->mesh[i] / T, 0.0, 1.0);
    S->guess.col(i) = (1 - s) * S->xr0 + s * S->xr1;
  }
  return S;
}

Vec StableInversionBvp::forcing_for(const Mat& Yd) {
  const Model& M = *req.model;
  const int n = M.nq();
  const std::vector<int>& Nd = inv->differential();
  Vec x = inv->x0(), u = inv->u0();
  inv->solve_algebraic_for(Yd, 0.0, x, u, work_);
  const Vec a = M.accelerations(0.0, x.head(n), x.tail(n), u);
  Vec g(d);
  for (int j = 0; j < d; ++j) g[j] = Nd[j] < n ? x[n + Nd[j]] : a[Nd[j] - n];
  return g;
}

Vec StableInversionBvp::forcing(double t) const {
  Vec g(d);
  add_forcing(t, g.data(), true);
  return g;
}

void StableInversionBvp::add_forcing(double t, double* out, bool overwrite) const {
  thread_local Mat Yd;
  req.path->eval(t, inv->servo().max_relative_degree(), Yd);
  Eigen::Map<Vec> g(out, d);
  if (overwrite)
    g = g0_;
  else
    g += g0_;
  g.noalias() += E_ * (Eigen::Map<const Vec>(Yd.data(), Yd.size()) -
                       Eigen::Map<const Vec>(Yd0_.data(), Yd0_.size()));
}

namespace {
// Of a time-ordered container (not empty), the entry nearest to t, from `it`, the first entry
// not before t; `time` gives an entry's time.
template <class It, class Time>
It nearest_in_time(It begin, It end, It it, double t, Time time) {
  if (it == end || (it != begin && t - time(*std::prev(it)) < time(*it) - t)) --it;
  return it;
}
}  // namespace

Vec StableInversionBvp::solved_accelerations(double t, const Vec& x, const Vec& u) const {
  const Model& M = *req.model;
  const int n = M.nq();
  // Those of the solve's last evaluation (before its last step, below its step tolerance), else
  // (outputs that need none; affine constraints) from the equations of motion.
  if (at_.a.size() == n && !inv->linear()) return at_.a;
  return M.accelerations(t, x.head(n), x.tail(n), u);
}

void StableInversionBvp::prepare_warm_starts(const BvpSolution& guess) {
  solved_.clear();
  tangents_.clear();
  warm_.clear();
  // The algebraic states along the guess at its nodes and midpoints (where the collocation
  // evaluates f first), solved in time order from the start rest, each started from the last
  // moved along the rest state's tangent: an evaluation at a time without a Jacobian of its own
  // starts from the nearest of them (not from wherever the previous evaluation, perhaps a
  // rejected trial step, ended: that could be another branch). At the nodes the guess is the
  // first iterate: those solves are its first evaluations of f.
  const std::vector<int>& Nd = inv->differential();
  Vec x = inv->x0(), u = inv->u0(), y_last = xr0;
  const Mat& dz = inv->rest_tangent();
  const Eigen::Index m = guess.x.size();
  warm_.reserve(static_cast<size_t>(2 * m));
  for (Eigen::Index i = 0; i < m; ++i)
    for (int half = 0; half < (i + 1 < m ? 2 : 1); ++half) {
      const double t = half ? 0.5 * (guess.x[i] + guess.x[i + 1]) : guess.x[i];
      const Vec y = half ? guess.eval(t) : Vec(guess.y.col(i));
      if (dz.rows() == inv->nz()) move_along(dz, y - y_last, x, u);
      y_last = y;
      for (int j = 0; j < d; ++j) x[Nd[j]] = y[j];
      inv->solve_algebraic(t, x, u, work_, nullptr, &at_);
      warm_.push_back(Warm{t, y, x, u});
      if (!half) solved_.insert_or_assign(t, Solved{y, x, u, solved_accelerations(t, x, u)});
    }
}

void StableInversionBvp::move_along(const Mat& dz, const Vec& dxN, Vec& x, Vec& u) {
  const Vec step = dz * dxN;
  x += step.head(x.size());
  u += step.tail(u.size());
}

void StableInversionBvp::internal_rhs(double t, const double* y, double* out, Mat* J,
                                      bool estimate) {
  const int n = req.model->nq();
  const std::vector<int>& Nd = inv->differential();
  const Eigen::Map<const Vec> yv(y, d);
  auto hit = solved_.find(t);
  const auto own = tangents_.find(t);  // this time's last Jacobian
  if (hit == solved_.end() || hit->second.y != yv) {
    // Start: along the tangent of this time's last Jacobian (a Newton iterate of the
    // collocation: first-order accurate for the next one), else from the nearest point solved
    // along the guess, moved along the nearest tangent; with that tangent's inverse Jacobian.
    Vec x, u;
    auto start_at_warm = [&] {
      const auto time = [](const Warm& e) { return e.t; };
      const auto first = std::lower_bound(warm_.begin(), warm_.end(), t,
                                          [&](const Warm& e, double tq) { return time(e) < tq; });
      const Warm& w = *nearest_in_time(warm_.begin(), warm_.end(), first, t, time);
      x = w.x;
      u = w.u;
      return Vec(yv - w.y);
    };
    if (own != tangents_.end()) {
      x = own->second.z.head(2 * n);
      u = own->second.z.tail(req.model->nu());
      follow_tangent(t, yv - own->second.y, x, u, &work_);
    } else {
      const Vec dxN = start_at_warm();
      follow_tangent(t, dxN, x, u, &work_);
    }
    struct Restore {  // the step tolerance of f's evaluations, whatever the solve does
      double &v, old;
      ~Restore() { v = old; }
    } restore{work_.step_tol, work_.step_tol};
    if (estimate) work_.step_tol = std::clamp(1e-4 * options.tol, restore.old, 1e-7);
    for (bool retried = false;; retried = true) {
      for (int j = 0; j < d; ++j) x[Nd[j]] = y[j];
      try {
        inv->solve_algebraic(t, x, u, work_, nullptr, &at_);
        break;
      } catch (const InfeasibleError&) {
        work_.have = false;
        if (!retried && !tangents_.empty()) {  // the tangent led astray: from the guess alone
          start_at_warm();
          continue;
        }
        // Internal states the constraints cannot meet (a trial step of Newton's line search
        // went too far): not finite, so the solver halves the step.
        for (int j = 0; j < d; ++j) out[j] = std::nan("");
        if (J) J->setConstant(d, d, std::nan(""));
        return;
      }
    }
    Vec a = solved_accelerations(t, x, u);
    if (estimate) {  // not kept: not solved to the precision the collocation's f is
      for (int j = 0; j < d; ++j) out[j] = Nd[j] < n ? x[n + Nd[j]] : a[Nd[j] - n];
      return;
    }
    if (solved_.size() > 100000) solved_.clear();  // meshes refined many times: start afresh
    hit = solved_.insert_or_assign(t, Solved{yv, std::move(x), std::move(u), std::move(a)}).first;
  }
  const Solved& s = hit->second;
  for (int j = 0; j < d; ++j) out[j] = Nd[j] < n ? s.x[n + Nd[j]] : s.a[Nd[j] - n];
  if (!J) return;
  // This time's last Jacobian is kept while the state stays within kJacobianReuse of where it
  // was taken (relative): that is Newton's matrix only, the residual and the convergence test
  // stay exact.
  if (own != tangents_.end()) {
    const Tangent& tg = own->second;
    double moved = 0;
    for (int j = 0; j < d; ++j)
      moved = std::max(moved, std::abs(y[j] - tg.y[j]) / (1 + std::abs(y[j])));
    if (moved <= kJacobianReuse) {
      *J = tg.J;
      return;
    }
  }
  Tangent tg;
  tg.y = yv;
  tg.z.resize(inv->nz());
  tg.z << s.x, s.a, s.u;
  tg.J = inv->internal_jacobian(t, tg.z, &tg.dz, &tg.H);
  *J = tg.J;
  if (tangents_.size() > 100000) tangents_.clear();
  tangents_.insert_or_assign(t, std::move(tg));
}

void StableInversionBvp::follow_tangent(double t, const Vec& dxN, Vec& x, Vec& u,
                                        ServoInverse::Work* w) const {
  if (tangents_.empty()) return;
  const Tangent& tg = nearest_in_time(tangents_.begin(), tangents_.end(), tangents_.lower_bound(t),
                                      t, [](const auto& e) { return e.first; })
                          ->second;
  move_along(tg.dz, dxN, x, u);
  if (w && tg.H.allFinite()) w->H = tg.H, w->have = true;
}

namespace {

// ψ_j(z) = ∫₀¹ e^{zτ} τ^j dτ, j = 0..3, for Re z <= 0: the series near 0, else the recurrence
// ψ_0 = (e^z − 1)/z, ψ_j = (e^z − j ψ_{j−1})/z (which amplifies round-off by at most j/|z| <= 3).
std::array<std::complex<double>, 4> psi(std::complex<double> z) {
  std::array<std::complex<double>, 4> r{};
  if (std::abs(z) < 1.0) {
    std::complex<double> zi = 1.0;  // z^i / i!
    for (int i = 0; i < 30; ++i) {
      for (int j = 0; j < 4; ++j) r[j] += zi / static_cast<double>(i + j + 1);
      zi *= z / static_cast<double>(i + 1);
    }
    return r;
  }
  const std::complex<double> ez = std::exp(z);
  r[0] = (ez - 1.0) / z;
  for (int j = 1; j < 4; ++j) r[j] = (ez - static_cast<double>(j) * r[j - 1]) / z;
  return r;
}

}  // namespace

bool StableInversionBvp::solve_by_dichotomy(BvpSolution& out) const {
  using C = std::complex<double>;
  const Eigen::Index N = req.samples();
  const int r = inv->servo().max_relative_degree();
  if (N < 2 || r + 1 > kPathMaxOrder) return false;  // ġ needs the path's derivative r + 1
  Eigen::EigenSolver<Mat> es(A);
  if (es.info() != Eigen::Success) return false;
  const Eigen::VectorXcd lam = es.eigenvalues();
  const Eigen::MatrixXcd V = es.eigenvectors();
  Eigen::PartialPivLU<Eigen::MatrixXcd> lu(V);
  const Eigen::MatrixXcd W = lu.inverse();
  if (!W.allFinite() ||
      V.cwiseAbs().colwise().sum().maxCoeff() * W.cwiseAbs().colwise().sum().maxCoeff() > 1e8)
    return false;
  const double h = 1.0 / req.sample_rate;
  // g and ġ at every grid point (ġ = E vec(Ẏd): the path one order higher; columns 0..r and
  // 1..r+1 of its derivatives are vec(Yd) and vec(Ẏd)). The modal forcing γ = W g, γ' = W ġ is
  // formed mode by mode below, so that no d × N complex matrix is ever stored (at high output
  // rates their allocation and first touch had cost more than the arithmetic).
  const Eigen::Index nv = Yd0_.size(), m = Yd0_.rows();
  // g = g0 + E (vec Yd − vec Yd0), as add_forcing, here with the path one order higher for ġ.
  const Vec gc = g0_ - E_ * Eigen::Map<const Vec>(Yd0_.data(), nv);
  Mat Gr(d, N), Gpr(d, N), Yd;
  for (Eigen::Index k = 0; k < N; ++k) {
    req.path->eval(t0 + static_cast<double>(k) * h, r + 1, Yd);
    Gr.col(k).noalias() = E_ * Eigen::Map<const Vec>(Yd.data(), nv);
    Gr.col(k) += gc;
    Gpr.col(k).noalias() = E_ * Eigen::Map<const Vec>(Yd.data() + m, nv);
  }
  // The cubic interpolant of g must represent it to the collocation solver's tolerance: checked
  // at every interval's midpoint (a coarse grid for a fast path would fail it: collocation then).
  {
    const double gscale = std::max(Gr.cwiseAbs().maxCoeff(), 1e-300);
    double err = 0;
    Vec gm(d), hermite(d);
    for (Eigen::Index k = 0; k + 1 < N; ++k) {
      add_forcing(t0 + (static_cast<double>(k) + 0.5) * h, gm.data(), true);
      hermite = 0.5 * (Gr.col(k) + Gr.col(k + 1)) + 0.125 * h * (Gpr.col(k) - Gpr.col(k + 1));
      err = std::max(err, (gm - hermite).cwiseAbs().maxCoeff());
    }
    if (err > options.tol * gscale) return false;
  }

  // Each mode in its stable direction. ∫₀^h e^{μs} q(s) ds for the cubic q with q(0) = a,
  // q'(0) = a', q(h) = b, q'(h) = b' (s measured from the start of the integration step). The
  // state is x − x_r0 = V w = Σ_i V_i w_i, accumulated mode by mode; of a complex-conjugate pair
  // (conjugate eigenvectors, forcing and solutions) one mode is integrated and counted twice.
  BvpSolution s;
  s.y = Mat::Zero(d, N);
  Eigen::RowVectorXd Gre(N), Gim(N), Gpre(N), Gpim(N), wre(N), wim(N);  // γ_i, γ'_i, w_i
  const Eigen::VectorXcd wend = W * (xr1 - xr0).cast<C>();
  for (int i = 0; i < d; ++i) {
    // Eigen returns a complex pair adjacent with exactly conjugate eigenvectors; a nearly real
    // pair it treats as two real modes (unrelated real vectors): those are integrated each.
    const bool pair = lam[i].imag() != 0.0 && i + 1 < d && lam[i + 1] == std::conj(lam[i]) &&
                      V.col(i + 1) == V.col(i).conjugate();
    Gre.noalias() = W.row(i).real() * Gr;
    Gim.noalias() = W.row(i).imag() * Gr;
    Gpre.noalias() = W.row(i).real() * Gpr;
    Gpim.noalias() = W.row(i).imag() * Gpr;
    auto G = [&](Eigen::Index k) { return C(Gre[k], Gim[k]); };
    auto Gp = [&](Eigen::Index k) { return C(Gpre[k], Gpim[k]); };
    const bool forward = lam[i].real() < 0;
    const C mu = forward ? lam[i] : -lam[i];  // Re mu < 0
    const C z = mu * h, ez = std::exp(z);
    // With the cubic's coefficients c2 h² = 3(b − a) − (2a' + b') h, c3 h³ = 2(a − b) + (a' + b') h
    // the integral h Σ_j c_j h^j ψ_j(z) is one fixed combination of a, b, a', b' per mode.
    const auto ps = psi(z);
    const C ka = h * (ps[0] - 3.0 * ps[2] + 2.0 * ps[3]), kb = h * (3.0 * ps[2] - 2.0 * ps[3]),
            kap = h * h * (ps[1] - 2.0 * ps[2] + ps[3]), kbp = h * h * (ps[3] - ps[2]);
    auto step_integral = [&](C a, C ap, C b, C bp) {
      return ka * a + kb * b + kap * ap + kbp * bp;
    };
    auto put = [&](Eigen::Index k, C w) { wre[k] = w.real(), wim[k] = w.imag(); };
    C w;
    if (forward) {  // w(t0) = 0; w_{k+1} = e^{λh} w_k + ∫ e^{λu} γ(t_{k+1} − u) du
      put(0, w = 0.0);
      for (Eigen::Index k = 0; k + 1 < N; ++k)
        put(k + 1, w = ez * w + step_integral(G(k + 1), -Gp(k + 1), G(k), -Gp(k)));
    } else {  // w(t1) given; w_k = e^{−λh} w_{k+1} − ∫ e^{−λs} γ(t_k + s) ds
      put(N - 1, w = wend[i]);
      for (Eigen::Index k = N - 1; k > 0; --k)
        put(k - 1, w = ez * w - step_integral(G(k - 1), Gp(k - 1), G(k), Gp(k)));
    }
    const double weight = pair ? 2.0 : 1.0;  // Re(V_i w_i) = Re V_i Re w_i − Im V_i Im w_i
    s.y.noalias() += (weight * V.col(i).real()) * wre;
    s.y.noalias() -= (weight * V.col(i).imag()) * wim;
    if (pair) ++i;
  }
  s.status = BvpStatus::converged;
  s.message = "linear internal dynamics solved by their dichotomy on the output grid";
  s.x = Vec::LinSpaced(N, t0, t0 + static_cast<double>(N - 1) * h);
  s.yp = std::move(Gr);  // ẋ = A (x − x_r0) + g
  s.yp.noalias() += A * s.y;
  s.y.colwise() += xr0;
  s.newton_iterations = 0;
  out = std::move(s);
  return true;
}

BvpProblem StableInversionBvp::problem() {
  BvpProblem P;
  P.n = d;
  P.f = [this](double t, const double* y, const double*, double* out) {
    Eigen::Map<Vec> f(out, d);
    f.noalias() = A * Eigen::Map<const Vec>(y, d);
    f.noalias() -= A * xr0;
    add_forcing(t, out, false);
  };
  P.jac = [this](double, const double*, const double*, double* dfdy, double*) {
    Eigen::Map<Mat>(dfdy, d, d) = A;
  };
  P.bc = [this](const double* ya, const double* yb, const double*, double* out) {
    Eigen::Map<Vec> g(out, d);
    g.head(Ws.rows()) = Ws * (Eigen::Map<const Vec>(ya, d) - xr0);
    g.tail(Wu.rows()) = Wu * (Eigen::Map<const Vec>(yb, d) - xr1);
  };
  return P;
}

BvpProblem StableInversionBvp::nonlinear_problem() {
  BvpProblem P = problem();
  if (linear) return P;
  if (warm_.empty()) throw std::logic_error("nonlinear_problem: prepare_warm_starts first");
  P.f = [this](double t, const double* y, const double*, double* out) {
    internal_rhs(t, y, out, nullptr);
  };
  P.f_estimate = [this](double t, const double* y, const double*, double* out) {
    internal_rhs(t, y, out, nullptr, true);
  };
  work_.step_tol = std::clamp(1e-6 * options.tol, 1e-11, 1e-9);
  P.jac = [this](double t, const double* y, const double*, double* dfdy, double*) {
    Vec f(d);
    Mat J;
    internal_rhs(t, y, f.data(), &J);
    Eigen::Map<Mat>(dfdy, d, d) = J;
  };
  return P;
}

namespace {

Termination termination_of(BvpStatus s) {
  switch (s) {
    case BvpStatus::converged:
      return Termination::converged;
    case BvpStatus::mesh_limit:
      return Termination::step_limit;
    case BvpStatus::singular_jacobian:
      return Termination::singular;
    case BvpStatus::newton_failure:
      return Termination::no_convergence;
  }
  return Termination::no_convergence;
}

// Continuation in the size of the motion, when Newton on the nonlinear problem failed from the
// linearised solution: the path shrunk towards its start by s, s growing to 1, each solve started
// from the last (the linearisation about the start is good for small motions). On success S
// becomes the full motion's problem (its warm starts, its partition).
BvpSolution continue_in_motion_size(std::unique_ptr<StableInversionBvp>& S,
                                    const std::shared_ptr<const Path>& path, BvpSolution failed,
                                    const BvpOptions& opt, const SolveControl& control,
                                    int* continuation) {
  Request fixed = S->req;                    // pre/post-actuation as chosen for the whole motion
  std::unique_ptr<StableInversionBvp> keep;  // the problem of the last solved size
  BvpSolution last;
  double s_done = 0, step = 0.125;
  for (int tries = 0; s_done < 1 && tries < 12; ++tries) {
    control.check();
    const double s_try = std::min(1.0, s_done + step);
    Request rs = fixed;
    rs.path = std::make_shared<ScaledPath>(path, s_try);
    auto Ss = stable_inversion_bvp(rs);
    BvpSolution start = last;
    if (s_done == 0) start = solve_bvp(Ss->problem(), Ss->mesh, Ss->guess, Vec(), opt);
    if (!start.ok()) break;
    bool ok = false;
    try {
      Ss->prepare_warm_starts(start);
      BvpSolution trial = solve_bvp(Ss->nonlinear_problem(), start.x, start.y, Vec(), opt);
      ok = trial.ok();
      if (ok) last = std::move(trial);
    } catch (const InfeasibleError&) {  // the warm starts along the guess: out of reach
    }
    ++*continuation;
    if (ok) {
      s_done = s_try;
      keep = std::move(Ss);
      step = std::min(0.5, 1.5 * step);
    } else {
      step *= 0.5;
      if (step < 0.01) break;
    }
  }
  if (s_done == 1) {
    keep->auto_pre = S->auto_pre;  // pre/post-actuation as chosen for the full motion
    keep->auto_post = S->auto_post;
    S = std::move(keep);
    return last;
  }
  if (last.x.size() > 0)
    failed.message +=
        "; continuation in the size of the motion reached " + std::to_string(s_done) + " of it";
  return failed;
}

// The BVP of the internal dynamics: by the dichotomy (linear models) or collocation; for a
// nonlinear model then Newton on the nonlinear problem from that linearised solution.
BvpSolution solve_internal_bvp(std::unique_ptr<StableInversionBvp>& S,
                               const std::shared_ptr<const Path>& path, const SolveControl& control,
                               bool* dichotomy, int* continuation) {
  BvpOptions opt = S->options;
  opt.check = [&control] { control.check(); };  // cancel and time limit between iterations
  BvpSolution sol;
  *dichotomy = S->linear && S->solve_by_dichotomy(sol);
  if (!*dichotomy) sol = solve_bvp(S->problem(), S->mesh, S->guess, Vec(), opt);
  control.check();
  if (S->linear || !sol.ok()) return sol;
  control.report("bvp", 0.2);
  BvpSolution lin = sol;
  S->prepare_warm_starts(lin);
  sol = solve_bvp(S->nonlinear_problem(), lin.x, lin.y, Vec(), opt);
  if (!sol.ok()) sol = continue_in_motion_size(S, path, std::move(sol), opt, control, continuation);
  control.check();
  return sol;
}

void describe_stable_inversion(const StableInversionBvp& S, const BvpSolution& sol, bool dichotomy,
                               int continuation, Summary& s) {
  const Request& req = S.req;
  s.extra["pre_actuation_s"] = req.pre_actuation;
  s.extra["post_actuation_s"] = req.post_actuation;
  s.extra["truncation_start"] = (sol.y.col(0) - S.xr0).cwiseAbs().maxCoeff();
  s.extra["truncation_end"] = (sol.y.col(sol.y.cols() - 1) - S.xr1).cwiseAbs().maxCoeff();
  s.extra["bvp_nodes"] = static_cast<double>(sol.x.size());
  s.extra["bvp_dichotomy"] = dichotomy ? 1.0 : 0.0;
  s.extra["bvp_newton_iterations"] = sol.newton_iterations;
  s.extra["unstable_zeros"] = S.unstable;
  if (!S.linear) s.extra["bvp_continuation"] = continuation;
  if (std::isfinite(S.slow_unstable)) s.extra["slowest_unstable_rate"] = S.slow_unstable;
  std::ostringstream os;
  os.precision(4);
  os << "stable inversion: " << S.unstable << " unstable zero" << (S.unstable == 1 ? "" : "s");
  if (std::isfinite(S.slow_unstable)) os << " (slowest " << S.slow_unstable << " 1/s)";
  os << "; pre-actuation " << req.pre_actuation << " s" << (S.auto_pre ? " (chosen)" : "")
     << ", post-actuation " << req.post_actuation << " s" << (S.auto_post ? " (chosen)" : "");
  s.message = s.message.empty() ? os.str() : s.message + "; " + os.str();
}

}  // namespace

std::vector<MethodLimit> BvpMethod::limits() const {
  return {{EffectProperty::no_unique_inverse, false, "an inversion needs one input per motion",
           "use method rigid, which closes the gap, or remove the effect"},
          // Smooth nonlinear equations of motion are solved by Newton from the linearised
          // problem; the nonlinear effects are not smooth enough for it.
          {EffectProperty::nonlinear, true, "stable inversion needs smooth internal dynamics",
           "remove the effect for the inversion, or use rigid, or dae if the output is minimum "
           "phase"},
          {EffectProperty::integrating_state, true,
           "stable inversion cannot split a zero eigenvalue of the internal dynamics",
           "invert the torque with bvp (the voltage follows from the armature equation), or use "
           "dae for a minimum-phase output"}};
}

std::vector<MethodOption> BvpMethod::options() const {
  const BvpOptions d = StableInversionBvp().options;
  return {{"tol", "", "collocation tolerance (RMS residual per interval, relative)", d.tol, 1e-12,
           1e-2},
          {"max_nodes", "", "collocation mesh budget", static_cast<double>(d.max_nodes), 10, 1e8,
           MethodOption::Kind::integer}};
}

InversionResult BvpMethod::solve(const Request& req_in, const MethodOptions& options,
                                 const SolveControl& control) const {
  const auto started = GridDriver::Clock::now();
  std::unique_ptr<StableInversionBvp> S = stable_inversion_bvp(req_in);
  // A flat output has no internal dynamics, and a minimum-phase one of a nonlinear model has
  // its whole internal state fixed at the start: either way the stable inverse is the causal
  // one, which dae integrates forward (IDAS at rtol 1e-10, in a fraction of the collocation's
  // time: the Sawyer's hand 0.06 s vs 1.5 s). A linear model's minimum-phase output keeps the
  // dichotomy, which is exact.
  if (S->d == 0 || (S->unstable == 0 && !S->inv->linear())) {
    const DaeMethod dae;
    InversionResult res = dae.solve(S->d == 0 ? req_in : S->req, default_options(dae), control);
    res.summary.method = name();
    if (S->d > 0)
      res.summary.message =
          "minimum phase: the stable inverse is the causal one (as dae); " + res.summary.message;
    return res;
  }
  S->options.tol = options.number("tol");
  S->options.max_nodes = static_cast<int>(options.integer("max_nodes"));
  control.report("bvp", 0.0);
  bool dichotomy = false;
  int continuation = 0;
  const BvpSolution sol = solve_internal_bvp(S, req_in.path, control, &dichotomy, &continuation);
  GridDriver grid(S->req, name(), started);
  if (!sol.ok())
    return grid.fail(termination_of(sol.status),
                     std::string("bvp: the boundary value problem was not solved (") +
                         bvp_status_name(sol.status) + "): " + sol.message);
  // The grid: internal state from the BVP solution, the rest from the constraints.
  const ServoInverse& inv = *S->inv;
  const std::vector<int>& Nd = inv.differential();
  ServoSampler samples(grid, inv);
  Vec x = inv.x0(), u = inv.u0();
  grid.run(
      control,
      [&](Eigen::Index k, double t) {
        const Vec xn = sol.eval(t);
        if (k >= 1) {  // x_S and u: extrapolated, moved along the tangent; x_N from the BVP
          samples.extrapolate(k, x, u);
          Vec dxN(S->d);
          for (int j = 0; j < S->d; ++j) dxN[j] = xn[j] - x[Nd[j]];
          S->follow_tangent(t, dxN, x, u, &samples.work());
        }
        for (int j = 0; j < S->d; ++j) x[Nd[j]] = xn[j];
        samples.record(k, t, x, u);
      },
      0, 0.5, 1.0);
  InversionResult res = samples.finish(control);
  describe_stable_inversion(*S, sol, dichotomy, continuation, res.summary);
  return res;
}

}  // namespace flexinv

#include "solvers/inversion/optimal_spline.hpp"

#include <algorithm>
#include <cmath>
#include <exception>
#include <limits>
#include <nlopt.hpp>

#include "problems/errors.hpp"
#include "problems/path.hpp"
#include "problems/text.hpp"
#include "solvers/inversion/method_rigid.hpp"
#include "solvers/numerics/bspline.hpp"

namespace flexinv {

namespace {

/// Rest at t with the outputs on y_d: r(t, q, 0, 0, u) = 0 and y_sel(q) = y_d, by Newton from
/// the rigid inverse (q = T q_r, u); least squares where outputs and inputs differ in number.
void static_start(const Request& req, double t, Vec& q, Vec& u) {
  const Model& M = *req.model;
  const int n = M.nq(), m = M.nu(), ms = static_cast<int>(req.output_index.size());
  RigidInverse inv(req.model, req.output_index, req.path);
  const RigidPoint r = inv.at(t, inv.rigid().initial_q());
  q = inv.rigid().embedding() * r.q_r;
  u = r.u;
  Mat Yd;
  req.path->eval(t, 0, Yd);
  const Vec zero = Vec::Zero(n);
  Mat Jq, Ju, Cq;
  for (int it = 0; it < 50; ++it) {
    Vec F(n + ms);
    F.head(n) = M.residual(t, q, zero, zero, u);
    const Vec y = M.outputs(q, zero, zero);
    for (int j = 0; j < ms; ++j) F[n + j] = y[req.output_index[j]] - Yd(j, 0);
    M.residual_jacobians(t, q, zero, zero, u, &Jq, nullptr, nullptr, &Ju);
    M.output_jacobians(q, zero, zero, &Cq, nullptr, nullptr);
    Mat J = Mat::Zero(n + ms, n + m);
    J.topLeftCorner(n, n) = Jq;
    J.topRightCorner(n, m) = Ju;
    for (int j = 0; j < ms; ++j) J.block(n + j, 0, 1, n) = Cq.row(req.output_index[j]);
    const Vec dx = J.colPivHouseholderQr().solve(-F);
    q += dx.head(n);
    u += dx.tail(m);
    if (dx.norm() <= 1e-13 * (1 + q.norm() + u.norm())) return;
  }
  throw InfeasibleError(req.origin +
                        ": method optimal (spline): no static equilibrium with the outputs on "
                        "the path's start (Newton did not converge)");
}

/// Constraints (scaled to order one) hold to this at the simulated optimum: the band's and the
/// bounds' rows relative to their widths, rest at the end relative to the motion's peak speed and
/// inertial force.
constexpr double kFeasible = 1e-4;

class SplineProblem {
 public:
  SplineProblem(const Request& req, const SplineSettings& s, const SolveControl& control)
      : req_(req),
        M_(*req.model),
        s_(s),
        control_(control),
        n_(M_.nq()),
        m_(M_.nu()),
        nc_(s.coefficients),
        spline_(req.t_start(),
                req.t_start() + static_cast<double>(req.samples() - 1) / req.sample_rate,
                s.coefficients) {
    const TranscriptionSettings& b = s_.base;
    const Eigen::Index N = req.samples();
    t_.resize(N);
    for (Eigen::Index k = 0; k < N; ++k)
      t_[k] = req.t_start() + static_cast<double>(k) / req.sample_rate;
    horizon_ = t_[N - 1] - t_[0];
    const double h = 1.0 / req.sample_rate;
    w_ = Vec::Constant(N, h);
    if (N % 2 == 1) {
      for (Eigen::Index k = 0; k < N; ++k)
        w_[k] = h / 3 * (k == 0 || k == N - 1 ? 1 : k % 2 ? 4 : 2);
    } else {
      w_[0] = w_[N - 1] = h / 2;
    }
    K_ = elastic_stiffness_of(M_, req.origin);
    const double T = req.path->duration();
    window_.resize(static_cast<size_t>(N));
    Yd_.resize(N, ms());
    Mat Y;
    for (Eigen::Index k = 0; k < N; ++k) {
      window_[static_cast<size_t>(k)] =
          b.servo_whole_horizon || (t_[k] >= -1e-9 * h && t_[k] <= T + 1e-9 * h);
      req.path->eval(std::clamp(t_[k], 0.0, T), 0, Y);
      Yd_.row(k) = Y.col(0).transpose();
    }
    req.path->eval(T, 0, Y);
    y_end_ = Y.col(0);
    // The path's range scales the band of the hard servo constraint and the end's output rows.
    double range = 0;
    for (int j = 0; j < ms(); ++j)
      range = std::max(range, Yd_.col(j).maxCoeff() - Yd_.col(j).minCoeff());
    y_scale_ = range > 0 ? range : 1;
    band_ = s_.path_tolerance > 0 ? s_.path_tolerance : 1e-3 * y_scale_;
    basis_.reserve(static_cast<size_t>(N));
    for (Eigen::Index k = 0; k < N; ++k) basis_.push_back(spline_.at(t_[k]));
    static_start(req, t_[0], q0_, u0_);
    std::vector<int> watched = req.output_index;
    for (const SensorBound& sb : b.sensor_bounds) watched.push_back(sb.sensor);
    linear_ = M_.is_linear() && outputs_linear(M_, watched);
    affine_ = s.affine;
    C_ = Mat::Zero(m_, nc_);
    C_.col(0) = u0_;
    input_.parameters = parameters();
    input_.value = [this](double t, double* u) {
      const CubicBSpline::Local L = spline_.at(t);
      for (int i = 0; i < m_; ++i) {
        u[i] = 0;
        for (int r = 0; r < 4; ++r) u[i] += L.value[static_cast<size_t>(r)] * C_(i, L.first + r);
      }
    };
    input_.jacobian = [this](double t, double* du) {
      const CubicBSpline::Local L = spline_.at(t);
      std::fill(du, du + m_ * parameters(), 0.0);
      for (int i = 0; i < m_; ++i)
        for (int r = 0; r < 4; ++r)
          if (L.first + r >= 1)
            du[i + m_ * index(i, L.first + r)] = L.value[static_cast<size_t>(r)];
    };
  }

  int parameters() const { return m_ * (nc_ - 1); }
  int ms() const { return static_cast<int>(req_.output_index.size()); }
  int index(int input, int j) const { return input * (nc_ - 1) + (j - 1); }
  const Vec& static_input() const { return u0_; }
  double band() const { return band_; }

  /// The rigid inverse's input fitted by the splines (least squares on the samples, the first
  /// coefficients fixed): the start.
  std::vector<double> rigid_fit() const {
    RigidInverse inv(req_.model, req_.output_index, req_.path);
    const Eigen::Index N = t_.size();
    Mat U(N, m_);
    Vec guess = inv.rigid().initial_q();
    for (Eigen::Index k = 0; k < N; ++k) {
      const RigidPoint r = inv.at(t_[k], guess);
      guess = r.q_r;
      U.row(k) = r.u.transpose();
    }
    Mat B = Mat::Zero(N, nc_ - 1);
    for (Eigen::Index k = 0; k < N; ++k) {
      const CubicBSpline::Local& L = basis_[static_cast<size_t>(k)];
      for (int r = 0; r < 4; ++r)
        if (L.first + r >= 1) B(k, L.first + r - 1) = L.value[static_cast<size_t>(r)];
    }
    std::vector<double> p(static_cast<size_t>(parameters()));
    const auto qr = B.colPivHouseholderQr();
    for (int i = 0; i < m_; ++i) {
      Vec rhs = U.col(i);
      for (Eigen::Index k = 0; k < N; ++k) {
        const CubicBSpline::Local& L = basis_[static_cast<size_t>(k)];
        if (L.first == 0) rhs[k] -= L.value[0] * u0_[i];
      }
      const Vec c = qr.solve(rhs);
      for (int j = 1; j < nc_; ++j) p[static_cast<size_t>(index(i, j))] = c[j - 1];
    }
    return p;
  }

  /// The motion at p (cached) and its sensitivities, extrapolated from the last simulation with
  /// sensitivities: y(p) = y(p_ref) + ∂y/∂p (p − p_ref), likewise q, v, a. A linear model with
  /// linear sensors moves affinely in the coefficients, so that one simulation gives the motion
  /// at every p exactly (up to the integration's tolerance); for the others SLSQP solves the
  /// linearised problem, whose optimum is simulated and linearised again (relinearise()).
  /// Without `affine` every new p is simulated.
  void evaluate(const double* p) {
    const int np = parameters();
    if (!last_.empty() && std::equal(last_.begin(), last_.end(), p)) return;
    set_coefficients(p);
    if (affine_ && !ref_p_.empty()) {
      Vec dp(np);
      for (int j = 0; j < np; ++j) dp[j] = p[j] - ref_p_[static_cast<size_t>(j)];
      SimulationResult& r = sim_.sim;
      for (Eigen::Index k = 0; k < t_.size(); ++k) {
        const size_t kk = static_cast<size_t>(k);
        r.q.row(k) = ref_.q.row(k) + (sim_.dq[kk] * dp).transpose();
        r.v.row(k) = ref_.v.row(k) + (sim_.dv[kk] * dp).transpose();
        r.a.row(k) = ref_.a.row(k) + (sim_.da[kk] * dp).transpose();
        r.y.row(k) = ref_.y.row(k) + (dY_[kk] * dp).transpose();
      }
      for (Eigen::Index k = 0; k < t_.size(); ++k) {
        Vec u(m_);
        input_.value(t_[k], u.data());
        r.u.row(k) = u.transpose();
      }
      last_.assign(p, p + np);
      return;
    }
    SimulationOptions o;
    o.control = &control_;
    o.stage = "optimal";
    sim_ = simulate_sensitivities(M_, input_, q0_, Vec::Zero(n_), t_, o);
    ++simulations_;
    control_.report("optimal", 0.9 * std::min(1.0, simulations_ / 100.0));
    if (!sim_.sim.ok)
      throw SimulationFailure("the simulation of a trial input failed: " + sim_.sim.message);
    const Eigen::Index N = t_.size();
    dY_.assign(static_cast<size_t>(N), Mat());
    Mat Cq, Cv, Ca;
    for (Eigen::Index k = 0; k < N; ++k) {
      const Vec q = sim_.sim.q.row(k).transpose(), v = sim_.sim.v.row(k).transpose(),
                a = sim_.sim.a.row(k).transpose();
      M_.output_jacobians(q, v, a, &Cq, &Cv, &Ca);
      const size_t kk = static_cast<size_t>(k);
      dY_[kk] = Cq * sim_.dq[kk] + Cv * sim_.dv[kk] + Ca * sim_.da[kk];  // ny × np
    }
    if (affine_) ref_ = sim_.sim, ref_p_.assign(p, p + np);
    last_.assign(p, p + np);
  }

  /// The motion at p simulated (not extrapolated): the result, and the check of its constraints.
  void simulate_at(const double* p) {
    set_coefficients(p);
    SimulationOptions o;
    o.control = &control_;
    o.stage = "optimal";
    sim_.sim = simulate(M_, input_.value, q0_, Vec::Zero(n_), t_, o);
    ++simulations_;
    if (!sim_.sim.ok)
      throw SimulationFailure("the simulation of the optimum failed: " + sim_.sim.message);
    last_.assign(p, p + parameters());
  }

  void set_coefficients(const double* p) {
    for (int i = 0; i < m_; ++i)
      for (int j = 1; j < nc_; ++j) C_(i, j) = p[index(i, j)];
  }

  /// The objective and its gradient at p.
  double objective(const double* p, double* grad) {
    evaluate(p);
    const TranscriptionSettings& b = s_.base;
    const int np = parameters();
    const Eigen::Index N = t_.size();
    Vec g = Vec::Zero(np);
    double J = 0;
    const double T = req_.path->duration();
    Mat du(m_, np), dr(m_, np);
    for (Eigen::Index k = 0; k < N; ++k) {
      const size_t kk = static_cast<size_t>(k);
      const double c = w_[k] / horizon_;
      const Vec q = sim_.sim.q.row(k).transpose();
      const Vec Kq = K_ * q;
      J += c * 0.5 * q.dot(Kq);
      g += c * sim_.dq[kk].transpose() * Kq;
      if (b.effort_weight > 0 || b.has_rate()) {
        const CubicBSpline::Local& L = basis_[kk];
        du.setZero(), dr.setZero();
        Vec u = Vec::Zero(m_), ur = Vec::Zero(m_);
        for (int i = 0; i < m_; ++i)
          for (int r = 0; r < 4; ++r) {
            const int j = L.first + r;
            u[i] += L.value[static_cast<size_t>(r)] * C_(i, j);
            ur[i] += L.rate[static_cast<size_t>(r)] * C_(i, j);
            if (j >= 1) {
              du(i, index(i, j)) = L.value[static_cast<size_t>(r)];
              dr(i, index(i, j)) = L.rate[static_cast<size_t>(r)];
            }
          }
        Vec wr(m_);
        for (int i = 0; i < m_; ++i) wr[i] = b.rate_of(i) * ur[i];
        J += c * (b.effort_weight * u.squaredNorm() + ur.dot(wr));
        g += c * 2 * (b.effort_weight * du.transpose() * u + dr.transpose() * wr);
      }
      double wy = 0;
      Vec target;
      if (b.servo_weight > 0 && window_[kk]) {
        wy = b.servo_weight;
        target = Yd_.row(k).transpose();
      } else if (b.vibration_weight > 0 && t_[k] > T) {
        wy = b.vibration_weight;
        target = y_end_;
      }
      if (wy > 0)
        for (int j = 0; j < ms(); ++j) {
          const int o = req_.output_index[static_cast<size_t>(j)];
          const double e = sim_.sim.y(k, o) - target[j];
          J += c * wy * e * e;
          g += c * wy * 2 * e * dY_[kk].row(o).transpose();
        }
    }
    if (grad) std::copy(g.data(), g.data() + np, grad);
    return J;
  }

  /// Inequality rows (<= 0, each scaled to order one): the servo band, the sensor bounds, the
  /// input-rate bound on the derivative's coefficients.
  int inequalities() const {
    const TranscriptionSettings& b = s_.base;
    int r = 0;
    const int N = static_cast<int>(t_.size());
    if (b.servo_weight == 0)
      for (int k = 0; k < N; ++k) r += window_[static_cast<size_t>(k)] ? 2 * ms() : 0;
    r += 2 * N * static_cast<int>(b.sensor_bounds.size());
    if (std::isfinite(b.input_rate_bound)) r += 2 * m_ * (nc_ - 1);
    return r;
  }
  void inequality_values(const double* p, double* out, double* grad) {
    evaluate(p);
    const TranscriptionSettings& b = s_.base;
    const int np = parameters();
    const Eigen::Index N = t_.size();
    int row = 0;
    auto put = [&](double value, const Vec* g, double factor) {
      out[row] = value;
      if (grad) {
        double* gr = grad + static_cast<size_t>(row) * np;
        if (g)
          for (int j = 0; j < np; ++j) gr[j] = factor * (*g)[j];
        else
          std::fill(gr, gr + np, 0.0);
      }
      ++row;
    };
    if (b.servo_weight == 0)
      for (Eigen::Index k = 0; k < N; ++k) {
        if (!window_[static_cast<size_t>(k)]) continue;
        for (int j = 0; j < ms(); ++j) {
          const int o = req_.output_index[static_cast<size_t>(j)];
          const double e = (sim_.sim.y(k, o) - Yd_(k, j)) / band_;
          const Vec dy = dY_[static_cast<size_t>(k)].row(o).transpose();
          put(e - 1, &dy, 1 / band_);
          put(-e - 1, &dy, -1 / band_);
        }
      }
    for (const SensorBound& sb : b.sensor_bounds) {
      const double half = 0.5 * (sb.hi - sb.lo);
      for (Eigen::Index k = 0; k < N; ++k) {
        const double y = sim_.sim.y(k, sb.sensor);
        const Vec dy = dY_[static_cast<size_t>(k)].row(sb.sensor).transpose();
        put((y - sb.hi) / half, &dy, 1 / half);
        put((sb.lo - y) / half, &dy, -1 / half);
      }
    }
    if (std::isfinite(b.input_rate_bound))
      for (int i = 0; i < m_; ++i)
        for (int j = 0; j + 1 < nc_; ++j) {
          // d_j (c_j+1 − c_j) / r in [−1, 1]
          const double f = spline_.rate_factor(j) / b.input_rate_bound;
          const double d = f * (C_(i, j + 1) - C_(i, j));
          Vec g = Vec::Zero(np);
          g[index(i, j + 1)] = f;
          if (j >= 1) g[index(i, j)] = -f;
          put(d - 1, &g, 1);
          put(-d - 1, &g, -1);
        }
  }

  /// Equality rows: rest at the end (v, a scaled per coordinate), the outputs on the path's end.
  int equalities() const {
    const TranscriptionSettings& b = s_.base;
    return (b.rest_at_end ? 2 * n_ : 0) + (b.hold_ends && !b.servo_whole_horizon ? ms() : 0);
  }
  void equality_values(const double* p, double* out, double* grad) {
    evaluate(p);
    const TranscriptionSettings& b = s_.base;
    const int np = parameters();
    const Eigen::Index e = t_.size() - 1;
    const size_t ee = static_cast<size_t>(e);
    if (v_scale_.size() == 0) {
      // From the first motion (the start's), in energy terms: v_i against the speed coordinate
      // i would have with the motion's peak kinetic energy, sqrt(2 E_max / M_ii), and a_i against
      // the peak inertial force, max |M a| / M_ii (per coordinate scales of the start's motion
      // would measure a stiff mode's rest by the integrator's noise).
      const Mat Mq = M_.mass_matrix(q0_);
      double E = 0, F = 0;
      const SimulationResult& r = sim_.sim;
      for (Eigen::Index k = 0; k < t_.size(); ++k) {
        const Vec v = r.v.row(k).transpose(), a = r.a.row(k).transpose();
        E = std::max(E, 0.5 * v.dot(Mq * v));
        F = std::max(F, (Mq * a).cwiseAbs().maxCoeff());
      }
      v_scale_.resize(n_), a_scale_.resize(n_);
      for (int i = 0; i < n_; ++i) {
        const double mi = std::abs(Mq(i, i));
        v_scale_[i] = E > 0 && mi > 0 ? std::sqrt(2 * E / mi) : 1;
        a_scale_[i] = F > 0 && mi > 0 ? F / mi : 1;
      }
    }
    int row = 0;
    auto put = [&](double value, const Vec& g) {
      out[row] = value;
      if (grad) std::copy(g.data(), g.data() + np, grad + static_cast<size_t>(row) * np);
      ++row;
    };
    if (b.rest_at_end) {
      for (int i = 0; i < n_; ++i)
        put(sim_.sim.v(e, i) / v_scale_[i], sim_.dv[ee].row(i).transpose() / v_scale_[i]);
      for (int i = 0; i < n_; ++i)
        put(sim_.sim.a(e, i) / a_scale_[i], sim_.da[ee].row(i).transpose() / a_scale_[i]);
    }
    if (b.hold_ends && !b.servo_whole_horizon)
      for (int j = 0; j < ms(); ++j) {
        const int o = req_.output_index[static_cast<size_t>(j)];
        put((sim_.sim.y(e, o) - y_end_[j]) / y_scale_, dY_[ee].row(o).transpose() / y_scale_);
      }
  }

  const SimulationResult& simulation() const { return sim_.sim; }
  bool affine() const { return affine_; }
  bool linear() const { return linear_; }
  /// The next evaluation simulates with sensitivities again (the affine motion's new origin).
  void relinearise() {
    ref_p_.clear();
    last_.clear();
  }
  const ParametricInput& input() const { return input_; }
  const Vec& q0() const { return q0_; }
  long simulations() const { return simulations_; }
  /// max |y_sel − y_d| on the band's samples.
  double path_error() const {
    double worst = 0;
    for (Eigen::Index k = 0; k < t_.size(); ++k) {
      if (!window_[static_cast<size_t>(k)]) continue;
      for (int j = 0; j < ms(); ++j)
        worst = std::max(
            worst, std::abs(sim_.sim.y(k, req_.output_index[static_cast<size_t>(j)]) - Yd_(k, j)));
    }
    return worst;
  }

  struct SimulationFailure : std::runtime_error {
    using std::runtime_error::runtime_error;
  };

 private:
  const Request& req_;
  const Model& M_;
  SplineSettings s_;
  const SolveControl& control_;
  int n_, m_, nc_;
  CubicBSpline spline_;
  Vec t_, w_;
  double horizon_ = 1, band_ = 1;
  Mat K_, Yd_;
  Vec y_end_;
  std::vector<char> window_;
  std::vector<CubicBSpline::Local> basis_;
  Vec q0_, u0_;
  Mat C_;
  ParametricInput input_;
  std::vector<double> last_;
  bool affine_ = false, linear_ = false;
  SimulationResult ref_;
  std::vector<double> ref_p_;
  SensitivityResult sim_;
  std::vector<Mat> dY_;
  Vec v_scale_, a_scale_;
  double y_scale_ = 1;
  long simulations_ = 0;
};

/// What NLopt's callbacks reach: the problem, where an exception goes, the objective's scale.
struct Data {
  SplineProblem* P;
  std::exception_ptr* error;
  double scale;
};

/// NLopt's vector-constraint callback for the rows F of the problem (inequalities, equalities);
/// an exception is kept and stops NLopt.
template <void (SplineProblem::*F)(const double*, double*, double*)>
void rows(unsigned, double* r, unsigned, const double* x, double* g, void* data) {
  auto* dd = static_cast<Data*>(data);
  try {
    (dd->P->*F)(x, r, g);
  } catch (...) {
    *dd->error = std::current_exception();
    throw nlopt::forced_stop();
  }
}

}  // namespace

InversionResult solve_spline(const Request& req, const SplineSettings& s, GridDriver& grid,
                             const SolveControl& control) {
  const Model& M = *req.model;
  const int n = M.nq();
  SplineProblem P(req, s, control);
  const TranscriptionSettings& b = s.base;
  const unsigned np = static_cast<unsigned>(P.parameters());
  for (int i = 0; i < M.nu(); ++i)
    if (std::abs(P.static_input()[i]) > b.bound_of(i))
      throw InfeasibleError(req.origin + ": method optimal: the bound " + num_text(b.bound_of(i)) +
                            " on " + M.inputs()[i] +
                            " (input_bound or its actuator_saturation) is below its static "
                            "input at the start, " +
                            num_text(P.static_input()[i]));
  nlopt::opt o(nlopt::LD_SLSQP, np);
  std::vector<double> lo(np), hi(np);
  for (unsigned j = 0; j < np; ++j) {
    const int input = static_cast<int>(j) / (s.coefficients - 1);  // P.index(i, j) order
    hi[j] = b.bound_of(input), lo[j] = -hi[j];
  }
  if (b.inputs_bounded()) {
    o.set_lower_bounds(lo);
    o.set_upper_bounds(hi);
  }
  // Exceptions (cancellation, a failed simulation) stop NLopt and are rethrown after it.
  std::exception_ptr error;
  Data d{&P, &error, 1.0};
  std::vector<double> p = P.rigid_fit();
  for (unsigned j = 0; j < np; ++j) p[j] = std::clamp(p[j], lo[j], hi[j]);
  // The objective scaled to 1 at the start (SLSQP's first step is the scaled gradient's).
  {
    const double J0 = P.objective(p.data(), nullptr);
    d.scale = J0 > 0 ? 1 / J0 : 1;
  }
  o.set_min_objective(
      [](unsigned, const double* x, double* g, void* data) -> double {
        auto* dd = static_cast<Data*>(data);
        try {
          const double J = dd->P->objective(x, g);
          if (g)
            for (int j = 0; j < dd->P->parameters(); ++j) g[j] *= dd->scale;
          return J * dd->scale;
        } catch (...) {
          *dd->error = std::current_exception();
          throw nlopt::forced_stop();
        }
      },
      &d);
  const int ni = P.inequalities(), ne = P.equalities();
  if (ni > 0)
    o.add_inequality_mconstraint(rows<&SplineProblem::inequality_values>, &d,
                                 std::vector<double>(static_cast<size_t>(ni), 1e-8));
  if (ne > 0)
    o.add_equality_mconstraint(rows<&SplineProblem::equality_values>, &d,
                               std::vector<double>(static_cast<size_t>(ne), 1e-8));
  // At s.tol SLSQP stopped on short steps 0.3 % above a linear model's minimum; a nonlinear
  // model's passes are approximations, refined by the next linearisation.
  o.set_ftol_rel(P.linear() ? 1e-3 * s.tol : s.tol);
  o.set_xtol_rel(s.tol);
  o.set_maxeval(s.max_evaluations);
  Summary& sum = grid.summary();
  sum.extra["spline_coefficients"] = s.coefficients;
  // SLSQP on the motion linearised at p_ref (exact for a linear model up to the sensitivities'
  // integration error); its optimum simulated; where that breaks a constraint the linearised
  // one met, or (nonlinear models) the objective still moves, linearised again there.
  const int max_passes = P.linear() ? 3 : 12;
  double J_last = std::numeric_limits<double>::quiet_NaN();  // the simulated optimum's J
  double worst_in = 0, worst_eq = 0;
  int evaluations = 0;
  for (int pass = 1;; ++pass) {
    double fmin = 0;
    nlopt::result status = nlopt::FAILURE;
    std::string failure;
    try {
      status = o.optimize(p, fmin);
    } catch (const nlopt::forced_stop&) {
    } catch (const nlopt::roundoff_limited&) {
      status = nlopt::ROUNDOFF_LIMITED;  // judged by its constraints below
    } catch (const std::exception& e) {
      failure = e.what();
    }
    evaluations += o.get_numevals();
    sum.extra["nlopt_status"] = static_cast<double>(status);
    sum.extra["nlopt_evaluations"] = evaluations;
    sum.extra["passes"] = pass;
    if (error) {
      try {
        std::rethrow_exception(error);
      } catch (const SplineProblem::SimulationFailure& e) {
        return grid.fail(Termination::integrator_failure,
                         std::string("optimal (spline): ") + e.what());
      }
    }
    if (!failure.empty())
      return grid.fail(Termination::no_convergence, "optimal (spline): NLopt: " + failure);
    if (status == nlopt::MAXEVAL_REACHED || status == nlopt::MAXTIME_REACHED)
      return grid.fail(Termination::step_limit, "optimal (spline): NLopt stopped after " +
                                                    std::to_string(evaluations) +
                                                    " evaluations (raise optimal.max_iterations)");
    // The point SLSQP returns, simulated: its constraints must hold.
    try {
      P.simulate_at(p.data());
    } catch (const SplineProblem::SimulationFailure& e) {
      return grid.fail(Termination::integrator_failure,
                       std::string("optimal (spline): ") + e.what());
    }
    std::vector<double> ineq(static_cast<size_t>(ni)), eq(static_cast<size_t>(ne));
    if (ni > 0) P.inequality_values(p.data(), ineq.data(), nullptr);
    if (ne > 0) P.equality_values(p.data(), eq.data(), nullptr);
    worst_in = worst_eq = 0;
    for (double v : ineq) worst_in = std::max(worst_in, v);
    for (double v : eq) worst_eq = std::max(worst_eq, std::abs(v));
    const bool feasible = worst_in <= kFeasible && worst_eq <= kFeasible;
    const double J = P.objective(p.data(), nullptr);
    const bool settled = P.linear() || std::abs(J - J_last) <= 1e-4 * std::abs(J);
    J_last = J;
    if ((feasible && settled) || !P.affine() || pass == max_passes) break;
    P.relinearise();
  }
  sum.extra["objective"] = J_last;
  sum.extra["simulations"] = static_cast<double>(P.simulations());
  sum.extra["constraint_violation"] = std::max(worst_in, worst_eq);
  sum.extra["simulation_steps"] = static_cast<double>(P.simulation().steps);
  if (worst_in > kFeasible || worst_eq > kFeasible) {
    std::string what = b.servo_weight == 0 && P.path_error() > P.band() * (1 + kFeasible)
                           ? "the path error " + num_text(P.path_error()) + " exceeds the band " +
                                 num_text(P.band()) + " (optimal.path_tolerance)"
                           : "a constraint is broken by " + num_text(std::max(worst_in, worst_eq)) +
                                 " of its scale";
    return grid.fail(Termination::no_convergence,
                     "optimal (spline): " + what + " with " + std::to_string(s.coefficients) +
                         " coefficients per input (more optimal.spline_coefficients, a wider "
                         "band, or parametrisation: transcription)");
  }
  const SimulationResult& sim = P.simulation();
  Mat Yd;
  grid.run(control, [&](Eigen::Index k, double t) {
    const Vec q = sim.q.row(k).transpose(), v = sim.v.row(k).transpose(),
              a = sim.a.row(k).transpose(), u = sim.u.row(k).transpose();
    req.path->eval(t, 0, Yd);
    grid.record(k, t, q, v, a, u, M.residual(t, q, v, a, u).cwiseAbs().maxCoeff(), Yd);
  });
  ReplayInput replay;
  replay.model = &M;
  replay.input = P.input().value;  // copies the functions; they refer to P, alive until return
  replay.q0 = P.q0();
  replay.v0 = Vec::Zero(n);
  return grid.finish(control, replay);
}

}  // namespace flexinv

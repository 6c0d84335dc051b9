#include "solvers/inversion/transcription.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <random>

#include <Eigen/Eigenvalues>

#include "problems/errors.hpp"
#include "problems/path.hpp"
#include "problems/text.hpp"

namespace flexinv {

Mat elastic_stiffness_of(const Model& M, const std::string& origin) {
  const int n = M.nq();
  const Vec zero = Vec::Zero(n);
  auto E = [&](const Vec& q) { return M.elastic_energy(q); };
  Mat K(n, n);
  for (int i = 0; i < n; ++i)
    for (int j = 0; j <= i; ++j) {
      Vec pp = zero, pm = zero, mp = zero, mm = zero;
      pp[i] += 1, pp[j] += 1;
      pm[i] += 1, pm[j] -= 1;
      mp[i] -= 1, mp[j] += 1;
      mm[i] -= 1, mm[j] -= 1;
      K(i, j) = K(j, i) = (E(pp) - E(pm) - E(mp) + E(mm)) / 4;
    }
  const double scale = std::max(K.cwiseAbs().maxCoeff(), 1e-300);
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j)
      if (std::abs(K(i, j)) < 1e-14 * scale) K(i, j) = 0;
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> d(-1, 1);
  for (int trial = 0; trial < 3; ++trial) {
    Vec q(n);
    for (int i = 0; i < n; ++i) q[i] = d(rng);
    const double e = E(q), e2 = 0.5 * q.dot(K * q);
    if (!(std::abs(e - e2) <= 1e-8 * std::max({std::abs(e), std::abs(e2), 1e-300}) + 1e-12 * scale))
      throw InputError(origin +
                       ": method optimal minimises the elastic energy, which must be "
                       "quadratic in the coordinates; the model's (" +
                       M.name() + ") is not (" + num_text(e) + " where ½ qᵀKq gives " +
                       num_text(e2) + ")");
  }
  return K;
}

std::vector<double> smoothing_weights(const Model& M, const Mat& K_e, double t0, const Vec& q0,
                                      const Vec& u0, double s) {
  const int n = M.nq(), m = M.nu();
  if (s <= 0 || K_e.cwiseAbs().maxCoeff() == 0) return {};
  Mat K, D, A, B;
  M.residual_jacobians(t0, q0, Vec::Zero(n), Vec::Zero(n), u0, &K, &D, &A, &B);
  const Mat Ks = 0.5 * (K + K.transpose()), Ms = 0.5 * (A + A.transpose());
  Eigen::GeneralizedSelfAdjointEigenSolver<Mat> ges(Ks, Ms);
  if (ges.info() != Eigen::Success) return {};
  const Vec& w2 = ges.eigenvalues();
  const double top = w2.cwiseAbs().maxCoeff();
  Mat C = Mat::Zero(m, m);
  double wc2 = 0;
  for (int k = 0; k < n; ++k) {
    if (!(w2[k] > 1e-9 * top)) continue;  // rigid-body (and unstable) modes hold no static energy
    const Vec phi = ges.eigenvectors().col(k);
    const double e = phi.dot(K_e * phi);
    if (!(e > 1e-6 * w2[k])) continue;  // not elastic (a pendulum mode under gravity)
    const Vec b = B.transpose() * phi;  // ∂r/∂u = −B: the sign squares away
    C += e / (w2[k] * w2[k]) * b * b.transpose();
    wc2 = std::max(wc2, w2[k]);
  }
  if (wc2 == 0 || C.diagonal().maxCoeff() <= 0) return {};
  std::vector<double> W(static_cast<size_t>(m));
  for (int i = 0; i < m; ++i) W[static_cast<size_t>(i)] = s * C(i, i) / (2 * wc2);
  return W;
}

bool outputs_linear(const Model& M, const std::vector<int>& sel) {
  const int n = M.nq();
  Vec q0 = M.initial_q(), v0 = Vec::Zero(n), a0 = Vec::Zero(n);
  Vec q1 = q0, v1 = v0, a1 = a0;
  for (int i = 0; i < n; ++i) q1[i] += 0.3 + 0.1 * i, v1[i] = 0.7 - 0.2 * i, a1[i] = 1.1 + 0.3 * i;
  Mat dq0, dv0, da0, dq1, dv1, da1;
  M.output_jacobians(q0, v0, a0, &dq0, &dv0, &da0);
  M.output_jacobians(q1, v1, a1, &dq1, &dv1, &da1);
  for (int j : sel) {
    const double s = std::max({dq0.row(j).cwiseAbs().maxCoeff(), dv0.row(j).cwiseAbs().maxCoeff(),
                               da0.row(j).cwiseAbs().maxCoeff(), 1e-300});
    if ((dq0.row(j) - dq1.row(j)).cwiseAbs().maxCoeff() > 1e-12 * s ||
        (dv0.row(j) - dv1.row(j)).cwiseAbs().maxCoeff() > 1e-12 * s ||
        (da0.row(j) - da1.row(j)).cwiseAbs().maxCoeff() > 1e-12 * s)
      return false;
  }
  return true;
}

namespace {

/// y, ẏ, ÿ of the sensors at one point from (q, v, a) (position-level sensors: the jet of
/// y(q + v τ + a τ²/2) to order 2 is exact), and with `J` the Jacobians of ÿ (and of y, ẏ) with
/// respect to (q, v, a): J[k] is ny × 3nq for derivative k.
void output_jets(const Model& M, const double* z, Mat* Y, std::array<Mat, 3>* J) {
  const int n = M.nq(), ny = M.ny();
  if (Y) {
    std::vector<Taylor4> q(n), v(n), a(n), y(ny);
    for (int i = 0; i < n; ++i) {
      q[i].c[0] = z[i], q[i].c[1] = z[n + i], q[i].c[2] = 0.5 * z[2 * n + i];
      v[i].c[0] = z[n + i], v[i].c[1] = z[2 * n + i];
      a[i].c[0] = z[2 * n + i];
    }
    M.outputs(q.data(), v.data(), a.data(), y.data());
    Y->resize(ny, 3);
    for (int j = 0; j < ny; ++j)
      for (int k = 0; k < 3; ++k) (*Y)(j, k) = y[j].derivative(k);
  }
  if (J) {
    // Seeded in q alone: with y a function of q, ẏ = y' v and ÿ = y' a + y''[v, v], so
    // ∂ẏ/∂v = ∂y/∂q, ∂ÿ/∂v = 2 ∂ẏ/∂q, ∂ÿ/∂a = ∂y/∂q (and y, ẏ do not depend on a, y not on v).
    for (Mat& Jk : *J) Jk.setZero(ny, 3 * n);
    std::vector<DTaylor4> q(n), v(n), a(n), y(ny);
    for (int i = 0; i < n; ++i) {
      q[i].v.c[0] = z[i], q[i].v.c[1] = z[n + i], q[i].v.c[2] = 0.5 * z[2 * n + i];
      v[i].v.c[0] = z[n + i], v[i].v.c[1] = z[2 * n + i];
      a[i].v.c[0] = z[2 * n + i];
    }
    for (int i = 0; i < n; ++i) {
      for (int k = 0; k < n; ++k) q[k].d = Taylor4{};
      q[i].d.c[0] = 1.0;
      M.outputs(q.data(), v.data(), a.data(), y.data());
      for (int j = 0; j < ny; ++j) {
        const double d0 = y[j].d.derivative(0), d1 = y[j].d.derivative(1);
        (*J)[0](j, i) = d0;
        (*J)[1](j, i) = d1;
        (*J)[2](j, i) = y[j].d.derivative(2);
        (*J)[1](j, n + i) = d0;
        (*J)[2](j, n + i) = 2 * d1;
        (*J)[2](j, 2 * n + i) = d0;
      }
    }
  }
}

}  // namespace

HermiteSimpson::HermiteSimpson(const Request& req, const TranscriptionSettings& settings)
    : req_(req), s_(settings) {
  const Model& M = *req.model;
  n_ = M.nq();
  m_ = M.nu();
  const Eigen::Index N = req.samples();
  if (N < 2) throw InputError(req.origin + ": method optimal needs at least 2 samples");
  P_ = static_cast<int>(2 * N - 1);
  t0_ = req.t_start();
  h_ = 1.0 / req.sample_rate;
  horizon_ = static_cast<double>(N - 1) * h_;
  linear_ = M.is_linear();
  std::vector<int> watched = req.output_index;
  for (const SensorBound& b : s_.sensor_bounds) watched.push_back(b.sensor);
  sensors_linear_ = outputs_linear(M, watched);
  K_ = elastic_stiffness_of(M, req.origin);
  servo_model_ = req.model;
  servo_index_ = req.output_index;
  if (M.ny() > m_)
    if (std::shared_ptr<const Model> only = M.with_sensors(req.output_index)) {
      servo_model_ = std::move(only);
      for (int j = 0; j < m_; ++j) servo_index_[static_cast<size_t>(j)] = j;
    }
  acceleration_level_ = true;
  for (int j : req.output_index)
    if (M.sensors()[j].level != Level::position) acceleration_level_ = false;
  // Acceleration level: ÿ at every point of the window, y and ẏ also at its first; at a point
  // at rest (v = a = 0 fixed) ẏ and ÿ vanish identically (rows that would make the Jacobian
  // rank-deficient): only y there, if any.
  // With hold_ends the outputs rest on the path's start and end values at the horizon's ends.
  bool window_started = false;
  for (int p = 0; p < P_; ++p) {
    const bool rest = p == 0 || (p == P_ - 1 && s_.rest_at_end);
    int lo = 0, hi = 0;
    if (servo_at(p) && s_.servo_weight > 0) {
      tracked_.push_back({p, s_.servo_weight, point_time(p)});
      if (!(rest && s_.hold_ends)) continue;
      lo = hi = 0;
    } else if (servo_at(p)) {
      lo = acceleration_level_ && window_started ? 2 : 0;
      hi = acceleration_level_ && !rest ? 2 : 0;
      window_started = true;
    } else if (!(rest && s_.hold_ends)) {
      continue;
    }
    if (lo > hi) continue;
    servo_point_.push_back(p);
    servo_lo_.push_back(lo);
    servo_hi_.push_back(hi);
    servo_row_.push_back(servo_rows_);  // relative to the servo block, made absolute below
    servo_rows_ += (hi - lo + 1) * m_;
  }
  rows_ = P_ * n_ + static_cast<int>(N - 1) * 4 * n_ + servo_rows_;
  for (int& r : servo_row_) r += rows_ - servo_rows_;
  const double T = req.path->duration();
  if (s_.vibration_weight > 0 && !s_.servo_whole_horizon)
    for (int p = 0; p < P_; ++p)
      if (point_time(p) > T && !servo_at(p)) tracked_.push_back({p, s_.vibration_weight, T});
  ineq_rows_ = P_ * static_cast<int>(s_.sensor_bounds.size()) +
               (std::isfinite(s_.input_rate_bound) ? static_cast<int>(N - 1) * 3 * m_ : 0);
  if (!tracked_.empty()) {
    Mat dq, dv, da;
    const Vec q0 = M.initial_q(), z = Vec::Zero(n_);
    M.output_jacobians(q0, z, z, &dq, &dv, &da);
    for (int c = 0; c < 3 * n_; ++c) {
      bool used = false;
      for (int j : req.output_index) {
        const Mat& D = c < n_ ? dq : c < 2 * n_ ? dv : da;
        used |= D(j, c % n_) != 0 || !sensors_linear_;
      }
      if (used) soft_cols_.push_back(c);
    }
  }
}

bool HermiteSimpson::servo_at(int p) const {
  if (s_.servo_whole_horizon) return true;
  const double t = point_time(p), T = req_.path->duration(), eps = 1e-9 * h_;
  return t >= -eps && t <= T + eps;
}

double HermiteSimpson::objective_scaling() const {
  if (!is_qp()) return 1;
  // A QP's Hessian is constant: its largest entry at any point.
  std::vector<int> r, c;
  hessian_structure(r, c);
  std::vector<double> v(r.size());
  hessian_values(Vec::Zero(variables()), 1.0, Vec::Zero(constraints()), v.data());
  double h = 0;
  for (double e : v) h = std::max(h, std::abs(e));
  return h > 0 ? 1e6 / h : 1;
}

bool HermiteSimpson::has_inequalities() const { return s_.inputs_bounded() || ineq_rows_ > 0; }

std::array<std::array<double, 3>, 3> HermiteSimpson::rate_rows() const {
  const double i = 1 / h_;
  return {{{-3 * i, 4 * i, -i}, {-i, 0, i}, {i, -4 * i, 3 * i}}};
}

std::array<std::array<double, 3>, 3> HermiteSimpson::rate_quadratic() const {
  const auto D = rate_rows();
  const double w[3] = {h_ / 6, 4 * h_ / 6, h_ / 6};
  std::array<std::array<double, 3>, 3> Q{};
  for (int a = 0; a < 3; ++a)
    for (int b = 0; b < 3; ++b)
      for (int k = 0; k < 3; ++k) Q[a][b] += D[k][a] * w[k] * D[k][b];
  return Q;
}

double HermiteSimpson::weight(int p) const {
  if (p % 2 == 1) return 2 * h_ / 3;
  return (p == 0 || p == P_ - 1) ? h_ / 6 : h_ / 3;
}

void HermiteSimpson::bounds(Vec& xl, Vec& xu, Vec& gl, Vec& gu) const {
  const double inf = std::numeric_limits<double>::infinity();
  xl.setConstant(variables(), -inf);
  xu.setConstant(variables(), inf);
  for (int p = 0; p < P_; ++p)
    for (int i = 0; i < m_; ++i) {
      xl[at(p) + 3 * n_ + i] = -s_.bound_of(i);
      xu[at(p) + 3 * n_ + i] = s_.bound_of(i);
    }
  auto rest = [&](int p) {
    for (int i = n_; i < 3 * n_; ++i) xl[at(p) + i] = xu[at(p) + i] = 0;
  };
  rest(0);
  if (s_.rest_at_end) rest(P_ - 1);
  gl.setZero(constraints());
  gu.setZero(constraints());
  // The inequality rows are normalised to [-1, 1] (centre and half-width): in sensor units a strain
  // bound's slack is 1e-4, and Ipopt's barrier, started for the objective's scale, then
  // regularises every iteration (500 iterations on the TEMSRAD tip with |eps_base| <= 3e-4).
  gl.tail(ineq_rows_).setConstant(-1);
  gu.tail(ineq_rows_).setConstant(1);
}

int HermiteSimpson::degrees_of_freedom() const {
  const int fixed = 2 * n_ * (s_.rest_at_end ? 2 : 1);  // v = a = 0 at the rest points
  return variables() - fixed - rows_;
}

void HermiteSimpson::relax_inequalities() {
  s_.input_bound = s_.input_rate_bound = std::numeric_limits<double>::infinity();
  s_.saturation.clear();
  s_.sensor_bounds.clear();
  ineq_rows_ = 0;
  sensors_linear_ = outputs_linear(*req_.model, req_.output_index);  // without the bounded ones
}

double HermiteSimpson::input_rate(const Vec& x, int k, int l, int i) const {
  const auto D = rate_rows();
  return D[l][0] * x[at(2 * k) + 3 * n_ + i] + D[l][1] * x[at(2 * k + 1) + 3 * n_ + i] +
         D[l][2] * x[at(2 * k + 2) + 3 * n_ + i];
}

void HermiteSimpson::start(Vec& x) const {
  x.setZero(variables());
  for (int p = 0; p < P_; ++p) {
    if (start_.rows() == P_ && start_.cols() == block())
      x.segment(at(p), block()) = start_.row(p).transpose();
    else
      x.segment(at(p), n_) = req_.model->initial_q();
  }
  // The rest the bounds impose (Ipopt moves a start onto its fixed bounds anyway).
  x.segment(at(0) + n_, 2 * n_).setZero();
  if (s_.rest_at_end) x.segment(at(P_ - 1) + n_, 2 * n_).setZero();
}

double HermiteSimpson::elastic_objective(const Vec& x) const {
  double J = 0;
  for (int p = 0; p < P_; ++p) {
    const auto q = x.segment(at(p), n_);
    J += weight(p) * 0.5 * q.dot(K_ * q);
  }
  return J / horizon_;
}

void HermiteSimpson::soft_residual(const Vec& x, const Tracked& tp, Vec& e, Mat* J) const {
  const Model& M = *req_.model;
  const Vec z = x.segment(at(tp.point), 3 * n_);
  const Vec y = M.outputs(z.head(n_), z.segment(n_, n_), z.tail(n_));
  Mat Yd;
  req_.path->eval(tp.target_time, 0, Yd);
  e.resize(m_);
  for (int j = 0; j < m_; ++j) e[j] = y[req_.output_index[j]] - Yd(j, 0);
  if (!J) return;
  Mat dq, dv, da;
  M.output_jacobians(z.head(n_), z.segment(n_, n_), z.tail(n_), &dq, &dv, &da);
  J->resize(m_, 3 * n_);
  for (int j = 0; j < m_; ++j) {
    const int o = req_.output_index[j];
    J->row(j) << dq.row(o), dv.row(o), da.row(o);
  }
}

double HermiteSimpson::objective(const Vec& x) const {
  double J = elastic_objective(x);
  Vec e;
  for (const Tracked& tp : tracked_) {
    soft_residual(x, tp, e, nullptr);
    J += tp.weight * weight(tp.point) * e.squaredNorm() / horizon_;
  }
  if (s_.effort_weight > 0)
    for (int p = 0; p < P_; ++p)
      J += s_.effort_weight * weight(p) * x.segment(at(p) + 3 * n_, m_).squaredNorm() / horizon_;
  if (s_.has_rate()) {
    const auto Q = rate_quadratic();
    for (int k = 0; k < (P_ - 1) / 2; ++k)
      for (int i = 0; i < m_; ++i) {
        const double c[3] = {x[at(2 * k) + 3 * n_ + i], x[at(2 * k + 1) + 3 * n_ + i],
                             x[at(2 * k + 2) + 3 * n_ + i]};
        for (int a = 0; a < 3; ++a)
          for (int b = 0; b < 3; ++b) J += s_.rate_of(i) / horizon_ * c[a] * Q[a][b] * c[b];
      }
  }
  return J;
}

void HermiteSimpson::gradient(const Vec& x, Vec& g) const {
  g.setZero(variables());
  Vec e;
  Mat Jy;
  for (const Tracked& tp : tracked_) {
    soft_residual(x, tp, e, &Jy);
    g.segment(at(tp.point), 3 * n_) +=
        2 * tp.weight * weight(tp.point) / horizon_ * (Jy.transpose() * e);
  }
  if (s_.has_rate()) {
    const auto Q = rate_quadratic();
    for (int k = 0; k < (P_ - 1) / 2; ++k)
      for (int i = 0; i < m_; ++i) {
        const int col[3] = {at(2 * k) + 3 * n_ + i, at(2 * k + 1) + 3 * n_ + i,
                            at(2 * k + 2) + 3 * n_ + i};
        for (int a = 0; a < 3; ++a)
          for (int b = 0; b < 3; ++b)
            g[col[a]] += 2 * s_.rate_of(i) / horizon_ * Q[a][b] * x[col[b]];
      }
  }
  for (int p = 0; p < P_; ++p) {
    g.segment(at(p), n_) += weight(p) / horizon_ * (K_ * x.segment(at(p), n_));
    if (s_.effort_weight > 0)
      g.segment(at(p) + 3 * n_, m_) +=
          2 * s_.effort_weight * weight(p) / horizon_ * x.segment(at(p) + 3 * n_, m_);
  }
}

void HermiteSimpson::constraint_values(const Vec& x, Vec& g) const {
  const Model& M = *req_.model;
  g.resize(constraints());
  Vec r(n_);
  for (int p = 0; p < P_; ++p) {
    const double* z = x.data() + at(p);
    M.residual(point_time(p), z, z + n_, z + 2 * n_, z + 3 * n_, r.data());
    g.segment(p * n_, n_) = r;
  }
  int row = P_ * n_;
  const int intervals = (P_ - 1) / 2;
  for (int k = 0; k < intervals; ++k) {
    const int a = at(2 * k), mid = at(2 * k + 1), b = at(2 * k + 2);
    for (int i = 0; i < n_; ++i) {
      const double qa = x[a + i], qb = x[b + i], qm = x[mid + i];
      const double va = x[a + n_ + i], vb = x[b + n_ + i], vm = x[mid + n_ + i];
      const double aa = x[a + 2 * n_ + i], ab = x[b + 2 * n_ + i], am = x[mid + 2 * n_ + i];
      g[row + i] = qm - 0.5 * (qa + qb) - h_ / 8 * (va - vb);
      g[row + n_ + i] = vm - 0.5 * (va + vb) - h_ / 8 * (aa - ab);
      g[row + 2 * n_ + i] = qb - qa - h_ / 6 * (va + 4 * vm + vb);
      g[row + 3 * n_ + i] = vb - va - h_ / 6 * (aa + 4 * am + ab);
    }
    row += 4 * n_;
  }
  Mat Yd, Y;
  Vec y(M.ny()), ys(servo_model_->ny());
  for (size_t s = 0; s < servo_point_.size(); ++s) {
    const int p = servo_point_[s];
    const double* z = x.data() + at(p);
    if (!acceleration_level_) {
      servo_model_->outputs(z, z + n_, z + 2 * n_, ys.data());
      req_.path->eval(point_time(p), 0, Yd);
      for (int j = 0; j < m_; ++j) g[row + j] = ys[servo_index_[j]] - Yd(j, 0);
      row += m_;
      continue;
    }
    output_jets(*servo_model_, z, &Y, nullptr);
    req_.path->eval(point_time(p), 2, Yd);
    for (int k = servo_lo_[s]; k <= servo_hi_[s]; ++k) {
      for (int j = 0; j < m_; ++j) g[row + j] = Y(servo_index_[j], k) - Yd(j, k);
      row += m_;
    }
  }
  if (!s_.sensor_bounds.empty())
    for (int p = 0; p < P_; ++p) {
      const double* z = x.data() + at(p);
      M.outputs(z, z + n_, z + 2 * n_, y.data());
      for (const SensorBound& b : s_.sensor_bounds)
        g[row++] = (y[b.sensor] - 0.5 * (b.lo + b.hi)) / (0.5 * (b.hi - b.lo));
    }
  if (std::isfinite(s_.input_rate_bound))
    for (int k = 0; k < (P_ - 1) / 2; ++k)
      for (int l = 0; l < 3; ++l)
        for (int i = 0; i < m_; ++i) g[row++] = input_rate(x, k, l, i) / s_.input_rate_bound;
}

void HermiteSimpson::jacobian_structure(std::vector<int>& rows, std::vector<int>& cols) const {
  rows.clear();
  cols.clear();
  auto add = [&](int r, int c) {
    rows.push_back(r);
    cols.push_back(c);
  };
  const int w = block();
  for (int p = 0; p < P_; ++p)
    for (int i = 0; i < n_; ++i)
      for (int c = 0; c < w; ++c) add(p * n_ + i, at(p) + c);
  int row = P_ * n_;
  const int intervals = (P_ - 1) / 2;
  for (int k = 0; k < intervals; ++k) {
    const int a = at(2 * k), mid = at(2 * k + 1), b = at(2 * k + 2);
    for (int s = 0; s < 2; ++s)  // Hermite: q (s = 0) and v (s = 1)
      for (int i = 0; i < n_; ++i) {
        const int r = row + s * n_ + i, o = s * n_ + i;
        add(r, mid + o), add(r, a + o), add(r, b + o), add(r, a + n_ + o), add(r, b + n_ + o);
      }
    for (int s = 0; s < 2; ++s)  // Simpson: q and v
      for (int i = 0; i < n_; ++i) {
        const int r = row + 2 * n_ + s * n_ + i, o = s * n_ + i;
        add(r, b + o), add(r, a + o), add(r, a + n_ + o), add(r, mid + n_ + o), add(r, b + n_ + o);
      }
    row += 4 * n_;
  }
  for (size_t s = 0; s < servo_point_.size(); ++s) {
    const int levels = servo_hi_[s] - servo_lo_[s] + 1;
    for (int j = 0; j < levels * m_; ++j)
      for (int c = 0; c < 3 * n_; ++c) add(row + j, at(servo_point_[s]) + c);
    row += levels * m_;
  }
  for (int p = 0; p < P_; ++p)
    for (size_t b = 0; b < s_.sensor_bounds.size(); ++b, ++row)
      for (int c = 0; c < 3 * n_; ++c) add(row, at(p) + c);
  if (std::isfinite(s_.input_rate_bound))
    for (int k = 0; k < (P_ - 1) / 2; ++k)
      for (int l = 0; l < 3; ++l)
        for (int i = 0; i < m_; ++i, ++row)
          for (int c = 0; c < 3; ++c) add(row, at(2 * k + c) + 3 * n_ + i);
}

void HermiteSimpson::jacobian_values(const Vec& x, double* val) const {
  const Model& M = *req_.model;
  Mat dq, dv, da, du;
  size_t k = 0;
  for (int p = 0; p < P_; ++p) {
    const Vec z = x.segment(at(p), block());
    M.residual_jacobians(point_time(p), z.head(n_), z.segment(n_, n_), z.segment(2 * n_, n_),
                         z.tail(m_), &dq, &dv, &da, &du);
    for (int i = 0; i < n_; ++i) {
      for (int c = 0; c < n_; ++c) val[k++] = dq(i, c);
      for (int c = 0; c < n_; ++c) val[k++] = dv(i, c);
      for (int c = 0; c < n_; ++c) val[k++] = da(i, c);
      for (int c = 0; c < m_; ++c) val[k++] = du(i, c);
    }
  }
  const int intervals = (P_ - 1) / 2;
  for (int iv = 0; iv < intervals; ++iv) {
    for (int s = 0; s < 2; ++s)
      for (int i = 0; i < n_; ++i) {
        val[k++] = 1, val[k++] = -0.5, val[k++] = -0.5, val[k++] = -h_ / 8, val[k++] = h_ / 8;
      }
    for (int s = 0; s < 2; ++s)
      for (int i = 0; i < n_; ++i) {
        val[k++] = 1, val[k++] = -1, val[k++] = -h_ / 6, val[k++] = -4 * h_ / 6, val[k++] = -h_ / 6;
      }
  }
  std::array<Mat, 3> J;
  for (size_t s = 0; s < servo_point_.size(); ++s) {
    const int p = servo_point_[s];
    const Vec z = x.segment(at(p), block());
    if (!acceleration_level_) {
      servo_model_->output_jacobians(z.head(n_), z.segment(n_, n_), z.segment(2 * n_, n_), &dq, &dv,
                                     &da);
      for (int j = 0; j < m_; ++j) {
        const int o = servo_index_[j];
        for (int c = 0; c < n_; ++c) val[k++] = dq(o, c);
        for (int c = 0; c < n_; ++c) val[k++] = dv(o, c);
        for (int c = 0; c < n_; ++c) val[k++] = da(o, c);
      }
      continue;
    }
    output_jets(*servo_model_, z.data(), nullptr, &J);
    for (int lv = servo_lo_[s]; lv <= servo_hi_[s]; ++lv)
      for (int j = 0; j < m_; ++j)
        for (int c = 0; c < 3 * n_; ++c) val[k++] = J[lv](servo_index_[j], c);
  }
  if (!s_.sensor_bounds.empty())
    for (int p = 0; p < P_; ++p) {
      const Vec z = x.segment(at(p), 3 * n_);
      M.output_jacobians(z.head(n_), z.segment(n_, n_), z.tail(n_), &dq, &dv, &da);
      for (const SensorBound& b : s_.sensor_bounds) {
        const double r = 0.5 * (b.hi - b.lo);
        for (int c = 0; c < n_; ++c) val[k++] = dq(b.sensor, c) / r;
        for (int c = 0; c < n_; ++c) val[k++] = dv(b.sensor, c) / r;
        for (int c = 0; c < n_; ++c) val[k++] = da(b.sensor, c) / r;
      }
    }
  if (std::isfinite(s_.input_rate_bound)) {
    const auto D = rate_rows();
    for (int iv = 0; iv < (P_ - 1) / 2; ++iv)
      for (int l = 0; l < 3; ++l)
        for (int i = 0; i < m_; ++i)
          for (int c = 0; c < 3; ++c) val[k++] = D[l][c] / s_.input_rate_bound;
  }
}

void HermiteSimpson::hessian_structure(std::vector<int>& rows, std::vector<int>& cols) const {
  rows.clear();
  cols.clear();
  if (!is_qp()) {  // exact_hessian: a dense block per point
    const int w = block();
    for (int p = 0; p < P_; ++p)
      for (int i = 0; i < w; ++i)
        for (int j = 0; j <= i; ++j) rows.push_back(at(p) + i), cols.push_back(at(p) + j);
  }
  for (int p = 0; p < P_ && is_qp(); ++p) {
    for (int i = 0; i < n_; ++i)
      for (int j = 0; j <= i; ++j)
        if (K_(i, j) != 0) rows.push_back(at(p) + i), cols.push_back(at(p) + j);
    if (s_.effort_weight > 0)
      for (int i = 0; i < m_; ++i)
        rows.push_back(at(p) + 3 * n_ + i), cols.push_back(at(p) + 3 * n_ + i);
  }
  for (const Tracked& tp : tracked_)  // the tracking terms' w J_yᵀ J_y (linear sensors)
    for (size_t a = 0; a < soft_cols_.size() && is_qp(); ++a)
      for (size_t b = 0; b <= a; ++b)
        rows.push_back(at(tp.point) + soft_cols_[a]), cols.push_back(at(tp.point) + soft_cols_[b]);
  if (s_.has_rate())  // (u_k, u_m, u_k+1) of every interval; shared nodes add up
    for (int k = 0; k < (P_ - 1) / 2; ++k)
      for (int i = 0; i < m_; ++i)
        for (int a = 0; a < 3; ++a)
          for (int b = 0; b <= a; ++b)
            rows.push_back(at(2 * k + a) + 3 * n_ + i), cols.push_back(at(2 * k + b) + 3 * n_ + i);
}

void HermiteSimpson::hessian_values(const Vec& x, double sigma, const Vec& lambda,
                                    double* val) const {
  size_t k = 0;
  if (!is_qp()) {
    Mat H;
    for (int p = 0; p < P_; ++p) {
      point_hessian(x, p, sigma, lambda, H);
      for (int i = 0; i < block(); ++i)
        for (int j = 0; j <= i; ++j) val[k++] = H(i, j);
    }
  }
  // A QP: only the objective's (the constraints are affine).
  for (int p = 0; p < P_ && is_qp(); ++p) {
    const double c = sigma * weight(p) / horizon_;
    for (int i = 0; i < n_; ++i)
      for (int j = 0; j <= i; ++j)
        if (K_(i, j) != 0) val[k++] = c * K_(i, j);
    if (s_.effort_weight > 0)
      for (int i = 0; i < m_; ++i) val[k++] = 2 * s_.effort_weight * c;
  }
  Vec e;
  Mat Jy;
  for (size_t t = 0; t < tracked_.size() && is_qp(); ++t) {
    const Tracked& tp = tracked_[t];
    soft_residual(x, tp, e, &Jy);
    const double c = 2 * sigma * tp.weight * weight(tp.point) / horizon_;
    for (size_t a = 0; a < soft_cols_.size(); ++a)
      for (size_t b = 0; b <= a; ++b)
        val[k++] = c * Jy.col(soft_cols_[a]).dot(Jy.col(soft_cols_[b]));
  }
  if (s_.has_rate()) {
    const auto Q = rate_quadratic();
    for (int iv = 0; iv < (P_ - 1) / 2; ++iv)
      for (int i = 0; i < m_; ++i) {
        const double c = 2 * sigma * s_.rate_of(i) / horizon_;
        for (int a = 0; a < 3; ++a)
          for (int b = 0; b <= a; ++b) val[k++] = c * Q[a][b];
      }
  }
}

namespace {

/// The entries (i, j) of a family of K quadratic forms φ_k(d) = dᵀ F_k d on `size` variables,
/// from φ at e_i and e_i + e_j (polarisation) over the pairs that can be nonzero: φ(d) returns
/// the K values as a std::array, put(i, j, F_ij) receives each entry once (i >= j).
template <size_t K, class F, class Put>
void polarise_forms(int size, F&& phi, const HessianPattern& live, Put&& put) {
  Vec d = Vec::Zero(size);
  std::vector<std::array<double, K>> diag(static_cast<size_t>(size), std::array<double, K>{});
  for (int i : live.diagonal) {
    d[i] = 1;
    diag[i] = phi(d);
    d[i] = 0;
    put(i, i, diag[i]);
  }
  for (const auto& [i, j] : live.pairs) {
    d[i] = d[j] = 1;
    std::array<double, K> h = phi(d);
    d[i] = d[j] = 0;
    for (size_t k = 0; k < K; ++k) h[k] = 0.5 * (h[k] - diag[i][k] - diag[j][k]);
    put(i, j, h);
  }
}

/// H += the symmetric matrix of the quadratic form φ(d) = dᵀ H d on the point's variables
/// (polarise_forms with one form); φ(d) gets d as a block()-sized vector.
template <class F>
void polarise(int size, F&& phi, Mat& H, const HessianPattern& live) {
  polarise_forms<1>(
      size, [&](const Vec& d) { return std::array<double, 1>{phi(d)}; }, live,
      [&](int i, int j, const std::array<double, 1>& h) {
        H(i, j) += h[0];
        if (i != j) H(j, i) += h[0];
      });
}

HessianPattern all_pairs(int dim) {
  HessianPattern p;
  for (int i = 0; i < dim; ++i) {
    p.diagonal.push_back(i);
    for (int j = 0; j < i; ++j) p.pairs.emplace_back(i, j);
  }
  return p;
}

/// The entries of a family of quadratic forms that can be nonzero: each form polarised in full
/// at three random points with random weights (make(z, weights) returns φ for the point values
/// z); what is exactly zero at all three is structural and skipped — the second derivatives in
/// the accelerations and inputs, which the equations of motion are affine in, and those of
/// coordinates that enter linearly (an elastic joint's motor side). Being zero at three random
/// points by accident would take a term that vanishes on a region (a dead zone) — and then the
/// Hessian only steers Ipopt's steps, not its solution, which the exact Jacobian fixes.
template <class MakePhi>
HessianPattern probe_pattern(const Model& M, int dim, int size, int weights, MakePhi&& make) {
  const int n = M.nq();
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> U(-1, 1);
  Mat seen = Mat::Zero(size, size);
  const HessianPattern all = all_pairs(dim);
  for (int trial = 0; trial < 3; ++trial) {
    Vec z(size), w(weights);
    for (int i = 0; i < size; ++i) z[i] = (i < n ? M.initial_q()[i] : 0.0) + 0.5 * U(rng);
    for (int i = 0; i < weights; ++i) w[i] = U(rng);
    Mat H = Mat::Zero(size, size);
    polarise(size, make(z.data(), w.data()), H, all);
    seen += H.cwiseAbs();
  }
  HessianPattern live;
  std::vector<char> used(static_cast<size_t>(dim), 0);
  for (const auto& [i, j] : all.pairs)
    if (seen(i, j) != 0) live.pairs.emplace_back(i, j), used[i] = used[j] = 1;
  for (int i = 0; i < dim; ++i)
    if (used[i] || seen(i, i) != 0) live.diagonal.push_back(i);
  return live;
}

}  // namespace

void HermiteSimpson::point_hessian(const Vec& x, int p, double sigma, const Vec& lambda,
                                   Mat& H) const {
  const Model& M = *req_.model;
  const int w = block(), ny = M.ny();
  const double* z = x.data() + at(p);
  H.setZero(w, w);
  // The objective: elastic energy and effort (the rate term couples points: hessian_values).
  const double c = sigma * weight(p) / horizon_;
  H.topLeftCorner(n_, n_) += c * K_;
  if (s_.effort_weight > 0)
    H.bottomRightCorner(m_, m_).diagonal().array() += 2 * s_.effort_weight * c;
  // The equations of motion: Σ_k λ_k ∇² r_k, from r(z + s d) on Taylor2 jets in s.
  {
    std::vector<Taylor2> arg(w), r(n_);
    const double t = point_time(p);
    auto form = [&](const double* zz, const double* lam) {
      return [&, zz, lam](const Vec& d) {
        for (int i = 0; i < w; ++i) arg[i] = Taylor2{}, arg[i].c[0] = zz[i], arg[i].c[1] = d[i];
        M.residual(t, arg.data(), arg.data() + n_, arg.data() + 2 * n_, arg.data() + 3 * n_,
                   r.data());
        double f = 0;
        for (int k = 0; k < n_; ++k) f += lam[k] * 2 * r[k].c[2];
        return f;
      };
    };
    if (!residual_pattern_) residual_pattern_ = probe_pattern(M, w, w, n_, form);
    polarise(w, form(z, lambda.data() + p * n_), H, *residual_pattern_);
  }
  // Sensors at the position level of (q, v, a) — the tracking terms, the sensor-bound rows, the
  // servo rows of sensors not at the position level: their weights on ∇² y_j from y(z + s d).
  Vec wy = Vec::Zero(ny);
  Mat Jsum = Mat::Zero(3 * n_, 3 * n_);
  for (const Tracked& tp : tracked_) {
    if (tp.point != p) continue;
    Vec e;
    Mat Jy;
    soft_residual(x, tp, e, &Jy);
    const double ct = 2 * sigma * tp.weight * weight(p) / horizon_;
    Jsum += ct * Jy.transpose() * Jy;
    for (int j = 0; j < m_; ++j) wy[req_.output_index[j]] += ct * e[j];
  }
  H.topLeftCorner(3 * n_, 3 * n_) += Jsum;
  const int nb = static_cast<int>(s_.sensor_bounds.size());
  for (int b = 0; b < nb && ineq_rows_ > 0; ++b) {
    const SensorBound& sb = s_.sensor_bounds[b];
    wy[sb.sensor] += lambda[rows_ + p * nb + b] / (0.5 * (sb.hi - sb.lo));
  }
  const auto sp = std::find(servo_point_.begin(), servo_point_.end(), p);
  const int si = sp == servo_point_.end() ? -1 : static_cast<int>(sp - servo_point_.begin());
  if (si >= 0 && !acceleration_level_)
    for (int j = 0; j < m_; ++j) wy[req_.output_index[j]] += lambda[servo_row_[si] + j];
  if (wy.cwiseAbs().maxCoeff() > 0) {
    std::vector<Taylor4> arg(3 * n_), y(ny);
    auto form = [&](const double* zz, const double* wt) {
      return [&, zz, wt](const Vec& d) {
        for (int i = 0; i < 3 * n_; ++i)
          arg[i] = Taylor4{}, arg[i].c[0] = zz[i], arg[i].c[1] = d[i];
        M.outputs(arg.data(), arg.data() + n_, arg.data() + 2 * n_, y.data());
        double f = 0;
        for (int j = 0; j < ny; ++j) f += wt[j] * y[j].derivative(2);
        return f;
      };
    };
    if (!sensor_pattern_) sensor_pattern_ = probe_pattern(M, 3 * n_, w, ny, form);
    polarise(w, form(z, wy.data()), H, *sensor_pattern_);
  }
  // The servo rows at the acceleration level, λ_L on y^(L) = d^L/dt^L y(q + v τ + a τ²/2) for
  // L = lo..hi. With y a function of q alone their second derivatives all come from q-Hessians
  // F_L = ∇²_q y^(L) (v, a fixed): y^(1) = y' v, y^(2) = y' a + y''[v, v], so
  //   L = 0: qq F_0;  L = 1: qq F_1, qv F_0;  L = 2: qq F_2, qv 2 F_1, vv 2 F_0, qa F_0
  // (the rest zero: aa, av; y^(L) is affine in a and at most quadratic in v). F_L[d, d] is from
  // Y(s, τ) = y(q + s d + v τ + a τ²/2) = Σ C_{b,L} s^b τ^L: F_L[d, d] = 2 L! C_{2,L}. On the line
  // (s, τ) = (α ε, ε) the ε^(L+2) coefficient is Σ_b α^b C_{b,L+2−b}, a polynomial of degree
  // <= 4 in α; at α = 0, ±1, ±2 its α² coefficient is C_{2,L}. So nq(nq+1)/2 directions in q
  // alone, four jets each (α = 0 does not see d: once per point).
  if (si >= 0 && acceleration_level_) {
    const Model& Ms = *servo_model_;
    const int lo = servo_lo_[si], hi = servo_hi_[si];
    const double* lam = lambda.data() + servo_row_[si];  // row (L − lo) m + j: y_j^(L)
    std::vector<Taylor4> q(n_), v(n_), a(n_), y(Ms.ny());
    for (int i = 0; i < n_; ++i) v[i] = Taylor4{}, a[i] = Taylor4{};
    // P[K][L] = Σ_j λ_L,j [ε^(K+2)] y_j(q + (α d + v) ε + a ε²/2), for the rows L of this point.
    using Table = std::array<std::array<double, 3>, 3>;
    auto coefficients = [&](const Vec& d, double al) {
      for (int i = 0; i < n_; ++i) {
        q[i] = Taylor4{};
        q[i].c[0] = z[i];
        q[i].c[1] = al * d[i] + z[n_ + i];
        q[i].c[2] = 0.5 * z[2 * n_ + i];
      }
      Ms.outputs(q.data(), v.data(), a.data(), y.data());
      Table P{};
      for (int K = 0; K < 3; ++K)
        for (int L = lo; L <= hi; ++L)
          for (int j = 0; j < m_; ++j)
            P[K][L] += lam[(L - lo) * m_ + j] * y[servo_index_[j]].c[K + 2];
      return P;
    };
    const Table P0 = coefficients(Vec::Zero(n_), 0);  // α = 0 does not see d
    // The forms G_KL[d, d] = Σ_j λ_L,j F_K,j[d, d] (index 3 K + L), F_K[d, d] = 2 K! C_{2,K}.
    auto forms = [&](const Vec& d) {
      const Table P1 = coefficients(d, 1), Pm1 = coefficients(d, -1), P2 = coefficients(d, 2),
                  Pm2 = coefficients(d, -2);
      std::array<double, 9> G{};
      for (int K = 0; K < 3; ++K)
        for (int L = lo; L <= hi; ++L) {
          const double C0 = P0[K][L], E1 = 0.5 * (P1[K][L] + Pm1[K][L]),
                       E2 = 0.5 * (P2[K][L] + Pm2[K][L]);
          G[3 * K + L] = 2 * (K == 2 ? 2 : 1) * (16 * (E1 - C0) - (E2 - C0)) / 12;
        }
      return G;
    };
    // Entry (i, j) of the q-forms into the blocks, by the table above; F symmetric in (i, j),
    // so the q-v and q-a blocks get both (q_i, ·_j) and (q_j, ·_i).
    auto put = [&](int i, int j, const std::array<double, 9>& G) {
      double qq = 0, qv = 0, vv = 0, qa = 0;
      for (int L = lo; L <= hi; ++L) {
        qq += G[3 * L + L];
        if (L == 1) qv += G[3 * 0 + 1];
        if (L == 2) qv += 2 * G[3 * 1 + 2], vv += 2 * G[3 * 0 + 2], qa += G[3 * 0 + 2];
      }
      auto sym = [&](int r, int c, double h) {
        H(r, c) += h;
        if (r != c) H(c, r) += h;
      };
      sym(i, j, qq);
      sym(n_ + i, n_ + j, vv);
      sym(i, n_ + j, qv);
      sym(i, 2 * n_ + j, qa);
      if (i != j) sym(j, n_ + i, qv), sym(j, 2 * n_ + i, qa);
    };
    if (!servo_pattern_) servo_pattern_ = all_pairs(n_);
    polarise_forms<9>(n_, forms, *servo_pattern_, put);
  }
}

}  // namespace flexinv

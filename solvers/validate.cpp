#include "solvers/validate.hpp"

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

Measurement load_measurement(const std::string& csv_path, const Model& model) {
  Table tab = read_csv(csv_path);
  Measurement m;
  m.origin = csv_path;
  const int tc = tab.require("t");
  const Eigen::Index n = tab.data.rows();
  if (n < 64)
    throw InputError(csv_path + ": " + std::to_string(n) + " rows; at least 64 samples are needed");
  m.t = tab.data.col(tc);
  std::vector<double> steps(static_cast<size_t>(n - 1));
  for (Eigen::Index i = 1; i < n; ++i) steps[i - 1] = m.t(i) - m.t(i - 1);
  std::nth_element(steps.begin(), steps.begin() + steps.size() / 2, steps.end());
  const double dt = steps[steps.size() / 2];  // the median step: one gap does not hide the others
  if (!(dt > 0)) throw InputError(csv_path + ": column t must increase");
  for (Eigen::Index i = 1; i < n; ++i)
    if (std::abs(m.t(i) - m.t(i - 1) - dt) > 0.01 * dt)
      throw InputError(csv_path + ": row " + std::to_string(i + 2) + ": t = " + num_text(m.t(i)) +
                       ": the data must be uniformly sampled (expected a step of " + num_text(dt) +
                       " s); resample it first");
  m.u.resize(n, model.nu());
  for (int k = 0; k < model.nu(); ++k) {
    const int c = tab.find(model.inputs()[k]);
    if (c < 0)
      throw InputError(csv_path + ": no column '" + model.inputs()[k] +
                       "': the data must hold every model input (the recorded command)");
    m.u.col(k) = tab.data.col(c);
  }
  for (int s = 0; s < model.ny(); ++s)
    if (tab.find(model.sensors()[s].name) >= 0) m.sensor_index.push_back(s);
  if (m.sensor_index.empty())
    throw InputError(csv_path + ": none of the model's sensors is a column of the data");
  m.y.resize(n, static_cast<Eigen::Index>(m.sensor_index.size()));
  for (size_t j = 0; j < m.sensor_index.size(); ++j)
    m.y.col(static_cast<Eigen::Index>(j)) =
        tab.data.col(tab.find(model.sensors()[m.sensor_index[j]].name));
  if (!m.y.allFinite() || !m.u.allFinite())
    throw InputError(csv_path + ": the data holds non-finite values");
  return m;
}

namespace {

/// The Savitzky–Golay window for n samples (odd, at least 5), or 0 if n is too short.
int sg_window(int window, int n) {
  int w = std::max(5, window | 1);
  if (w > n) w = (n - 1) | 1;
  return w < 5 ? 0 : w;
}

/// Savitzky–Golay coefficients (order 4) on w points: row p evaluates derivative `deriv` at point
/// p of the window (p = w/2: the centre).
struct SgKernels {
  SgKernels(int w, int deriv, double dt)
      : w(w), m(w / 2), order(std::min(4, w - 1)), deriv(deriv), dt(dt) {
    // Least-squares polynomial on w points; row p of E·pinv(V) evaluates the derivative at p.
    Mat V(w, order + 1);
    for (int i = 0; i < w; ++i)
      for (int k = 0; k <= order; ++k) V(i, k) = std::pow(static_cast<double>(i - m), k);
    P = (V.transpose() * V).ldlt().solve(V.transpose());  // (order+1) × w
  }
  Eigen::RowVectorXd at(int p) const {
    Eigen::RowVectorXd row = Eigen::RowVectorXd::Zero(w);
    const double s = static_cast<double>(p - m);
    for (int k = deriv; k <= order; ++k) {
      double c = 1;
      for (int j = 0; j < deriv; ++j) c *= static_cast<double>(k - j);
      row += c * std::pow(s, k - deriv) * P.row(k);
    }
    return row / std::pow(dt, deriv);
  }
  int w, m, order, deriv;
  double dt;
  Mat P;
};

}  // namespace

Vec savitzky_golay(const Vec& x, double dt, int window, int deriv) {
  const int n = static_cast<int>(x.size());
  const int w = sg_window(window, n);
  if (w == 0) return x;
  const SgKernels K(w, deriv, dt);
  const int m = K.m;
  const Eigen::RowVectorXd centre = K.at(m);
  Vec y(n);
  for (int i = 0; i < n; ++i) {
    if (i < m)
      y(i) = K.at(i).dot(x.segment(0, w));
    else if (i >= n - m)
      y(i) = K.at(w - (n - i)).dot(x.segment(n - w, w));
    else
      y(i) = centre.dot(x.segment(i - m, w));
  }
  return y;
}

Vec acceleration_filter(const Vec& g, int window) {
  // The centre Savitzky–Golay second-derivative kernel c (dt = 1) kills constants and lines, so
  // c = Δ²κ with κ its double cumulative sum; SG2(x) = κ * Δ²x, and Δ²x ≈ dt² ẍ: K = κ.
  const int n = static_cast<int>(g.size());
  const int w = sg_window(window, n);
  if (w == 0) return g;
  const Eigen::RowVectorXd c = SgKernels(w, 2, 1.0).at(w / 2);
  Vec kappa(w - 2);
  double s1 = 0, s2 = 0;
  for (int i = 0; i < w - 2; ++i) {
    s1 += c(i);
    s2 += s1;
    kappa(i) = s2;
  }
  const int m = w / 2;
  Vec y(n);
  for (int i = 0; i < n; ++i) {
    double s = 0;
    for (int l = 0; l < w - 2; ++l) s += kappa(l) * g(std::clamp(i - m + l + 1, 0, n - 1));
    y(i) = s;
  }
  return y;
}

namespace {

/// Sensors that read one coordinate directly (y = q_j): they drive the comparison.
std::vector<std::pair<int, int>> driving_pairs(const Model& model, const Measurement& data) {
  Mat dq, dv, da;
  Vec a0 = Vec::Zero(model.nq());
  model.output_jacobians(model.initial_q(), model.initial_v(), a0, &dq, &dv, &da);
  std::vector<std::pair<int, int>> pairs;  // (column in data, coordinate)
  std::vector<bool> used(model.nq(), false);
  for (size_t c = 0; c < data.sensor_index.size(); ++c) {
    const int s = data.sensor_index[c];
    if (model.sensors()[s].level != Level::position) continue;
    if (dv.row(s).norm() > 0 || da.row(s).norm() > 0) continue;
    int j;
    const double big = dq.row(s).cwiseAbs().maxCoeff(&j);
    if (std::abs(big - 1.0) > 1e-12 || dq.row(s).cwiseAbs().sum() - big > 1e-12 || used[j])
      continue;
    used[j] = true;
    pairs.emplace_back(static_cast<int>(c), j);
  }
  return pairs;
}

/// The motor behind a backlash gap, estimated from the command and the measured motion of the
/// joint it drives, with the contact taken as rigid and inelastic (what samples at 1 kHz resolve
/// of a gear contact): in contact the motor moves with the joint and the gear passes
/// u − J_m a_joint while that pushes; otherwise the motor flies freely under u until it meets a
/// wall, where its momentum relative to the joint passes as an impulse.
struct GapEstimate {
  Vec torque;   ///< mean gear torque over each sample interval [t_k, t_k+1) (a held input)
  Vec q, v, a;  ///< the motor at the samples
};
GapEstimate estimate_gap(const Vec& u, const Vec& qj, const Vec& vj, const Vec& aj, double dt,
                         double b, double J, bool hold) {
  const Eigen::Index N = u.size();
  constexpr int sub = 16;  // substeps per interval to find the impacts
  const double h = dt / sub;
  GapEstimate g{Vec::Zero(N), Vec(N), Vec(N), Vec(N)};
  int side = 0;  // +1, −1: in contact on that wall (the motor pushes that way); 0: in the gap
  double qm = qj(0), vm = vj(0);
  for (Eigen::Index k = 0; k < N; ++k) {
    g.q(k) = qm;
    g.v(k) = vm;
    if (k + 1 == N) {
      g.torque(k) = side != 0 ? u(k) - J * aj(k) : 0.0;
      g.a(k) = (u(k) - g.torque(k)) / J;
      break;
    }
    double sum = 0;  // ∫ gear torque over the interval
    for (int i = 0; i < sub; ++i) {
      const double s1 = (i + 1.0) / sub, sm = (i + 0.5) / sub;
      // the joint by cubic Hermite interpolation of the smoothed motion
      const double h00 = 2 * s1 * s1 * s1 - 3 * s1 * s1 + 1, h10 = s1 * s1 * s1 - 2 * s1 * s1 + s1,
                   h01 = -2 * s1 * s1 * s1 + 3 * s1 * s1, h11 = s1 * s1 * s1 - s1 * s1;
      const double qj1 = h00 * qj(k) + h10 * dt * vj(k) + h01 * qj(k + 1) + h11 * dt * vj(k + 1);
      const double vj1 = (1 - s1) * vj(k) + s1 * vj(k + 1);
      const double aj_m = (1 - sm) * aj(k) + sm * aj(k + 1);
      const double um = hold ? u(k) : (1 - sm) * u(k) + sm * u(k + 1);
      if (side != 0 && side * (um - J * aj_m) <= 0) side = 0;  // the joint runs away: separate
      if (side != 0) {
        sum += (um - J * aj_m) * h;
        qm = qj1 + side * b;
        vm = vj1;
        continue;
      }
      qm += vm * h + 0.5 * um / J * h * h;
      vm += um / J * h;
      const double d = qm - qj1;
      if (std::abs(d) >= b) {  // impact: the relative momentum passes to the joint
        side = d > 0 ? 1 : -1;
        sum += J * (vm - vj1);
        qm = qj1 + side * b;
        vm = vj1;
      }
    }
    g.torque(k) = sum / dt;
    g.a(k) = (u(k) - g.torque(k)) / J;
  }
  return g;
}

DataComparison compare_with_gaps(const Model& model, const Measurement& data,
                                 const ValidateOptions& opt,
                                 const std::vector<std::pair<int, int>>& pairs);

}  // namespace

DataComparison compare_to_measurement(const Model& model, const Measurement& data,
                                      const ValidateOptions& opt) {
  const int nq = model.nq(), nu = model.nu();
  const Eigen::Index N = data.t.size();
  const double dt = (data.t(N - 1) - data.t(0)) / static_cast<double>(N - 1);
  auto pairs = driving_pairs(model, data);
  if (pairs.empty())
    throw InputError(data.origin +
                     ": no measured sensor reads a coordinate directly (a hub_angle or joint angle "
                     "sensor that reads nothing else: an extra_mode gain on it makes it a "
                     "mixture); the comparison drives the flexible dynamics by the measured hub "
                     "motion, so the data must hold one");
  for (const ActuatorState& s : actuator_states(model))
    if (s.kind == ActuatorState::motor) return compare_with_gaps(model, data, opt, pairs);
  DataComparison cmp;
  cmp.t = data.t;
  std::vector<bool> is_driven(nq, false);
  cmp.q = Mat::Zero(N, nq);
  cmp.v = Mat::Zero(N, nq);
  cmp.a = Mat::Zero(N, nq);
  for (auto [c, j] : pairs) {
    cmp.driven.push_back(j);
    is_driven[j] = true;
    cmp.driving_sensors.push_back(model.sensors()[data.sensor_index[c]].name);
    // The sensor's constant part (a sensor_offset) is not part of the coordinate.
    const Vec z = Vec::Zero(nq);
    const double y0 = model.outputs(z, z, z)(data.sensor_index[c]);
    Vec y = data.y.col(c).array() - y0;
    cmp.q.col(j) = savitzky_golay(y, dt, opt.smoothing_window, 0);
    cmp.v.col(j) = savitzky_golay(y, dt, opt.smoothing_window, 1);
    cmp.a.col(j) = savitzky_golay(y, dt, opt.smoothing_window, 2);
  }
  std::vector<int> F;
  for (int j = 0; j < nq; ++j)
    if (!is_driven[j]) F.push_back(j);
  const int nf = static_cast<int>(F.size());
  const Mat u_applied = input_effects(model.effect_list(), model).apply(data.t, data.u);

  // Free coordinates: implicit trapezoidal rule on x = (q_F, v_F), simplified Newton.
  Vec q(nq), v(nq), a(nq), u(nu);
  auto set_driven = [&](double s, Eigen::Index k) {  // s in [0,1] between samples k and k+1
    const Eigen::Index k1 = std::min<Eigen::Index>(k + 1, N - 1);
    for (int j : cmp.driven) {
      q(j) = (1 - s) * cmp.q(k, j) + s * cmp.q(k1, j);
      v(j) = (1 - s) * cmp.v(k, j) + s * cmp.v(k1, j);
      a(j) = (1 - s) * cmp.a(k, j) + s * cmp.a(k1, j);
    }
    u = opt.input_hold ? Vec(u_applied.row(k).transpose())  // held over [t_k, t_k+1]
                       : Vec(((1 - s) * u_applied.row(k) + s * u_applied.row(k1)).transpose());
  };
  Mat M = model.mass_matrix(model.initial_q());
  bool constant_mass = true;
  {
    Vec qp = model.initial_q() + Vec::Constant(nq, 0.1);
    constant_mass = (model.mass_matrix(qp) - M).norm() <= 1e-12 * M.norm();
  }
  auto select = [&](const Mat& A) {
    Mat S(nf, nf);
    for (int i = 0; i < nf; ++i)
      for (int j = 0; j < nf; ++j) S(i, j) = A(F[i], F[j]);
    return S;
  };
  // The free systems are small (a few modes): explicit inverses and preallocated vectors keep
  // the per-step cost at a few matrix-vector products (the fits call this hundreds of times).
  Mat Minv = nf > 0 ? Mat(select(M).inverse()) : Mat();
  Vec r(nq), af(nf), fx(2 * nf);
  auto accel = [&](double t, const Vec& x) -> const Vec& {  // x = (q_F, v_F) → a_F; fills q, v, a
    for (int i = 0; i < nf; ++i) {
      q(F[i]) = x(i);
      v(F[i]) = x(nf + i);
      a(F[i]) = 0;
    }
    if (!constant_mass) Minv = select(model.mass_matrix(q)).inverse();
    model.residual(t, q.data(), v.data(), a.data(), u.data(), r.data());
    for (int i = 0; i < nf; ++i) {
      double s = 0;
      for (int j = 0; j < nf; ++j) s -= Minv(i, j) * r(F[j]);
      af(i) = s;
    }
    for (int i = 0; i < nf; ++i) a(F[i]) = af(i);
    return af;
  };
  auto jacobian = [&](double t) {  // at the current q, v, a, u
    Mat dq, dv;
    model.residual_jacobians(t, q, v, a, u, &dq, &dv, nullptr, nullptr);
    Mat J = Mat::Zero(2 * nf, 2 * nf);
    J.topRightCorner(nf, nf).setIdentity();
    J.bottomLeftCorner(nf, nf) = -Minv * select(dq);
    J.bottomRightCorner(nf, nf) = -Minv * select(dv);
    return J;
  };
  // Substeps: ω·h ≤ 0.25 for the oscillating modes (accuracy), |λ|·h ≤ 2 for fast real ones (an
  // armature's −R/L: the trapezoidal rule would make them ring).
  int substeps = 1;
  if (nf > 0) {
    const Eigen::VectorXcd ev = held_eigenvalues(model, cmp.driven);
    for (Eigen::Index i = 0; i < ev.size(); ++i) {
      const double need = std::abs(ev(i).imag()) > 1e-9 * std::abs(ev(i))
                              ? std::abs(ev(i)) * dt / 0.25
                              : std::abs(ev(i).real()) * dt / 2.0;
      substeps = std::max(substeps, static_cast<int>(std::ceil(need)));
    }
  }
  const std::vector<ActuatorState> actuators = actuator_states(model);  // armature charges only
  substeps = std::min(substeps, 50);
  Vec x = Vec::Zero(2 * nf);
  for (int i = 0; i < nf; ++i) {
    x(i) = model.initial_q()(F[i]);
    x(nf + i) = model.initial_v()(F[i]);
  }
  Mat newton;  // (I − h/2 J)⁻¹
  double newton_h = -1;
  auto refresh = [&](double t, double h) {
    newton = (Mat::Identity(2 * nf, 2 * nf) - 0.5 * h * jacobian(t)).inverse();
    newton_h = h;
  };
  auto f_of = [&](double t, const Vec& xs) -> const Vec& {
    fx.head(nf) = xs.tail(nf);
    fx.tail(nf) = accel(t, xs);
    return fx;
  };
  auto record = [&](Eigen::Index k) {
    set_driven(0, k);
    accel(data.t(k), x);
    cmp.q.row(k) = q.transpose();
    cmp.v.row(k) = v.transpose();
    cmp.a.row(k) = a.transpose();
  };
  if (nf > 0) {
    record(0);
    const double h = dt / substeps;
    Vec f0(2 * nf), xn(2 * nf), G(2 * nf), dx(2 * nf);
    long unconverged = 0;
    for (Eigen::Index k = 0; k + 1 < N; ++k) {
      for (int s = 0; s < substeps; ++s) {
        const double s0 = static_cast<double>(s) / substeps,
                     s1 = static_cast<double>(s + 1) / substeps;
        const double t0 = data.t(k) + s0 * dt, t1 = data.t(k) + s1 * dt;
        set_driven(s0, k);
        f0 = f_of(t0, x);
        if (newton_h != h) refresh(t0, h);  // else a stale Jacobian, refreshed when Newton is slow
        set_driven(s1, k);
        xn = x + h * f0;  // explicit predictor
        bool converged = false;
        for (int it = 0; it < 8 && !converged; ++it) {
          G = xn - x - 0.5 * h * (f0 + f_of(t1, xn));
          dx.noalias() = newton * G;
          xn -= dx;
          converged = dx.norm() <= 1e-10 * (1.0 + xn.norm());
          if (!converged && (it == 2 || it == 5)) refresh(t1, h);
        }
        if (!converged) ++unconverged;
        x = xn;
      }
      record(k + 1);
    }
    if (std::getenv("FLEXINV_DIAGNOSE_TRACE") && unconverged > 0)
      std::fprintf(stderr, "  validate: %ld substeps without Newton convergence\n", unconverged);
  } else {
    for (Eigen::Index k = 0; k < N; ++k) {
      set_driven(0, k);
      cmp.q.row(k) = q.transpose();
      cmp.v.row(k) = v.transpose();
      cmp.a.row(k) = a.transpose();
    }
  }

  // Sensor channels.
  Mat Y(N, model.ny());
  {
    Vec qk(nq), vk(nq), ak(nq), yk(model.ny());
    for (Eigen::Index k = 0; k < N; ++k) {
      qk = cmp.q.row(k).transpose();
      vk = cmp.v.row(k).transpose();
      ak = cmp.a.row(k).transpose();
      model.outputs(qk.data(), vk.data(), ak.data(), yk.data());
      Y.row(k) = yk.transpose();
    }
  }
  for (size_t c = 0; c < data.sensor_index.size(); ++c) {
    const Sensor& S = model.sensors()[data.sensor_index[c]];
    if (std::find(cmp.driving_sensors.begin(), cmp.driving_sensors.end(), S.name) !=
        cmp.driving_sensors.end())
      continue;
    Channel ch{S.name,
               S.unit,
               "sensor",
               data.y.col(static_cast<Eigen::Index>(c)),
               Y.col(data.sensor_index[c]),
               -1,
               ""};
    cmp.channels.push_back(std::move(ch));
  }
  // Torque balance of each driven coordinate an actuator acts on.
  // An input acts on coordinate j directly (∂r_j/∂u ≠ 0) or through an actuator state.
  Mat du;
  {
    const Vec z = Vec::Zero(nq);
    model.residual_jacobians(0.0, model.initial_q(), z, z, Vec::Zero(nu), nullptr, nullptr, nullptr,
                             &du);
  }
  // Per sample, once for every channel: the residual with the recorded input (full) and with
  // the actuators off (passive, no armature current); their difference is what they deliver.
  Mat full_r, passive_r;
  auto residuals = [&] {
    full_r.resize(N, nq);
    passive_r.resize(N, nq);
    Vec uk(nu), qk(nq), vk(nq), ak(nq), r(nq);
    const Vec u0 = Vec::Zero(nu);
    for (Eigen::Index k = 0; k < N; ++k) {
      // A held command acts on [t_k, t_k+1): around t_k the hub felt half the previous and half
      // this sample (what the smoothed acceleration at t_k averages over).
      uk = u_applied.row(k).transpose();
      if (opt.input_hold && k > 0) uk = 0.5 * (uk + u_applied.row(k - 1).transpose());
      qk = cmp.q.row(k).transpose();
      vk = cmp.v.row(k).transpose();
      ak = cmp.a.row(k).transpose();
      model.residual(data.t(k), qk.data(), vk.data(), ak.data(), uk.data(), r.data());
      full_r.row(k) = r.transpose();
      for (const ActuatorState& s : actuators) vk(s.coord) = 0;
      model.residual(data.t(k), qk.data(), vk.data(), ak.data(), u0.data(), r.data());
      passive_r.row(k) = r.transpose();
    }
  };
  const auto frictions = coulomb_frictions(model);
  for (int j : cmp.driven) {
    std::string input;
    if (du.row(j).norm() > 0) {
      int k;
      du.row(j).cwiseAbs().maxCoeff(&k);
      input = model.inputs()[k];
    }
    for (const ActuatorState& s : actuators)
      if (s.joint == j) input = s.input;
    if (input.empty()) continue;
    if (full_r.size() == 0) residuals();
    Channel ch{
        "torque_" + model.coordinates()[j], "N m", "torque_balance", Vec(N), Vec(N), j, input};
    if (model.coordinate_units()[j] == "m") ch.unit = "N";
    for (Eigen::Index k = 0; k < N; ++k) {
      double passive = passive_r(k, j);
      const double delivered = passive - full_r(k, j);
      for (const CoulombFriction& f : frictions) {
        if (f.coord != j) continue;
        // Exact Karnopp law: the motion is known here.
        const double w = cmp.v(k, j);
        passive -= f.smooth(w);
        passive += std::abs(w) > f.dv ? std::copysign(f.tau_c, w)
                                      : std::clamp(delivered - passive, -f.tau_s, f.tau_s);
      }
      ch.model(k) = passive;       // what the mechanics need
      ch.measured(k) = delivered;  // what the actuators deliver
    }
    // The needed side sees the measured accelerations through the filter K that the
    // Savitzky–Golay second derivative applies to the true ones (and the free coordinates are
    // driven by that motion); the delivered torque passes the same K. Then both are smoothed alike.
    ch.measured = acceleration_filter(ch.measured, opt.smoothing_window);
    ch.model = savitzky_golay(ch.model, dt, opt.smoothing_window, 0);
    ch.measured = savitzky_golay(ch.measured, dt, opt.smoothing_window, 0);
    cmp.channels.push_back(std::move(ch));
  }
  std::string drv;
  for (const auto& s : cmp.driving_sensors) drv += (drv.empty() ? "" : ", ") + s;
  cmp.approach =
      "The measured " + drv + " drives the model (Savitzky-Golay order 4, " +
      std::to_string(opt.smoothing_window) +
      "-sample window, gives its velocity and acceleration), because an open-loop simulation of "
      "an arm with a free rigid-body mode driven by the measured torque would drift. The flexible "
      "coordinates (and any actuator current or extra mode) are integrated from rest by their own "
      "equations, driven by that motion and by the recorded input (implicit trapezoidal rule, " +
      std::to_string(substeps) + " substep(s) per sample" +
      (opt.input_hold ? ", the recorded input held over each sample" : "") +
      "). Sensors are compared directly; the hub is compared by its torque balance: the torque the "
      "actuator model delivers from the recorded input against the torque the mechanics need for "
      "the "
      "measured motion, both through the filter the smoothing applies to the measured "
      "acceleration, "
      "then smoothed alike (Coulomb friction by the exact Karnopp law, "
      "since the motion is known).";
  return cmp;
}

namespace {

/// A model with a backlash gap in front of a measured joint: the gear torque is estimated
/// (estimate_gap) and the model without the gap is compared, driven by that torque; the motors
/// are put back into the result.
DataComparison compare_with_gaps(const Model& model, const Measurement& data,
                                 const ValidateOptions& opt,
                                 const std::vector<std::pair<int, int>>& pairs) {
  const Eigen::Index N = data.t.size();
  const double dt = (data.t(N - 1) - data.t(0)) / static_cast<double>(N - 1);
  std::shared_ptr<const Model> reduced = dynamic_cast<const EffectModel&>(model).without_backlash();
  Measurement through = data;  // the recorded command replaced by what crosses each gap
  const Mat u_applied = input_effects(model.effect_list(), model).apply(data.t, data.u);
  through.u = u_applied;
  std::vector<std::pair<int, GapEstimate>> motors;
  for (const ActuatorState& s : actuator_states(model)) {
    if (s.kind != ActuatorState::motor) continue;
    const auto it =
        std::find_if(pairs.begin(), pairs.end(), [&](auto p) { return p.second == s.joint; });
    if (it == pairs.end())
      throw InputError(data.origin + ": the backlash of input '" + s.input +
                       "' is in front of a joint that no measured sensor reads directly; the "
                       "comparison needs that joint's angle");
    const Vec z = Vec::Zero(model.nq());
    const double y0 = model.outputs(z, z, z)(data.sensor_index[it->first]);
    const Vec y = data.y.col(it->first).array() - y0;
    const int in = model.input_index(s.input);
    // Where the motor is in the gap needs the joint angle to a fraction of the gap at the
    // moment of each impact: a lighter smoothing than the torque balance's (which would smear
    // an impact over its window); the torque in contact takes the usual acceleration.
    GapEstimate g = estimate_gap(u_applied.col(in), savitzky_golay(y, dt, opt.gap_window, 0),
                                 savitzky_golay(y, dt, opt.gap_window, 1),
                                 savitzky_golay(y, dt, opt.smoothing_window, 2), dt, s.half_width,
                                 s.inertia, opt.input_hold);
    through.u.col(in) = g.torque;
    motors.emplace_back(s.coord, std::move(g));
  }
  ValidateOptions held = opt;  // the torque through a gap is known as a mean over each interval
  held.input_hold = true;
  DataComparison r = compare_to_measurement(*reduced, through, held);
  // Back to the model's coordinates.
  const Eigen::Index nq = model.nq();
  Mat q = Mat::Zero(N, nq), v = Mat::Zero(N, nq), a = Mat::Zero(N, nq);
  for (Eigen::Index j = 0; j < nq; ++j) {
    const auto& names = reduced->coordinates();
    const auto it = std::find(names.begin(), names.end(), model.coordinates()[j]);
    if (it == names.end()) continue;
    const auto jr = it - names.begin();
    q.col(j) = r.q.col(jr);
    v.col(j) = r.v.col(jr);
    a.col(j) = r.a.col(jr);
  }
  for (const auto& [coord, g] : motors) {
    q.col(coord) = g.q;
    v.col(coord) = g.v;
    a.col(coord) = g.a;
  }
  r.q = std::move(q);
  r.v = std::move(v);
  r.a = std::move(a);
  r.approach +=
      " The motor behind the backlash is not measured: it is estimated from the recorded command "
      "and "
      "the measured joint motion with a rigid, inelastic gear contact (in contact it moves with "
      "the "
      "joint and passes the command less its own inertia's share; in the gap it flies freely until "
      "it meets a wall), and that torque drives the model and is the delivered side of the torque "
      "balance.";
  return r;
}

}  // namespace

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

std::vector<Peak> residual_peaks(const Vec& residual, double rate_hz) {
  const int seg = std::min(welch_segment(residual.size(), rate_hz), static_cast<int>(2 * rate_hz));
  return find_peaks(welch(residual, rate_hz, seg), 4.0, 6, 1.0);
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

}  // namespace flexinv

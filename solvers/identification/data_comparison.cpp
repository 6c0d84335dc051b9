#include "solvers/identification/data_comparison.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>

#include "problems/effects.hpp"
#include "problems/errors.hpp"
#include "solvers/identification/validate.hpp"
#include "solvers/numerics/savitzky_golay.hpp"

namespace flexinv {

namespace {

/// Sensors that read one coordinate directly (y = g q_j + y0, g = 1 unless a sensor_gain says
/// otherwise): they drive the comparison.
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
    if (!(big > 0) || dq.row(s).cwiseAbs().sum() - big > 1e-12 * big || used[j]) continue;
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

namespace {

/// The driven coordinates follow their sensors, smoothed and differentiated twice.
void drive_by_measurement(const Model& model, const Measurement& data, const ValidateOptions& opt,
                          const std::vector<std::pair<int, int>>& pairs, double dt,
                          DataComparison& cmp) {
  const int nq = model.nq();
  const Eigen::Index N = data.t.size();
  cmp.t = data.t;
  cmp.q = Mat::Zero(N, nq);
  cmp.v = Mat::Zero(N, nq);
  cmp.a = Mat::Zero(N, nq);
  Mat dq, dv, da;
  model.output_jacobians(model.initial_q(), model.initial_v(), Vec::Zero(nq), &dq, &dv, &da);
  for (auto [c, j] : pairs) {
    cmp.driven.push_back(j);
    cmp.driving_sensors.push_back(model.sensors()[data.sensor_index[c]].name);
    // The sensor's constant part (a sensor_offset) and its scale (a sensor_gain) are not part
    // of the coordinate.
    const Vec z = Vec::Zero(nq);
    const double y0 = model.outputs(z, z, z)(data.sensor_index[c]);
    const double gain = dq(data.sensor_index[c], j);
    Vec y = (data.y.col(c).array() - y0) / gain;
    cmp.q.col(j) = savitzky_golay(y, dt, opt.smoothing_window, 0);
    cmp.v.col(j) = savitzky_golay(y, dt, opt.smoothing_window, 1);
    cmp.a.col(j) = savitzky_golay(y, dt, opt.smoothing_window, 2);
  }
}

/// The free coordinates x = (q_F, v_F) integrated through their own equations of motion, driven
/// by the measured motion of the driven ones and by the applied input: implicit trapezoidal rule,
/// simplified Newton. The free systems are small (a few modes): explicit inverses and
/// preallocated vectors keep the per-step cost at a few matrix-vector products (the fits call
/// this hundreds of times).
class FreeCoordinates {
 public:
  FreeCoordinates(const Model& model, const Measurement& data, const ValidateOptions& opt,
                  const Mat& u_applied, DataComparison& cmp)
      : model_(model), data_(data), opt_(opt), u_applied_(u_applied), cmp_(cmp) {
    const int nq = model.nq();
    for (int j = 0; j < nq; ++j)
      if (std::find(cmp.driven.begin(), cmp.driven.end(), j) == cmp.driven.end()) F_.push_back(j);
    nf_ = static_cast<int>(F_.size());
    q_.resize(nq), v_.resize(nq), a_.resize(nq), u_.resize(model.nu());
    const Mat M = model.mass_matrix(model.initial_q());
    const Vec qp = model.initial_q() + Vec::Constant(nq, 0.1);
    constant_mass_ = (model.mass_matrix(qp) - M).norm() <= 1e-12 * M.norm();
    Minv_ = nf_ > 0 ? Mat(select(M).inverse()) : Mat();
    r_.resize(nq), af_.resize(nf_), fx_.resize(2 * nf_);
  }

  /// Substeps per sample: ω·h ≤ 0.25 for the oscillating modes (accuracy), |λ|·h ≤ 2 for fast
  /// real ones (an armature's −R/L: the trapezoidal rule would make them ring); at most 50.
  int substeps(double dt) const {
    int substeps = 1;
    if (nf_ > 0) {
      const Eigen::VectorXcd ev = held_eigenvalues(model_, cmp_.driven);
      for (Eigen::Index i = 0; i < ev.size(); ++i) {
        const double need = std::abs(ev(i).imag()) > 1e-9 * std::abs(ev(i))
                                ? std::abs(ev(i)) * dt / 0.25
                                : std::abs(ev(i).real()) * dt / 2.0;
        substeps = std::max(substeps, static_cast<int>(std::ceil(need)));
      }
    }
    return std::min(substeps, 50);
  }

  /// Fills cmp.q, v, a at every sample (from rest, the model's initial state).
  void integrate(double dt, int substeps) {
    const Eigen::Index N = data_.t.size();
    if (nf_ == 0) {
      for (Eigen::Index k = 0; k < N; ++k) {
        set_driven(0, k);
        store(k);
      }
      return;
    }
    Vec x = Vec::Zero(2 * nf_);
    for (int i = 0; i < nf_; ++i) {
      x(i) = model_.initial_q()(F_[i]);
      x(nf_ + i) = model_.initial_v()(F_[i]);
    }
    const double h = dt / substeps;
    Vec f0(2 * nf_), xn(2 * nf_), G(2 * nf_), dx(2 * nf_);
    // The record at a sample evaluates the dynamics there (set_driven(0, k), t_k): that is the
    // first substep's f0, taken from it instead of evaluated again.
    auto record_f = [&](Eigen::Index k) {
      record(k, x);
      f0.head(nf_) = x.tail(nf_);
      f0.tail(nf_) = af_;
    };
    record_f(0);
    long unconverged = 0;
    for (Eigen::Index k = 0; k + 1 < N; ++k) {
      for (int s = 0; s < substeps; ++s) {
        const double s0 = static_cast<double>(s) / substeps,
                     s1 = static_cast<double>(s + 1) / substeps;
        const double t0 = data_.t(k) + s0 * dt, t1 = data_.t(k) + s1 * dt;
        set_driven(s0, k);
        if (s > 0) f0 = f_of(t0, x);
        if (newton_h_ != h) refresh(t0, h);  // else a stale Jacobian, refreshed when slow
        set_driven(s1, k);
        xn = x + h * f0;  // explicit predictor
        bool converged = false;
        for (int it = 0; it < 8 && !converged; ++it) {
          G = xn - x - 0.5 * h * (f0 + f_of(t1, xn));
          dx.noalias() = newton_ * G;
          xn -= dx;
          converged = dx.norm() <= 1e-10 * (1.0 + xn.norm());
          if (!converged && (it == 2 || it == 5)) refresh(t1, h);
        }
        if (!converged) ++unconverged;
        x = xn;
      }
      record_f(k + 1);
    }
    if (std::getenv("FLEXINV_DIAGNOSE_TRACE") && unconverged > 0)
      std::fprintf(stderr, "  validate: %ld substeps without Newton convergence\n", unconverged);
  }

 private:
  // The driven coordinates and the input at s in [0, 1] between samples k and k+1.
  void set_driven(double s, Eigen::Index k) {
    const Eigen::Index k1 = std::min<Eigen::Index>(k + 1, data_.t.size() - 1);
    for (int j : cmp_.driven) {
      q_(j) = (1 - s) * cmp_.q(k, j) + s * cmp_.q(k1, j);
      v_(j) = (1 - s) * cmp_.v(k, j) + s * cmp_.v(k1, j);
      a_(j) = (1 - s) * cmp_.a(k, j) + s * cmp_.a(k1, j);
    }
    if (opt_.input_hold)  // held over [t_k, t_k+1]
      u_ = u_applied_.row(k).transpose();
    else
      u_ = ((1 - s) * u_applied_.row(k) + s * u_applied_.row(k1)).transpose();
  }
  Mat select(const Mat& A) const {
    Mat S(nf_, nf_);
    for (int i = 0; i < nf_; ++i)
      for (int j = 0; j < nf_; ++j) S(i, j) = A(F_[i], F_[j]);
    return S;
  }
  // x = (q_F, v_F) → a_F; fills q, v, a.
  const Vec& accel(double t, const Vec& x) {
    for (int i = 0; i < nf_; ++i) {
      q_(F_[i]) = x(i);
      v_(F_[i]) = x(nf_ + i);
      a_(F_[i]) = 0;
    }
    if (!constant_mass_) Minv_ = select(model_.mass_matrix(q_)).inverse();
    model_.residual(t, q_.data(), v_.data(), a_.data(), u_.data(), r_.data());
    for (int i = 0; i < nf_; ++i) {
      double s = 0;
      for (int j = 0; j < nf_; ++j) s -= Minv_(i, j) * r_(F_[j]);
      af_(i) = s;
    }
    for (int i = 0; i < nf_; ++i) a_(F_[i]) = af_(i);
    return af_;
  }
  Mat jacobian(double t) const {  // at the current q, v, a, u
    Mat dq, dv;
    model_.residual_jacobians(t, q_, v_, a_, u_, &dq, &dv, nullptr, nullptr);
    Mat J = Mat::Zero(2 * nf_, 2 * nf_);
    J.topRightCorner(nf_, nf_).setIdentity();
    J.bottomLeftCorner(nf_, nf_) = -Minv_ * select(dq);
    J.bottomRightCorner(nf_, nf_) = -Minv_ * select(dv);
    return J;
  }
  void refresh(double t, double h) {  // (I − h/2 J)⁻¹
    newton_ = (Mat::Identity(2 * nf_, 2 * nf_) - 0.5 * h * jacobian(t)).inverse();
    newton_h_ = h;
  }
  const Vec& f_of(double t, const Vec& xs) {
    fx_.head(nf_) = xs.tail(nf_);
    fx_.tail(nf_) = accel(t, xs);
    return fx_;
  }
  void record(Eigen::Index k, const Vec& x) {
    set_driven(0, k);
    accel(data_.t(k), x);
    store(k);
  }
  void store(Eigen::Index k) {
    cmp_.q.row(k) = q_.transpose();
    cmp_.v.row(k) = v_.transpose();
    cmp_.a.row(k) = a_.transpose();
  }

  const Model& model_;
  const Measurement& data_;
  const ValidateOptions& opt_;
  const Mat& u_applied_;
  DataComparison& cmp_;
  std::vector<int> F_;
  int nf_ = 0;
  bool constant_mass_ = true;
  Vec q_, v_, a_, u_, r_, af_, fx_;
  Mat Minv_, newton_;
  double newton_h_ = -1;
};

/// Every measured sensor that does not drive a coordinate, against the model's.
void sensor_channels(const Model& model, const Measurement& data, DataComparison& cmp) {
  const int nq = model.nq();
  const Eigen::Index N = data.t.size();
  Mat Y(N, model.ny());
  Vec qk(nq), vk(nq), ak(nq), yk(model.ny());
  for (Eigen::Index k = 0; k < N; ++k) {
    qk = cmp.q.row(k).transpose();
    vk = cmp.v.row(k).transpose();
    ak = cmp.a.row(k).transpose();
    model.outputs(qk.data(), vk.data(), ak.data(), yk.data());
    Y.row(k) = yk.transpose();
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
}

/// Per sample: the residual with the recorded input (full) and with the actuators off (passive,
/// no armature current); their difference is what the actuators deliver.
void actuator_residuals(const Model& model, const Measurement& data, const ValidateOptions& opt,
                        const Mat& u_applied, const DataComparison& cmp, Mat& full_r,
                        Mat& passive_r) {
  const int nq = model.nq(), nu = model.nu();
  const Eigen::Index N = data.t.size();
  const std::vector<ActuatorState> actuators = actuator_states(model);  // armature charges only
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
}

/// The torque balance of each driven coordinate an actuator acts on (directly, ∂r_j/∂u ≠ 0, or
/// through an actuator state): delivered against needed.
void torque_channels(const Model& model, const Measurement& data, const ValidateOptions& opt,
                     const Mat& u_applied, double dt, DataComparison& cmp) {
  const int nq = model.nq(), nu = model.nu();
  const Eigen::Index N = data.t.size();
  Mat du;
  const Vec z = Vec::Zero(nq);
  model.residual_jacobians(0.0, model.initial_q(), z, z, Vec::Zero(nu), nullptr, nullptr, nullptr,
                           &du);
  const std::vector<ActuatorState> actuators = actuator_states(model);
  Mat full_r, passive_r;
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
    if (full_r.size() == 0) actuator_residuals(model, data, opt, u_applied, cmp, full_r, passive_r);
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
}

std::string approach_text(const DataComparison& cmp, const ValidateOptions& opt, int substeps) {
  std::string drv;
  for (const auto& s : cmp.driving_sensors) drv += (drv.empty() ? "" : ", ") + s;
  return "The measured " + drv + " drives the model (Savitzky-Golay order 4, " +
         std::to_string(opt.smoothing_window) +
         "-sample window, gives its velocity and acceleration), because an open-loop simulation "
         "of an arm with a free rigid-body mode driven by the measured torque would drift. The "
         "flexible coordinates (and any actuator current or extra mode) are integrated from rest "
         "by their own equations, driven by that motion and by the recorded input (implicit "
         "trapezoidal rule, " +
         std::to_string(substeps) + " substep(s) per sample" +
         (opt.input_hold ? ", the recorded input held over each sample" : "") +
         "). Sensors are compared directly; the hub is compared by its torque balance: the "
         "torque the actuator model delivers from the recorded input against the torque the "
         "mechanics need for the measured motion, both through the filter the smoothing applies "
         "to the measured acceleration, then smoothed alike (Coulomb friction by the exact "
         "Karnopp law, since the motion is known).";
}

}  // namespace

DataComparison compare_to_measurement(const Model& model, const Measurement& data,
                                      const ValidateOptions& opt) {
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
  drive_by_measurement(model, data, opt, pairs, dt, cmp);
  const Mat u_applied = input_effects(model.effect_list(), model).apply(data.t, data.u);
  FreeCoordinates free(model, data, opt, u_applied, cmp);
  const int substeps = free.substeps(dt);
  free.integrate(dt, substeps);
  sensor_channels(model, data, cmp);
  torque_channels(model, data, opt, u_applied, dt, cmp);
  cmp.approach = approach_text(cmp, opt, substeps);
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

}  // namespace flexinv

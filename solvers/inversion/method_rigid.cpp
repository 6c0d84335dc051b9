#include "solvers/inversion/method_rigid.hpp"

#include <Eigen/SVD>
#include <chrono>
#include <cmath>
#include <sstream>

#include "problems/errors.hpp"
#include "problems/text.hpp"
#include "solvers/inversion/grid.hpp"

namespace flexinv {

RigidInverse::RigidInverse(std::shared_ptr<const Model> model, std::vector<int> outputs,
                           std::shared_ptr<const Path> path)
    : model_(std::move(model)), rigid_(model_), out_(std::move(outputs)), path_(std::move(path)) {
  if (rigid_.nq() != rigid_.nu())
    throw InfeasibleError("rigid inversion needs a fully actuated rigid model: " + model_->name() +
                          " has " + std::to_string(rigid_.nq()) + " rigid coordinates and " +
                          std::to_string(rigid_.nu()) + " inputs");
  if (static_cast<int>(out_.size()) != rigid_.nu())
    throw std::invalid_argument("RigidInverse: one output per input is needed");
}

RigidPoint RigidInverse::at(double t, const Vec& guess) const {
  const int n = rigid_.nq(), m = rigid_.nu();
  Mat Yd;
  path_->eval(t, 2, Yd);
  const Vec yd = Yd.col(0), yd1 = Yd.col(1), yd2 = Yd.col(2);
  const Vec zero = Vec::Zero(n);
  auto sel = [&](const Vec& y) {
    Vec s(m);
    for (int i = 0; i < m; ++i) s[i] = y[out_[i]];
    return s;
  };
  auto jac = [&](const Vec& q) {
    Mat Yq;
    rigid_.output_jacobians(q, zero, zero, &Yq, nullptr, nullptr);
    Mat J(m, n);
    for (int i = 0; i < m; ++i) J.row(i) = Yq.row(out_[i]);
    return J;
  };
  // 1. inverse kinematics, damped Newton.
  Vec q = guess;
  Vec g = sel(rigid_.outputs(q, zero, zero)) - yd;
  const double tol = 1e-13 * (1.0 + yd.cwiseAbs().maxCoeff());
  bool converged = g.cwiseAbs().maxCoeff() <= tol;
  for (int it = 0; it < 60 && !converged; ++it) {
    Mat J = jac(q);
    Vec dq = J.colPivHouseholderQr().solve(-g);
    double step = 1.0, gn = g.norm();
    Vec qn, gnew;
    for (int ls = 0; ls < 30; ++ls, step *= 0.5) {
      qn = q + step * dq;
      gnew = sel(rigid_.outputs(qn, zero, zero)) - yd;
      if (gnew.allFinite() && gnew.norm() < gn) break;
    }
    if (!(gnew.norm() < gn)) break;
    q = qn;
    g = gnew;
    converged = g.cwiseAbs().maxCoeff() <= tol;
  }
  Mat J = jac(q);
  Eigen::JacobiSVD<Mat> svd(J);
  const Vec sv = svd.singularValues();
  const double cond_inv = sv.size() ? sv.minCoeff() / std::max(sv.maxCoeff(), 1e-300) : 0.0;
  if (!converged) {
    std::string why =
        cond_inv < 1e-6 ? " (the arm ends stretched in a singular configuration)" : "";
    throw InfeasibleError("path leaves the workspace at " + time_text(t) + ": no configuration " +
                          "reaches " + vec_text(yd) + "; the closest misses by " + vec_text(g) +
                          why);
  }
  if (cond_inv < 1e-6) {
    std::ostringstream os;
    os.precision(3);
    os << "singular configuration at " << time_text(t) << ": the output Jacobian has condition "
       << "number " << 1.0 / std::max(cond_inv, 1e-300) << " at q_r = " << vec_text(q)
       << " (the path passes through or too close to a singularity)";
    throw InfeasibleError(os.str());
  }
  // 2. velocities and accelerations.
  auto lu = J.fullPivLu();
  Vec v = lu.solve(yd1);
  std::vector<Dual2> Q(n), Z(n, Dual2(0.0)), Y(rigid_.ny());
  for (int j = 0; j < n; ++j) Q[j] = Dual2(Dual1(q[j], v[j]), Dual1(v[j], 0.0));
  rigid_.outputs(Q.data(), Z.data(), Z.data(), Y.data());
  Vec h(m);
  for (int i = 0; i < m; ++i) h[i] = Y[out_[i]].d.d;
  Vec a = lu.solve(yd2 - h);
  // 3. inputs: Newton on the projected equations (one step when they are affine in u).
  Vec u = Vec::Zero(m);
  for (int it = 0; it < 8; ++it) {
    Vec r = rigid_.residual(t, q, v, a, u);
    if (r.cwiseAbs().maxCoeff() <= 1e-13 * (1.0 + u.cwiseAbs().maxCoeff())) break;
    Mat Ru;
    rigid_.residual_jacobians(t, q, v, a, u, nullptr, nullptr, nullptr, &Ru);
    u -= Ru.fullPivLu().solve(r);
  }
  if (!u.allFinite()) throw InfeasibleError("no finite input realises the path at " + time_text(t));
  return {q, v, a, u};
}

std::vector<MethodLimit> RigidMethod::limits() const {
  // The rigid model freezes every coordinate that is not a rigid joint, an armature's charge
  // included, which would leave the input without effect.
  return {{EffectProperty::actuator_dynamics, false, "the rigid inversion does not invert them",
           "use method dae (it inverts them), or remove the effect to get the rigid torque"}};
}

InversionResult RigidMethod::solve(const Request& req, const MethodOptions&,
                                   const SolveControl& control) const {
  GridDriver grid(req, name(), GridDriver::Clock::now());
  RigidInverse inv(req.model, req.output_index, req.path);
  const RigidModel& R = inv.rigid();
  const Eigen::Index N = grid.samples();
  Mat qr(N, R.nq());
  Vec guess = R.initial_q();
  const Mat& T = R.embedding();
  Mat Yd;
  grid.run(control, [&](Eigen::Index k, double t) {
    RigidPoint p = inv.at(t, guess);
    guess = p.q_r;
    qr.row(k) = p.q_r.transpose();
    req.path->eval(t, 0, Yd);
    grid.record(k, t, T * p.q_r, T * p.v_r, T * p.a_r, p.u,
                R.residual(t, p.q_r, p.v_r, p.a_r, p.u).cwiseAbs().maxCoeff(), Yd);
  });
  if (req.path->continuity() < 2)
    grid.summary().message = "the path is continuous only up to derivative " +
                             std::to_string(req.path->continuity()) +
                             ": the rigid input jumps where the path's acceleration does";
  // Replayed on the rigid model with the exact (continuous) inverse as input, warm-started from
  // the nearest grid sample, from the computed initial state.
  ReplayInput replay;
  replay.model = &R;
  replay.input = [&](double t, double* u) {
    Eigen::Index k = std::llround((t - req.t_start()) * req.sample_rate);
    k = std::clamp<Eigen::Index>(k, 0, N - 1);
    RigidPoint p = inv.at(t, qr.row(k).transpose());
    for (int i = 0; i < R.nu(); ++i) u[i] = p.u[i];
  };
  if (req.replay) {
    RigidPoint p0 = inv.at(req.t_start(), qr.row(0).transpose());
    replay.q0 = p0.q_r;
    replay.v0 = p0.v_r;
  }
  return grid.finish(control, replay);
}

}  // namespace flexinv

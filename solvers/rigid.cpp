#include "solvers/rigid.hpp"

#include <Eigen/SVD>
#include <chrono>
#include <cmath>
#include <sstream>

#include "problems/errors.hpp"
#include "problems/text.hpp"
#include "solvers/replay.hpp"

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

InversionResult invert_rigid(const Request& req, const SolveControl& control) {
  auto t0 = std::chrono::steady_clock::now();
  RigidInverse inv(req.model, req.output_index, req.path);
  const RigidModel& R = inv.rigid();
  const Model& M = *req.model;
  const Eigen::Index N = req.samples();
  InversionResult res;
  Trajectory& tr = res.trajectory;
  tr = Trajectory::for_model(M, N);
  Summary& s = res.summary;
  s.method = "rigid";
  s.outputs = req.outputs;
  s.t_start = req.t_start();
  s.t_end = req.t_start() + static_cast<double>(N - 1) / req.sample_rate;
  s.sample_rate_hz = req.sample_rate;
  s.samples = N;
  Mat qr(N, R.nq());
  Vec guess = R.initial_q();
  const Mat& T = R.embedding();
  double res_max = 0, path_err = 0;
  Mat Yd;
  for (Eigen::Index k = 0; k < N; ++k) {
    if (k % 256 == 0) {
      control.check();
      control.report("rigid", static_cast<double>(k) / static_cast<double>(N));
    }
    const double t = req.t_start() + static_cast<double>(k) / req.sample_rate;
    RigidPoint p = inv.at(t, guess);
    guess = p.q_r;
    qr.row(k) = p.q_r.transpose();
    tr.t[k] = t;
    tr.u.row(k) = p.u.transpose();
    Vec q = T * p.q_r, v = T * p.v_r, a = T * p.a_r;
    tr.q.row(k) = q.transpose();
    tr.v.row(k) = v.transpose();
    tr.y.row(k) = M.outputs(q, v, a).transpose();
    res_max = std::max(res_max, R.residual(t, p.q_r, p.v_r, p.a_r, p.u).cwiseAbs().maxCoeff());
    req.path->eval(t, 0, Yd);
    for (int i = 0; i < M.nu(); ++i)
      path_err = std::max(path_err, std::abs(tr.y(k, req.output_index[i]) - Yd(i, 0)));
  }
  s.residual_max = res_max;
  s.path_error_max = path_err;
  s.solve_time_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  s.set_input_stats(tr.u);
  s.status = "ok";
  if (req.path->continuity() < 2)
    s.message = "the path is continuous only up to derivative " +
                std::to_string(req.path->continuity()) +
                ": the rigid input jumps where the path's acceleration does";
  if (req.replay) {
    // Replay on the rigid model with the exact (continuous) inverse as input, warm-started from
    // the nearest grid sample, from the computed initial state.
    InputFunction u_of_t = [&](double t, double* u) {
      Eigen::Index k = std::llround((t - req.t_start()) * req.sample_rate);
      k = std::clamp<Eigen::Index>(k, 0, N - 1);
      Vec g = qr.row(k).transpose();
      RigidPoint p = inv.at(t, g);
      for (int i = 0; i < R.nu(); ++i) u[i] = p.u[i];
    };
    RigidPoint p0 = inv.at(req.t_start(), qr.row(0).transpose());
    ReplayReport rep = replay(R, u_of_t, p0.q_r, p0.v_r, tr.t, *req.path, req.output_index,
                              req.replay_rtol, &control, req.replay_max_steps);
    s.replay_error_max = rep.ok ? rep.error_max : -1.0;  // −1: not available
    s.replay_time_s = rep.wall_time_s;
    if (!rep.ok) {
      s.status = "failed";
      s.message = "replay failed: " + rep.message + (s.message.empty() ? "" : "; " + s.message);
    }
  }
  return res;
}

}  // namespace flexinv

#include "solvers/simulation/simulate.hpp"

#include <chrono>
#include <cmath>
#include <exception>
#include <sstream>

#include "problems/errors.hpp"
#include "solvers/numerics/sundials.hpp"

namespace flexinv {

std::string SimulationOptions::validate() const {
  if (!(rtol > 0 && rtol < 1)) return "rtol = " + std::to_string(rtol) + ": must be in (0, 1)";
  if (!(atol > 0)) return "atol = " + std::to_string(atol) + ": must be > 0";
  if (!(max_step >= 0)) return "max_step: must be >= 0 [s]";
  if (max_steps < 1) return "max_steps: must be >= 1";
  return "";
}

namespace {

// Everything the IDAS callbacks need; exceptions are caught here and rethrown after the solve.
struct Ctx {
  const Model* model;
  const InputFunction* input;
  int n, m;
  Vec q, v, a, u, r;
  Mat Jq, Jv, Ja;
  std::exception_ptr error;
};

int residual_cb(sunrealtype t, N_Vector yy, N_Vector yp, N_Vector rr, void* ud) {
  Ctx& c = *static_cast<Ctx*>(ud);
  try {
    const double* y = N_VGetArrayPointer(yy);
    const double* dy = N_VGetArrayPointer(yp);
    double* res = N_VGetArrayPointer(rr);
    const int n = c.n;
    (*c.input)(t, c.u.data());
    c.model->residual(t, y, y + n, dy + n, c.u.data(), res + n);
    for (int i = 0; i < n; ++i) res[i] = dy[i] - y[n + i];
    for (int i = 0; i < 2 * n; ++i)
      if (!std::isfinite(res[i])) return 1;  // recoverable: IDAS retries with a smaller step
    return 0;
  } catch (...) {
    c.error = std::current_exception();
    return -1;
  }
}

int jacobian_cb(sunrealtype t, sunrealtype cj, N_Vector yy, N_Vector yp, N_Vector, SUNMatrix J,
                void* ud, N_Vector, N_Vector, N_Vector) {
  Ctx& c = *static_cast<Ctx*>(ud);
  try {
    const double* y = N_VGetArrayPointer(yy);
    const double* dy = N_VGetArrayPointer(yp);
    const int n = c.n;
    c.q = Eigen::Map<const Vec>(y, n);
    c.v = Eigen::Map<const Vec>(y + n, n);
    c.a = Eigen::Map<const Vec>(dy + n, n);
    (*c.input)(t, c.u.data());
    c.model->residual_jacobians(t, c.q, c.v, c.a, c.u, &c.Jq, &c.Jv, &c.Ja, nullptr);
    Eigen::Map<Mat> A(SUNDenseMatrix_Data(J), 2 * n, 2 * n);  // column-major like Eigen
    A.setZero();
    A.topLeftCorner(n, n).diagonal().setConstant(cj);
    A.topRightCorner(n, n).diagonal().setConstant(-1.0);
    A.bottomLeftCorner(n, n) = c.Jq;
    A.bottomRightCorner(n, n) = c.Jv + cj * c.Ja;
    return 0;
  } catch (...) {
    c.error = std::current_exception();
    return -1;
  }
}

}  // namespace

SimulationResult simulate(const Model& model, const InputFunction& input, const Vec& q0,
                          const Vec& v0, const Vec& t_out, const SimulationOptions& opt) {
  std::string bad = opt.validate();
  if (!bad.empty()) throw InputError("simulation options: " + bad);
  const int n = model.nq(), m = model.nu();
  if (q0.size() != n || v0.size() != n)
    throw std::invalid_argument("simulate: initial state has the wrong size");
  if (t_out.size() < 1) throw std::invalid_argument("simulate: no output times");
  for (Eigen::Index k = 1; k < t_out.size(); ++k)
    if (!(t_out[k] > t_out[k - 1]))
      throw std::invalid_argument("simulate: output times must increase");

  auto wall0 = std::chrono::steady_clock::now();
  SimulationResult res;
  const Eigen::Index N = t_out.size();
  res.t = t_out;
  res.q.resize(N, n);
  res.v.resize(N, n);
  res.a.resize(N, n);
  res.u.resize(N, m);
  res.y.resize(N, model.ny());

  Ctx c{&model, &input, n, m, Vec(n), Vec(n), Vec(n), Vec::Zero(m), Vec(n), {}, {}, {}, nullptr};

  IdaWorkspace ida(2 * n);
  void* mem = ida.mem();

  auto store = [&](Eigen::Index k, const double* y, const double* dy) {
    res.q.row(k) = Eigen::Map<const Vec>(y, n).transpose();
    res.v.row(k) = Eigen::Map<const Vec>(y + n, n).transpose();
    res.a.row(k) = Eigen::Map<const Vec>(dy + n, n).transpose();
    Vec u(m);
    input(t_out[k], u.data());
    res.u.row(k) = u.transpose();
    Vec qk = res.q.row(k).transpose(), vk = res.v.row(k).transpose(), ak = res.a.row(k).transpose();
    res.y.row(k) = model.outputs(qk, vk, ak).transpose();
  };

  Eigen::Index done = 0;
  {
    // Consistent initial values: y' = [v0; a0] with M(q0) a0 = −r(t0, q0, v0, 0, u(t0)).
    Vec u0(m);
    input(t_out[0], u0.data());
    Vec a0 = model.accelerations(t_out[0], q0, v0, u0);
    double* y = ida.y_data();
    double* dy = ida.yp_data();
    for (int i = 0; i < n; ++i) {
      y[i] = q0[i], y[n + i] = v0[i];
      dy[i] = v0[i], dy[n + i] = a0[i];
    }
    store(0, y, dy);
    done = 1;
    // Failures are reported in the result's message (IDAS prints nothing).
    ida.init(residual_cb, jacobian_cb, t_out[0], &c);
    IDASStolerances(mem, opt.rtol, opt.atol);
    IDASetMaxNumSteps(mem, opt.max_steps);
    if (opt.max_step > 0) IDASetMaxStep(mem, opt.max_step);
    if (!opt.stop_at_outputs && N > 1) IDASetStopTime(mem, t_out[N - 1]);
    res.ok = true;
    for (Eigen::Index k = 1; k < N; ++k) {
      if (opt.control && k % 128 == 0) {
        opt.control->check();
        opt.control->report(opt.stage, static_cast<double>(k) / static_cast<double>(N));
      }
      if (opt.stop_at_outputs) IDASetStopTime(mem, t_out[k]);
      sunrealtype tret = 0;
      int flag = IDASolve(mem, t_out[k], &tret, ida.y(), ida.yp(), IDA_NORMAL);
      if (c.error) std::rethrow_exception(c.error);
      if (flag < 0) {
        std::ostringstream os;
        os << "integration stopped at t = " << tret << " s (" << ida_flag_text(flag) << ")";
        res.ok = false;
        res.message = os.str();
        break;
      }
      store(k, y, dy);
      done = k + 1;
    }
  }
  long nst = 0, nre = 0, nje = 0;
  IDAGetNumSteps(mem, &nst);
  IDAGetNumResEvals(mem, &nre);
  IDAGetNumJacEvals(mem, &nje);
  res.steps = nst, res.residual_evals = nre, res.jacobian_evals = nje;
  if (done < N) {  // keep what was computed
    res.t.conservativeResize(done);
    res.q.conservativeResize(done, n);
    res.v.conservativeResize(done, n);
    res.a.conservativeResize(done, n);
    res.u.conservativeResize(done, m);
    res.y.conservativeResize(done, model.ny());
  }
  res.wall_time_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - wall0).count();
  return res;
}

}  // namespace flexinv

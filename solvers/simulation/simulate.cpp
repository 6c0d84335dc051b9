#include "solvers/simulation/simulate.hpp"

#include <chrono>
#include <cmath>
#include <exception>
#include <memory>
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
  const Model* model = nullptr;
  const InputFunction* input = nullptr;
  int n = 0, m = 0;
  Vec q, v, a, u, r;
  Mat Jq, Jv, Ja, Ju;
  const ParametricInput* sens = nullptr;  ///< with forward sensitivities
  Mat du_dp;                              ///< nu × np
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

// The sensitivity residuals [s'_q − s_v; r_q s_q + r_v s_v + r_a s'_v + r_u ∂u/∂p_j].
int sensitivity_cb(int Ns, sunrealtype t, N_Vector yy, N_Vector yp, N_Vector, N_Vector* yS,
                   N_Vector* ypS, N_Vector* rS, void* ud, N_Vector, N_Vector, N_Vector) {
  Ctx& c = *static_cast<Ctx*>(ud);
  try {
    const int n = c.n;
    c.q = Eigen::Map<const Vec>(N_VGetArrayPointer(yy), n);
    c.v = Eigen::Map<const Vec>(N_VGetArrayPointer(yy) + n, n);
    c.a = Eigen::Map<const Vec>(N_VGetArrayPointer(yp) + n, n);
    (*c.input)(t, c.u.data());
    c.model->residual_jacobians(t, c.q, c.v, c.a, c.u, &c.Jq, &c.Jv, &c.Ja, &c.Ju);
    c.sens->jacobian(t, c.du_dp.data());
    for (int j = 0; j < Ns; ++j) {
      const double* s = N_VGetArrayPointer(yS[j]);
      const double* ds = N_VGetArrayPointer(ypS[j]);
      double* r = N_VGetArrayPointer(rS[j]);
      for (int i = 0; i < n; ++i) r[i] = ds[i] - s[n + i];
      Eigen::Map<Vec> rr(r + n, n);
      rr = c.Jq * Eigen::Map<const Vec>(s, n) + c.Jv * Eigen::Map<const Vec>(s + n, n) +
           c.Ja * Eigen::Map<const Vec>(ds + n, n) + c.Ju * c.du_dp.col(j);
      for (int i = 0; i < 2 * n; ++i)
        if (!std::isfinite(r[i])) return 1;
    }
    return 0;
  } catch (...) {
    c.error = std::current_exception();
    return -1;
  }
}

/// N_Vector arrays of one IDAS sensitivity problem, freed in every case.
struct SensVectors {
  int count = 0;
  N_Vector *s = nullptr, *ds = nullptr;
  SensVectors(int np, N_Vector like) : count(np) {
    s = N_VCloneVectorArray(np, like);
    ds = N_VCloneVectorArray(np, like);
  }
  ~SensVectors() {
    N_VDestroyVectorArray(s, count);
    N_VDestroyVectorArray(ds, count);
  }
  SensVectors(const SensVectors&) = delete;
  SensVectors& operator=(const SensVectors&) = delete;
};

SimulationResult run(const Model& model, const InputFunction& input, const Vec& q0, const Vec& v0,
                     const Vec& t_out, const SimulationOptions& opt, const ParametricInput* sens,
                     SensitivityResult* out) {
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

  Ctx c;
  c.model = &model, c.input = &input, c.n = n, c.m = m;
  c.q = c.v = c.a = c.r = Vec(n);
  c.u = Vec::Zero(m);
  c.sens = sens;
  c.du_dp = Mat::Zero(m, sens ? sens->parameters : 0);

  IdaWorkspace ida(2 * n);
  void* mem = ida.mem();
  const int np = sens ? sens->parameters : 0;
  std::unique_ptr<SensVectors> sv;
  if (sens) {
    sv = std::make_unique<SensVectors>(np, ida.y());
    out->dq.assign(static_cast<size_t>(N), Mat::Zero(n, np));
    out->dv = out->da = out->dq;
  }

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
    if (sens) {
      // s_j(t0) = 0; s'_j(t0) = [0; −M⁻¹ r_u ∂u/∂p_j].
      Mat Ja, Ju;
      model.residual_jacobians(t_out[0], q0, v0, a0, u0, nullptr, nullptr, &Ja, &Ju);
      sens->jacobian(t_out[0], c.du_dp.data());
      const Mat da0 = -Ja.partialPivLu().solve(Ju * c.du_dp);
      for (int j = 0; j < np; ++j) {
        N_VConst(0.0, sv->s[j]);
        N_VConst(0.0, sv->ds[j]);
        double* d = N_VGetArrayPointer(sv->ds[j]);
        for (int i = 0; i < n; ++i) d[n + i] = da0(i, j);
        out->da[0].col(j) = da0.col(j);
      }
      if (IDASensInit(mem, np, IDA_STAGGERED, sensitivity_cb, sv->s, sv->ds) != IDA_SUCCESS ||
          IDASensEEtolerances(mem) != IDA_SUCCESS)
        throw std::runtime_error("simulate_sensitivities: IDAS refused the sensitivity setup");
      IDASetSensErrCon(mem, SUNTRUE);  // without: 1e-3 errors in a stiff mode's sensitivity
    }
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
      if (sens) {
        IDAGetSens(mem, &tret, sv->s);
        IDAGetSensDky(mem, tret, 1, sv->ds);
        for (int j = 0; j < np; ++j) {
          const double* sj = N_VGetArrayPointer(sv->s[j]);
          const double* dj = N_VGetArrayPointer(sv->ds[j]);
          for (int i = 0; i < n; ++i)
            out->dq[k](i, j) = sj[i], out->dv[k](i, j) = sj[n + i], out->da[k](i, j) = dj[n + i];
        }
      }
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
  if (sens) {
    out->dq.resize(static_cast<size_t>(done));
    out->dv.resize(static_cast<size_t>(done));
    out->da.resize(static_cast<size_t>(done));
  }
  res.wall_time_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - wall0).count();
  return res;
}

}  // namespace

SimulationResult simulate(const Model& model, const InputFunction& input, const Vec& q0,
                          const Vec& v0, const Vec& t_out, const SimulationOptions& opt) {
  return run(model, input, q0, v0, t_out, opt, nullptr, nullptr);
}

SensitivityResult simulate_sensitivities(const Model& model, const ParametricInput& input,
                                         const Vec& q0, const Vec& v0, const Vec& t_out,
                                         const SimulationOptions& opt) {
  if (input.parameters < 1 || !input.value || !input.jacobian)
    throw std::invalid_argument("simulate_sensitivities: no parameters or no input functions");
  SensitivityResult out;
  out.sim = run(model, input.value, q0, v0, t_out, opt, &input, &out);
  return out;
}

}  // namespace flexinv

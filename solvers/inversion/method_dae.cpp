#include "solvers/inversion/method_dae.hpp"

#include <Eigen/Eigenvalues>
#include <Eigen/QR>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <exception>
#include <limits>
#include <sstream>

#include "problems/errors.hpp"
#include "problems/path.hpp"
#include "problems/text.hpp"
#include "solvers/inversion/servo_inverse.hpp"
#include "solvers/numerics/hermite.hpp"
#include "solvers/numerics/sundials.hpp"

namespace flexinv {

namespace {

struct IdaCtx {
  const ServoInverse* inv;
  Vec z, zp, F;
  Mat J;
  std::exception_ptr error;
};

int dae_residual_cb(sunrealtype t, N_Vector yy, N_Vector yp, N_Vector rr, void* ud) {
  IdaCtx& c = *static_cast<IdaCtx*>(ud);
  try {
    const int nz = c.inv->nz();
    c.z = Eigen::Map<const Vec>(N_VGetArrayPointer(yy), nz);
    c.zp = Eigen::Map<const Vec>(N_VGetArrayPointer(yp), nz);
    c.inv->dae_residual(t, c.z, c.zp, c.F);
    if (!c.F.allFinite()) return 1;
    Eigen::Map<Vec>(N_VGetArrayPointer(rr), nz) = c.F;
    return 0;
  } catch (...) {
    c.error = std::current_exception();
    return -1;
  }
}

int dae_jacobian_cb(sunrealtype t, sunrealtype cj, N_Vector yy, N_Vector, N_Vector, SUNMatrix J,
                    void* ud, N_Vector, N_Vector, N_Vector) {
  IdaCtx& c = *static_cast<IdaCtx*>(ud);
  try {
    const int nz = c.inv->nz();
    c.z = Eigen::Map<const Vec>(N_VGetArrayPointer(yy), nz);
    c.inv->dae_jacobian(t, c.z, cj, c.J,
                        ServoInverse::ServoRows::differences);  // (an iteration matrix)
    Eigen::Map<Mat>(SUNDenseMatrix_Data(J), nz, nz) = c.J;
    return 0;
  } catch (...) {
    c.error = std::current_exception();
    return -1;
  }
}

// The internal dynamics by IDAS on the index-1 system, sample by sample; algebraic variables
// are excluded from the error test (they follow from x_N through equations solved to
// round-off). Returns "" or why IDAS stopped (and sets `stop`).
std::string integrate_internal_dynamics(const ServoInverse& inv, GridDriver& grid,
                                        ServoSampler& samples, const MethodOptions& opt,
                                        const SolveControl& control, Termination* stop,
                                        long* steps) {
  const Model& M = *grid.request().model;
  const int n = M.nq(), m = M.nu(), nx = 2 * n, nz = inv.nz();
  const std::vector<int>& Nd = inv.differential();
  const double t0 = grid.time(0);
  const Eigen::Index N = grid.samples();
  Vec x = inv.x0(), u = inv.u0();
  IdaWorkspace ida(nz, true);
  IdaCtx c{&inv, Vec(nz), Vec(nz), Vec(nz), Mat(nz, nz), nullptr};
  Eigen::Map<Vec> z(ida.y_data(), nz), zp(ida.yp_data(), nz), id(ida.id_data(), nz);
  z.setZero();
  zp.setZero();
  id.setZero();
  samples.record(0, t0, x, u);
  z.head(nx) = x;
  z.segment(nx, n) = M.accelerations(t0, x.head(n), x.tail(n), u);
  z.tail(m) = u;
  for (size_t j = 0; j < Nd.size(); ++j) zp[Nd[j]] = samples.dXN(0, static_cast<Eigen::Index>(j));
  for (int i : Nd) id[i] = 1.0;
  ida.init(dae_residual_cb, dae_jacobian_cb, t0, &c);
  IDASStolerances(ida.mem(), opt.number("rtol"), opt.number("atol"));
  IDASetSuppressAlg(ida.mem(), SUNTRUE);
  IDASetMaxNumSteps(ida.mem(), opt.integer("max_steps"));
  const double period = 1.0 / grid.request().sample_rate;
  const double t_last = t0 + static_cast<double>(N - 1) * period;
  // First steps of a twentieth of the output period (IDAS's own guess was 2e-6 s at 500 Hz, and
  // each doubling towards the period a new Jacobian), and the iteration matrix kept until cj is
  // off by 90 % (IDAS scales the correction for the mismatch) rather than 25 %: on the Sawyer 91
  // → 73 Jacobians, 33 → 31 ms; its joint-PD variant 35 → 31 ms, the TEMSRAD hub 6.4 → 5.9 ms.
  IDASetInitStep(ida.mem(), period / 20);
  IDASetDeltaCjLSetup(ida.mem(), 0.9);
  // The path's ends, where it leaves and reaches rest: there its derivative of order
  // continuity() + 1 jumps, and so does one of the internal dynamics'. IDAS stops at each and
  // restarts its BDF history (IDAReInit): stepping across, the high-order formula's error test
  // failed until the step had shrunk to 1e-5 s and the order to 1 (the Sawyer: about half of
  // its Jacobians and convergence failures were at the two kinks).
  std::vector<double> kinks;
  for (double b : {0.0, grid.request().path->duration()})
    if (b > t0 + 1e-9 * period && b < t_last - 1e-9 * period) kinks.push_back(b);
  size_t next_kink = 0;
  auto set_stop = [&] {
    IDASetStopTime(ida.mem(), next_kink < kinks.size() ? kinks[next_kink] : t_last);
  };
  if (N > 1) set_stop();
  std::string failure;
  grid.run(
      control,
      [&](Eigen::Index k, double) {
        if (!failure.empty()) return;
        // t0 + k·(1/rate), not the driver's t0 + k/rate: the two differ by an ulp, which moves
        // IDAS's steps and the inputs by ~1e-9 relative (checked: scripts/check_outputs.sh).
        const double t = t0 + static_cast<double>(k) * period;
        sunrealtype tret = 0;
        for (;;) {
          const int flag = IDASolve(ida.mem(), t, &tret, ida.y(), ida.yp(), IDA_NORMAL);
          if (c.error) std::rethrow_exception(c.error);
          if (flag < 0) {
            *stop = flag == IDA_TOO_MUCH_WORK ? Termination::step_limit
                                              : Termination::integrator_failure;
            failure =
                "dae: IDAS stopped integrating the internal dynamics at t = " + num_text(tret) +
                " s (" + ida_flag_text(flag) + ")";
            return;
          }
          if (flag != IDA_TSTOP_RETURN || next_kink >= kinks.size()) break;
          IDAReInit(ida.mem(), tret, ida.y(), ida.yp());  // at a kink: a fresh history
          ++next_kink;
          set_stop();
          if (tret >= t - 1e-9 * period) break;
        }
        x = z.head(nx);  // x_N from IDAS; x_S and u are projected onto the constraints
        u = z.tail(m);
        samples.record(k, t, x, u);
      },
      1);
  *steps = ida.steps();
  return failure;
}

// What the summary says of the internal dynamics.
void describe_internal_dynamics(const ServoInverse& inv, long ida_steps, Summary& s) {
  const int nN = static_cast<int>(inv.differential().size());
  std::string note = "flat output: no internal dynamics";
  if (nN > 0) {
    double re = -1e300, rho = 0;
    for (Eigen::Index i = 0; i < inv.zero_dynamics().size(); ++i) {
      re = std::max(re, inv.zero_dynamics()[i].real());
      rho = std::max(rho, std::abs(inv.zero_dynamics()[i]));
    }
    s.extra["zero_dynamics_max_real"] = re;
    s.extra["ida_steps"] = static_cast<double>(ida_steps);
    note = "internal dynamics of dimension " + std::to_string(nN) +
           (re < -1e-6 * rho
                ? " (stable zero dynamics, slowest decay rate " + num_text(-re, 4) + " 1/s)"
                : " (marginally stable zero dynamics: undamped internal modes)");
  }
  s.message = s.message.empty() ? note : s.message + "; " + note;
}

}  // namespace

std::vector<MethodLimit> DaeMethod::limits() const {
  return {{EffectProperty::no_unique_inverse, false, "an inversion needs one input per motion",
           "use method rigid, which closes the gap, or remove the effect"}};
}

std::vector<MethodOption> DaeMethod::options() const {
  return {{"rtol", "", "IDAS relative tolerance on the internal dynamics", 1e-10, 1e-14, 1e-3},
          {"atol", "", "IDAS absolute tolerance on the internal dynamics", 1e-12, 1e-16, 1.0},
          {"max_steps", "", "IDAS step budget for one output interval", 100000, 1, 1e9,
           MethodOption::Kind::integer}};
}

InversionResult DaeMethod::solve(const Request& req, const MethodOptions& opt,
                                 const SolveControl& control) const {
  GridDriver grid(req, name(), GridDriver::Clock::now());
  ServoInverse inv(req.model, req.output_index, req.path, req.t_start(), req.origin);
  inv.require_minimum_phase();
  ServoSampler samples(grid, inv);
  long ida_steps = 0;
  if (inv.differential().empty()) {
    // Flat output: the algebraic equations at every sample, started from an extrapolation
    // (quartic: often within the Newton tolerance already).
    Vec x = inv.x0(), u = inv.u0();
    grid.run(control, [&](Eigen::Index k, double) {
      if (k >= 1) samples.extrapolate(k, x, u);
      samples.record(k, req.t_start() + static_cast<double>(k) * (1.0 / req.sample_rate), x, u);
    });
  } else {
    Termination stop = Termination::not_solved;
    const std::string failure =
        integrate_internal_dynamics(inv, grid, samples, opt, control, &stop, &ida_steps);
    if (!failure.empty()) return grid.fail(stop, failure);
  }
  InversionResult res = samples.finish(control);
  describe_internal_dynamics(inv, ida_steps, res.summary);
  return res;
}

}  // namespace flexinv

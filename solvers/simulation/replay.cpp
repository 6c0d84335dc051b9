#include "solvers/simulation/replay.hpp"

#include <cmath>

namespace flexinv {

ReplayReport replay(const Model& model, const InputFunction& input, const Vec& q0, const Vec& v0,
                    const Vec& t, const Path& path, const std::vector<int>& outputs, double rtol,
                    const SolveControl* control, long max_steps) {
  SimulationOptions opt;
  opt.max_steps = max_steps;
  opt.control = control;
  opt.stage = "replay";
  opt.rtol = rtol;
  opt.atol = rtol * 1e-2;
  ReplayReport rep;
  rep.sim = simulate(model, input, q0, v0, t, opt);
  rep.ok = rep.sim.ok;
  rep.message = rep.sim.message;
  rep.wall_time_s = rep.sim.wall_time_s;
  Mat Yd;
  for (Eigen::Index k = 0; k < rep.sim.t.size(); ++k) {
    path.eval(rep.sim.t[k], 0, Yd);
    for (size_t i = 0; i < outputs.size(); ++i)
      rep.error_max = std::max(rep.error_max, std::abs(rep.sim.y(k, outputs[i]) - Yd(i, 0)));
  }
  return rep;
}

}  // namespace flexinv

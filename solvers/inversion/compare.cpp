#include "solvers/inversion/compare.hpp"

#include <cmath>

#include "problems/errors.hpp"
#include "problems/limits.hpp"
#include "problems/signal.hpp"
#include "problems/text.hpp"
#include "solvers/inversion/invert.hpp"
#include "solvers/inversion/method.hpp"
#include "solvers/inversion/servo_constraints.hpp"

namespace flexinv {

namespace {

/// How the plant is driven and observed: the request model's input and output names.
struct PlantPorts {
  std::vector<int> in, out;
};

PlantPorts plant_ports(const Request& req, const Model& plant, const std::string& origin) {
  PlantPorts p;
  for (const std::string& name : req.model->inputs()) {
    const int i = plant.input_index(name);
    if (i < 0)
      throw InputError(origin + ": the plant has no input " + name +
                       " (the request's model drives inputs by name)");
    p.in.push_back(i);
  }
  for (const std::string& name : req.outputs) {
    const int i = plant.sensor_index(name);
    if (i < 0)
      throw InputError(origin + ": the plant has no sensor " + name +
                       " (the request's outputs are compared by name)");
    p.out.push_back(i);
  }
  if (plant.nu() != req.model->nu())
    throw InputError(origin + ": the plant has " + std::to_string(plant.nu()) +
                     " inputs, the request's model " + std::to_string(req.model->nu()));
  return p;
}

/// One method's inversion (a method that fails is reported in its row).
MethodComparison invert_with(const Request& req, const std::string& method,
                             const SolveControl& control) {
  MethodComparison row;
  row.method = method;
  Request r = req;
  r.method = method;
  // Its defaults. reset() rebinds the copy; assigning would overwrite the node it shares with
  // req (yaml-cpp nodes are references) and wipe the request's own method's options for the
  // methods compared after it.
  if (method != req.method) r.method_options.reset();
  r.replay = false;  // the plant run is the test
  try {
    InversionResult inv = invert(r, control);
    row.summary = inv.summary;
    row.inversion = inv.trajectory;
    if (!inv.summary.usable()) row.message = inv.summary.message;
  } catch (const InfeasibleError& e) {
    row.message = e.what();
  } catch (const InputError& e) {
    row.message = e.what();
  }
  return row;
}

/// The plant driven by one method's input from rest, and what a lab would measure of it.
void drive_plant(const Request& req, const Model& plant, const PlantPorts& ports,
                 const RestState& rest, const CompareOptions& opt, const SolveControl& control,
                 const Comparison& cmp, Eigen::Index N, MethodComparison& row) {
  const Trajectory& tr = row.inversion;
  const Eigen::Index total = cmp.t.size();
  const int m = static_cast<int>(req.outputs.size());
  row.peak_input = row.summary.peak_inputs;
  row.rms_input = row.summary.rms_inputs;
  Mat U = Mat::Zero(tr.samples(), plant.nu());
  for (int i = 0; i < req.model->nu(); ++i) U.col(ports.in[i]) = tr.u.col(i);
  // Before its first sample a method's input is its first value (at rest), after the last
  // its last.
  SampledSignal sig(tr.t, U, Interpolation::cubic, row.method + " input");
  InputFunction u = [&](double t, double* out) { sig.eval(t, out); };
  row.input.resize(total, req.model->nu());  // in the request model's input order
  Vec uk(plant.nu());
  for (Eigen::Index k = 0; k < total; ++k) {
    sig.eval(cmp.t[k], uk.data());
    for (int i = 0; i < req.model->nu(); ++i) row.input(k, i) = uk[ports.in[i]];
  }
  SimulationOptions so;
  so.rtol = opt.rtol;
  so.atol = opt.rtol * 1e-2;
  so.control = &control;
  so.stage = "compare";
  row.plant_run = simulate(plant, u, rest.q, Vec::Zero(plant.nq()), cmp.t, so);
  const SimulationResult& sim = row.plant_run;
  if (!sim.ok) {
    row.message = "plant simulation under the " + row.method + " input failed: " + sim.message;
    return;
  }
  row.y_plant.resize(sim.t.size(), m);
  row.elastic.resize(sim.t.size());
  for (int i = 0; i < m; ++i) row.y_plant.col(i) = sim.y.col(ports.out[i]);
  double se = 0, ee = 0;
  for (Eigen::Index k = 0; k < sim.t.size(); ++k) {
    const double e = (row.y_plant.row(k) - cmp.yd.row(k)).norm();
    const double E = plant.elastic_energy(sim.q.row(k).transpose());
    row.elastic[k] = E;
    if (k < N) {
      row.track_max = std::max(row.track_max, e);
      se += e * e;
      ee += E;
    }
    row.elastic_peak = std::max(row.elastic_peak, E);
    if (cmp.t[k] > cmp.path_end) row.residual_vibration = std::max(row.residual_vibration, e);
  }
  row.track_rms = std::sqrt(se / static_cast<double>(N));
  row.elastic_mean = ee / static_cast<double>(N);
  row.ok = true;
}

}  // namespace

Comparison compare(const Request& req, const CompareOptions& opt, const SolveControl& control) {
  if (opt.methods.empty()) throw InputError("compare: no methods given");
  for (const std::string& m : opt.methods)
    if (!find_method(m))
      throw InputError("compare: method " + m +
                       " is not available (available: " + method_names_text() + ")");
  if (!(opt.settle >= 0) || !std::isfinite(opt.settle))
    throw InputError("compare: --settle = " + num_text(opt.settle) +
                     ": expected a finite time >= 0 [s]");
  const Model& plant = opt.plant ? *opt.plant : *req.model;
  const std::string plant_origin = opt.plant ? opt.plant_origin : req.model_origin;
  const PlantPorts ports = plant_ports(req, plant, plant_origin);
  // The comparison grid (the request's, plus the settling window) and what each method's plant
  // run keeps on it, checked before any inversion runs.
  const std::string where =
      "compare: --settle = " + num_text(opt.settle) + " s at " + num_text(req.sample_rate) + " Hz";
  const double grid = static_cast<double>(
      checked_count(req.sample_count() + std::ceil(opt.settle * req.sample_rate), 1,
                    resource_limits().max_samples, "samples on the comparison grid", where,
                    "shorten --settle or the request, or lower its sample_rate"));
  const double per_method = 2.0 * plant.nq() + plant.ny() + 2.0 * plant.nu() +
                            2.0 * static_cast<double>(req.outputs.size()) + 3.0;
  check_memory(grid * sizeof(double) *
                   (1.0 + static_cast<double>(req.outputs.size()) +
                    static_cast<double>(opt.methods.size()) * per_method),
               "the comparison's plant simulation", where, "shorten --settle or compare fewer methods");

  Comparison cmp;
  cmp.plant_name = plant.name();
  cmp.outputs = req.outputs;
  cmp.inputs = req.model->inputs();
  cmp.path_end = req.path->duration();
  const int m = static_cast<int>(req.outputs.size());
  // Every inversion first: a method may choose its own grid (bvp picks its pre/post-actuation),
  // and all plant runs share one grid covering all of them, plus the settling window.
  for (const std::string& method : opt.methods)
    cmp.methods.push_back(invert_with(req, method, control));
  double t_first = req.t_start(),
         t_grid_end = req.t_start() + (req.samples() - 1) / req.sample_rate;
  for (const MethodComparison& row : cmp.methods)
    if (row.message.empty() && row.inversion.samples() > 0) {
      t_first = std::min(t_first, row.inversion.t[0]);
      t_grid_end = std::max(t_grid_end, row.inversion.t[row.inversion.samples() - 1]);
    }
  const Eigen::Index N =
      static_cast<Eigen::Index>(std::llround((t_grid_end - t_first) * req.sample_rate)) + 1;
  const Eigen::Index Ns = static_cast<Eigen::Index>(std::llround(opt.settle * req.sample_rate));
  cmp.t.resize(N + Ns);
  for (Eigen::Index k = 0; k < N + Ns; ++k)
    cmp.t[k] = t_first + static_cast<double>(k) / req.sample_rate;
  cmp.yd.resize(N + Ns, m);
  Mat Yd;
  for (Eigen::Index k = 0; k < N + Ns; ++k) {
    req.path->eval(cmp.t[k], 0, Yd);
    cmp.yd.row(k) = Yd.col(0).transpose();
  }
  // The plant rests on the path's start.
  RestState rest =
      rest_state(plant, ports.out, cmp.t[0], cmp.yd.row(0).transpose(), plant.initial_q());

  for (MethodComparison& row : cmp.methods)
    if (row.message.empty()) drive_plant(req, plant, ports, rest, opt, control, cmp, N, row);
  return cmp;
}

}  // namespace flexinv

#include "solvers/inversion/result.hpp"

#include "problems/text.hpp"

namespace flexinv {

Trajectory Trajectory::for_model(const Model& model, Eigen::Index N) {
  Trajectory tr;
  tr.t.resize(N);
  tr.u.resize(N, model.nu());
  tr.q.resize(N, model.nq());
  tr.v.resize(N, model.nq());
  tr.y.resize(N, model.ny());
  tr.input_names = model.inputs();
  tr.input_units = model.input_units();
  tr.coordinate_names = model.coordinates();
  tr.coordinate_units = model.coordinate_units();
  for (const Sensor& s : model.sensors()) {
    tr.sensor_names.push_back(s.name);
    tr.sensor_units.push_back(s.unit);
  }
  return tr;
}

std::vector<std::string> Trajectory::columns() const {
  std::vector<std::string> c = {"t"};
  c.insert(c.end(), input_names.begin(), input_names.end());
  c.insert(c.end(), coordinate_names.begin(), coordinate_names.end());
  for (const auto& n : coordinate_names) c.push_back(n + "_dot");
  c.insert(c.end(), sensor_names.begin(), sensor_names.end());
  return c;
}

std::vector<std::string> Trajectory::units() const {
  std::vector<std::string> c = {"s"};
  c.insert(c.end(), input_units.begin(), input_units.end());
  c.insert(c.end(), coordinate_units.begin(), coordinate_units.end());
  for (const auto& u : coordinate_units) c.push_back(u + "/s");
  c.insert(c.end(), sensor_units.begin(), sensor_units.end());
  return c;
}

Mat Trajectory::table() const {
  const Eigen::Index N = t.size();
  Mat T(N, 1 + u.cols() + 2 * q.cols() + y.cols());
  T << t, u, q, v, y;
  return T;
}

const char* termination_name(Termination t) {
  switch (t) {
    case Termination::not_solved:
      return "not_solved";
    case Termination::converged:
      return "converged";
    case Termination::no_convergence:
      return "no_convergence";
    case Termination::singular:
      return "singular";
    case Termination::step_limit:
      return "step_limit";
    case Termination::integrator_failure:
      return "integrator_failure";
    case Termination::replay_failed:
      return "replay_failed";
    case Termination::non_finite:
      return "non_finite";
  }
  return "not_solved";
}

Termination termination_from_name(const std::string& name) {
  for (Termination t : {Termination::converged, Termination::no_convergence, Termination::singular,
                        Termination::step_limit, Termination::integrator_failure,
                        Termination::replay_failed, Termination::non_finite})
    if (name == termination_name(t)) return t;
  return Termination::not_solved;
}

std::string first_non_finite(const Trajectory& tr) {
  // The common case by vectorised sums (a NaN or an infinity makes its block's sum non-finite;
  // a sum that overflows only sends it to the search); the first one sample by sample.
  if (std::isfinite(tr.t.sum()) && std::isfinite(tr.u.sum()) && std::isfinite(tr.q.sum()) &&
      std::isfinite(tr.v.sum()) && std::isfinite(tr.y.sum()))
    return "";
  const std::vector<std::string> names = tr.columns();
  const Mat* blocks[] = {&tr.u, &tr.q, &tr.v, &tr.y};
  for (Eigen::Index k = 0; k < tr.t.size(); ++k) {
    if (!std::isfinite(tr.t[k])) return "t at sample " + std::to_string(k);
    Eigen::Index col = 1;
    for (const Mat* b : blocks) {
      for (Eigen::Index j = 0; j < b->cols(); ++j, ++col)
        if (!std::isfinite((*b)(k, j)))
          return names[static_cast<size_t>(col)] + " = " + num_text((*b)(k, j)) +
                 " at t = " + num_text(tr.t[k]) + " s (sample " + std::to_string(k) + ")";
    }
  }
  return "";
}

void Summary::set_input_stats(const Mat& u) {
  peak_inputs.resize(static_cast<size_t>(u.cols()));
  rms_inputs.resize(static_cast<size_t>(u.cols()));
  for (Eigen::Index i = 0; i < u.cols(); ++i) {
    peak_inputs[i] = u.col(i).cwiseAbs().maxCoeff();
    rms_inputs[i] = std::sqrt(u.col(i).squaredNorm() / static_cast<double>(u.rows()));
  }
}

}  // namespace flexinv

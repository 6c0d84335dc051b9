#include "solvers/inversion/invert.hpp"

#include "problems/effects.hpp"

namespace flexinv {

Request load_request_parts(const RequestParts& parts, const std::string& origin,
                           ModelCache* cache) {
  Request r = parse_request_parts(parts, origin, cache);
  check_method(r);
  return r;
}

Request load_request(const Field& root) {
  return load_request_parts(request_parts(root), root.file());
}

Request load_request_file(const std::string& path) { return load_request(Field::load_file(path)); }

Request load_request_text(const std::string& text, const std::string& origin) {
  return load_request(Field::load_string(text, origin));
}

InversionResult invert(const Request& req, const SolveControl& control) {
  const CheckedMethod m = check_method(req);  // again: the request may have been edited since
  InversionResult r = m.method->solve(req, m.options, control);
  // The methods invert the equations of motion for the input the actuators must apply; input
  // delay and saturation sit between the command and the model, so the command at t is the
  // input needed at t + d (the last sample held; before the grid starts the actuator is taken to
  // apply the first command), and a saturated actuator cannot apply it at all.
  const InputEffects ie = input_effects(req.model->effect_list(), *req.model);
  if (!ie.empty() && r.summary.usable()) {
    Trajectory& tr = r.trajectory;
    tr.u = ie.invert(tr.t, tr.u, tr.input_names);
    r.summary.set_input_stats(tr.u);
    r.summary.message += std::string(r.summary.message.empty() ? "" : "; ") +
                         "inputs are commands: input_delay / actuator_saturation applied";
  }
  // Nothing non-finite is ever reported as a result (stored, published, played).
  if (r.summary.usable()) {
    const std::string where = first_non_finite(r.trajectory);
    if (!where.empty()) {
      r.summary.termination = Termination::non_finite;
      r.summary.message = "the trajectory has a non-finite value: " + where;
      r.trajectory = Trajectory::for_model(*req.model, 0);
    }
  }
  return r;
}

}  // namespace flexinv

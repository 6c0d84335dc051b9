#include "solvers/inversion.hpp"

#include <cmath>

#include "problems/effects.hpp"
#include "problems/errors.hpp"
#include "solvers/dae.hpp"
#include "solvers/rigid.hpp"
#include "solvers/stable_inversion.hpp"

namespace flexinv {

namespace {
InversionResult dispatch(const Request& req, const SolveControl& control) {
  if (req.method != "rigid")
    for (const auto& e : req.model->effect_list())
      if (e.type == "backlash")
        throw InputError(req.origin + ": method = " + req.method +
                         ": the model's backlash on input " + e.input +
                         " has no unique inverse inside the gap (the joint does not "
                         "depend on the motor there); use method rigid, which closes the gap, or "
                         "remove the effect");
  if (req.method == "rigid") {
    // The rigid model freezes every coordinate that is not a rigid joint, the armature charge of
    // a motor_electrical effect included, which would leave the input without effect.
    for (const auto& e : req.model->effect_list())
      if (e.type == "motor_electrical")
        throw InputError(
            req.origin + ": method = rigid: the model's motor_electrical effect on input " +
            e.input +
            " puts armature dynamics between the input and the joint, which "
            "the rigid inversion does not invert; use method dae (it inverts them), or "
            "remove the effect to get the rigid torque");
    return invert_rigid(req, control);
  }
  if (req.method == "dae") return invert_dae(req, control);
  if (req.method == "bvp") return invert_bvp(req, control);
  throw InputError(req.origin + ": method = " + req.method + ": not available in this build");
}
}  // namespace

InversionResult invert(const Request& req, const SolveControl& control) {
  InversionResult r = dispatch(req, control);
  // The methods invert the equations of motion for the input the actuators must apply; input
  // delay and saturation sit between the command and the model, so the command at t is the
  // input needed at t + d (the last sample held; before the grid starts the actuator is taken to
  // apply the first command), and a saturated actuator cannot apply it at all.
  const InputEffects ie = input_effects(req.model->effect_list(), *req.model);
  if (!ie.empty() && r.summary.ok()) {
    Trajectory& tr = r.trajectory;
    tr.u = ie.invert(tr.t, tr.u, tr.input_names);
    r.summary.set_input_stats(tr.u);
    r.summary.message += std::string(r.summary.message.empty() ? "" : "; ") +
                         "inputs are commands: input_delay / actuator_saturation applied";
  }
  return r;
}

}  // namespace flexinv

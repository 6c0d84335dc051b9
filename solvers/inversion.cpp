#include "solvers/inversion.hpp"

#include "problems/errors.hpp"
#include "solvers/dae.hpp"
#include "solvers/rigid.hpp"
#include "solvers/stable_inversion.hpp"

namespace flexinv {

InversionResult invert(const Request& req, const SolveControl& control) {
  if (req.method == "rigid") return invert_rigid(req, control);
  if (req.method == "dae") return invert_dae(req, control);
  if (req.method == "bvp") return invert_bvp(req, control);
  throw InputError(req.origin + ": method = " + req.method + ": not available in this build");
}

}  // namespace flexinv

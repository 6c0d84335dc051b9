// One entry point for every inversion method: the CLI (`flexinv solve`) and the DDS service call
// this same function, so both give bit-identical trajectories for one request.
#pragma once

#include "problems/request.hpp"
#include "solvers/control.hpp"
#include "solvers/trajectory.hpp"

namespace flexinv {

/// Runs the request's method. Bad input throws InputError; an infeasible path throws
/// InfeasibleError with the time and the reason; a numerical failure is reported in the summary.
InversionResult invert(const Request& req, const SolveControl& control = {});

}  // namespace flexinv

// One entry point for every inversion method: the CLI (`flexinv solve`) and the DDS service load
// requests through these functions and call invert(), so both give bit-identical trajectories
// for one request.
#pragma once

#include "problems/request.hpp"
#include "solvers/inversion/method.hpp"
#include "solvers/inversion/result.hpp"
#include "solvers/simulation/control.hpp"

namespace flexinv {

/// A request read and checked completely: problems/request.hpp's parse, then the method, its
/// options and its limits against the model's effects (check_method). Errors name the file, the
/// field, the value and what was expected.
Request load_request_parts(const RequestParts& parts, const std::string& origin,
                           ModelCache* cache = nullptr);
Request load_request(const Field& root);
Request load_request_file(const std::string& path);
Request load_request_text(const std::string& text, const std::string& origin);

/// Runs the request's method. Bad input throws InputError; a path without a solution throws
/// InfeasibleError with the time and the reason; a numerical failure is the summary's
/// termination (Summary::usable() false).
InversionResult invert(const Request& req, const SolveControl& control = {});

}  // namespace flexinv

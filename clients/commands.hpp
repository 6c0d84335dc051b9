// The `flexinv` subcommands. Each returns the process exit code:
//   0 success, 1 the computation failed or the request is infeasible (message on stderr),
//   2 bad usage or bad input (message names the file, field and value).
#pragma once

#include <string>

namespace flexinv::cli {

struct ModesArgs {
  std::string model;
  bool json = false;
  double accuracy = 0.05;  ///< requested quasi-static modal truncation accuracy (relative)
};
struct SimulateArgs {
  std::string model, input, output;
  std::string interp = "linear";
  double rate = 0;  ///< output rate [Hz]; 0: at the input samples
  double rtol = 1e-8;
  bool json = false;
};
struct SolveArgs {
  std::string request, output;
  bool json = false;
};

int run_modes(const ModesArgs& a);
int run_simulate(const SimulateArgs& a);
int run_solve(const SolveArgs& a);

}  // namespace flexinv::cli

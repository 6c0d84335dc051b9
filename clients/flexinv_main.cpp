// flexinv — feedforward inputs and state trajectories for flexible manipulators.
#include <CLI/CLI.hpp>
#include <iostream>

#include "clients/commands.hpp"

int main(int argc, char** argv) {
  using namespace flexinv::cli;
  CLI::App app{"flexinv: feedforward inversion for flexible manipulators (docs/cli.md)"};
  app.require_subcommand(1);
  app.set_version_flag("--version", std::string("flexinv 0.1.0"));

  ModesArgs ma;
  auto* modes = app.add_subcommand("modes", "natural frequencies [Hz] and mode shapes at sensors");
  modes->add_option("MODEL", ma.model, "model file (YAML)")->required()->check(CLI::ExistingFile);
  modes->add_flag("--json", ma.json, "print JSON instead of a table");
  modes->add_option("--accuracy", ma.accuracy,
                    "requested relative accuracy of the modal truncation (quasi-static check)")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);

  SimulateArgs sa;
  auto* sim = app.add_subcommand("simulate", "drive the model with sampled inputs (CSV)");
  sim->add_option("MODEL", sa.model, "model file (YAML)")->required()->check(CLI::ExistingFile);
  sim->add_option("--input,-i", sa.input, "input CSV: t and one column per model input")
      ->required()
      ->check(CLI::ExistingFile);
  sim->add_option("-o,--output", sa.output, "output CSV (t, inputs, coordinates, velocities, sensors)")
      ->required();
  sim->add_option("--interp", sa.interp, "input interpolation between samples")
      ->capture_default_str()
      ->check(CLI::IsMember({"zoh", "linear", "cubic"}));
  sim->add_option("--rate", sa.rate, "output rate [Hz] (default: at the input samples)")
      ->check(CLI::NonNegativeNumber);
  sim->add_option("--rtol", sa.rtol, "integrator relative tolerance")
      ->capture_default_str()
      ->check(CLI::Range(1e-14, 1e-2));
  sim->add_flag("--json", sa.json, "print a JSON summary");

  SolveArgs so;
  auto* solve = app.add_subcommand("solve", "compute feedforward inputs and states for a request");
  solve->add_option("REQUEST", so.request, "request file (YAML, docs/requests.md)")
      ->required()
      ->check(CLI::ExistingFile);
  solve->add_option("-o,--output", so.output, "write the trajectory as CSV");
  solve->add_flag("--json", so.json, "print the summary as JSON");

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    int code = app.exit(e);
    if (code != 0) {
      std::cerr << "hint: run 'flexinv --help' or 'flexinv <command> --help'\n";
      return 2;
    }
    return 0;
  }
  if (*modes) return run_modes(ma);
  if (*sim) return run_simulate(sa);
  return run_solve(so);
}

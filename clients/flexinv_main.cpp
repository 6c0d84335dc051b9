// flexinv — feedforward inputs and state trajectories for flexible manipulators.
#include <CLI/CLI.hpp>
#include <algorithm>
#include <cstdlib>
#include <iostream>

#include "clients/cli_checks.hpp"
#include "clients/commands.hpp"
#include "clients/network_options.hpp"
#include "problems/limits.hpp"
#include "service/worker.hpp"

int main(int argc, char** argv) {
  using namespace flexinv::cli;
  flexinv::reuse_freed_memory();  // (problems/limits.hpp: commands that solve many times)
  // Fast DDS turns participants into clients of the discovery server this names (ROS 2's
  // variable), which would send to an address nobody gave flexinv: --discovery-server it is.
  ::unsetenv("ROS_DISCOVERY_SERVER");
  // A server's worker process (service/worker.hpp): not a command for users.
  if ((argc == 3 || argc == 4) && std::string(argv[1]) == "__worker") {
    char* end = nullptr;
    const long fd = std::strtol(argv[2], &end, 10);
    if (*end != '\0' || fd < 3) return 2;
    long result_fd = -1;
    if (argc == 4) {
      result_fd = std::strtol(argv[3], &end, 10);
      if (*end != '\0' || result_fd != fd + 1) return 2;
    }
    return flexinv::service::worker_main(static_cast<int>(fd), static_cast<int>(result_fd));
  }
  const char* kSecureHelp =
      "DDS Security: this participant's directory from scripts/make-lab-pki (docs/service.md)";
  CLI::App app{"flexinv: feedforward inversion for flexible manipulators (docs/cli.md)"};
  app.require_subcommand(1);
  app.set_version_flag("--version", std::string("flexinv 0.1.0"));
  // Resource limits (problems/limits.hpp), for every command (before or after its name).
  flexinv::ResourceLimits limits;
  double budget_gib = limits.memory_bytes / (1024.0 * 1024 * 1024);
  app.add_option("--memory-budget", budget_gib,
                 "memory one solve or command may use [GiB]; larger requests are refused")
      ->capture_default_str()
      ->check(number_in(1e-4, 1e6));
  app.fallthrough();

  ModesArgs ma;
  auto* modes = app.add_subcommand("modes", "natural frequencies [Hz] and mode shapes at sensors");
  modes->add_option("MODEL", ma.model, "model file (YAML)")->required()->check(CLI::ExistingFile);
  modes->add_flag("--json", ma.json, "print JSON instead of a table");
  modes
      ->add_option("--accuracy", ma.accuracy,
                   "requested relative accuracy of the modal truncation (quasi-static check)")
      ->capture_default_str()
      ->check(positive_number());
  modes
      ->add_option("--hold", ma.hold,
                   "coordinates held at their initial values (comma-separated, e.g. the drives "
                   "s1,s2: the modes with the drives' position controllers holding them)")
      ->delimiter(',');

  SimulateArgs sa;
  auto* sim = app.add_subcommand("simulate", "drive the model with sampled inputs (CSV)");
  sim->add_option("MODEL", sa.model, "model file (YAML)")->required()->check(CLI::ExistingFile);
  sim->add_option("--input,-i", sa.input, "input CSV: t and one column per model input")
      ->required()
      ->check(CLI::ExistingFile);
  sim->add_option("-o,--output", sa.output,
                  "output CSV (t, inputs, coordinates, velocities, sensors)")
      ->required();
  sim->add_option("--interp", sa.interp, "input interpolation between samples")
      ->capture_default_str()
      ->check(CLI::IsMember({"zoh", "linear", "cubic"}));
  sim->add_option("--rate", sa.rate, "output rate [Hz] (default 0: at the input samples)")
      ->check(non_negative_number());
  sim->add_option("--rtol", sa.rtol, "integrator relative tolerance")
      ->capture_default_str()
      ->check(number_in(1e-14, 1e-2));
  sim->add_flag("--json", sa.json, "print a JSON summary");

  SolveArgs so;
  auto* solve = app.add_subcommand("solve", "compute feedforward inputs and states for a request");
  solve->add_option("REQUEST", so.request, "request file (YAML, docs/requests.md)")
      ->required()
      ->check(CLI::ExistingFile);
  solve->add_option("-o,--output", so.output, "write the trajectory as CSV");
  solve->add_flag("--json", so.json, "print the summary as JSON");
  solve->add_flag("-v,--verbose", so.verbose,
                  "print the solver's own log on stderr (optimal: Ipopt's iterations)");

  bool methods_json = false;
  auto* meth = app.add_subcommand(
      "methods", "the inversion methods: their options and the effects they cannot invert");
  meth->add_flag("--json", methods_json, "print JSON instead of text");

  CompareArgs ca;
  auto* cmp = app.add_subcommand(
      "compare", "run several methods on one request and drive the plant with each input");
  cmp->add_option("REQUEST", ca.request, "request file (YAML, docs/requests.md)")
      ->required()
      ->check(CLI::ExistingFile);
  cmp->add_option("--methods", ca.methods, "comma-separated methods")->capture_default_str();
  cmp->add_option("--plant", ca.plant,
                  "\"truth\" model driven by the inputs (default: the request's)")
      ->check(CLI::ExistingFile);
  cmp->add_option("--settle", ca.settle, "simulated time after the grid, last input held [s]")
      ->capture_default_str()
      ->check(non_negative_number());
  cmp->add_option("--csv", ca.csv, "write the signals of every method as one CSV");
  cmp->add_flag("--json", ca.json, "print JSON instead of a table");

  DiagnoseArgs va, da;
  auto* val = app.add_subcommand("validate", "compare a model with a measured run, per sensor");
  auto* dia = app.add_subcommand(
      "diagnose", "rank the physical effects the model misses, fit them, and apply the top one");
  for (auto [sub, args] : {std::pair{val, &va}, std::pair{dia, &da}}) {
    sub->add_option("--model", args->model, "model file (YAML, docs/models.md)")
        ->required()
        ->check(CLI::ExistingFile);
    sub->add_option("--data", args->data,
                    "measured run (CSV: t, inputs, sensors; docs/diagnose.md)")
        ->required()
        ->check(CLI::ExistingFile);
    sub->add_option("--report", args->report, "write the self-contained HTML report");
    sub->add_flag("--json", args->json, "print JSON instead of tables");
    sub->add_option("--window", args->window,
                    "Savitzky-Golay window for the measured hub motion [samples, odd]")
        ->capture_default_str();
  }
  for (auto [sub, args] : {std::pair{val, &va}, std::pair{dia, &da}}) {
    sub->add_option("--from", args->t_from,
                    "use the recording from this time on [s] (default: its start)")
        ->check(finite_number());
    sub->add_option("--to", args->t_to, "use the recording up to this time [s] (default: its end)")
        ->check(finite_number());
  }
  dia->add_option("--apply", da.apply, "write the model with the top finding added");
  dia->add_option(
         "--block", da.block,
         "length of the cross-validation blocks [s], >= 8 samples (default: record/50, >= 0.2 s)")
      ->check(positive_number());
  dia->add_option("--folds", da.folds, "folds of the cross-validation (block b in fold b mod K)")
      ->capture_default_str()
      ->check(CLI::Range(2, 20));
  dia->add_option("--min-explained", da.min_explained,
                  "share of a channel's residual above its noise floor that the verdict needs "
                  "removed, held out")
      ->capture_default_str()
      ->check(number_in(0, 1, true));
  dia->add_option("--threads", da.threads,
                  "threads screening the candidates (the diagnosis does not depend on it); 0: "
                  "one per core")
      ->capture_default_str()
      ->check(CLI::Range(0, 256));
  dia->add_flag("-q,--quiet", da.quiet, "no progress lines on stderr");

  EstimateArgs es;
  auto* est = app.add_subcommand(
      "estimate", "estimate what was not measured (EKF or high-gain observer) from a recording");
  est->add_option("--model", es.model, "model file (YAML, docs/models.md)")
      ->required()
      ->check(CLI::ExistingFile);
  est->add_option("--data", es.data, "measured run (CSV: t, inputs, sensors; docs/diagnose.md)")
      ->required()
      ->check(CLI::ExistingFile);
  est->add_option("--use", es.use, "the measured sensors the estimator uses (comma-separated)")
      ->required()
      ->delimiter(',');
  est->add_option("--method", es.method, "ekf | high_gain")
      ->capture_default_str()
      ->check(CLI::IsMember({"ekf", "high_gain"}));
  est->add_option("-o,--output", es.output, "write the estimate (CSV, docs/estimate.md)");
  est->add_option("--sigma", es.sigma,
                  "measurement noise σ of a used sensor, name=value (default: from the data)")
      ->delimiter(',');
  est->add_option("--process-noise", es.process_noise,
                  "γ [W] of the generalised-force noise (default: from innovation consistency)")
      ->check(positive_number());
  est->add_option("--model-error", es.model_error,
                  "relative force error of the model that sets the floor of the process noise")
      ->capture_default_str()
      ->check(non_negative_number());
  est->add_option("--decay-rate", es.decay_rate, "high_gain: prescribed error decay rate α [1/s]")
      ->capture_default_str()
      ->check(positive_number());
  est->add_option("--initial", es.initial,
                  "initial estimate of a coordinate or velocity (name or name_dot)=value "
                  "(default: the model's initial state)")
      ->delimiter(',');
  est->add_option("--initial-sigma", es.initial_sigma,
                  "σ of the initial estimate of a coordinate or velocity, name=value (default: "
                  "10 × the filter's steady-state σ)")
      ->delimiter(',');
  est->add_option("--substeps", es.substeps, "RK4 steps per sample (default 0: automatic)")
      ->capture_default_str()
      ->check(CLI::Range(0, 1000));
  est->add_option("--burn-in", es.burn_in, "time left out of the innovation statistics [s]")
      ->capture_default_str()
      ->check(non_negative_number());
  est->add_option("--from", es.t_from, "use the recording from this time on [s]")
      ->check(finite_number());
  est->add_option("--to", es.t_to, "use the recording up to this time [s]")->check(finite_number());
  est->add_option("--report", es.report,
                  "write an HTML report: measured, estimated (±σ) and open-loop model signals");
  est->add_flag("--json", es.json, "print the summary as JSON");
  est->add_flag("-q,--quiet", es.quiet, "no progress lines on stderr");

  ServeArgs sv;
  auto* serve = app.add_subcommand("serve", "serve trajectories over DDS (docs/service.md)");
  serve->add_option("--domain", sv.domain, "DDS domain id")
      ->capture_default_str()
      ->check(CLI::Range(0, 232));
  serve->add_option("--workers", sv.workers, "solver threads")
      ->capture_default_str()
      ->check(CLI::Range(1, 256));
  serve->add_option("--queue", sv.queue, "queue capacity (a full queue answers busy)")
      ->capture_default_str()
      ->check(CLI::Range(1, 100000));
  serve->add_option("--store", sv.store, "SQLite trajectory store (cache and archive)");
  add_network_options(serve, sv.net);
  serve->add_option("--secure", sv.secure, kSecureHelp)->check(CLI::ExistingDirectory);
  serve->add_option("--id", sv.id, "server id (default: <hostname>-<pid>)");
  serve->add_option("--time-limit", sv.time_limit, "default per-request time limit [s]")
      ->capture_default_str()
      ->check(positive_number());
  serve->add_option("--model", sv.models, "register a model: NAME=FILE (repeatable)");
  serve
      ->add_option("--data-dir", sv.data_dirs,
                   "a directory whose files requests may name (repeatable; default: none, the "
                   "samples travel in the request)")
      ->check(CLI::ExistingDirectory);
  serve
      ->add_option("--isolation", sv.isolation,
                   "process: each solve in a worker process (a crash ends the worker, not the "
                   "server); thread: in the server (faster, a crash ends the server)")
      ->capture_default_str()
      ->check(CLI::IsMember({"process", "thread"}));
  serve->add_flag("--quiet", sv.quiet, "no log lines");

  RequestArgs rq;
  auto* request = app.add_subcommand("request", "send a request to a server over DDS");
  request->add_option("REQUEST", rq.request, "request file (YAML)")
      ->required()
      ->check(CLI::ExistingFile);
  request->add_option("--domain", rq.domain, "DDS domain id")
      ->capture_default_str()
      ->check(CLI::Range(0, 232));
  request->add_option("--secure", rq.secure, kSecureHelp)->check(CLI::ExistingDirectory);
  add_network_options(request, rq.net);
  request->add_option("-o,--output", rq.output, "write the trajectory as CSV (as solve -o)");
  request->add_option("--trajectory-id", rq.trajectory_id, "key on the trajectory topic");
  request->add_option("--timeout", rq.timeout, "give up after [s] (the request is cancelled)")
      ->capture_default_str()
      ->check(positive_number());
  request->add_flag("--json", rq.json, "print the summary as JSON");
  request->add_flag("--quiet", rq.quiet, "no progress display");

  BatchArgs ba;
  auto* batch = app.add_subcommand("batch", "precompute a list or grid of requests into a store");
  batch->add_option("JOBS", ba.jobs, "jobs file (YAML, docs/service.md)")
      ->required()
      ->check(CLI::ExistingFile);
  batch->add_option("--store", ba.store, "SQLite trajectory store")->required();
  batch->add_option("--domain", ba.domain, "DDS domain id")
      ->capture_default_str()
      ->check(CLI::Range(0, 232));
  add_network_options(batch, ba.net);
  batch
      ->add_option("--servers", ba.servers,
                   "wait until this many servers are reachable before the first request (servers "
                   "found later take work too)")
      ->capture_default_str()
      ->check(CLI::Range(1, 10000));
  batch->add_option("--secure", ba.secure, kSecureHelp)->check(CLI::ExistingDirectory);
  batch->add_option("--timeout", ba.timeout, "give up after [s] (a rerun resumes)")
      ->capture_default_str()
      ->check(positive_number());
  batch->add_flag("--json", ba.json, "print the result as JSON");

  ExportArgs ea;
  auto* exp = app.add_subcommand("export", "export a stored trajectory (csv, hdf5, mat)");
  exp->add_option("STORE", ea.store, "SQLite trajectory store")->required();
  exp->add_option("--id", ea.id, "trajectory id or request hash");
  exp->add_option("--format", ea.format, "csv | hdf5 | mat")
      ->capture_default_str()
      ->check(CLI::IsMember({"csv", "hdf5", "mat"}));
  exp->add_option("-o,--output", ea.output, "output file (default: ID.csv/.h5/.mat)");
  exp->add_flag("--list", ea.list, "list the stored trajectories");

  // A first word that is no command (CLI11 would say only "A subcommand is required").
  if (argc >= 2 && argv[1][0] != '-') {
    bool known = false;
    std::string names;
    for (const CLI::App* c : app.get_subcommands([](const CLI::App*) { return true; })) {
      known |= c->get_name() == argv[1];
      names += (names.empty() ? "" : ", ") + c->get_name();
    }
    if (!known) {
      std::cerr << "error: unknown command '" << argv[1] << "' (commands: " << names << ")\n"
                << "hint: run 'flexinv --help' or 'flexinv <command> --help'\n";
      return 2;
    }
  }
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
  limits.memory_bytes = budget_gib * 1024.0 * 1024 * 1024;
  limits.max_csv_bytes = std::min(limits.max_csv_bytes, limits.memory_bytes / 4);
  flexinv::set_resource_limits(limits);
  if (*modes) return run_modes(ma);
  if (*meth) return run_methods(methods_json);
  if (*sim) return run_simulate(sa);
  if (*serve) return run_serve(sv);
  if (*request) return run_request(rq);
  if (*batch) return run_batch(ba);
  if (*exp) return run_export(ea);
  if (*cmp) return run_compare(ca);
  if (*val) return run_validate(va);
  if (*dia) return run_diagnose(da);
  if (*est) return run_estimate(es);
  return run_solve(so);
}

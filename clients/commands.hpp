// The `flexinv` subcommands. Each returns the process exit code:
//   0 success, 1 the computation failed or the request is infeasible (message on stderr),
//   2 bad usage or bad input (message names the file, field and value).
#pragma once

#include <functional>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "service/network.hpp"
#include "solvers/estimation/estimate.hpp"
#include "solvers/inversion/result.hpp"

namespace flexinv::cli {

struct ModesArgs {
  std::string model;
  bool json = false;
  double accuracy = 0.05;         ///< requested quasi-static modal truncation accuracy (relative)
  std::vector<std::string> hold;  ///< coordinates held (removed from the linearisation)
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
  bool verbose = false;  ///< the solver's own log (Ipopt's iterations) on stderr
};

struct CompareArgs {
  std::string request, methods = "rigid,dae", plant, csv;
  double settle = 1.0;
  bool json = false;
};

struct DiagnoseArgs {
  std::string model, data, report, apply;
  bool json = false, quiet = false;
  int window = 31;   ///< Savitzky–Golay window of the driven coordinates [samples]
  double block = 0;  ///< diagnose: fit/score block length [s], 0 = automatic
  double min_explained = 0.3;
  int folds = 5;
  int threads = 0;  ///< diagnose: threads screening the candidates, 0 = one per core
  double t_from = -1e300, t_to = 1e300;  ///< the part of the recording used [s]
};

struct EstimateArgs {
  std::string model, data, output, method = "ekf", report;
  std::vector<std::string> use, sigma, initial, initial_sigma;  ///< all but use: name=value
  double process_noise = -1, model_error = 0.01, decay_rate = 20, burn_in = 1.0;
  int substeps = 0;
  double t_from = -1e300, t_to = 1e300;
  bool json = false, quiet = false;
};

struct ServeArgs {
  int domain = 0, workers = 1, queue = 64;
  std::string store, secure, id;
  service::Network net;
  double time_limit = 600;
  std::vector<std::string> models;     ///< NAME=FILE
  std::vector<std::string> data_dirs;  ///< directories a request may name files under
  std::string isolation = "process";   ///< process | thread
  bool quiet = false;
};
struct RequestArgs {
  std::string request, output, secure, trajectory_id;
  service::Network net;
  int domain = 0;
  double timeout = 600;
  bool json = false, quiet = false;
};
struct BatchArgs {
  std::string jobs, store, secure;
  service::Network net;
  int domain = 0;
  int servers = 1;  ///< reachable servers to wait for before the first request
  double timeout = 3600;
  bool json = false;
};
struct ExportArgs {
  std::string store, id, format = "csv", output;
  bool list = false;
};

/// Runs a command body, turning the library's exceptions into messages and exit codes.
int guarded(const std::function<int()>& body);
void print_summary(const Summary& s, const std::vector<std::string>& inputs);
/// InputError if two of the command's files, (option, path) with "" for one not given, are the
/// same file: an output would be written over an input or over another output.
void check_distinct_files(const std::vector<std::pair<std::string, std::string>>& files);

int run_modes(const ModesArgs& a);
int run_serve(const ServeArgs& a);
int run_request(const RequestArgs& a);
int run_batch(const BatchArgs& a);
int run_export(const ExportArgs& a);
int run_simulate(const SimulateArgs& a);
int run_solve(const SolveArgs& a);
int run_methods(bool json);
int run_compare(const CompareArgs& a);
int run_validate(const DiagnoseArgs& a);
int run_diagnose(const DiagnoseArgs& a);
int run_estimate(const EstimateArgs& a);

/// The summary of an estimate (estimate_command.cpp): method, noise, consistency, design.
nlohmann::json estimate_summary_json(const Model& model, const EstimateResult& r);
/// The HTML report of `estimate` (diagnose_command.cpp, with the other reports): per sensor the
/// measured signal where the file has it, the estimate with ±3σ (EKF), and the model driven open
/// loop by the recorded inputs.
void write_estimate_report(const std::string& path, const std::string& model_file,
                           const std::string& data_file, const Model& model,
                           const Measurement& data, const EstimateResult& r);

}  // namespace flexinv::cli

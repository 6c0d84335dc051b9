#include "solvers/inversion/summary_json.hpp"

namespace flexinv {

nlohmann::json summary_to_json(const Summary& s) {
  using nlohmann::json;
  json j;
  j["method"] = s.method;
  j["status"] = s.status();
  j["termination"] = termination_name(s.termination);
  j["message"] = s.message;
  j["outputs"] = s.outputs;
  j["grid"] = {{"t_start", s.t_start},
               {"t_end", s.t_end},
               {"sample_rate_hz", s.sample_rate_hz},
               {"samples", s.samples}};
  j["timings"] = {{"solve_s", s.solve_time_s}, {"replay_s", s.replay_time_s}};
  j["residual_max"] = s.residual_max;
  j["path_error_max"] = s.path_error_max;
  j["replay_error_max"] = s.replay_error_max < 0 ? json(nullptr) : json(s.replay_error_max);
  j["peak_inputs"] = s.peak_inputs;
  j["rms_inputs"] = s.rms_inputs;
  for (const auto& [k, v] : s.extra) j["extra"][k] = v;
  return j;
}

}  // namespace flexinv

namespace flexinv {

Summary summary_from_json(const nlohmann::json& j) {
  Summary s;
  s.method = j.value("method", "");
  // Summaries stored before terminations existed have only the status.
  s.termination = j.contains("termination")
                      ? termination_from_name(j.value("termination", ""))
                      : (j.value("status", "failed") == "ok" ? Termination::converged
                                                             : Termination::not_solved);
  s.message = j.value("message", "");
  s.outputs = j.value("outputs", std::vector<std::string>{});
  if (j.contains("grid")) {
    const auto& g = j["grid"];
    s.t_start = g.value("t_start", 0.0);
    s.t_end = g.value("t_end", 0.0);
    s.sample_rate_hz = g.value("sample_rate_hz", 0.0);
    s.samples = g.value("samples", 0L);
  }
  if (j.contains("timings")) {
    s.solve_time_s = j["timings"].value("solve_s", 0.0);
    s.replay_time_s = j["timings"].value("replay_s", 0.0);
  }
  s.residual_max = j.value("residual_max", 0.0);
  s.path_error_max = j.value("path_error_max", 0.0);
  s.replay_error_max = j.contains("replay_error_max") && j["replay_error_max"].is_number()
                           ? j["replay_error_max"].get<double>()
                           : -1.0;
  s.peak_inputs = j.value("peak_inputs", std::vector<double>{});
  s.rms_inputs = j.value("rms_inputs", std::vector<double>{});
  if (j.contains("extra"))
    for (auto it = j["extra"].begin(); it != j["extra"].end(); ++it)
      if (it.value().is_number()) s.extra[it.key()] = it.value();  // (non-finite numbers: null)
  return s;
}

}  // namespace flexinv

#include "solvers/inversion/summary_json.hpp"

#include <limits>
#include <vector>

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

namespace {
// A number of the summary: non-finite values were written as null (JSON has no NaN) and come
// back as NaN; anything else that is not a number is `otherwise`.
double number(const nlohmann::json& j, const char* key, double otherwise) {
  if (!j.contains(key)) return otherwise;
  const auto& v = j[key];
  return v.is_number() ? v.get<double>()
         : v.is_null() ? std::numeric_limits<double>::quiet_NaN()
                       : otherwise;
}
std::vector<double> numbers(const nlohmann::json& j, const char* key) {
  std::vector<double> out;
  if (!j.contains(key) || !j[key].is_array()) return out;
  for (const auto& v : j[key])
    out.push_back(v.is_number() ? v.get<double>() : std::numeric_limits<double>::quiet_NaN());
  return out;
}
}  // namespace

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
    s.t_start = number(g, "t_start", 0.0);
    s.t_end = number(g, "t_end", 0.0);
    s.sample_rate_hz = number(g, "sample_rate_hz", 0.0);
    s.samples = g.value("samples", 0L);
  }
  if (j.contains("timings")) {
    s.solve_time_s = number(j["timings"], "solve_s", 0.0);
    s.replay_time_s = number(j["timings"], "replay_s", 0.0);
  }
  s.residual_max = number(j, "residual_max", 0.0);
  s.path_error_max = number(j, "path_error_max", 0.0);
  s.replay_error_max = j.contains("replay_error_max") && j["replay_error_max"].is_number()
                           ? j["replay_error_max"].get<double>()
                           : -1.0;
  s.peak_inputs = numbers(j, "peak_inputs");
  s.rms_inputs = numbers(j, "rms_inputs");
  if (j.contains("extra"))
    for (auto it = j["extra"].begin(); it != j["extra"].end(); ++it)
      if (it.value().is_number()) s.extra[it.key()] = it.value();  // (non-finite numbers: null)
  return s;
}

}  // namespace flexinv

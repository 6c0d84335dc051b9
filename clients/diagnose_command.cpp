// `flexinv validate` and `flexinv diagnose`: model vs measurement, the missing effect, the report.
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <nlohmann/json.hpp>

#include "clients/commands.hpp"
#include "problems/errors.hpp"
#include "problems/model_io.hpp"
#include "problems/yaml_field.hpp"
#include "report_assets.hpp"
#include "solvers/identification/diagnose.hpp"

namespace flexinv::cli {

using nlohmann::json;

namespace {

json finite(double x) { return std::isfinite(x) ? json(x) : json(nullptr); }

json modes_json(const std::vector<Peak>& peaks) {
  json a = json::array();
  for (const Peak& p : peaks) a.push_back({{"f_hz", finite(p.f_hz)}, {"zeta", finite(p.zeta)}});
  return a;
}

json validation_json(const Validation& v) {
  json nr = json::object(), chans = json::array();
  for (const auto& c : v.channels) {
    nr[c.name] = finite(c.error.nrmse);
    chans.push_back({{"name", c.name},
                     {"unit", c.unit},
                     {"kind", c.kind},
                     {"nrmse", finite(c.error.nrmse)},
                     {"max_error", finite(c.error.max_error)},
                     {"t_max_error", c.error.t_max_error},
                     {"measured_modes", modes_json(c.measured_modes)},
                     {"model_modes", modes_json(c.model_modes)}});
  }
  return {{"score", finite(v.score)},
          {"nrmse", nr},
          {"channels", chans},
          {"window", {v.t_from, v.t_to}},
          {"model_modes_held", modes_json(v.held_modes)},
          {"driving_sensors", v.comparison.driving_sensors}};
}

json pairs_json(const std::vector<std::pair<std::string, double>>& p) {
  json o = json::object();
  for (const auto& [k, x] : p) o[k] = finite(x);
  return o;
}

json split_json(const Diagnosis& d) {
  json f = json::array(), s = json::array();
  for (const auto& [a, b] : d.fit_blocks) f.push_back({a, b});
  for (const auto& [a, b] : d.score_blocks) s.push_back({a, b});
  return {{"fit_blocks", f}, {"score_blocks", s}};
}

json finding_json(const Finding& f) {
  json j = {{"effect", f.effect},
            {"parameters", pairs_json(f.parameters)},
            {"uncertainty", pairs_json(f.uncertainty)},
            {"fixed", f.fixed},
            {"score_fit", finite(f.score_fit)},
            {"score_after", finite(f.score_after)},
            {"improvement", finite(f.improvement)},
            {"ranked", finite(f.ranked)},
            {"evaluations", f.evaluations},
            {"evidence", f.evidence}};
  if (!f.target.empty()) j[f.effect == "sensor_offset" ? "sensor" : "input"] = f.target;
  return j;
}

// Every k-th sample so that a series has at most `limit` points (the report stays small).
std::vector<double> thin(const Vec& x, Eigen::Index step) {
  std::vector<double> out;
  for (Eigen::Index i = 0; i < x.size(); i += step) out.push_back(std::isfinite(x(i)) ? x(i) : 0.0);
  return out;
}

// What a diagnosis found, as both the report and --json give it.
json diagnosis_json(const Diagnosis& d) {
  json fs = json::array();
  for (const auto& f : d.findings) fs.push_back(finding_json(f));
  return {{"split", split_json(d)},
          {"findings", fs},
          {"verdict", d.verdict},
          {"verdict_reason", d.verdict_reason}};
}

json report_json(const std::string& command, const std::string& model_name,
                 const std::string& model_file, const std::string& data_file,
                 const Measurement& data, const Validation& v, const Diagnosis* d) {
  const DataComparison& c = v.comparison;
  const Eigen::Index step = std::max<Eigen::Index>(1, (c.t.size() + 3999) / 4000);
  json series = {{"t", thin(c.t, step)},
                 {"measured", json::object()},
                 {"model", json::object()},
                 {"after", json::object()}};
  const double rate = data.rate_hz();
  const int seg = welch_segment(c.t.size(), rate);
  json spectra = {{"measured", json::object()},
                  {"residual", json::object()},
                  {"peaks", json::object()},
                  {"model_modes_hz", json::array()}};
  for (const Peak& p : v.held_modes) spectra["model_modes_hz"].push_back(p.f_hz);
  std::vector<double> f;
  for (const Channel& ch : c.channels) {
    series["measured"][ch.name] = thin(ch.measured, step);
    series["model"][ch.name] = thin(ch.model, step);
    Spectrum sm = welch(ch.measured, rate, seg);
    Spectrum sr = welch(Vec(ch.measured - ch.model), rate, seg);
    if (f.empty()) f.assign(sm.f.data(), sm.f.data() + sm.f.size());
    spectra["measured"][ch.name] =
        std::vector<double>(sm.amplitude.data(), sm.amplitude.data() + sm.amplitude.size());
    spectra["residual"][ch.name] =
        std::vector<double>(sr.amplitude.data(), sr.amplitude.data() + sr.amplitude.size());
    json pk = json::array();
    for (const Peak& p : residual_peaks(Vec(ch.measured - ch.model), rate))  // as the diagnosis
      pk.push_back({{"f_hz", p.f_hz}, {"amplitude", p.amplitude}});
    spectra["peaks"][ch.name] = pk;
  }
  spectra["f"] = f;
  json sensors = json::array();
  for (const auto& ch : v.channels)
    sensors.push_back({{"name", ch.name},
                       {"unit", ch.unit},
                       {"kind", ch.kind},
                       {"nrmse", finite(ch.error.nrmse)},
                       {"max_error", finite(ch.error.max_error)},
                       {"t_max_error", ch.error.t_max_error},
                       {"measured_modes", modes_json(ch.measured_modes)},
                       {"model_modes", modes_json(ch.model_modes)}});
  json nr = json::object();
  for (const auto& ch : v.channels) nr[ch.name] = finite(ch.error.nrmse);
  json r = {{"title", "flexinv " + command + " — " + model_file + " vs " + data_file},
            {"command", command},
            {"model", {{"name", model_name}, {"file", model_file}}},
            {"data", {{"file", data_file}, {"rows", data.t.size()}, {"rate_hz", rate}}},
            {"approach", c.approach},
            {"baseline", {{"score", finite(v.score)}, {"nrmse", nr}}},
            {"sensors", sensors},
            {"series", series},
            {"spectra", spectra}};
  if (d) {
    r.update(diagnosis_json(*d));
    for (const auto& [name, cmp] : d->after) {
      json a = json::object();
      for (const Channel& ch : cmp.channels) a[ch.name] = thin(ch.model, step);
      r["series"]["after"][name] = a;
    }
  }
  return r;
}

void write_report(const std::string& path, const json& data) {
  std::string page{report::kTemplate};
  auto put = [&](std::string_view marker, std::string_view value) {
    const size_t i = page.find(marker);
    if (i == std::string::npos)
      throw std::runtime_error("report template lacks " + std::string(marker));
    page.replace(i, marker.size(), value);
  };
  put("/*FLEXINV_UPLOT_CSS*/", report::kUplotCss);
  put("/*FLEXINV_UPLOT_JS*/", report::kUplotJs);
  std::string js = data.dump(-1, ' ', false, json::error_handler_t::replace);
  for (size_t i = 0; (i = js.find("</", i)) != std::string::npos; i += 3) js.replace(i, 2, "<\\/");
  put("/*FLEXINV_REPORT_DATA*/", js);
  std::ofstream out(path, std::ios::binary);
  if (!out) throw InputError(path + ": cannot write the report");
  out << page;
  if (!out) throw InputError(path + ": write failed");
}

std::string mode_list(const std::vector<Peak>& peaks) {
  std::string s;
  char b[64];
  for (size_t i = 0; i < peaks.size() && i < 3; ++i) {
    std::snprintf(b, sizeof b, "%s%.2f Hz (ζ %.3f)", i ? ", " : "", peaks[i].f_hz, peaks[i].zeta);
    s += b;
  }
  return s.empty() ? "-" : s;
}

void print_validation(const Validation& v, const std::string& scored) {
  std::printf("%-16s %-7s %10s %12s %9s  %s\n", "channel", "kind", "nrmse", "max error", "at [s]",
              "measured modes | model modes");
  for (const auto& c : v.channels)
    std::printf("%-16s %-7s %10.4f %12.4g %9.3f  %s | %s\n", c.name.c_str(),
                c.kind == "sensor" ? "sensor" : "torque", c.error.nrmse, c.error.max_error,
                c.error.t_max_error, mode_list(c.measured_modes).c_str(),
                mode_list(c.model_modes).c_str());
  std::printf("score (mean NRMSE on %s): %.4f\n", scored.c_str(), v.score);
}

ValidateOptions validate_options(const DiagnoseArgs& a) {
  ValidateOptions o;
  if (a.window < 5 || a.window % 2 == 0)
    throw InputError("--window " + std::to_string(a.window) +
                     ": expected an odd number of samples >= 5");
  o.smoothing_window = a.window;
  o.t_from = a.t_from;
  o.t_to = a.t_to;
  return o;
}

}  // namespace

int run_validate(const DiagnoseArgs& a) {
  return guarded([&] {
    auto model = load_model_file(a.model);
    Measurement data = load_measurement(a.data, *model);
    ValidateOptions o = validate_options(a);
    Validation v = validate(*model, data, o);
    if (!a.report.empty())
      write_report(a.report,
                   report_json("validate", model->name(), a.model, a.data, data, v, nullptr));
    if (a.json) {
      json j = validation_json(v);
      j["model"] = a.model;
      j["data"] = a.data;
      j["approach"] = v.comparison.approach;
      std::cout << j.dump(2) << "\n";
    } else {
      std::printf("validate: %s vs %s (%ld samples at %.4g Hz)\n", a.model.c_str(), a.data.c_str(),
                  static_cast<long>(data.t.size()), data.rate_hz());
      char w[64];
      std::snprintf(w, sizeof w, "%.4g..%.4g s", v.t_from, v.t_to);
      print_validation(v, w);
      std::printf("approach: %s\n", v.comparison.approach.c_str());
      if (!a.report.empty()) std::printf("report: %s\n", a.report.c_str());
    }
    return 0;
  });
}

int run_diagnose(const DiagnoseArgs& a) {
  return guarded([&] {
    const std::string text = read_text_file(a.model);
    auto model = load_model_text(text, a.model);
    Measurement data = load_measurement(a.data, *model);
    DiagnoseOptions o;
    o.validate = validate_options(a);
    o.block = a.block;
    o.min_improvement = a.min_improvement;
    if (!a.quiet)
      o.progress = [](const std::string& s) { std::fprintf(stderr, "%s\n", s.c_str()); };
    Diagnosis d = diagnose(text, a.model, data, o);
    if (!a.report.empty())
      write_report(a.report,
                   report_json("diagnose", model->name(), a.model, a.data, data, d.baseline, &d));
    std::string applied;
    if (!a.apply.empty()) {
      if (d.verdict == "none") {
        applied = "verdict none: nothing to apply, " + a.apply + " not written";
      } else {
        std::ofstream out(a.apply);
        if (!out) throw InputError(a.apply + ": cannot write");
        out << "# " << a.model << " with " << d.verdict << " added by flexinv diagnose\n"
            << d.findings.front().model_yaml;
        applied = "wrote " + a.apply + " (" + d.verdict + " added)";
      }
    }
    if (a.json) {
      const json baseline = validation_json(d.baseline);
      json j = diagnosis_json(d);
      j["baseline"] = {{"score", finite(d.baseline.score)}, {"nrmse", baseline["nrmse"]}};
      j["approach"] = d.baseline.comparison.approach;
      j["baseline_detail"] = baseline;
      if (!applied.empty()) j["applied"] = applied;
      std::cout << j.dump(2) << "\n";
    } else {
      std::printf("diagnose: %s vs %s; fitted on %zu blocks of %.3g s, scored on the %zu between\n",
                  a.model.c_str(), a.data.c_str(), d.fit_blocks.size(),
                  d.fit_blocks.front().second - d.fit_blocks.front().first, d.score_blocks.size());
      print_validation(d.baseline, "the score blocks");
      std::printf("\n%-4s %-32s %10s %12s  %s\n", "rank", "effect", "score", "improvement",
                  "parameters");
      int k = 0;
      for (const auto& f : d.findings) {
        std::string ps;
        char b[96];
        for (size_t i = 0; i < f.parameters.size(); ++i) {
          std::snprintf(b, sizeof b, "%s%s=%.4g", i ? " " : "", f.parameters[i].first.c_str(),
                        f.parameters[i].second);
          ps += b;
        }
        const std::string name = f.target.empty() ? f.effect : f.effect + " (" + f.target + ")";
        std::printf("%-4d %-32s %10.4f %11.1f%%  %s\n", ++k, name.c_str(), f.score_after,
                    100 * f.improvement, ps.c_str());
      }
      std::printf("\nverdict: %s\n  %s\n", d.verdict.c_str(), d.verdict_reason.c_str());
      if (!applied.empty()) std::printf("%s\n", applied.c_str());
      if (!a.report.empty()) std::printf("report: %s\n", a.report.c_str());
    }
    return 0;
  });
}

}  // namespace flexinv::cli

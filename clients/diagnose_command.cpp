// `flexinv validate` and `flexinv diagnose`: model vs measurement, the missing effect, the report.
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <nlohmann/json.hpp>
#include <set>

#include "clients/commands.hpp"
#include "problems/errors.hpp"
#include "problems/model_io.hpp"
#include "problems/text.hpp"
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
  json b = json::array();
  for (const Block& x : d.blocks) b.push_back({x.from, x.to, x.fold});
  return {{"folds", d.folds}, {"blocks", b}};
}

json channel_evidence_json(const ChannelEvidence& e) {
  return {{"channel", e.channel},
          {"unit", e.unit},
          {"rms_floor", finite(std::sqrt(e.floor))},
          {"rms_before", finite(std::sqrt(e.before))},
          {"rms_after", finite(std::sqrt(std::max(e.after, 0.0)))},
          {"explained", finite(e.explained)},
          {"folds_better", e.folds_better},
          {"evidence", e.evidence},
          {"harmed", e.harmed}};
}

json finding_json(const Finding& f) {
  json j = {{"effect", f.effect},
            {"label", finding_label(f)},
            {"parameters", pairs_json(f.parameters)},
            {"uncertainty", pairs_json(f.uncertainty)},
            {"fixed", f.fixed},
            {"score_fit", finite(f.score_fit)},
            {"score_after", finite(f.score_after)},
            {"improvement", finite(f.improvement)},
            {"explained", finite(f.explained)},
            {"ranked", finite(f.ranked)},
            {"cross_validated", f.cross_validated},
            {"fold_explained", f.fold_explained},
            {"channels", json::array()},
            {"flags", f.flags},
            {"refitted", pairs_json(f.refitted)},
            {"evaluations", f.evaluations},
            {"evidence", f.evidence}};
  for (const ChannelEvidence& e : f.channels) j["channels"].push_back(channel_evidence_json(e));
  if (!f.target.empty()) j[f.effect.rfind("sensor_", 0) == 0 ? "sensor" : "input"] = f.target;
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
  json floor = json::object();
  for (size_t i = 0; i < d.noise_floor.size() && i < d.baseline.channels.size(); ++i)
    floor[d.baseline.channels[i].name] = finite(std::sqrt(d.noise_floor[i]));
  return {{"split", split_json(d)},
          {"noise_floor_rms", floor},
          {"findings", fs},
          {"verdict", d.verdict},
          {"evidence_channels", d.evidence_channels},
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
    // From the first bin above 0 Hz: the report's frequency axis is logarithmic.
    auto from1 = [](const Vec& x) {
      return std::vector<double>(x.data() + 1, x.data() + x.size());
    };
    if (f.empty()) f = from1(sm.f);
    spectra["measured"][ch.name] = from1(sm.amplitude);
    spectra["residual"][ch.name] = from1(sr.amplitude);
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

// `data`: the part of the recording used (a window beyond it would be cut to it silently).
ValidateOptions validate_options(const DiagnoseArgs& a, const Measurement& data) {
  ValidateOptions o;
  if (a.window < 5 || a.window % 2 == 0)
    throw InputError("--window " + std::to_string(a.window) +
                     ": expected an odd number of samples >= 5");
  if (a.window > data.t.size())
    throw InputError("--window " + std::to_string(a.window) + ": longer than the " +
                     std::to_string(data.t.size()) + " samples of " + a.data +
                     " used: expected an odd number of samples >= 5 and at most that");
  o.smoothing_window = a.window;
  return o;
}

}  // namespace

void write_estimate_report(const std::string& path, const std::string& model_file,
                           const std::string& data_file, const Model& model,
                           const Measurement& data, const EstimateResult& r) {
  // The validation's page (measured vs the model driven as validate drives it), with the
  // estimate of every sensor added, interpolated onto the page's time base.
  json rep;
  try {
    const Validation v = validate(model, data, ValidateOptions{});
    rep = report_json("estimate", model.name(), model_file, data_file, data, v, nullptr);
    rep["approach"] = "Estimated by " + r.method + " from " + join(r.use) +
                      "; the model signals are validate's (" + v.comparison.approach + ")";
  } catch (const InputError& e) {
    const Eigen::Index step = std::max<Eigen::Index>(1, (data.t.size() + 3999) / 4000);
    rep = {{"title", "flexinv estimate — " + model_file + " vs " + data_file},
           {"command", "estimate"},
           {"model", {{"name", model.name()}, {"file", model_file}}},
           {"data", {{"file", data_file}, {"rows", data.t.size()}, {"rate_hz", data.rate_hz()}}},
           {"approach", "Estimated by " + r.method + " from " + join(r.use) +
                            "; no model comparison: " + e.what()},
           {"sensors", json::array()},
           {"series", {{"t", thin(data.t, step)}, {"measured", json::object()}}}};
    for (size_t c = 0; c < data.sensor_index.size(); ++c)
      rep["series"]["measured"][model.sensors()[data.sensor_index[c]].name] =
          thin(data.y.col(static_cast<Eigen::Index>(c)), step);
  }
  const std::vector<double> T = rep["series"]["t"].get<std::vector<double>>();
  auto resample = [&](const Vec& y) {
    std::vector<double> out(T.size());
    for (size_t k = 0; k < T.size(); ++k) {
      const double x = std::clamp((T[k] - r.t(0)) / (r.t(r.t.size() - 1) - r.t(0)), 0.0, 1.0) *
                       double(r.t.size() - 1);
      const Eigen::Index i = std::min<Eigen::Index>(static_cast<Eigen::Index>(x), r.t.size() - 2);
      const double f = x - double(i);
      out[k] = (1 - f) * y(i) + f * y(i + 1);
    }
    return out;
  };
  std::set<std::string> listed;
  for (const json& s : rep["sensors"]) listed.insert(s["name"].get<std::string>());
  for (int i = 0; i < model.ny(); ++i) {
    const Sensor& s = model.sensors()[i];
    if (!listed.count(s.name))
      rep["sensors"].push_back({{"name", s.name}, {"unit", s.unit}, {"kind", "estimated"}});
    rep["series"]["estimated"][s.name] = resample(r.y.col(i));
    if (r.method == "ekf") rep["series"]["estimated_sigma"][s.name] = resample(r.sigma_y.col(i));
  }
  rep["estimate"] = estimate_summary_json(model, r);
  write_report(path, rep);
}

int run_validate(const DiagnoseArgs& a) {
  return guarded([&] {
    check_distinct_files({{"--model", a.model}, {"--data", a.data}, {"--report", a.report}});
    auto model = load_model_file(a.model);
    const Measurement data = time_window(load_measurement(a.data, *model), a.t_from, a.t_to);
    ValidateOptions o = validate_options(a, data);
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
    check_distinct_files(
        {{"--model", a.model}, {"--data", a.data}, {"--report", a.report}, {"--apply", a.apply}});
    const std::string text = read_text_file(a.model);
    auto model = load_model_text(text, a.model);
    const Measurement data = time_window(load_measurement(a.data, *model), a.t_from, a.t_to);
    DiagnoseOptions o;
    o.validate = validate_options(a, data);
    o.block = a.block;
    o.folds = a.folds;
    o.threads = a.threads;
    o.min_explained = a.min_explained;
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
      std::printf("diagnose: %s vs %s; %zu blocks of %.3g s in %d folds, each held out once\n",
                  a.model.c_str(), a.data.c_str(), d.blocks.size(),
                  d.blocks.empty() ? 0.0 : d.blocks.front().to - d.blocks.front().from, d.folds);
      print_validation(d.baseline, "the whole record");
      std::printf("noise floor (RMS):");
      for (size_t i = 0; i < d.noise_floor.size(); ++i)
        std::printf(" %s %.3g", d.baseline.channels[i].name.c_str(), std::sqrt(d.noise_floor[i]));
      std::printf("\n\n%-4s %-32s %10s %10s %4s  %s\n", "rank", "effect", "score", "explained",
                  "cv", "parameters");
      int k = 0;
      for (const auto& f : d.findings) {
        std::string ps;
        char b[96];
        for (size_t i = 0; i < f.parameters.size(); ++i) {
          std::snprintf(b, sizeof b, "%s%s=%.4g", i ? " " : "", f.parameters[i].first.c_str(),
                        f.parameters[i].second);
          ps += b;
        }
        const std::string name = finding_label(f);
        std::string where;  // the channel it explains most of
        const ChannelEvidence* top = nullptr;
        for (const ChannelEvidence& e : f.channels)
          if (e.explained > 0 && (!top || e.explained > top->explained)) top = &e;
        if (top) where = " [" + top->channel + "]";
        std::printf("%-4d %-32s %10.4f %9.1f%% %4s  %s%s\n", ++k, name.c_str(), f.score_after,
                    100 * f.explained, f.cross_validated ? "yes" : "-", ps.c_str(), where.c_str());
        for (const std::string& fl : f.flags) std::printf("       ! %s\n", fl.c_str());
        for (const auto& [name, value] : f.refitted)
          std::printf("       refitted with it: %s = %.4g\n", name.c_str(), value);
      }
      std::printf("\nverdict: %s\n  %s\n", d.verdict.c_str(), d.verdict_reason.c_str());
      if (!applied.empty()) std::printf("%s\n", applied.c_str());
      if (!a.report.empty()) std::printf("report: %s\n", a.report.c_str());
    }
    return 0;
  });
}

}  // namespace flexinv::cli

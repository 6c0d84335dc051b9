// `flexinv compare`: every method on one request, each input played into the plant.
#include <cstdio>
#include <iostream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "clients/commands.hpp"
#include "problems/errors.hpp"
#include "problems/model_io.hpp"
#include "problems/request.hpp"
#include "problems/signal.hpp"
#include "problems/yaml_field.hpp"
#include "solvers/inversion/compare.hpp"
#include "solvers/inversion/invert.hpp"
#include "solvers/inversion/summary_json.hpp"

namespace flexinv::cli {

using nlohmann::json;

namespace {

std::vector<std::string> split_methods(const std::string& s) {
  std::vector<std::string> out;
  std::stringstream ss(s);
  std::string item;
  while (std::getline(ss, item, ','))
    if (!item.empty()) out.push_back(item);
  return out;
}

std::string list_text(const std::vector<double>& v) {
  std::string s;
  char buf[32];
  for (size_t i = 0; i < v.size(); ++i) {
    std::snprintf(buf, sizeof buf, "%s%.4g", i ? ", " : "", v[i]);
    s += buf;
  }
  return s;
}

// One wide CSV on the comparison grid: t, the path, then per method the input it played (its
// first value held before its grid, the last after), the plant's outputs, the error norm and the
// plant's elastic energy (failed methods are left out).
void write_comparison_csv(const std::string& file, const Comparison& c) {
  std::vector<std::string> cols{"t"};
  for (const auto& o : c.outputs) cols.push_back(o + "_d");
  for (const auto& m : c.methods) {
    if (!m.ok) continue;
    for (const auto& u : c.inputs) cols.push_back(m.method + "_" + u);
    for (const auto& o : c.outputs) cols.push_back(m.method + "_" + o);
    cols.push_back(m.method + "_error");
    cols.push_back(m.method + "_elastic_energy");
  }
  const Eigen::Index N = c.t.size();
  Mat D(N, static_cast<Eigen::Index>(cols.size()));
  Eigen::Index col = 0;
  D.col(col++) = c.t;
  for (Eigen::Index i = 0; i < c.yd.cols(); ++i) D.col(col++) = c.yd.col(i);
  for (const auto& m : c.methods) {
    if (!m.ok) continue;
    for (Eigen::Index i = 0; i < static_cast<Eigen::Index>(c.inputs.size()); ++i)
      D.col(col++) = m.input.col(i);
    for (Eigen::Index i = 0; i < m.y_plant.cols(); ++i) D.col(col++) = m.y_plant.col(i);
    D.col(col++) = (m.y_plant - c.yd).rowwise().norm();
    D.col(col++) = m.elastic;
  }
  write_csv(file, cols, D);
}

}  // namespace

int run_compare(const CompareArgs& a) {
  return guarded([&] {
    check_distinct_files({{"REQUEST", a.request}, {"--plant", a.plant}, {"--csv", a.csv}});
    Request req = load_request_file(a.request);
    CompareOptions opt;
    opt.methods = split_methods(a.methods);
    opt.settle = a.settle;
    if (!a.plant.empty()) {
      opt.plant = load_model_file(a.plant);
      opt.plant_origin = a.plant;
    }
    Comparison c = compare(req, opt);
    if (!a.csv.empty()) write_comparison_csv(a.csv, c);
    bool all_ok = true;
    for (const auto& m : c.methods) all_ok &= m.ok;
    // With a plant: the same request inverted on the plant's own model, played into the plant
    // (seed 000's story: feedforward from model-1 on the "real robot" model-2, versus from
    // model-2): the reduction in maximum tracking error and in oscillation amplitude per method.
    Comparison own;
    if (opt.plant) {
      RequestParts parts = request_parts(Field::load_file(a.request));
      parts.model_yaml = read_text_file(a.plant);
      parts.model_origin = a.plant;
      const Request req_plant = load_request_parts(parts, a.request);
      CompareOptions o2 = opt;
      own = compare(req_plant, o2);
    }
    auto reduction = [](double from, double to) { return from > 0 ? 1.0 - to / from : 0.0; };
    auto own_of = [&](const std::string& method) -> const MethodComparison* {
      for (const auto& m : own.methods)
        if (m.method == method && m.ok) return &m;
      return nullptr;
    };
    if (a.json) {
      json j;
      j["plant"] = c.plant_name;
      j["outputs"] = c.outputs;
      j["inputs"] = c.inputs;
      j["path_end_s"] = c.path_end;
      j["settle_s"] = a.settle;
      for (const auto& m : c.methods) {
        json r = {{"method", m.method}, {"status", m.ok ? "ok" : "failed"}, {"message", m.message}};
        if (m.ok) {
          r["peak_input"] = m.peak_input;
          r["rms_input"] = m.rms_input;
          r["tracking_error_max"] = m.track_max;
          r["tracking_error_rms"] = m.track_rms;
          r["residual_vibration"] = m.residual_vibration;
          r["elastic_energy_peak"] = m.elastic_peak;
          r["elastic_energy_mean"] = m.elastic_mean;
          r["solve_time_s"] = m.summary.solve_time_s;
          if (const MethodComparison* o = opt.plant ? own_of(m.method) : nullptr)
            r["plant_model_inverse"] = {
                {"tracking_error_max", o->track_max},
                {"residual_vibration", o->residual_vibration},
                {"tracking_error_max_reduction", reduction(m.track_max, o->track_max)},
                {"residual_vibration_reduction",
                 reduction(m.residual_vibration, o->residual_vibration)}};
        }
        j["methods"].push_back(r);
      }
      std::cout << j.dump(2) << "\n";
    } else {
      std::printf("plant %s, outputs", c.plant_name.c_str());
      for (const auto& o : c.outputs) std::printf(" %s", o.c_str());
      std::printf(", path ends at %.6g s, %.6g s settling simulated\n\n", c.path_end, a.settle);
      std::printf("%-8s %-22s %-22s %-11s %-11s %-11s %-11s %-11s\n", "method", "peak |u|", "rms u",
                  "track max", "track rms", "resid. vib", "E_el peak", "E_el mean");
      for (const auto& m : c.methods) {
        if (!m.ok) {
          std::printf("%-8s failed: %s\n", m.method.c_str(), m.message.c_str());
          continue;
        }
        std::printf("%-8s %-22s %-22s %-11.3e %-11.3e %-11.3e %-11.3e %-11.3e\n", m.method.c_str(),
                    list_text(m.peak_input).c_str(), list_text(m.rms_input).c_str(), m.track_max,
                    m.track_rms, m.residual_vibration, m.elastic_peak, m.elastic_mean);
      }
      if (opt.plant) {
        std::printf("\ninverted on the plant's own model (%s) instead, played into the plant:\n",
                    a.plant.c_str());
        std::printf("%-8s %-11s %-11s %-13s %-13s\n", "method", "track max", "resid. vib",
                    "track max -%", "resid. vib -%");
        for (const auto& m : c.methods) {
          const MethodComparison* o = own_of(m.method);
          if (!m.ok || !o) {
            std::printf("%-8s not available (%s)\n", m.method.c_str(),
                        !m.ok ? "failed on the request's model" : "failed on the plant's model");
            continue;
          }
          std::printf("%-8s %-11.3e %-11.3e %-13.1f %-13.1f\n", m.method.c_str(), o->track_max,
                      o->residual_vibration, 100 * reduction(m.track_max, o->track_max),
                      100 * reduction(m.residual_vibration, o->residual_vibration));
        }
      }
    }
    return all_ok ? 0 : 1;
  });
}

}  // namespace flexinv::cli

// `flexinv estimate`: the EKF or the high-gain observer over a recording (docs/estimate.md).
#include <cmath>
#include <cstdio>
#include <iostream>
#include <nlohmann/json.hpp>

#include "clients/commands.hpp"
#include "problems/errors.hpp"
#include "problems/model_io.hpp"
#include "problems/text.hpp"
#include "solvers/estimation/estimate.hpp"

namespace flexinv::cli {

using nlohmann::json;

namespace {

json finite_or_null(double x) { return std::isfinite(x) ? json(x) : json(nullptr); }

}  // namespace

json estimate_summary_json(const Model& model, const EstimateResult& r) {
  json used = json::array();
  for (size_t i = 0; i < r.use.size(); ++i)
    used.push_back({{"sensor", r.use[i]},
                    {"sigma", r.sigma[i]},
                    {"sigma_source", r.sigma_source[i]},
                    {"innovation_rms", r.innovation_rms[i]}});
  json j = {{"model", model.name()},
            {"method", r.method},
            {"samples", r.t.size()},
            {"rate_hz", r.t.size() > 1 ? (r.t.size() - 1) / (r.t(r.t.size() - 1) - r.t(0)) : 0.0},
            {"substeps", r.substeps},
            {"use", used},
            {"process_noise_w", r.process_noise},
            {"process_noise_estimated", r.process_noise_estimated},
            {"process_noise_floor_w", r.process_noise_floor},
            {"process_noise_from_floor", r.process_noise_from_floor},
            {"process_noise_bound", r.process_noise_bound}};
  if (r.method == "ekf") {
    j["mean_nis"] = finite_or_null(r.mean_nis);
    j["held_out"] = r.held_out;
    j["held_out_ratio"] = finite_or_null(r.held_out_ratio);
  }
  if (r.method == "high_gain")
    j["high_gain"] = {{"decay_rate", r.decay_rate},
                      {"error_spectral_radius", r.error_spectral_radius},
                      {"designed_radius", std::exp(-r.decay_rate / double(j["rate_hz"]))},
                      {"lipschitz_margin", finite_or_null(r.lipschitz_margin)}};
  return j;
}

int run_estimate(const EstimateArgs& a) {
  return guarded([&] {
    check_distinct_files(
        {{"--model", a.model}, {"--data", a.data}, {"--output", a.output}, {"--report", a.report}});
    auto model = load_model_file(a.model);
    const Measurement data = time_window(load_measurement(a.data, *model), a.t_from, a.t_to);
    EstimateOptions o;
    o.method = parse_estimator_method(a.method, "--method");
    o.use = a.use;
    for (const std::string& s : a.sigma) o.sigma.push_back(name_value(s, "--sigma"));
    o.process_noise = a.process_noise;
    o.model_error = a.model_error;
    o.decay_rate = a.decay_rate;
    o.substeps = a.substeps;
    o.burn_in = a.burn_in;
    if (!a.quiet && !a.json)
      o.progress = [](const std::string& s) { std::fprintf(stderr, "%s\n", s.c_str()); };
    // --initial and --initial-sigma: name=value for a coordinate (q) or its rate (name_dot)
    auto state_values = [&](const std::vector<std::string>& items, const std::string& option,
                            Vec x) {
      const auto& c = model->coordinates();
      for (const std::string& item : items) {
        const auto [name, value] = name_value(item, option);
        bool found = false;
        for (int i = 0; i < model->nq(); ++i) {
          if (c[i] == name) x[i] = value, found = true;
          if (c[i] + "_dot" == name) x[model->nq() + i] = value, found = true;
        }
        if (!found)
          throw InputError(option + " " + item + ": " + model->name() + " has no coordinate '" +
                           name + "' (its coordinates: " + join(c) + ", and each with _dot)");
      }
      return x;
    };
    if (!a.initial.empty()) {
      Vec x0(2 * model->nq());
      x0 << model->initial_q(), model->initial_v();
      x0 = state_values(a.initial, "--initial", x0);
      o.q0 = x0.head(model->nq());
      o.v0 = x0.tail(model->nq());
    }
    if (!a.initial_sigma.empty()) {
      o.initial_sigma =
          state_values(a.initial_sigma, "--initial-sigma", Vec::Zero(2 * model->nq()));
      if ((o.initial_sigma.array() < 0).any())
        throw InputError("--initial-sigma: a σ must be >= 0");
    }
    const EstimateResult r = estimate(model, data, o);
    if (!a.output.empty()) write_estimate_csv(a.output, *model, r);
    if (!a.report.empty()) write_estimate_report(a.report, a.model, a.data, *model, data, r);
    json j = estimate_summary_json(*model, r);
    if (a.json) {
      j["output"] = a.output;
      std::cout << j.dump(2) << "\n";
      return 0;
    }
    std::printf("estimate: %s on %s, %s, %ld samples at %.4g Hz, %d RK4 steps per sample\n",
                a.model.c_str(), a.data.c_str(), r.method.c_str(), static_cast<long>(r.t.size()),
                data.rate_hz(), r.substeps);
    std::printf("%-16s %12s  %-28s %14s\n", "measured", "sigma", "sigma from", "innovation rms");
    for (size_t i = 0; i < r.use.size(); ++i)
      std::printf("%-16s %12.4g  %-28s %14.4g\n", r.use[i].c_str(), r.sigma[i],
                  r.sigma_source[i].c_str(), r.innovation_rms[i]);
    const char* how =
        !r.process_noise_estimated ? " (given)"
        : r.process_noise_from_floor
            ? " (the floor of --model-error: the data are consistent with less)"
        : r.process_noise_bound == "upper"
            ? " (the search's upper bound: NOT consistent — the model misses something large; "
              "see flexinv diagnose)"
            : " (from consistency; the --model-error floor is lower)";
    std::printf("process noise   %.4g W%s\n", r.process_noise, how);
    if (r.method == "ekf")
      std::printf("mean NIS        %.3f (consistent: <= %zu, the number of used sensors)\n",
                  r.mean_nis, r.use.size());
    if (r.method == "ekf" && !r.held_out.empty())
      std::printf("held out        %s: mean e²/(σ_est² + σ²) %.3f (consistent: <= 1)\n",
                  join(r.held_out).c_str(), r.held_out_ratio);
    if (r.method == "high_gain")
      std::printf(
          "high gain       decay rate %.4g 1/s: error spectral radius %.6f (designed <= %.6f), "
          "Lipschitz margin %.4g 1/s\n",
          r.decay_rate, r.error_spectral_radius, std::exp(-r.decay_rate / data.rate_hz()),
          r.lipschitz_margin);
    if (!a.output.empty()) std::printf("wrote %s\n", a.output.c_str());
    if (!a.report.empty()) std::printf("report: %s\n", a.report.c_str());
    return 0;
  });
}

}  // namespace flexinv::cli

#include "clients/commands.hpp"

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <nlohmann/json.hpp>

#include "problems/effects.hpp"
#include "problems/errors.hpp"
#include "problems/flexible_link.hpp"
#include "problems/limits.hpp"
#include "problems/model_io.hpp"
#include "problems/modes.hpp"
#include "problems/multibody.hpp"
#include "problems/signal.hpp"
#include "problems/text.hpp"
#include "solvers/inversion/invert.hpp"
#include "solvers/inversion/method.hpp"
#include "solvers/inversion/summary_json.hpp"
#include "solvers/simulation/simulate.hpp"

namespace flexinv::cli {

using nlohmann::json;

int guarded(const std::function<int()>& body) {
  try {
    return body();
  } catch (const InputError& e) {
    std::cerr << "error: " << e.what() << "\n";
    return 2;
  } catch (const InfeasibleError& e) {
    std::cerr << "infeasible: " << e.what() << "\n";
    return 1;
  } catch (const std::invalid_argument& e) {  // an option's value (service/network.hpp)
    std::cerr << "error: " << e.what() << "\n";
    return 2;
  } catch (const UnavailableError& e) {
    std::cerr << "unavailable: " << e.what() << "\n";
    return 1;
  } catch (const CancelledError& e) {  // (Ctrl-C: the shell's 128 + SIGINT)
    std::cerr << "cancelled: " << e.what() << "\n";
    return e.timed_out() ? 1 : 130;
  } catch (const std::exception& e) {
    std::cerr << "internal error: " << e.what() << "\n";
    return 1;
  }
}

void check_distinct_files(const std::vector<std::pair<std::string, std::string>>& files) {
  namespace fs = std::filesystem;
  std::vector<fs::path> seen;
  for (size_t i = 0; i < files.size(); ++i) {
    std::error_code ec;
    const fs::path p =
        files[i].second.empty() ? fs::path() : fs::weakly_canonical(files[i].second, ec);
    seen.push_back(ec ? fs::path(files[i].second).lexically_normal() : p);
    for (size_t j = 0; !seen[i].empty() && j < i; ++j)
      if (!seen[j].empty() && seen[j] == seen[i])
        throw InputError(files[i].first + " " + files[i].second + ": the same file as " +
                         files[j].first + " " + files[j].second +
                         " (it would be written over): name another file");
  }
}

void print_summary(const Summary& s, const std::vector<std::string>& inputs) {
  std::printf("method          %s\n", s.method.c_str());
  std::printf("status          %s%s%s\n", s.status(), s.message.empty() ? "" : ": ",
              s.message.c_str());
  std::printf("grid            %.6g .. %.6g s at %.6g Hz (%ld samples)\n", s.t_start, s.t_end,
              s.sample_rate_hz, static_cast<long>(s.samples));
  std::printf("solve time      %.3f ms\n", 1e3 * s.solve_time_s);
  std::printf("residual max    %.3e\n", s.residual_max);
  std::printf("path error max  %.3e\n", s.path_error_max);
  if (s.replay_error_max >= 0)
    std::printf("replay error    %.3e  (%.3f ms)\n", s.replay_error_max, 1e3 * s.replay_time_s);
  for (size_t i = 0; i < s.peak_inputs.size(); ++i)
    std::printf("input %-9s peak %.6g  rms %.6g\n", inputs[i].c_str(), s.peak_inputs[i],
                s.rms_inputs[i]);
}

namespace {

// Smallest mode count whose quasi-static truncation error meets `accuracy` at every sensor.
int modes_needed(const FlexibleLinkParams& base, double accuracy) {
  for (int m = 1; m <= 30; ++m) {
    FlexibleLinkParams p = base;
    p.modes = m;
    p.beam.elements = std::max(base.beam.elements, 4 * m);
    FlexibleLink link(p);
    bool ok = true;
    for (const auto& e : link.truncation()) ok &= e.rel_error <= accuracy;
    if (ok) return m;
  }
  return -1;
}

}  // namespace

int run_modes(const ModesArgs& a) {
  return guarded([&] {
    auto model = load_model_file(a.model);
    std::vector<int> held;
    for (const std::string& h : a.hold) {
      const auto& c = model->coordinates();
      const auto it = std::find(c.begin(), c.end(), h);
      if (it == c.end())
        throw InputError("--hold " + h + ": the model " + model->name() +
                         " has no such coordinate (its coordinates: " + join(c) + ")");
      if (std::count(a.hold.begin(), a.hold.end(), h) > 1)
        throw InputError("--hold " + join(a.hold) + ": " + h + " is listed twice");
      held.push_back(static_cast<int>(it - c.begin()));
    }
    if (!held.empty() && held.size() == model->coordinates().size())
      throw InputError("--hold " + join(a.hold) + ": that is every coordinate of " + model->name() +
                       ": nothing is left to move (hold fewer)");
    auto modes = modal_analysis(*model, model->initial_q(), held);
    for (size_t i = 0; i < modes.size(); ++i) {
      bool finite = std::isfinite(modes[i].freq_hz) && std::isfinite(modes[i].damping_ratio);
      for (int k = 0; k < model->ny(); ++k)  // (NaN for the sensors that are not positions)
        if (model->sensors()[k].level == Level::position)
          finite &= std::isfinite(modes[i].sensor_values[k]);
      if (!finite)
        throw InputError(a.model + ": mode " + std::to_string(i + 1) + " has frequency " +
                         num_text(modes[i].freq_hz) + " Hz, damping " +
                         num_text(modes[i].damping_ratio) +
                         " and non-finite values: the model's parameters are outside what double "
                         "precision can analyse (check their magnitudes and units)");
    }
    json j;
    j["model"] = model->name();
    j["type"] = model->type();
    json jm = json::array();
    for (size_t i = 0; i < modes.size(); ++i) {
      const ModeInfo& m = modes[i];
      json e = {{"mode", i + 1},    {"frequency_hz", m.freq_hz}, {"damping_ratio", m.damping_ratio},
                {"rigid", m.rigid}, {"unstable", m.unstable},    {"overdamped", m.overdamped}};
      if (m.unstable) e["growth_rate"] = m.growth_rate;
      for (int s = 0; s < model->ny(); ++s)
        if (model->sensors()[s].level == Level::position)
          e["sensors"][model->sensors()[s].name] = m.sensor_values[s];
      jm.push_back(e);
    }
    j["modes"] = jm;
    if (!held.empty()) j["held"] = a.hold;
    // A multibody model's beams: the frequencies of each beam's basis problem (the link alone on
    // its joints, with its rigid bodies and a support at each loop joint: seed 000's Table 1).
    json links = json::array();
    if (auto* mb = dynamic_cast<const PlanarMultibody*>(&bare_model(*model)))
      for (size_t b = 0; b < mb->params().bodies.size(); ++b)
        if (mb->params().bodies[b].beam) {
          std::vector<double> f;
          for (Eigen::Index k = 0; k < mb->beam_omega(static_cast<int>(b)).size(); ++k)
            f.push_back(mb->beam_omega(static_cast<int>(b))(k) / (2 * M_PI));
          links.push_back({{"body", mb->params().bodies[b].name}, {"frequencies_hz", f}});
        }
    if (!links.empty()) j["links"] = links;
    std::string warning;
    if (auto* link = dynamic_cast<const FlexibleLink*>(&bare_model(*model))) {
      json tr = json::array();
      bool ok = true;
      double worst = 0;
      for (const auto& e : link->truncation()) {
        tr.push_back({{"sensor", e.sensor},
                      {"full_fe", e.full},
                      {"kept_modes", e.reduced},
                      {"rel_error", e.rel_error}});
        ok &= e.rel_error <= a.accuracy;
        worst = std::max(worst, e.rel_error);
      }
      int need = ok ? link->params().modes : modes_needed(link->params(), a.accuracy);
      j["truncation"] = {{"accuracy", a.accuracy},
                         {"ok", ok},
                         {"modes", link->params().modes},
                         {"modes_needed", need},
                         {"sensors", tr}};
      if (!ok) {
        char buf[256];
        std::snprintf(buf, sizeof buf,
                      "modes: %d is too few for accuracy %g: quasi-static truncation error %.3g; "
                      "%d modes needed",
                      link->params().modes, a.accuracy, worst, need);
        warning = buf;
        j["warning"] = warning;
      }
    }
    if (a.json) {
      std::cout << j.dump(2) << "\n";
    } else {
      std::printf("%s (%s): %d coordinates, %d inputs\n", model->name().c_str(),
                  model->type().c_str(), model->nq(), model->nu());
      std::printf("%4s %12s %10s", "mode", "f [Hz]", "zeta");
      for (const Sensor& s : model->sensors())
        if (s.level == Level::position) std::printf(" %12s", s.name.c_str());
      std::printf("\n");
      for (size_t i = 0; i < modes.size(); ++i) {
        const ModeInfo& m = modes[i];
        std::printf("%4zu %12.5f %10.4f", i + 1, m.freq_hz, m.damping_ratio);
        for (int s = 0; s < model->ny(); ++s)
          if (model->sensors()[s].level == Level::position)
            std::printf(" %12.4e", m.sensor_values[s]);
        if (m.unstable)
          std::printf("  (unstable at this pose: growth rate %.4g 1/s)\n", m.growth_rate);
        else
          std::printf("%s\n", m.rigid ? "  (rigid)" : m.overdamped ? "  (overdamped)" : "");
      }
      if (!held.empty()) std::printf("held: %s\n", join(a.hold).c_str());
      for (const json& l : links) {
        std::printf("link %s alone (its joints, bodies and loop supports) [Hz]:",
                    l["body"].get<std::string>().c_str());
        for (double f : l["frequencies_hz"]) std::printf(" %.4g", f);
        std::printf("\n");
      }
      if (!warning.empty()) std::printf("WARNING: %s\n", warning.c_str());
    }
    return 0;
  });
}

int run_simulate(const SimulateArgs& a) {
  return guarded([&] {
    check_distinct_files({{"MODEL", a.model}, {"--input", a.input}, {"--output", a.output}});
    auto model = load_model_file(a.model);
    Table in = read_csv(a.input);
    const int tc = in.require("t");
    Mat U(in.data.rows(), model->nu());
    for (int i = 0; i < model->nu(); ++i) U.col(i) = in.data.col(in.require(model->inputs()[i]));
    Vec tin = in.data.col(tc);
    U = input_effects(model->effect_list(), *model).apply(tin, U);  // delay, saturation
    SampledSignal sig(tin, U, parse_interpolation(a.interp), a.input);
    Vec tout = tin;
    if (a.rate > 0) {
      const double span = tin[tin.size() - 1] - tin[0];
      const std::string where = "simulate: --rate " + num_text(a.rate) + " Hz over the " +
                                num_text(span) + " s of " + a.input;
      const double count = std::floor(span * a.rate + 1e-9) + 1;
      if (count < 2)
        throw InputError(where + ": gives 1 output sample; at least 2 are needed (raise --rate)");
      const Eigen::Index N = checked_count(count, 2, resource_limits().max_samples,
                                           "output samples", where, "lower --rate");
      check_memory(
          static_cast<double>(N) * 8.0 * 4 * (1 + model->nu() + 2 * model->nq() + model->ny()),
          "the simulated trajectory", where, "lower --rate");
      tout.resize(N);
      for (Eigen::Index k = 0; k < N; ++k) tout[k] = tin[0] + static_cast<double>(k) / a.rate;
    }
    SimulationOptions opt;
    opt.rtol = a.rtol;
    opt.atol = a.rtol * 1e-2;
    opt.stop_at_outputs = a.rate <= 0 && a.interp != "cubic";
    InputFunction u = [&](double t, double* out) { sig.eval(t, out); };
    SimulationResult r = simulate(*model, u, model->initial_q(), model->initial_v(), tout, opt);
    Trajectory tr = Trajectory::for_model(*model, r.t.size());
    tr.t = r.t;
    tr.u = r.u;
    tr.q = r.q;
    tr.v = r.v;
    tr.y = r.y;
    write_csv(a.output, tr.columns(), tr.table());
    if (a.json) {
      json j = {{"status", r.ok ? "ok" : "failed"},
                {"message", r.message},
                {"samples", r.t.size()},
                {"steps", r.steps},
                {"residual_evals", r.residual_evals},
                {"jacobian_evals", r.jacobian_evals},
                {"wall_time_s", r.wall_time_s},
                {"output", a.output}};
      std::cout << j.dump(2) << "\n";
    } else {
      std::printf("simulated %s: %s%ld samples, %ld steps, %.3f ms -> %s\n", model->name().c_str(),
                  r.ok ? "" : "failed after ", static_cast<long>(r.t.size()), r.steps,
                  1e3 * r.wall_time_s, a.output.c_str());
    }
    if (!r.ok) {
      std::cerr << "simulation failed: " << r.message << " (samples up to there were written)\n";
      return 1;
    }
    return 0;
  });
}

int run_solve(const SolveArgs& a) {
  return guarded([&] {
    check_distinct_files({{"REQUEST", a.request}, {"--output", a.output}});
    Request req = load_request_file(a.request);
    SolveControl control;
    if (a.verbose) control.log = [](const std::string& line) { std::cerr << line << "\n"; };
    InversionResult res = invert(req, control);
    // A failed solve has no trajectory (a failed replay keeps its computed trajectory).
    if (!a.output.empty() && res.trajectory.samples() > 0)
      write_csv(a.output, res.trajectory.columns(), res.trajectory.table());
    if (a.json)
      std::cout << summary_to_json(res.summary).dump(2) << "\n";
    else
      print_summary(res.summary, req.model->inputs());
    if (!res.summary.usable()) {
      std::cerr << "error: " << res.summary.message << "\n";
      return 1;
    }
    return 0;
  });
}

namespace {
const char* property_name(EffectProperty p) {
  switch (p) {
    case EffectProperty::nonlinear:
      return "nonlinear";
    case EffectProperty::no_unique_inverse:
      return "no_unique_inverse";
    case EffectProperty::actuator_dynamics:
      return "actuator_dynamics";
    case EffectProperty::integrating_state:
      return "integrating_state";
  }
  return "";
}
}  // namespace

int run_methods(bool as_json) {
  return guarded([&] {
    json all = json::array();
    for (const Method* m : methods()) {
      json opts = json::array(), limits = json::array();
      for (const MethodOption& o : m->options()) {
        if (o.kind == MethodOption::Kind::sensor_bounds) {
          opts.push_back({{"name", o.name},
                          {"kind", "sensor_bounds"},
                          {"default", json::object()},
                          {"doc", o.doc}});
          continue;
        }
        if (o.kind == MethodOption::Kind::choice) {
          opts.push_back({{"name", o.name},
                          {"kind", "choice"},
                          {"default", o.choices.at(0)},
                          {"choices", o.choices},
                          {"doc", o.doc}});
          continue;
        }
        opts.push_back({{"name", o.name},
                        {"kind", o.kind == MethodOption::Kind::boolean   ? "boolean"
                                 : o.kind == MethodOption::Kind::integer ? "integer"
                                                                         : "number"},
                        {"default", o.fallback},
                        {"min", o.min},
                        {"max", o.max},
                        {"doc", o.doc}});
      }
      for (const MethodLimit& l : m->limits()) {
        std::vector<std::string> effects;
        for (const std::string& e : effect_types())
          for (const EffectPropertyReason& r : effect_properties(e))
            if (r.property == l.property) effects.push_back(e);
        limits.push_back({{"property", property_name(l.property)},
                          {"effects", effects},
                          {"why", l.why},
                          {"instead", l.instead}});
      }
      all.push_back({{"name", m->name()},
                     {"description", m->description()},
                     {"options", opts},
                     {"limits", limits}});
    }
    if (as_json) {
      std::cout << all.dump(2) << "\n";
      return 0;
    }
    for (const json& m : all) {
      std::printf("%-8s %s\n", m["name"].get<std::string>().c_str(),
                  m["description"].get<std::string>().c_str());
      for (const json& o : m["options"])
        std::printf("         option %s (default %s): %s\n", o["name"].get<std::string>().c_str(),
                    o["default"].is_number()   ? num_text(o["default"].get<double>()).c_str()
                    : o["default"].is_string() ? o["default"].get<std::string>().c_str()
                                               : "none",
                    o["doc"].get<std::string>().c_str());
      for (const json& l : m["limits"]) {
        std::string effects;
        for (const json& e : l["effects"])
          effects += (effects.empty() ? "" : ", ") + e.get<std::string>();
        std::printf("         refuses %s (%s): %s\n", l["property"].get<std::string>().c_str(),
                    effects.c_str(), l["why"].get<std::string>().c_str());
      }
    }
    return 0;
  });
}

}  // namespace flexinv::cli

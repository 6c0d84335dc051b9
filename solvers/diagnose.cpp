#include "solvers/diagnose.hpp"

#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <limits>
#include <nlopt.hpp>

#include "problems/errors.hpp"
#include "problems/flexible_link.hpp"
#include "problems/model_io.hpp"
#include "problems/text.hpp"
#include "problems/yaml_field.hpp"

namespace flexinv {

namespace {

double mean_nrmse(const DataComparison& c, const std::vector<char>& mask) {
  double s = 0;
  for (const Channel& ch : c.channels) s += channel_error(c.t, ch.measured, ch.model, mask).nrmse;
  return c.channels.empty() ? 0.0 : s / static_cast<double>(c.channels.size());
}

double correlation(const Vec& a, const Vec& b) {
  Vec x = a.array() - a.mean(), y = b.array() - b.mean();
  const double d = x.norm() * y.norm();
  return d > 0 ? x.dot(y) / d : 0.0;
}

/// The entries of x where mask != 0.
Vec masked(const Vec& x, const std::vector<char>& mask) {
  Vec out(x.size());
  Eigen::Index n = 0;
  for (Eigen::Index k = 0; k < x.size(); ++k)
    if (mask[k]) out(n++) = x(k);
  return out.head(n);
}

std::string pct(double x) { return num_text(std::round(1000 * x) / 10) + " %"; }
std::string g3(double x) {
  char b[32];
  std::snprintf(b, sizeof b, "%.3g", x);
  return b;
}

YAML::Node effect_node(const EffectSpec& e) {
  YAML::Node n(YAML::NodeType::Map);
  n.SetStyle(YAML::EmitterStyle::Flow);
  n["type"] = e.type;
  if (!e.input.empty()) n["input"] = e.input;
  if (!e.sensor.empty()) n["sensor"] = e.sensor;
  for (const auto& [k, v] : e.parameters) n[k] = v;
  if (!e.gains.empty()) {
    YAML::Node g(YAML::NodeType::Map);
    for (const auto& [k, v] : e.gains) g[k] = v;
    n["gains"] = g;
  }
  return n;
}

YAML::Node with_effect(const YAML::Node& root, const EffectSpec& e) {
  YAML::Node n = YAML::Clone(root);
  YAML::Node list = n["effects"];
  if (!list.IsDefined() || list.IsNull() || !list.IsSequence()) {
    n["effects"] = YAML::Node(YAML::NodeType::Sequence);
    list = n["effects"];
  }
  list.push_back(effect_node(e));
  return n;
}

std::string emit(const YAML::Node& n) {
  YAML::Emitter out;
  out.SetDoublePrecision(10);
  out << n;
  return std::string(out.c_str()) + "\n";
}

/// A candidate: parameters with bounds, the model it builds, and a special cost if it has one.
struct Candidate {
  std::string effect;
  std::vector<std::string> names;
  std::vector<double> x0, lo, hi;
  std::function<YAML::Node(const std::vector<double>&)> build;
  std::string evidence;
  std::string target;  ///< sensor (sensor_offset) or input (several inputs) it acts on
  std::vector<std::string> fixed;
  /// Optional closed-form post step (extra_mode gains, sensor offsets): given the comparison of
  /// the built model on the fit part, returns the cost and may fill extra parameters.
  std::function<double(const std::vector<double>&, const DataComparison&,
                       std::vector<std::pair<std::string, double>>*, YAML::Node*)>
      refine;
};

struct Context {
  YAML::Node root;
  std::string origin;
  Measurement data;
  std::vector<char> fit;  ///< samples of the fit part
  ValidateOptions vo;
  DataComparison base;  ///< baseline model on the whole record
};

struct Evaluation {
  double cost = std::numeric_limits<double>::infinity();
  YAML::Node node;
  std::vector<std::pair<std::string, double>> extra;
};

Evaluation evaluate(const Context& cx, const Candidate& c, const std::vector<double>& x) {
  Evaluation ev;
  try {
    ev.node = c.build(x);
    auto model = load_model(Field(ev.node, cx.origin));
    DataComparison cmp = compare_to_measurement(*model, cx.data, cx.vo);
    if (c.refine)
      ev.cost = c.refine(x, cmp, &ev.extra, &ev.node);
    else
      ev.cost = mean_nrmse(cmp, cx.fit);
    if (!std::isfinite(ev.cost)) ev.cost = std::numeric_limits<double>::infinity();
  } catch (const std::exception& e) {
    // out of the model's valid range, or the comparison failed: not a candidate value
    if (std::getenv("FLEXINV_DIAGNOSE_TRACE"))
      std::fprintf(stderr, "  %s: %s\n", c.effect.c_str(), e.what());
  }
  return ev;
}

}  // namespace

Validation validate(const Model& model, const Measurement& data, const ValidateOptions& opt) {
  Validation V;
  V.comparison = compare_to_measurement(model, data, opt);
  const DataComparison& c = V.comparison;
  V.t_from = std::max(opt.t_from, data.t(0));
  V.t_to = std::min(opt.t_to, data.t(data.t.size() - 1));
  if (opt.score_mask.empty()) {
    long n = 0;
    for (Eigen::Index k = 0; k < data.t.size(); ++k)
      n += data.t(k) >= V.t_from && data.t(k) <= V.t_to;
    if (n < 2)
      throw InputError(data.origin + ": the scored window " + num_text(opt.t_from) + " .. " +
                       num_text(opt.t_to) + " s holds " + std::to_string(n) +
                       " samples; the data span " + num_text(data.t(0)) + " .. " +
                       num_text(data.t(data.t.size() - 1)) + " s");
  }
  V.held_modes = held_modes(model, c.driven);
  const double rate = data.rate_hz();
  const int seg = welch_segment(data.t.size(), rate);
  const Vec drive = c.a.col(c.driven.at(0));
  double s = 0;
  for (const Channel& ch : c.channels) {
    ChannelReport r{ch.name,
                    ch.unit,
                    ch.kind,
                    opt.score_mask.empty()
                        ? channel_error(c.t, ch.measured, ch.model, V.t_from, V.t_to)
                        : channel_error(c.t, ch.measured, ch.model, opt.score_mask),
                    {},
                    {}};
    if (ch.kind == "sensor") {
      // Only where the smoothed hub acceleration has content (the filter's pass band).
      const double f_max = 2.5 * rate / opt.smoothing_window;
      for (auto* modes : {&r.measured_modes, &r.model_modes}) {
        const Vec& y = modes == &r.measured_modes ? ch.measured : ch.model;
        for (const Peak& p : find_peaks(transfer(drive, y, rate, seg), 3.0, 8, 2.0))
          if (p.f_hz <= f_max) modes->push_back(p);
        std::sort(modes->begin(), modes->end(),
                  [](const Peak& a, const Peak& b) { return a.f_hz < b.f_hz; });
      }
    }
    s += r.error.nrmse;
    V.channels.push_back(std::move(r));
  }
  V.score = V.channels.empty() ? 0 : s / static_cast<double>(V.channels.size());
  return V;
}

Diagnosis diagnose(const std::string& model_yaml, const std::string& origin,
                   const Measurement& data, const DiagnoseOptions& opt) {
  auto say = [&](const std::string& s) {
    if (opt.progress) opt.progress(s);
  };
  Context cx;
  Field root = Field::load_string(model_yaml, origin);
  cx.root = root.node();
  cx.origin = origin;
  cx.data = data;
  const Eigen::Index N = data.t.size();
  const double t0 = data.t(0), t_end = data.t(N - 1);
  const double block = opt.block > 0 ? opt.block : std::max(1.0, (t_end - t0) / 10);
  if (!(block <= 0.5 * (t_end - t0)))
    throw InputError("diagnose: block length " + num_text(block) + " s: the record (" +
                     num_text(t_end - t0) + " s) must hold at least two blocks");
  Diagnosis D;
  cx.fit.resize(static_cast<size_t>(N));
  std::vector<char> score(static_cast<size_t>(N));
  for (Eigen::Index k = 0; k < N; ++k) {
    const long b = static_cast<long>(std::floor((data.t(k) - t0) / block));
    cx.fit[k] = b % 2 == 0;
    score[k] = !cx.fit[k];
  }
  for (double a = t0; a < t_end; a += 2 * block) {
    D.fit_blocks.emplace_back(a, std::min(a + block, t_end));
    if (a + block < t_end) D.score_blocks.emplace_back(a + block, std::min(a + 2 * block, t_end));
  }
  cx.vo = opt.validate;
  auto base = load_model(root);
  const std::string type = base->type();

  ValidateOptions vs = opt.validate;
  vs.score_mask = score;
  say("diagnose: baseline comparison (" + std::to_string(N) + " samples, blocks of " +
      num_text(block) + " s)");
  D.baseline = validate(*base, data, vs);
  const double base_score = D.baseline.score;
  cx.base = D.baseline.comparison;
  const DataComparison& bf = cx.base;
  const double rate = data.rate_hz();
  const std::string first_input = base->inputs().at(0);

  // --- signatures on the fit part ---------------------------------------------------------
  std::vector<const Channel*> torques, sensors;
  for (const Channel& ch : bf.channels) {
    if (ch.kind == "torque_balance") torques.push_back(&ch);
    if (ch.kind == "sensor") sensors.push_back(&ch);
  }
  std::vector<Candidate> cands;
  const std::vector<EffectSpec>& have = base->effect_list();
  auto has_effect = [&](const std::string& t, const std::string& input = "") {
    for (const auto& e : have)
      if (e.type == t && (input.empty() || e.input == input)) return true;
    return false;
  };
  std::string target;  // the input the candidates built now act on
  auto effect_candidate =
      [&](const std::string& type_, std::vector<std::string> names, std::vector<double> x0,
          std::vector<double> lo, std::vector<double> hi,
          std::function<EffectSpec(const std::vector<double>&)> spec, std::string evidence) {
        Candidate c;
        c.effect = type_;
        c.names = std::move(names);
        c.x0 = std::move(x0);
        c.lo = std::move(lo);
        c.hi = std::move(hi);
        YAML::Node r = cx.root;
        c.build = [r, spec](const std::vector<double>& x) { return with_effect(r, spec(x)); };
        c.evidence = std::move(evidence);
        c.target = target;
        cands.push_back(std::move(c));
      };
  // A physical parameter of the model file: `set` writes the value into a copy of the file.
  auto parameter_candidate = [&](const std::string& name, double v0, double lo, double hi,
                                 std::function<void(YAML::Node&, double)> set,
                                 std::string evidence) {
    Candidate c;
    c.effect = "parameter:" + name;
    c.names = {name};
    c.x0 = {v0};
    c.lo = {lo};
    c.hi = {hi};
    YAML::Node r = cx.root;
    c.build = [r, set](const std::vector<double>& x) {
      YAML::Node n = YAML::Clone(r);
      set(n, x[0]);
      return n;
    };
    c.evidence = std::move(evidence);
    cands.push_back(std::move(c));
  };
  auto link_parameter = [](const std::string& p) {
    return [p](YAML::Node& n, double x) { n["parameters"][p] = x; };
  };

  // Effects at each actuator: from the torque balance of the coordinate it drives.
  for (const Channel* torque : torques) {
    const std::string in0 = torque->input;
    target = torques.size() > 1 ? in0 : "";
    const Vec omega = masked(bf.v.col(torque->coord), cx.fit),
              alpha = masked(bf.a.col(torque->coord), cx.fit);
    // What the model needs minus what it gets, on the fit part.
    const Vec e = masked(Vec(torque->model - torque->measured), cx.fit);
    const Vec needed = masked(torque->model, cx.fit), delivered = masked(torque->measured, cx.fit);
    const Vec u_fit = masked(data.u.col(base->input_index(in0)), cx.fit);
    const double A_rms = std::sqrt((delivered.array() - delivered.mean()).square().mean());
    const double scale = std::max(A_rms, 1e-12);
    Vec sgn = omega.unaryExpr([](double w) { return std::tanh(w / 0.01); });
    const double rho_s = correlation(-e, sgn), rho_v = correlation(-e, omega),
                 rho_a = correlation(e, alpha);
    const double tc0 = std::max(0.0, -e.dot(sgn) / std::max(sgn.squaredNorm(), 1e-300));
    const double b0 = std::max(0.0, -e.dot(omega) / std::max(omega.squaredNorm(), 1e-300));
    if (!has_effect("coulomb_friction", in0))
      effect_candidate(
          "coulomb_friction", {"tau_c", "tau_s", "dv"},
          {std::max(tc0, 0.01 * scale), std::max(tc0, 0.01 * scale), 0.01},
          // dv up to 0.05 rad/s: a wider dead zone would let the stick law absorb noise.
          {0.0, 1e-9, 1e-4}, {std::max(3 * tc0, 0.5 * scale), std::max(5 * tc0, 0.5 * scale), 0.05},
          [in0](const std::vector<double>& x) {
            return EffectSpec{
                "coulomb_friction", in0, "", {{"tau_c", x[0]}, {"tau_s", x[1]}, {"dv", x[2]}}, {}};
          },
          "residual hub torque follows sign(velocity) (correlation " + g3(rho_s) + ", " + g3(tc0) +
              " N m): Coulomb friction");
    if (!has_effect("viscous_friction", in0))
      effect_candidate(
          "viscous_friction", {"b"}, {std::max(b0, 1e-6)}, {0.0},
          {std::max(3 * b0,
                    2 * scale / std::max(std::sqrt(omega.squaredNorm() / omega.size()), 1e-9))},
          [in0](const std::vector<double>& x) {
            return EffectSpec{"viscous_friction", in0, "", {{"b", x[0]}}, {}};
          },
          "residual hub torque follows the velocity (correlation " + g3(rho_v) +
              "): viscous friction");
    // Lag of the delivered torque behind the needed one (on the whole record: it needs contiguous
    // samples; it only gives the search its start).
    const Eigen::Index n = N;
    const int maxlag = static_cast<int>(0.05 * rate);
    double best = -2;
    int lag = 0;
    for (int L = 0; L <= maxlag && L < n / 4; ++L) {
      // needed(t) = delivered(t − d): the needed torque follows the delivered one by d.
      const double r =
          correlation(torque->model.segment(L, n - L), torque->measured.segment(0, n - L));
      if (r > best) {
        best = r;
        lag = L;
      }
    }
    if (!has_effect("input_delay", in0))
      effect_candidate(
          "input_delay", {"d"}, {std::max(lag / rate, 1.0 / rate)}, {0.0}, {0.05},
          [in0](const std::vector<double>& x) {
            return EffectSpec{"input_delay", in0, "", {{"d", x[0]}}, {}};
          },
          "the needed torque follows the delivered one best " + num_text(1000 * lag / rate) +
              " ms later (cross-correlation " + g3(best) + "): input delay");
    const double umax = u_fit.cwiseAbs().maxCoeff();
    {
      double big = 0, small = 0;
      long nb = 0, ns = 0;
      for (Eigen::Index k = 0; k < e.size(); ++k) {
        if (std::abs(u_fit(k)) > 0.8 * umax) {
          big += e(k) * e(k);
          ++nb;
        } else {
          small += e(k) * e(k);
          ++ns;
        }
      }
      const double ratio =
          (nb && ns && small > 0) ? std::sqrt(big / nb) / std::sqrt(small / ns) : 1.0;
      if (!has_effect("actuator_saturation", in0) && umax > 0)
        effect_candidate(
            "actuator_saturation", {"limit"}, {0.8 * umax}, {0.02 * umax}, {umax},
            [in0](const std::vector<double>& x) {
              return EffectSpec{"actuator_saturation", in0, "", {{"limit", x[0]}}, {}};
            },
            "the residual hub torque is " + g3(ratio) + "x larger where |" + in0 +
                "| exceeds 80 % of its peak: actuator saturation");
    }
    if (!has_effect("motor_electrical", in0)) {
      // needed ≈ c1·u + c2·ω: a gain other than one and a velocity term say that the input is a
      // voltage through an armature with back-EMF.
      Eigen::MatrixXd X(e.size(), 2);
      X.col(0) = u_fit;
      X.col(1) = omega;
      Eigen::Vector2d c = X.colPivHouseholderQr().solve(needed);
      const double gain0 = c(0) > 0 ? c(0) : 1.0, ke0 = std::max(-c(1) / gain0, 1e-4);
      Candidate cand;
      cand.effect = "motor_electrical";
      cand.names = {"k_t", "k_e", "L"};
      cand.x0 = {gain0, ke0, 1e-4};
      cand.lo = {0.1 * gain0, 1e-6, std::max(1e-6, 0.1 / rate)};  // L/R below dt/10 is invisible
      cand.hi = {10 * gain0, std::max(20 * ke0, 1.0), 0.05};
      cand.fixed = {"R = 1 Ohm (only k_t/R, k_e and L/R follow from voltage and motion)"};
      cand.target = target;
      YAML::Node r = cx.root;
      cand.build = [r, in0](const std::vector<double>& x) {
        return with_effect(r, EffectSpec{"motor_electrical",
                                         in0,
                                         "",
                                         {{"R", 1.0}, {"L", x[2]}, {"k_t", x[0]}, {"k_e", x[1]}},
                                         {}});
      };
      cand.evidence = "the needed hub torque is " + g3(c(0)) + " x " + in0 + " " +
                      (c(1) < 0 ? "- " : "+ ") + g3(std::abs(c(1))) +
                      " x velocity: a voltage input through an armature with back-EMF";
      cands.push_back(std::move(cand));
    }
    if (type == "flexible_link" && !has_effect("backlash", in0) &&
        !has_effect("motor_electrical", in0)) {
      // A gap: the hub gets nothing while the motor crosses it, just after the command turns.
      const int after = std::max(1, static_cast<int>(0.02 * rate));
      double near = 0, far = 0;
      long nn = 0, nfar = 0, since = 1 << 30;
      for (Eigen::Index k = 1; k < delivered.size(); ++k) {
        since = (delivered(k) > 0) != (delivered(k - 1) > 0) ? 0 : since + 1;
        (since <= after ? near : far) += e(k) * e(k);
        ++(since <= after ? nn : nfar);
      }
      const double turn_ratio =
          nn && nfar && far > 0 ? std::sqrt(near / nn) / std::sqrt(far / nfar) : 1.0;
      const double J0 = dynamic_cast<const FlexibleLink&>(bare_model(*base)).params().J_hub;
      Candidate c;
      c.effect = "backlash";
      c.names = {"width", "J_motor"};
      c.x0 = {0.002, 0.3 * J0};
      c.lo = {1e-5, 0.02 * J0};
      c.hi = {0.05, 0.9 * J0};
      c.fixed = {
          "J_hub = the model's J_hub - J_motor (the model's hub inertia held both)",
          "contact stiffness and damping: defaults (the comparison takes the contact as rigid)"};
      c.target = target;
      YAML::Node r = cx.root;
      c.build = [r, in0, J0](const std::vector<double>& x) {
        YAML::Node n = with_effect(
            r, EffectSpec{"backlash", in0, "", {{"width", x[0]}, {"J_motor", x[1]}}, {}});
        n["parameters"]["J_hub"] = J0 - x[1];
        return n;
      };
      c.evidence = "the residual hub torque is " + g3(turn_ratio) + "x larger in the " +
                   num_text(1000.0 * after / rate) +
                   " ms after the delivered torque turns: the motor crosses a gap (backlash)";
      cands.push_back(std::move(c));
    }
    if (type == "flexible_link")
      for (std::string p : {"J_hub", "m_tip"}) {
        const auto& lp = dynamic_cast<const FlexibleLink&>(bare_model(*base)).params();
        const double v0 = p == "J_hub" ? lp.J_hub : lp.m_tip;
        if (!(v0 > 0)) continue;
        parameter_candidate(p, v0, 0.4 * v0, 2.5 * v0, link_parameter(p),
                            p == "J_hub"
                                ? "residual hub torque follows the hub acceleration (correlation " +
                                      g3(rho_a) + "): inertia"
                                : "payload mass changes hub inertia and mode frequencies");
      }
  }

  // Residual spectra of the sensors: peaks with and without a model mode near them.
  const std::vector<Peak>& modes = D.baseline.held_modes;
  struct Unexplained {
    std::string sensor;
    Peak peak;
  };
  std::vector<Unexplained> lonely;
  std::string shifted;
  for (size_t i = 0; i < sensors.size(); ++i) {
    const Channel& ch = *sensors[i];
    Vec res = ch.measured - ch.model;
    for (const Peak& p : residual_peaks(res, rate)) {
      double nearest = 1e300, nf = 0;
      for (const Peak& m : modes)
        if (std::abs(m.f_hz - p.f_hz) < nearest) {
          nearest = std::abs(m.f_hz - p.f_hz);
          nf = m.f_hz;
        }
      if (std::getenv("FLEXINV_DIAGNOSE_TRACE"))
        std::fprintf(stderr, "  residual peak %s %.3f Hz prominence %.3g (nearest mode %.3g Hz)\n",
                     ch.name.c_str(), p.f_hz, p.prominence, nf);
      if (nearest > 0.1 * p.f_hz)
        lonely.push_back({ch.name, p});
      else if (shifted.empty())
        shifted = "residual peak at " + num_text(std::round(p.f_hz * 10) / 10) + " Hz in " +
                  ch.name + " next to the model mode at " + num_text(std::round(nf * 10) / 10) +
                  " Hz";
    }
  }
  std::sort(lonely.begin(), lonely.end(), [](const Unexplained& a, const Unexplained& b) {
    return a.peak.prominence > b.peak.prominence;
  });
  const double tip_rms = [&] {
    if (type != "flexible_link") return 0.0;
    const auto& link = dynamic_cast<const FlexibleLink&>(bare_model(*base));
    Eigen::RowVectorXd row = link.deflection_row(link.params().beam.L, 0);
    const int ne = static_cast<int>(row.size());
    Vec w = bf.q.middleCols(1, ne) * row.transpose();
    return std::sqrt(w.squaredNorm() / static_cast<double>(w.size()));
  }();

  // Up to two distinct unexplained peaks above 2 Hz (below, the closed-loop hub motion itself
  // dominates the residual), each a candidate mode.
  std::vector<Unexplained> tried;
  for (const Unexplained& u : lonely) {
    if (sensors.empty() || tried.size() >= 2 || u.peak.f_hz < 2.0) continue;
    bool distinct = true;
    for (const auto& t : tried)
      distinct = distinct && std::abs(t.peak.f_hz - u.peak.f_hz) > 0.1 * u.peak.f_hz;
    if (!distinct) continue;
    tried.push_back(u);
    Candidate cand;
    cand.effect = "extra_mode";
    cand.names = {"frequency", "zeta"};
    cand.x0 = {u.peak.f_hz, std::clamp(u.peak.zeta, 0.005, 0.2)};
    cand.lo = {0.9 * u.peak.f_hz, 0.001};
    cand.hi = {1.1 * u.peak.f_hz, 0.3};
    cand.fixed = {"input_gain = 1 (only input_gain x gain is observable)"};
    std::vector<std::string> names;
    for (const Channel* c : sensors) names.push_back(c->name);
    YAML::Node r = cx.root;
    auto spec = [first_input, names](const std::vector<double>& x, const std::vector<double>& g) {
      EffectSpec s{"extra_mode",
                   first_input,
                   "",
                   {{"frequency", x[0]}, {"zeta", x[1]}, {"input_gain", 1.0}},
                   {}};
      for (size_t i = 0; i < names.size(); ++i)
        s.gains.emplace_back(names[i], g.empty() ? 1.0 : g[i]);
      return s;
    };
    cand.build = [r, spec](const std::vector<double>& x) { return with_effect(r, spec(x, {})); };
    const DataComparison* basefit = &cx.base;
    const std::vector<char>* fit = &cx.fit;
    cand.refine = [basefit, fit, spec, r, names](
                      const std::vector<double>& x, const DataComparison& cmp,
                      std::vector<std::pair<std::string, double>>* extra, YAML::Node* node) {
      // The mode adds g·η to each sensor: the best gains are a linear least-squares problem.
      std::vector<double> g;
      double s = 0;
      for (size_t i = 0; i < cmp.channels.size(); ++i) {
        const Channel& ch = cmp.channels[i];
        const Channel& b = basefit->channels[i];
        if (ch.kind != "sensor") {
          s += channel_error(cmp.t, ch.measured, ch.model, *fit).nrmse;
          continue;
        }
        Vec eta = ch.model - b.model;
        const Vec ef = masked(eta, *fit), rf = masked(Vec(ch.measured - b.model), *fit);
        const double gi = ef.squaredNorm() > 0 ? rf.dot(ef) / ef.squaredNorm() : 0.0;
        g.push_back(gi);
        s += channel_error(cmp.t, ch.measured, Vec(b.model + gi * eta), *fit).nrmse;
      }
      extra->clear();
      for (size_t i = 0; i < names.size(); ++i) extra->emplace_back("gain:" + names[i], g[i]);
      *node = with_effect(r, spec(x, g));
      return s / static_cast<double>(cmp.channels.size());
    };
    cand.evidence = "residual peak at " + num_text(std::round(u.peak.f_hz * 10) / 10) + " Hz in " +
                    u.sensor + " (" + g3(u.peak.prominence) +
                    "x the spectrum around it) with no model mode within 10 %: unmodelled mode";
    cands.push_back(std::move(cand));
  }
  if (type == "flexible_link" && !has_effect("amplitude_dependent_stiffness") && tip_rms > 0) {
    const double k = 4.0 / (tip_rms * tip_rms);  // κ w² up to 4 at the model's RMS deflection
    effect_candidate(
        "amplitude_dependent_stiffness", {"kappa"}, {0.0}, {-k}, {k},
        [](const std::vector<double>& x) {
          return EffectSpec{"amplitude_dependent_stiffness", "", "", {{"kappa", x[0]}}, {}};
        },
        shifted.empty() ? "mode frequencies of the model and the data differ with amplitude"
                        : shifted + ": stiffness that changes with amplitude");
  }
  if (type == "flexible_link") {
    for (std::string p : {"E", "zeta"}) {
      const auto& lp = dynamic_cast<const FlexibleLink&>(bare_model(*base)).params();
      const double v0 = p == "E" ? lp.beam.E : lp.zeta;
      if (p == "E" && !(v0 > 0)) continue;
      std::string damp;
      if (!D.baseline.channels.empty())
        for (const auto& ch : D.baseline.channels)
          if (!ch.measured_modes.empty() && !ch.model_modes.empty()) {
            const Peak& m = ch.measured_modes.front();
            const Peak* best = &ch.model_modes.front();
            for (const Peak& q : ch.model_modes)
              if (std::abs(q.f_hz - m.f_hz) < std::abs(best->f_hz - m.f_hz)) best = &q;
            damp = p == "E"
                       ? "in " + ch.name + " the measured mode is at " +
                             num_text(std::round(m.f_hz * 100) / 100) + " Hz, the model's at " +
                             num_text(std::round(best->f_hz * 100) / 100) + " Hz"
                       : "in " + ch.name + " the measured damping ratio is " + g3(m.zeta) +
                             ", the model's " + g3(best->zeta);
            break;
          }
      parameter_candidate(
          p, v0, p == "zeta" ? std::max(0.2 * v0, 1e-3) : 0.4 * v0,
          p == "zeta" ? std::min(5 * v0 + 0.01, 0.5) : 2.5 * v0, link_parameter(p),
          damp.empty() ? (p == "E" ? "mode frequencies differ" : "mode damping differs")
                       : damp + (p == "E" ? ": stiffness parameter" : ": damping parameter"));
    }
  }
  if (type == "serial_arm") {
    // Serial arms: every positive stiffness, damping, inertia and mass of the joints and links,
    // within a factor of ten (log scale).
    for (const std::string list : {"joints", "links"}) {
      const YAML::Node items = cx.root[list];
      for (size_t i = 0; items.IsSequence() && i < items.size(); ++i)
        for (const std::string key : {"stiffness", "damping", "motor_inertia", "inertia", "mass"}) {
          const YAML::Node v = items[i][key];
          if (!v.IsDefined() || !v.IsScalar()) continue;
          const double v0 = v.as<double>();
          if (!(v0 > 0)) continue;
          const std::string name = list + "[" + std::to_string(i) + "]." + key;
          parameter_candidate(
              name, v0, 0.1 * v0, 10 * v0,
              [list, i, key](YAML::Node& n, double x) { n[list][i][key] = x; },
              "the torque balance depends on the " + name + " through the measured " +
                  (key == "stiffness" || key == "damping" ? "deflection" : "acceleration"));
        }
    }
  }
  // Sensor offsets: the best offset is the mean residual, per sensor.
  for (const Channel* ch : sensors) {
    const Vec res = masked(Vec(ch->measured - ch->model), cx.fit);
    const double off0 = res.mean();
    const double se = std::sqrt((res.array() - off0).square().mean() / (res.size() / 50.0 + 1));
    Candidate cand;
    cand.effect = "sensor_offset";
    cand.names = {"offset"};
    cand.x0 = {off0};
    const double span = std::max(std::abs(off0) * 3, 1e-12);
    cand.lo = {-span};
    cand.hi = {span};
    const std::string sname = ch->name;
    YAML::Node r = cx.root;
    cand.build = [r, sname](const std::vector<double>& x) {
      return with_effect(r, EffectSpec{"sensor_offset", "", sname, {{"offset", x[0]}}, {}});
    };
    cand.target = sname;
    cand.evidence = "the residual of " + sname + " has mean " + g3(off0) + " " + ch->unit + " (" +
                    g3(std::abs(off0) / std::max(se, 1e-300)) + " standard errors): sensor offset";
    cands.push_back(std::move(cand));
  }

  // --- fit every candidate on the fit part, score it on the rest ----------------------------
  int idx = 0;
  for (Candidate& c : cands) {
    ++idx;
    say("diagnose: fitting " + c.effect + (c.target.empty() ? "" : " (" + c.target + ")") + " (" +
        std::to_string(idx) + "/" + std::to_string(cands.size()) + ")");
    const size_t n = c.names.size();
    std::vector<bool> logscale(n);
    for (size_t i = 0; i < n; ++i) logscale[i] = c.lo[i] > 0 && c.hi[i] / c.lo[i] > 20;
    auto to_phys = [&](const std::vector<double>& z) {
      std::vector<double> x(n);
      for (size_t i = 0; i < n; ++i)
        x[i] = logscale[i] ? c.lo[i] * std::pow(c.hi[i] / c.lo[i], z[i])
                           : c.lo[i] + z[i] * (c.hi[i] - c.lo[i]);
      return x;
    };
    std::vector<double> z0(n);
    for (size_t i = 0; i < n; ++i) {
      const double x0 = std::clamp(c.x0[i], c.lo[i], c.hi[i]);
      z0[i] = logscale[i] ? std::log(x0 / c.lo[i]) / std::log(c.hi[i] / c.lo[i])
                          : (c.hi[i] > c.lo[i] ? (x0 - c.lo[i]) / (c.hi[i] - c.lo[i]) : 0.0);
    }
    int evals = 0;
    Evaluation best;
    std::vector<double> best_x = to_phys(z0);
    auto objective = [&](const std::vector<double>& z) {
      ++evals;
      Evaluation ev = evaluate(cx, c, to_phys(z));
      if (std::getenv("FLEXINV_DIAGNOSE_TRACE"))
        std::fprintf(stderr, "  %s x0=%.6g cost=%.6g\n", c.effect.c_str(), to_phys(z)[0], ev.cost);
      if (ev.cost < best.cost) {
        best = ev;
        best_x = to_phys(z);
      }
      return std::isfinite(ev.cost) ? ev.cost : 1e6;
    };
    nlopt::opt o(nlopt::LN_SBPLX, static_cast<unsigned>(n));
    o.set_lower_bounds(std::vector<double>(n, 0.0));
    o.set_upper_bounds(std::vector<double>(n, 1.0));
    o.set_initial_step(std::vector<double>(n, 0.1));
    o.set_xtol_abs(1e-4);
    o.set_ftol_rel(1e-5);
    o.set_maxeval(c.effect == "sensor_offset" ? 25 : opt.max_evaluations);
    std::function<double(const std::vector<double>&)> fobj = objective;
    struct Wrap {
      std::function<double(const std::vector<double>&)>* f;
    } w{&fobj};
    o.set_min_objective(
        [](unsigned dim, const double* z, double*, void* data) {
          auto* wp = static_cast<Wrap*>(data);
          return (*wp->f)(std::vector<double>(z, z + dim));
        },
        &w);
    std::vector<double> z = z0;
    if (n == 1 && c.effect != "sensor_offset") {
      // One parameter: a coarse scan first (the costs of saturation limits or delays have local
      // minima), then the local search from the best point.
      double fz = objective(z0);
      for (int g = 0; g < 10; ++g) {
        const std::vector<double> zg{0.05 + 0.1 * g};
        const double fg = objective(zg);
        if (fg < fz) {
          fz = fg;
          z = zg;
        }
      }
      o.set_initial_step(std::vector<double>(n, 0.03));
    }
    double fmin = 0;
    try {
      o.optimize(z, fmin);
    } catch (const std::exception&) {
      // roundoff-limited or out of budget: keep the best point seen
    }
    if (!std::isfinite(best.cost)) continue;
    Finding f;
    f.effect = c.effect;
    f.target = c.target;
    for (size_t i = 0; i < n; ++i) f.parameters.emplace_back(c.names[i], best_x[i]);
    for (const auto& e : best.extra) f.parameters.push_back(e);
    f.fixed = c.fixed;
    f.score_fit = best.cost;
    f.evaluations = evals;
    f.evidence = c.evidence;
    // Uncertainty: curvature of the fit cost (white-residual approximation).
    const double neff = static_cast<double>(std::count(cx.fit.begin(), cx.fit.end(), 1)) /
                        std::max(1, opt.validate.smoothing_window / 3);
    for (size_t i = 0; i < n; ++i) {
      const double h = std::max(1e-3 * std::abs(best_x[i]), 1e-6 * (c.hi[i] - c.lo[i]));
      std::vector<double> xp = best_x, xm = best_x;
      xp[i] += h;
      xm[i] -= h;
      const double cp = evaluate(cx, c, xp).cost, cm = evaluate(cx, c, xm).cost;
      const double H = (cp - 2 * best.cost + cm) / (h * h);
      // J = NRMSE: σ² = J / (N_eff J″) (Gauss–Newton with white residuals). A neighbour outside
      // the valid range leaves it unknown.
      f.uncertainty.emplace_back(
          c.names[i], std::isfinite(H) && H > 0 ? std::sqrt(best.cost / (neff * H)) : std::nan(""));
    }
    f.model_yaml = emit(best.node);
    try {
      auto m = load_model_text(f.model_yaml, origin);  // exactly what --apply writes
      Validation v = validate(*m, data, vs);
      f.score_after = v.score;
      D.after.emplace_back(f.effect, std::move(v.comparison));
    } catch (const std::exception& ex) {  // the fitted model cannot be built: not a finding
      say("diagnose: " + f.effect + " dropped: its fitted model does not validate (" + ex.what() +
          ")");
      continue;
    }
    f.improvement = base_score > 0 ? (base_score - f.score_after) / base_score : 0.0;
    f.ranked = f.improvement - opt.penalty_per_parameter * static_cast<double>(f.parameters.size());
    D.findings.push_back(std::move(f));
  }
  // One sensor_offset finding: the best sensor's.
  {
    int keep = -1;
    for (size_t i = 0; i < D.findings.size(); ++i)
      if (D.findings[i].effect == "sensor_offset" &&
          (keep < 0 || D.findings[i].ranked > D.findings[keep].ranked))
        keep = static_cast<int>(i);
    std::vector<Finding> kept;
    std::vector<std::pair<std::string, DataComparison>> after;
    for (size_t i = 0; i < D.findings.size(); ++i)
      if (D.findings[i].effect != "sensor_offset" || static_cast<int>(i) == keep) {
        kept.push_back(std::move(D.findings[i]));
        after.push_back(std::move(D.after[i]));
      }
    D.findings = std::move(kept);
    D.after = std::move(after);
  }
  std::vector<size_t> order(D.findings.size());
  for (size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::sort(order.begin(), order.end(),
            [&](size_t a, size_t b) { return D.findings[a].ranked > D.findings[b].ranked; });
  std::vector<Finding> ranked;
  std::vector<std::pair<std::string, DataComparison>> after;
  for (size_t i : order) {
    ranked.push_back(std::move(D.findings[i]));
    if (after.size() < 3) after.push_back(std::move(D.after[i]));
  }
  D.findings = std::move(ranked);
  D.after = std::move(after);
  if (!D.findings.empty() && D.findings.front().ranked >= opt.min_improvement) {
    D.verdict = D.findings.front().effect;
    D.verdict_reason = D.findings.front().evidence +
                       "; adding it lowers the score on the held-out part from " + g3(base_score) +
                       " to " + g3(D.findings.front().score_after) + " (" +
                       pct(D.findings.front().improvement) + ")";
  } else {
    D.verdict = "none";
    D.verdict_reason =
        D.findings.empty()
            ? "no candidate could be fitted"
            : "no candidate improves the held-out score by " + pct(opt.min_improvement) +
                  " after the parameter penalty (best: " + D.findings.front().effect + ", " +
                  pct(D.findings.front().improvement) + ", " + pct(D.findings.front().ranked) +
                  " after the penalty): what is left is noise, what the model already has, or " +
                  "something none of the candidates describes";
  }
  say("diagnose: verdict " + D.verdict);
  return D;
}

}  // namespace flexinv

#include "solvers/identification/candidates.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>

#include "problems/text.hpp"

namespace flexinv {

Vec masked(const Vec& x, const std::vector<char>& mask) {
  Vec out(x.size());
  Eigen::Index n = 0;
  for (Eigen::Index k = 0; k < x.size(); ++k)
    if (mask[k]) out(n++) = x(k);
  return out.head(n);
}

namespace {

double correlation(const Vec& a, const Vec& b) {
  Vec x = a.array() - a.mean(), y = b.array() - b.mean();
  const double d = x.norm() * y.norm();
  return d > 0 ? x.dot(y) / d : 0.0;
}

std::string g3(double x) {
  char b[32];
  std::snprintf(b, sizeof b, "%.3g", x);
  return b;
}

bool has_effect(const Model& m, const std::string& type, const std::string& input = "") {
  for (const auto& e : m.effect_list())
    if (e.type == type && (input.empty() || e.input == input)) return true;
  return false;
}

/// A candidate that adds one effect built from its parameters.
Candidate effect_candidate(const std::string& type, std::vector<std::string> names,
                           std::vector<double> x0, std::vector<double> lo, std::vector<double> hi,
                           std::function<EffectSpec(const std::vector<double>&)> spec,
                           std::string evidence, std::string target) {
  Candidate c;
  c.effect = type;
  c.names = std::move(names);
  c.x0 = std::move(x0);
  c.lo = std::move(lo);
  c.hi = std::move(hi);
  c.change = [spec](const std::vector<double>& x) { return ModelChange{{spec(x)}, {}}; };
  c.evidence = std::move(evidence);
  c.target = std::move(target);
  return c;
}

/// The residual torque of one actuator on the fit part and its correlations with the motion.
struct TorqueSignature {
  std::string input, target;  ///< the input; the target shown ("" when the model has one)
  Vec omega, alpha, e, needed, delivered, u_fit;
  double scale = 0, rho_s = 0, rho_v = 0, rho_a = 0, tc0 = 0, b0 = 0;
};

TorqueSignature torque_signature(const DiagnosisEvidence& ev, const Channel& torque, bool several) {
  const DataComparison& bf = ev.baseline.comparison;
  TorqueSignature s;
  s.input = torque.input;
  s.target = several ? torque.input : "";
  s.omega = masked(bf.v.col(torque.coord), ev.fit);
  s.alpha = masked(bf.a.col(torque.coord), ev.fit);
  // What the model needs minus what it gets, on the fit part.
  s.e = masked(Vec(torque.model - torque.measured), ev.fit);
  s.needed = masked(torque.model, ev.fit);
  s.delivered = masked(torque.measured, ev.fit);
  s.u_fit = masked(ev.data.u.col(ev.model.input_index(s.input)), ev.fit);
  const double A_rms = std::sqrt((s.delivered.array() - s.delivered.mean()).square().mean());
  s.scale = std::max(A_rms, 1e-12);
  Vec sgn = s.omega.unaryExpr([](double w) { return std::tanh(w / 0.01); });
  s.rho_s = correlation(-s.e, sgn);
  s.rho_v = correlation(-s.e, s.omega);
  s.rho_a = correlation(s.e, s.alpha);
  s.tc0 = std::max(0.0, -s.e.dot(sgn) / std::max(sgn.squaredNorm(), 1e-300));
  s.b0 = std::max(0.0, -s.e.dot(s.omega) / std::max(s.omega.squaredNorm(), 1e-300));
  return s;
}

void coulomb_candidate(const TorqueSignature& s, std::vector<Candidate>& out) {
  const std::string in = s.input;
  const double tc0 = s.tc0, scale = s.scale;
  out.push_back(effect_candidate(
      "coulomb_friction", {"tau_c", "tau_s", "dv"},
      {std::max(tc0, 0.01 * scale), std::max(tc0, 0.01 * scale), 0.01},
      // dv up to 0.05 rad/s: a wider dead zone would let the stick law absorb noise.
      {0.0, 1e-9, 1e-4}, {std::max(3 * tc0, 0.5 * scale), std::max(5 * tc0, 0.5 * scale), 0.05},
      [in](const std::vector<double>& x) {
        return EffectSpec{
            "coulomb_friction", in, "", {{"tau_c", x[0]}, {"tau_s", x[1]}, {"dv", x[2]}}, {}};
      },
      "residual hub torque follows sign(velocity) (correlation " + g3(s.rho_s) + ", " + g3(tc0) +
          " N m): Coulomb friction",
      s.target));
}

void viscous_candidate(const TorqueSignature& s, std::vector<Candidate>& out) {
  const std::string in = s.input;
  const double w_rms = std::sqrt(s.omega.squaredNorm() / static_cast<double>(s.omega.size()));
  out.push_back(effect_candidate(
      "viscous_friction", {"b"}, {std::max(s.b0, 1e-6)}, {0.0},
      {std::max(3 * s.b0, 2 * s.scale / std::max(w_rms, 1e-9))},
      [in](const std::vector<double>& x) {
        return EffectSpec{"viscous_friction", in, "", {{"b", x[0]}}, {}};
      },
      "residual hub torque follows the velocity (correlation " + g3(s.rho_v) +
          "): viscous friction",
      s.target));
}

void delay_candidate(const DiagnosisEvidence& ev, const TorqueSignature& s, const Channel& torque,
                     std::vector<Candidate>& out) {
  // Lag of the delivered torque behind the needed one (on the whole record: it needs contiguous
  // samples; it only gives the search its start).
  const Eigen::Index n = ev.data.t.size();
  const int maxlag = static_cast<int>(0.05 * ev.rate_hz);
  double best = -2;
  int lag = 0;
  for (int L = 0; L <= maxlag && L < n / 4; ++L) {
    // needed(t) = delivered(t − d): the needed torque follows the delivered one by d.
    const double r = correlation(torque.model.segment(L, n - L), torque.measured.segment(0, n - L));
    if (r > best) {
      best = r;
      lag = L;
    }
  }
  const std::string in = s.input;
  out.push_back(effect_candidate(
      "input_delay", {"d"}, {std::max(lag / ev.rate_hz, 1.0 / ev.rate_hz)}, {0.0}, {0.05},
      [in](const std::vector<double>& x) {
        return EffectSpec{"input_delay", in, "", {{"d", x[0]}}, {}};
      },
      "the needed torque follows the delivered one best " + num_text(1000 * lag / ev.rate_hz) +
          " ms later (cross-correlation " + g3(best) + "): input delay",
      s.target));
}

void saturation_candidate(const TorqueSignature& s, std::vector<Candidate>& out) {
  const double umax = s.u_fit.cwiseAbs().maxCoeff();
  if (!(umax > 0)) return;
  double big = 0, small = 0;
  long nb = 0, ns = 0;
  for (Eigen::Index k = 0; k < s.e.size(); ++k) {
    if (std::abs(s.u_fit(k)) > 0.8 * umax) {
      big += s.e(k) * s.e(k);
      ++nb;
    } else {
      small += s.e(k) * s.e(k);
      ++ns;
    }
  }
  const double ratio = (nb && ns && small > 0) ? std::sqrt(big / nb) / std::sqrt(small / ns) : 1.0;
  const std::string in = s.input;
  out.push_back(effect_candidate(
      "actuator_saturation", {"limit"}, {0.8 * umax}, {0.02 * umax}, {umax},
      [in](const std::vector<double>& x) {
        return EffectSpec{"actuator_saturation", in, "", {{"limit", x[0]}}, {}};
      },
      "the residual hub torque is " + g3(ratio) + "x larger where |" + in +
          "| exceeds 80 % of its peak: actuator saturation",
      s.target));
}

void electrical_candidate(const DiagnosisEvidence& ev, const TorqueSignature& s,
                          std::vector<Candidate>& out) {
  // needed ≈ c1·u + c2·ω: a gain other than one and a velocity term say that the input is a
  // voltage through an armature with back-EMF.
  Eigen::MatrixXd X(s.e.size(), 2);
  X.col(0) = s.u_fit;
  X.col(1) = s.omega;
  Eigen::Vector2d c = X.colPivHouseholderQr().solve(s.needed);
  // A gain near one says the command is the torque: its velocity term is viscous friction and
  // an armature's lag would only stand in for a delay (a viscous friction with a delay was
  // diagnosed as motor electrics); an actuator constant off by a little is input_gain's.
  if (c(0) > 0.75 && c(0) < 1.33) return;
  const double gain0 = c(0) > 0 ? c(0) : 1.0, ke0 = std::max(-c(1) / gain0, 1e-4);
  const std::string in = s.input;
  Candidate cand = effect_candidate(
      "motor_electrical", {"k_t", "k_e", "L"}, {gain0, ke0, 1e-4},
      {0.1 * gain0, 1e-6, std::max(1e-6, 0.1 / ev.rate_hz)},  // L/R below dt/10 is invisible
      {10 * gain0, std::max(20 * ke0, 1.0), 0.05},
      [in](const std::vector<double>& x) {
        return EffectSpec{"motor_electrical",
                          in,
                          "",
                          {{"R", 1.0}, {"L", x[2]}, {"k_t", x[0]}, {"k_e", x[1]}},
                          {}};
      },
      "the needed hub torque is " + g3(c(0)) + " x " + in + " " + (c(1) < 0 ? "- " : "+ ") +
          g3(std::abs(c(1))) + " x velocity: a voltage input through an armature with back-EMF",
      s.target);
  cand.fixed = {"R = 1 Ohm (only k_t/R, k_e and L/R follow from voltage and motion)"};
  out.push_back(std::move(cand));
}

/// A gap between the actuator and what it drives: proposed where the model names the inertia on
/// the actuator side of the input (the hub), which the motor behind the gap takes a share of.
void backlash_candidate(const DiagnosisEvidence& ev, const TorqueSignature& s,
                        std::vector<Candidate>& out) {
  const int k = ev.model.input_index(s.input);
  const ModelParameter* hub = nullptr;
  const std::vector<ModelParameter> params = ev.model.parameters();
  for (const ModelParameter& p : params)
    if (p.actuator_input == k && p.kind == ModelParameter::Kind::inertia) hub = &p;
  if (!hub) return;
  // The hub gets nothing while the motor crosses the gap, just after the command turns.
  const int after = std::max(1, static_cast<int>(0.02 * ev.rate_hz));
  double near = 0, far = 0;
  long nn = 0, nfar = 0, since = 1 << 30;
  for (Eigen::Index j = 1; j < s.delivered.size(); ++j) {
    since = (s.delivered(j) > 0) != (s.delivered(j - 1) > 0) ? 0 : since + 1;
    (since <= after ? near : far) += s.e(j) * s.e(j);
    ++(since <= after ? nn : nfar);
  }
  const double turn_ratio =
      nn && nfar && far > 0 ? std::sqrt(near / nn) / std::sqrt(far / nfar) : 1.0;
  const double J0 = hub->value;
  const std::string in = s.input, hub_name = hub->name;
  Candidate c;
  c.effect = "backlash";
  c.names = {"width", "J_motor"};
  c.x0 = {0.002, 0.3 * J0};
  c.lo = {1e-5, 0.02 * J0};
  c.hi = {0.05, 0.9 * J0};
  c.fixed = {
      hub_name + " = the model's " + hub_name + " - J_motor (the model's hub inertia held both)",
      "contact stiffness and damping: defaults (the comparison takes the contact as rigid)"};
  c.target = s.target;
  c.change = [in, J0, hub_name](const std::vector<double>& x) {
    return ModelChange{{EffectSpec{"backlash", in, "", {{"width", x[0]}, {"J_motor", x[1]}}, {}}},
                       {{hub_name, J0 - x[1]}}};
  };
  c.evidence = "the residual hub torque is " + g3(turn_ratio) + "x larger in the " +
               num_text(1000.0 * after / ev.rate_hz) +
               " ms after the delivered torque turns: the motor crosses a gap (backlash)";
  out.push_back(std::move(c));
}

/// An actuator constant off by a factor: the needed torque is a multiple of the delivered one.
void input_gain_candidate(const TorqueSignature& s, std::vector<Candidate>& out) {
  const double dd = s.delivered.squaredNorm();
  if (!(dd > 0)) return;
  const double k0 = std::clamp(s.needed.dot(s.delivered) / dd, 0.25, 4.0);
  const std::string in = s.input;
  out.push_back(effect_candidate(
      "input_gain", {"gain"}, {k0}, {0.2}, {5.0},
      [in](const std::vector<double>& x) {
        return EffectSpec{"input_gain", in, "", {{"gain", x[0]}}, {}};
      },
      "the needed hub torque is " + g3(k0) + " x the delivered one (least squares, correlation " +
          g3(correlation(s.needed, s.delivered)) + "): an actuator constant off by that factor",
      s.target));
}

void actuator_candidates(const DiagnosisEvidence& ev, const Channel& torque, bool several,
                         std::vector<Candidate>& out) {
  const TorqueSignature s = torque_signature(ev, torque, several);
  const Model& m = ev.model;
  const std::string& in = s.input;
  if (!has_effect(m, "coulomb_friction", in)) coulomb_candidate(s, out);
  if (!has_effect(m, "viscous_friction", in)) viscous_candidate(s, out);
  if (!has_effect(m, "input_delay", in)) delay_candidate(ev, s, torque, out);
  if (!has_effect(m, "actuator_saturation", in)) saturation_candidate(s, out);
  if (!has_effect(m, "input_gain", in)) input_gain_candidate(s, out);  // also a voltage's
  if (!has_effect(m, "motor_electrical", in)) electrical_candidate(ev, s, out);
  if (!has_effect(m, "backlash", in) && !has_effect(m, "motor_electrical", in))
    backlash_candidate(ev, s, out);
}

/// A residual spectral peak with no model mode near it.
struct Unexplained {
  std::string sensor;
  Peak peak;
};

/// The residual peaks of the sensors: those with no model mode within 10 % (strongest first),
/// and the first one next to a model mode, in words.
std::vector<Unexplained> residual_resonances(const DiagnosisEvidence& ev, std::string* shifted) {
  const std::vector<Peak>& modes = ev.baseline.held_modes;
  std::vector<Unexplained> lonely;
  for (const Channel& ch : ev.baseline.comparison.channels) {
    if (ch.kind != "sensor") continue;
    Vec res = ch.measured - ch.model;
    for (const Peak& p : residual_peaks(res, ev.rate_hz)) {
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
      else if (shifted->empty())
        *shifted = "residual peak at " + num_text(std::round(p.f_hz * 10) / 10) + " Hz in " +
                   ch.name + " next to the model mode at " + num_text(std::round(nf * 10) / 10) +
                   " Hz";
    }
  }
  std::sort(lonely.begin(), lonely.end(), [](const Unexplained& a, const Unexplained& b) {
    return a.peak.prominence > b.peak.prominence;
  });
  return lonely;
}

Candidate mode_candidate(const DiagnosisEvidence& ev, const Unexplained& u) {
  Candidate cand;
  cand.effect = "extra_mode";
  cand.names = {"frequency", "zeta"};
  cand.x0 = {u.peak.f_hz, std::clamp(u.peak.zeta, 0.005, 0.2)};
  cand.lo = {0.9 * u.peak.f_hz, 0.001};
  cand.hi = {1.1 * u.peak.f_hz, 0.3};
  cand.fixed = {"input_gain = 1 (only input_gain x gain is observable)"};
  std::vector<std::string> names;
  for (const Channel& c : ev.baseline.comparison.channels)
    if (c.kind == "sensor") names.push_back(c.name);
  const std::string input = ev.model.inputs().at(0);
  auto spec = [input, names](const std::vector<double>& x, const std::vector<double>& g) {
    EffectSpec s{
        "extra_mode", input, "", {{"frequency", x[0]}, {"zeta", x[1]}, {"input_gain", 1.0}}, {}};
    for (size_t i = 0; i < names.size(); ++i)
      s.gains.emplace_back(names[i], g.empty() ? 1.0 : g[i]);
    return s;
  };
  cand.change = [spec](const std::vector<double>& x) { return ModelChange{{spec(x, {})}, {}}; };
  const DataComparison* basefit = &ev.baseline.comparison;
  const std::vector<char>* fit = &ev.fit;
  cand.refine = [basefit, fit, spec, names](const std::vector<double>& x, const DataComparison& cmp,
                                            std::vector<std::pair<std::string, double>>* extra,
                                            ModelChange* change) {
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
    *change = ModelChange{{spec(x, g)}, {}};
    return s / static_cast<double>(cmp.channels.size());
  };
  cand.evidence = "residual peak at " + num_text(std::round(u.peak.f_hz * 10) / 10) + " Hz in " +
                  u.sensor + " (" + g3(u.peak.prominence) +
                  "x the spectrum around it) with no model mode within 10 %: unmodelled mode";
  return cand;
}

/// The spring of a flexible link's beam whose stiffness may change with the amplitude: searched
/// up to κ s² = 4 at the baseline's RMS deflection. (Joint springs are not proposed yet.)
void stiffness_candidate(const DiagnosisEvidence& ev, const std::string& shifted,
                         std::vector<Candidate>& out) {
  const std::optional<Spring> spring = ev.model.spring(0);
  if (!spring || !spring->beam || has_effect(ev.model, "amplitude_dependent_stiffness")) return;
  const Mat& q = ev.baseline.comparison.q;
  Vec s = Vec::Zero(q.rows());
  for (size_t i = 0; i < spring->coords.size(); ++i)
    s += spring->amplitude(static_cast<Eigen::Index>(i)) * q.col(spring->coords[i]);
  const double rms = std::sqrt(s.squaredNorm() / static_cast<double>(s.size()));
  if (!(rms > 0)) return;
  const double k = 4.0 / (rms * rms);
  out.push_back(effect_candidate(
      "amplitude_dependent_stiffness", {"kappa"}, {0.0}, {-k}, {k},
      [](const std::vector<double>& x) {
        return EffectSpec{"amplitude_dependent_stiffness", "", "", {{"kappa", x[0]}}, {}};
      },
      shifted.empty() ? "mode frequencies of the model and the data differ with amplitude"
                      : shifted + ": stiffness that changes with amplitude",
      ""));
}

void spectral_candidates(const DiagnosisEvidence& ev, std::vector<Candidate>& out) {
  std::string shifted;
  const std::vector<Unexplained> lonely = residual_resonances(ev, &shifted);
  // Up to two distinct unexplained peaks, each a candidate mode (residual_peaks: from the lowest
  // frequency the record resolves).
  std::vector<Unexplained> tried;
  for (const Unexplained& u : lonely) {
    if (tried.size() >= 2) continue;
    bool distinct = true;
    for (const auto& t : tried)
      distinct = distinct && std::abs(t.peak.f_hz - u.peak.f_hz) > 0.1 * u.peak.f_hz;
    if (!distinct) continue;
    tried.push_back(u);
    out.push_back(mode_candidate(ev, u));
  }
  stiffness_candidate(ev, shifted, out);
}

/// The measured against the model's resonance (or damping) of the first channel with both.
std::string mode_comparison(const Validation& v, bool damping) {
  for (const auto& ch : v.channels)
    if (!ch.measured_modes.empty() && !ch.model_modes.empty()) {
      const Peak& m = ch.measured_modes.front();
      const Peak* best = &ch.model_modes.front();
      for (const Peak& q : ch.model_modes)
        if (std::abs(q.f_hz - m.f_hz) < std::abs(best->f_hz - m.f_hz)) best = &q;
      return damping ? "in " + ch.name + " the measured damping ratio is " + g3(m.zeta) +
                           ", the model's " + g3(best->zeta)
                     : "in " + ch.name + " the measured mode is at " +
                           num_text(std::round(m.f_hz * 100) / 100) + " Hz, the model's at " +
                           num_text(std::round(best->f_hz * 100) / 100) + " Hz";
    }
  return "";
}

std::string parameter_evidence(const DiagnosisEvidence& ev, const ModelParameter& p) {
  using K = ModelParameter::Kind;
  if (p.kind == K::stiffness || p.kind == K::damping) {
    const std::string modes = mode_comparison(ev.baseline, p.kind == K::damping);
    const std::string what = p.kind == K::damping ? "damping parameter " : "stiffness parameter ";
    return modes.empty() ? what + p.name + " (no measured mode to compare with)"
                         : modes + ": " + what + p.name;
  }
  if (p.kind == K::inertia) {
    for (const Channel& ch : ev.baseline.comparison.channels)
      if (ch.kind == "torque_balance") {
        const Vec e = masked(Vec(ch.model - ch.measured), ev.fit);
        const Vec alpha = masked(ev.baseline.comparison.a.col(ch.coord), ev.fit);
        return "residual torque follows the acceleration (correlation " +
               g3(correlation(e, alpha)) + "): inertia " + p.name;
      }
  }
  return "the " + p.name + " changes the inertia the actuators move and the mode frequencies";
}

/// The part of a parameter name before its last '.' ("joints[1]" of "joints[1].stiffness"; ""
/// for the flexible link's "E").
std::string owner(const std::string& name) {
  const size_t dot = name.rfind('.');
  return dot == std::string::npos ? "" : name.substr(0, dot);
}

void parameter_candidates(const DiagnosisEvidence& ev, std::vector<Candidate>& out) {
  const std::vector<ModelParameter> params = ev.model.parameters();
  // A stiffness and the damping of the same part, fitted together: a mode's frequency and its
  // damping. Fitted one at a time, an undamped model's ringing pulls the stiffness the wrong
  // way, and a damping fitted to the wrong frequency runs to its bound.
  using K = ModelParameter::Kind;
  for (const ModelParameter& k : params) {
    if (!k.searched() || k.kind != K::stiffness) continue;
    for (const ModelParameter& d : params) {
      if (!d.searched() || d.kind != K::damping || owner(d.name) != owner(k.name)) continue;
      Candidate c;
      c.effect = "parameter:" + k.name + "+" + d.name;
      c.names = {k.name, d.name};
      c.x0 = {k.value, d.value};
      c.lo = {k.search_min, d.search_min};
      c.hi = {k.search_max, d.search_max};
      const std::string kn = k.name, dn = d.name;
      c.change = [kn, dn](const std::vector<double>& x) {
        return ModelChange{{}, {{kn, x[0]}, {dn, x[1]}}};
      };
      const std::string f = mode_comparison(ev.baseline, false),
                        z = mode_comparison(ev.baseline, true);
      c.evidence = (f.empty() ? std::string("no measured mode to compare with") : f + "; " + z) +
                   ": stiffness " + k.name + " and damping " + d.name + " together";
      out.push_back(std::move(c));
    }
  }
  for (const ModelParameter& p : params) {
    if (!p.searched()) continue;
    Candidate c;
    c.effect = "parameter:" + p.name;
    c.names = {p.name};
    c.x0 = {p.value};
    c.lo = {p.search_min};
    c.hi = {p.search_max};
    const std::string name = p.name;
    c.change = [name](const std::vector<double>& x) { return ModelChange{{}, {{name, x[0]}}}; };
    c.evidence = parameter_evidence(ev, p);
    out.push_back(std::move(c));
  }
}

/// The best offset of a sensor is its mean residual.
void offset_candidates(const DiagnosisEvidence& ev, std::vector<Candidate>& out) {
  for (const Channel& ch : ev.baseline.comparison.channels) {
    if (ch.kind != "sensor") continue;
    const Vec res = masked(Vec(ch.measured - ch.model), ev.fit);
    const double off0 = res.mean();
    const double se = std::sqrt((res.array() - off0).square().mean() / (res.size() / 50.0 + 1));
    const double span = std::max(std::abs(off0) * 3, 1e-12);
    const std::string sname = ch.name;
    Candidate c = effect_candidate(
        "sensor_offset", {"offset"}, {off0}, {-span}, {span},
        [sname](const std::vector<double>& x) {
          return EffectSpec{"sensor_offset", "", sname, {{"offset", x[0]}}, {}};
        },
        "the residual of " + sname + " has mean " + g3(off0) + " " + ch.unit + " (" +
            g3(std::abs(off0) / std::max(se, 1e-300)) + " standard errors): sensor offset",
        sname);
    out.push_back(std::move(c));
  }
}

/// A sensor's scale factor: the measured channel is a multiple of the model's (least squares);
/// only where the model's channel has content and follows the measured one.
void gain_candidates(const DiagnosisEvidence& ev, std::vector<Candidate>& out) {
  for (const Channel& ch : ev.baseline.comparison.channels) {
    if (ch.kind != "sensor") continue;
    bool has = false;
    for (const auto& e : ev.model.effect_list())
      has = has || (e.type == "sensor_gain" && e.sensor == ch.name);
    if (has) continue;
    const Vec y = masked(ch.model, ev.fit), m = masked(ch.measured, ev.fit);
    const Vec yc = y.array() - y.mean(), mc = m.array() - m.mean();
    const double rho = correlation(y, m);
    if (!(yc.squaredNorm() > 0) || rho < 0.3) continue;
    const double g0 = std::clamp(mc.dot(yc) / yc.squaredNorm(), 0.25, 4.0);
    const std::string sname = ch.name;
    out.push_back(effect_candidate(
        "sensor_gain", {"gain"}, {g0}, {0.2}, {5.0},
        [sname](const std::vector<double>& x) {
          return EffectSpec{"sensor_gain", "", sname, {{"gain", x[0]}}, {}};
        },
        "the measured " + sname + " is " + g3(g0) + " x the model's (least squares, correlation " +
            g3(rho) + "): a calibration factor of the sensor",
        sname));
  }
}

}  // namespace

std::vector<Candidate> propose_candidates(const DiagnosisEvidence& ev) {
  std::vector<Candidate> out;
  std::vector<const Channel*> torques;
  for (const Channel& ch : ev.baseline.comparison.channels)
    if (ch.kind == "torque_balance") torques.push_back(&ch);
  for (const Channel* torque : torques) actuator_candidates(ev, *torque, torques.size() > 1, out);
  spectral_candidates(ev, out);
  parameter_candidates(ev, out);
  gain_candidates(ev, out);
  offset_candidates(ev, out);
  return out;
}

}  // namespace flexinv

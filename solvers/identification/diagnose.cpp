#include "solvers/identification/diagnose.hpp"

#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <limits>
#include <nlopt.hpp>

#include "problems/errors.hpp"
#include "problems/limits.hpp"
#include "problems/model_io.hpp"
#include "problems/text.hpp"
#include "problems/yaml_field.hpp"
#include "solvers/identification/candidates.hpp"

namespace flexinv {

namespace {

// More blocks than this are shorter than any effect the fits can see (and each costs a
// comparison per candidate).
constexpr double kMaxBlocks = 1000;

double mean_nrmse(const DataComparison& c, const std::vector<char>& mask) {
  double s = 0;
  for (const Channel& ch : c.channels) s += channel_error(c.t, ch.measured, ch.model, mask).nrmse;
  return c.channels.empty() ? 0.0 : s / static_cast<double>(c.channels.size());
}

std::string pct(double x) { return num_text(std::round(1000 * x) / 10) + " %"; }
std::string g3(double x) {
  char b[32];
  std::snprintf(b, sizeof b, "%.3g", x);
  return b;
}
bool trace() { return std::getenv("FLEXINV_DIAGNOSE_TRACE") != nullptr; }

struct Context {
  std::shared_ptr<const Model> model;  ///< as loaded, with its effects
  YAML::Node root;                     ///< its file: what the findings' model files start from
  std::string origin;
  Measurement data;
  std::vector<char> fit;  ///< samples of the fit part
  ValidateOptions vo;
};

/// The model with a candidate's change: parameters set on the bare model, then the model's
/// effects and the added ones (checked as a model file's would be).
std::shared_ptr<const Model> changed_model(const Context& cx, const ModelChange& change) {
  std::shared_ptr<Model> bare = bare_model(*cx.model).with_parameters(change.set);
  std::vector<EffectSpec> added = change.add;
  check_effects(added, *bare);
  std::vector<EffectSpec> effects = cx.model->effect_list();
  effects.insert(effects.end(), added.begin(), added.end());
  return with_effects(bare, effects);
}

struct Evaluation {
  double cost = std::numeric_limits<double>::infinity();
  ModelChange change;
  std::vector<std::pair<std::string, double>> extra;
};

Evaluation evaluate(const Context& cx, const Candidate& c, const std::vector<double>& x) {
  Evaluation ev;
  try {
    ev.change = c.change(x);
    const auto model = changed_model(cx, ev.change);
    DataComparison cmp = compare_to_measurement(*model, cx.data, cx.vo);
    if (c.refine)
      ev.cost = c.refine(x, cmp, &ev.extra, &ev.change);
    else
      ev.cost = mean_nrmse(cmp, cx.fit);
    if (!std::isfinite(ev.cost)) ev.cost = std::numeric_limits<double>::infinity();
  } catch (const std::exception& e) {
    // out of the model's valid range, or the comparison failed: not a candidate value
    if (trace()) std::fprintf(stderr, "  %s: %s\n", c.effect.c_str(), e.what());
  }
  return ev;
}

/// Fit and score parts: blocks of `block` seconds, even ones fit, odd ones score.
void split_blocks(const Measurement& data, double block, std::vector<char>& fit,
                  std::vector<char>& score, Diagnosis& D) {
  const Eigen::Index N = data.t.size();
  const double t0 = data.t(0), t_end = data.t(N - 1);
  fit.resize(static_cast<size_t>(N));
  score.resize(static_cast<size_t>(N));
  for (Eigen::Index k = 0; k < N; ++k) {
    const long b = static_cast<long>(std::floor((data.t(k) - t0) / block));
    fit[k] = b % 2 == 0;
    score[k] = !fit[k];
  }
  for (double a = t0; a < t_end; a += 2 * block) {
    D.fit_blocks.emplace_back(a, std::min(a + block, t_end));
    if (a + block < t_end) D.score_blocks.emplace_back(a + block, std::min(a + 2 * block, t_end));
  }
}

/// The candidate's parameters mapped to the unit cube (log scale over ranges wider than 20x).
struct Scaling {
  const Candidate& c;
  std::vector<bool> log;
  explicit Scaling(const Candidate& cand) : c(cand), log(cand.names.size()) {
    for (size_t i = 0; i < log.size(); ++i) log[i] = c.lo[i] > 0 && c.hi[i] / c.lo[i] > 20;
  }
  std::vector<double> physical(const std::vector<double>& z) const {
    std::vector<double> x(z.size());
    for (size_t i = 0; i < z.size(); ++i)
      x[i] = log[i] ? c.lo[i] * std::pow(c.hi[i] / c.lo[i], z[i])
                    : c.lo[i] + z[i] * (c.hi[i] - c.lo[i]);
    return x;
  }
  std::vector<double> unit(const std::vector<double>& xs) const {
    std::vector<double> z(xs.size());
    for (size_t i = 0; i < xs.size(); ++i) {
      const double x0 = std::clamp(xs[i], c.lo[i], c.hi[i]);
      z[i] = log[i] ? std::log(x0 / c.lo[i]) / std::log(c.hi[i] / c.lo[i])
                    : (c.hi[i] > c.lo[i] ? (x0 - c.lo[i]) / (c.hi[i] - c.lo[i]) : 0.0);
    }
    return z;
  }
};

/// Bounded Subplex on the fit part from the candidate's start (one parameter: a coarse scan
/// first, the costs of saturation limits or delays have local minima). Returns the best point
/// seen, its evaluation and the number of evaluations.
Evaluation fit_candidate(const Context& cx, const Candidate& c, int max_evaluations,
                         std::vector<double>* best_x, int* evals) {
  const size_t n = c.names.size();
  const Scaling scale(c);
  const std::vector<double> z0 = scale.unit(c.x0);
  Evaluation best;
  *best_x = scale.physical(z0);
  *evals = 0;
  std::function<double(const std::vector<double>&)> objective = [&](const std::vector<double>& z) {
    ++*evals;
    Evaluation ev = evaluate(cx, c, scale.physical(z));
    if (trace())
      std::fprintf(stderr, "  %s x0=%.6g cost=%.6g\n", c.effect.c_str(), scale.physical(z)[0],
                   ev.cost);
    if (ev.cost < best.cost) {
      best = ev;
      *best_x = scale.physical(z);
    }
    return std::isfinite(ev.cost) ? ev.cost : 1e6;
  };
  nlopt::opt o(nlopt::LN_SBPLX, static_cast<unsigned>(n));
  o.set_lower_bounds(std::vector<double>(n, 0.0));
  o.set_upper_bounds(std::vector<double>(n, 1.0));
  o.set_initial_step(std::vector<double>(n, 0.1));
  o.set_xtol_abs(1e-4);
  o.set_ftol_rel(1e-5);
  o.set_maxeval(c.effect == "sensor_offset" ? 25 : max_evaluations);
  o.set_min_objective(
      [](unsigned dim, const double* z, double*, void* data) {
        auto* f = static_cast<std::function<double(const std::vector<double>&)>*>(data);
        return (*f)(std::vector<double>(z, z + dim));
      },
      &objective);
  std::vector<double> z = z0;
  if (n == 1 && c.effect != "sensor_offset") {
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
  return best;
}

/// σ of each parameter from the curvature of the fit cost (white-residual approximation: J =
/// NRMSE, σ² = J / (N_eff J″)); a neighbour outside the valid range leaves it unknown.
std::vector<std::pair<std::string, double>> uncertainty(const Context& cx, const Candidate& c,
                                                        const std::vector<double>& x, double cost,
                                                        int smoothing_window) {
  const double neff = static_cast<double>(std::count(cx.fit.begin(), cx.fit.end(), 1)) /
                      std::max(1, smoothing_window / 3);
  std::vector<std::pair<std::string, double>> out;
  for (size_t i = 0; i < c.names.size(); ++i) {
    const double h = std::max(1e-3 * std::abs(x[i]), 1e-6 * (c.hi[i] - c.lo[i]));
    std::vector<double> xp = x, xm = x;
    xp[i] += h;
    xm[i] -= h;
    const double cp = evaluate(cx, c, xp).cost, cm = evaluate(cx, c, xm).cost;
    const double H = (cp - 2 * cost + cm) / (h * h);
    out.emplace_back(c.names[i],
                     std::isfinite(H) && H > 0 ? std::sqrt(cost / (neff * H)) : std::nan(""));
  }
  return out;
}

/// One candidate fitted and scored; false if it could not be fitted or its model does not
/// validate (said on the progress stream).
bool finding_of(const Context& cx, const Candidate& c, const DiagnoseOptions& opt,
                const ValidateOptions& vs, double base_score, Diagnosis& D) {
  std::vector<double> x;
  int evals = 0;
  const Evaluation best = fit_candidate(cx, c, opt.max_evaluations, &x, &evals);
  if (!std::isfinite(best.cost)) return false;
  Finding f;
  f.effect = c.effect;
  f.target = c.target;
  for (size_t i = 0; i < c.names.size(); ++i) f.parameters.emplace_back(c.names[i], x[i]);
  for (const auto& e : best.extra) f.parameters.push_back(e);
  f.fixed = c.fixed;
  f.score_fit = best.cost;
  f.evaluations = evals;
  f.evidence = c.evidence;
  f.uncertainty = uncertainty(cx, c, x, best.cost, opt.validate.smoothing_window);
  try {
    f.model_yaml =
        model_file_with(cx.root, bare_model(*cx.model), best.change.add, best.change.set);
    auto m = load_model_text(f.model_yaml, cx.origin);  // exactly what --apply writes
    Validation v = validate(*m, cx.data, vs);
    f.score_after = v.score;
    D.after.emplace_back(f.effect, std::move(v.comparison));
  } catch (const std::exception& ex) {
    if (opt.progress)
      opt.progress("diagnose: " + f.effect + " dropped: its fitted model does not validate (" +
                   ex.what() + ")");
    return false;
  }
  f.improvement = base_score > 0 ? (base_score - f.score_after) / base_score : 0.0;
  f.ranked = f.improvement - opt.penalty_per_parameter * static_cast<double>(f.parameters.size());
  D.findings.push_back(std::move(f));
  return true;
}

/// One sensor_offset finding (the best sensor's), then all ranked best first; the series of the
/// first three kept.
void rank_findings(Diagnosis& D) {
  int keep = -1;
  for (size_t i = 0; i < D.findings.size(); ++i)
    if (D.findings[i].effect == "sensor_offset" &&
        (keep < 0 || D.findings[i].ranked > D.findings[keep].ranked))
      keep = static_cast<int>(i);
  std::vector<size_t> order;
  for (size_t i = 0; i < D.findings.size(); ++i)
    if (D.findings[i].effect != "sensor_offset" || static_cast<int>(i) == keep) order.push_back(i);
  std::stable_sort(order.begin(), order.end(),  // ties: in the order they were proposed
                   [&](size_t a, size_t b) { return D.findings[a].ranked > D.findings[b].ranked; });
  std::vector<Finding> ranked;
  std::vector<std::pair<std::string, DataComparison>> after;
  for (size_t i : order) {
    ranked.push_back(std::move(D.findings[i]));
    if (after.size() < 3) after.push_back(std::move(D.after[i]));
  }
  D.findings = std::move(ranked);
  D.after = std::move(after);
}

void verdict(Diagnosis& D, const DiagnoseOptions& opt) {
  const double base_score = D.baseline.score;
  if (!D.findings.empty() && D.findings.front().ranked >= opt.min_improvement) {
    const Finding& f = D.findings.front();
    D.verdict = f.effect;
    D.verdict_reason = f.evidence + "; adding it lowers the score on the held-out part from " +
                       g3(base_score) + " to " + g3(f.score_after) + " (" + pct(f.improvement) +
                       ")";
    return;
  }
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

}  // namespace

Diagnosis diagnose(const std::string& model_yaml, const std::string& origin,
                   const Measurement& data, const DiagnoseOptions& opt) {
  auto say = [&](const std::string& s) {
    if (opt.progress) opt.progress(s);
  };
  Context cx;
  const Field root = Field::load_string(model_yaml, origin);
  cx.root = root.node();
  cx.origin = origin;
  cx.data = data;
  cx.vo = opt.validate;
  cx.model = load_model(root);
  const Eigen::Index N = data.t.size();
  const double t0 = data.t(0), t_end = data.t(N - 1);
  const double block = opt.block > 0 ? opt.block : std::max(1.0, (t_end - t0) / 10);
  if (!(block <= 0.5 * (t_end - t0)))
    throw InputError("diagnose: block length " + num_text(block) + " s: the record (" +
                     num_text(t_end - t0) + " s) must hold at least two blocks");
  checked_count(
      (t_end - t0) / block, 2, kMaxBlocks, "fit and score blocks",
      "diagnose: --block " + num_text(block) + " s on a record of " + num_text(t_end - t0) + " s",
      "raise --block");
  Diagnosis D;
  std::vector<char> score;
  split_blocks(data, block, cx.fit, score, D);
  ValidateOptions vs = opt.validate;
  vs.score_mask = score;
  say("diagnose: baseline comparison (" + std::to_string(N) + " samples, blocks of " +
      num_text(block) + " s)");
  D.baseline = validate(*cx.model, data, vs);
  const std::vector<Candidate> cands =
      propose_candidates({*cx.model, data, D.baseline, cx.fit, data.rate_hz()});
  for (size_t i = 0; i < cands.size(); ++i) {
    const Candidate& c = cands[i];
    say("diagnose: fitting " + c.effect + (c.target.empty() ? "" : " (" + c.target + ")") + " (" +
        std::to_string(i + 1) + "/" + std::to_string(cands.size()) + ")");
    finding_of(cx, c, opt, vs, D.baseline.score, D);
  }
  rank_findings(D);
  verdict(D, opt);
  say("diagnose: verdict " + D.verdict);
  return D;
}

}  // namespace flexinv

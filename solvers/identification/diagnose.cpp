#include "solvers/identification/diagnose.hpp"

#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <limits>
#include <map>
#include <mutex>
#include <nlopt.hpp>
#include <optional>
#include <system_error>
#include <thread>

#include "problems/errors.hpp"
#include "problems/limits.hpp"
#include "problems/model_io.hpp"
#include "problems/text.hpp"
#include "problems/yaml_field.hpp"
#include "solvers/identification/candidates.hpp"
#include "solvers/identification/noise_floor.hpp"

namespace flexinv {

namespace {

// More blocks than this are shorter than any effect the fits can see (and each costs a
// comparison per candidate).
constexpr double kMaxBlocks = 1000;
/// The fewest samples of a cross-validation block (a shorter one holds no dynamics to fit).
constexpr int kMinBlockSamples = 8;

double mean_nrmse(const DataComparison& c, const std::vector<char>& mask) {
  double s = 0;
  for (const Channel& ch : c.channels) s += channel_error(c.t, ch.measured, ch.model, mask).nrmse;
  return c.channels.empty() ? 0.0 : s / static_cast<double>(c.channels.size());
}

/// Sum of squared residuals of each channel over each fold: [channel][fold].
using FoldSums = std::vector<std::vector<double>>;
FoldSums fold_sums(const DataComparison& c, const std::vector<int>& fold_of, int folds) {
  FoldSums s(c.channels.size(), std::vector<double>(static_cast<size_t>(folds), 0.0));
  for (size_t i = 0; i < c.channels.size(); ++i) {
    const Channel& ch = c.channels[i];
    for (Eigen::Index k = 0; k < c.t.size(); ++k) {
      const double d = ch.model(k) - ch.measured(k);
      s[i][fold_of[k]] += d * d;
    }
  }
  return s;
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
  std::vector<char> fit;  ///< samples the fits use (all, or all but one fold)
  ValidateOptions vo;
  std::vector<int> fold_of;  ///< fold of each sample
  int folds = 0;
  std::vector<double> floor;  ///< noise floor per channel (mean square)
  FoldSums base;              ///< the baseline's squared residuals per channel and fold
  std::vector<double> ref;    ///< RMS(measured − mean) per channel (NRMSE's reference)
  std::vector<std::pair<std::string, std::string>> channels;  ///< name and unit of each
  const std::vector<Candidate>* candidates = nullptr;
};

/// The model with a candidate's change: parameters set on the bare model, then the model's
/// effects and the added ones (checked as a model file's would be).
std::shared_ptr<const Model> changed_model(const Context& cx, const ModelChange& change) {
  std::shared_ptr<Model> bare = bare_model(*cx.model).with_parameters(change.set);
  std::vector<EffectSpec> added = change.add;
  check_effects(added, *bare);
  std::vector<EffectSpec> effects =
      change.existing.empty() ? cx.model->effect_list() : change.existing;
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
/// first, the costs of saturation limits or delays have local minima; `from_fit`: the start is
/// an earlier fit's optimum, searched around with a small step and no scan). Returns the best
/// point seen, its evaluation and the number of evaluations.
Evaluation fit_candidate(const Context& cx, const Candidate& c, int max_evaluations,
                         std::vector<double>* best_x, int* evals, bool from_fit = false) {
  const size_t n = c.names.size();
  const Scaling scale(c);
  const std::vector<double> z0 = scale.unit(c.x0);
  Evaluation best;
  *best_x = scale.physical(z0);
  *evals = 0;
  // Subplex comes back to points it has evaluated (on a bound, after a step is halved): each is
  // evaluated once (the comparison is deterministic), and only those count as evaluations.
  std::map<std::vector<double>, double> seen;
  std::function<double(const std::vector<double>&)> objective = [&](const std::vector<double>& z) {
    if (const auto at = seen.find(z); at != seen.end()) return at->second;
    ++*evals;
    Evaluation ev = evaluate(cx, c, scale.physical(z));
    if (trace())
      std::fprintf(stderr, "  %s x0=%.6g cost=%.6g\n", c.effect.c_str(), scale.physical(z)[0],
                   ev.cost);
    if (ev.cost < best.cost) {
      best = ev;
      *best_x = scale.physical(z);
    }
    return seen[z] = std::isfinite(ev.cost) ? ev.cost : 1e6;
  };
  nlopt::opt o(nlopt::LN_SBPLX, static_cast<unsigned>(n));
  o.set_lower_bounds(std::vector<double>(n, 0.0));
  o.set_upper_bounds(std::vector<double>(n, 1.0));
  o.set_initial_step(std::vector<double>(n, from_fit ? 0.01 : 0.1));
  o.set_xtol_abs(1e-4);
  o.set_ftol_rel(1e-5);
  // A sensor's offset or gain: a smooth one-dimensional cost, started at its least-squares value.
  const bool sensor = c.effect == "sensor_offset" || c.effect == "sensor_gain";
  o.set_maxeval(sensor ? std::min(15, max_evaluations) : max_evaluations);
  o.set_min_objective(
      [](unsigned dim, const double* z, double*, void* data) {
        auto* f = static_cast<std::function<double(const std::vector<double>&)>*>(data);
        return (*f)(std::vector<double>(z, z + dim));
      },
      &objective);
  std::vector<double> z = z0;
  if (n == 1 && !sensor && !from_fit) {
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

/// What a model (a fitted candidate, or one fold model per fold) does to each channel, against
/// the baseline: `after[i][f]` is channel i's sum of squared residuals over fold f.
std::vector<ChannelEvidence> channel_evidence(const Context& cx, const FoldSums& after,
                                              const DiagnoseOptions& opt) {
  const double n = static_cast<double>(cx.fold_of.size());
  std::vector<ChannelEvidence> out;
  for (size_t i = 0; i < after.size(); ++i) {
    ChannelEvidence e;
    e.channel = cx.channels[i].first;
    e.unit = cx.channels[i].second;
    e.floor = cx.floor[i];
    double s0 = 0, s1 = 0;
    for (int f = 0; f < cx.folds; ++f) {
      s0 += cx.base[i][f];
      s1 += after[i][f];
      e.folds_better += after[i][f] < cx.base[i][f];
    }
    e.before = s0 / n;
    e.after = s1 / n;
    const double systematic = e.before - e.floor;
    e.explained = e.before > (1 + opt.min_excess) * e.floor && systematic > 0
                      ? (e.before - e.after) / systematic
                      : 0.0;
    e.harmed = e.after - e.before > opt.max_harm * e.before;
    out.push_back(e);
  }
  return out;
}

/// Mean NRMSE over the channels from sums of squares per fold, against the baseline's RMS of each
/// measured channel (a torque balance's delivered side changes with an actuator effect).
double score_of(const Context& cx, const FoldSums& sums) {
  const double n = static_cast<double>(cx.fold_of.size());
  double s = 0;
  for (size_t i = 0; i < sums.size(); ++i) {
    double t = 0;
    for (double x : sums[i]) t += x;
    s += std::sqrt(t / n) / cx.ref[i];
  }
  return sums.empty() ? 0.0 : s / static_cast<double>(sums.size());
}

/// The rule of DiagnoseOptions on a finding's channels: marks the evidence channels and sets the
/// finding's explained share (its best channel's) and its rank: the log-likelihood gain per
/// sample of Gaussian residuals with a variance of their own in each channel,
/// Σ_c ln(before_c / after_c), less the parameter penalty (held out when cross-validated, so
/// the penalty only breaks near ties). True if it may be the verdict.
bool passes(Finding& f, const DiagnoseOptions& opt, int folds) {
  const int min_folds = opt.min_folds >= 0 ? opt.min_folds : std::max(1, folds - 1);
  bool harm = false, any = false;
  double gain = 0;
  f.explained = 0;
  for (ChannelEvidence& e : f.channels) {
    harm = harm || e.harmed;
    f.explained = std::max(f.explained, e.explained);
    if (e.before > 0 && e.after > 0) gain += std::log(e.before / e.after);
  }
  for (ChannelEvidence& e : f.channels) {
    e.evidence = !harm && e.explained >= opt.min_explained &&
                 (!f.cross_validated || e.folds_better >= min_folds);
    any = any || e.evidence;
  }
  f.ranked = gain - opt.penalty_per_parameter * static_cast<double>(f.parameters.size());
  return any;
}

/// A fitted value at its search bound, or outside what the model calls physically plausible.
std::vector<std::string> fit_flags(const Model& model, const Candidate& c,
                                   const std::vector<double>& x) {
  std::vector<std::string> flags;
  for (size_t i = 0; i < c.names.size(); ++i) {
    const double span = c.hi[i] - c.lo[i];
    if (span > 0 && (x[i] - c.lo[i] < 1e-3 * span || c.hi[i] - x[i] < 1e-3 * span))
      flags.push_back(c.names[i] + " = " + g3(x[i]) + " is at its search bound [" + g3(c.lo[i]) +
                      ", " + g3(c.hi[i]) + "]: the best value may lie beyond it");
  }
  if (c.effect.rfind("parameter:", 0) == 0)
    for (const ModelParameter& p : model.parameters())
      for (size_t i = 0; i < c.names.size(); ++i)
        if (c.names[i] == p.name && p.plausible_max > p.plausible_min &&
            (x[i] < p.plausible_min || x[i] > p.plausible_max))
          flags.push_back(p.name + " = " + g3(x[i]) + " " + p.unit +
                          " is outside the physically plausible " + g3(p.plausible_min) + " .. " +
                          g3(p.plausible_max) + " " + p.unit + " (" + p.plausible_why +
                          "): it may stand in for another effect");
  return flags;
}

/// One candidate's screening: its finding and its comparison, or nothing (`dropped` says why
/// when its fitted model does not validate).
struct Screened {
  std::optional<Finding> finding;
  std::pair<std::string, DataComparison> after;
  std::string dropped;
};

/// The candidate fitted on the whole record; its finding screened (in-sample). Reads the
/// context only: the candidates are screened in parallel.
Screened screen(const Context& cx, const Candidate& c, const DiagnoseOptions& opt) {
  Screened out;
  std::vector<double> x;
  int evals = 0;
  const Evaluation best = fit_candidate(cx, c, opt.max_evaluations, &x, &evals);
  if (!std::isfinite(best.cost)) return out;
  Finding f;
  f.effect = c.effect;
  f.target = c.target;
  f.candidate = static_cast<int>(&c - cx.candidates->data());
  for (size_t i = 0; i < c.names.size(); ++i) f.parameters.emplace_back(c.names[i], x[i]);
  for (const auto& e : best.extra) f.parameters.push_back(e);
  f.fixed = c.fixed;
  f.flags = fit_flags(*cx.model, c, x);
  f.evaluations = evals;
  f.evidence = c.evidence;
  f.uncertainty = uncertainty(cx, c, x, best.cost, opt.validate.smoothing_window);
  try {
    f.model_yaml =
        model_file_with(cx.root, bare_model(*cx.model), best.change.add, best.change.set);
    auto m = load_model_text(f.model_yaml, cx.origin);  // exactly what --apply writes
    Validation v = validate(*m, cx.data, cx.vo);
    if (v.comparison.channels.size() != cx.channels.size())
      throw std::runtime_error("it compares other channels than the model");
    const FoldSums sums = fold_sums(v.comparison, cx.fold_of, cx.folds);
    f.score_fit = v.score;  // what validate says of the written file
    f.score_after = f.score_fit;
    f.channels = channel_evidence(cx, sums, opt);
    out.after = {finding_label(f), std::move(v.comparison)};
  } catch (const std::exception& ex) {
    out.dropped = "diagnose: " + f.effect + " dropped: its fitted model does not validate (" +
                  ex.what() + ")";
    return out;
  }
  passes(f, opt, cx.folds);
  if (f.explained < 0.05) f.flags.clear();  // bounds of a candidate that explains nothing
  out.finding = std::move(f);
  return out;
}

/// Every candidate screened, `threads` at a time (0: one per core); the results in the
/// candidates' order, as one thread gives them. Progress: a line as each is done.
std::vector<Screened> screen_all(const Context& cx, const std::vector<Candidate>& cands,
                                 const DiagnoseOptions& opt) {
  std::vector<Screened> out(cands.size());
  std::vector<std::exception_ptr> failed(cands.size());
  std::atomic<size_t> next{0};
  std::mutex said;
  size_t done = 0;
  auto work = [&] {
    for (size_t i; (i = next++) < cands.size();) {
      try {
        out[i] = screen(cx, cands[i], opt);
      } catch (...) {
        failed[i] = std::current_exception();
      }
      if (!opt.progress) continue;
      const std::lock_guard<std::mutex> lock(said);
      const Candidate& c = cands[i];
      opt.progress("diagnose: fitted " + c.effect +
                   (c.target.empty() ? "" : " (" + c.target + ")") + " (" + std::to_string(++done) +
                   "/" + std::to_string(cands.size()) + ")");
      if (!out[i].dropped.empty()) opt.progress(out[i].dropped);
    }
  };
  const unsigned cores = std::max(1u, std::thread::hardware_concurrency());
  const size_t n = std::min<size_t>(cands.size(), opt.threads > 0 ? opt.threads : cores);
  std::vector<std::thread> pool;
  for (size_t t = 1; t < n; ++t) {
    try {
      pool.emplace_back(work);
    } catch (const std::system_error&) {
      break;  // no more threads to be had: those there are (at least this one) do the rest
    }
  }
  work();
  for (std::thread& t : pool) t.join();
  for (const std::exception_ptr& e : failed)
    if (e) std::rethrow_exception(e);
  return out;
}

/// K-fold cross-validation of a screened finding: fold k is predicted by the candidate refitted
/// (from the signature start, as the screening fit) on the other folds.
void cross_validate(Context& cx, const Candidate& c, const DiagnoseOptions& opt, Finding& f) {
  const std::vector<char> all = cx.fit;
  FoldSums held(cx.base.size(), std::vector<double>(static_cast<size_t>(cx.folds), 0.0));
  std::vector<FoldSums> per_fold;
  for (int k = 0; k < cx.folds; ++k) {
    for (size_t s = 0; s < cx.fit.size(); ++s) cx.fit[s] = cx.fold_of[s] != k;
    std::vector<double> x;
    int evals = 0;
    const Evaluation best = fit_candidate(cx, c, opt.cv_evaluations, &x, &evals);
    f.evaluations += evals;
    FoldSums sums;
    try {
      if (!std::isfinite(best.cost)) throw std::runtime_error("no finite cost");
      sums = fold_sums(compare_to_measurement(*changed_model(cx, best.change), cx.data, cx.vo),
                       cx.fold_of, cx.folds);
    } catch (const std::exception&) {
      sums = cx.base;  // the fold could not be fitted: it predicts nothing better than the model
    }
    for (size_t i = 0; i < held.size(); ++i) held[i][k] = sums[i][k];
    per_fold.push_back(std::move(sums));
  }
  cx.fit = all;
  f.cross_validated = true;
  f.channels = channel_evidence(cx, held, opt);
  f.score_after = score_of(cx, held);
  // The spread: each fold's own explained share on the best channel.
  size_t best = 0;
  for (size_t i = 0; i < f.channels.size(); ++i)
    if (f.channels[i].explained > f.channels[best].explained) best = i;
  f.fold_explained.clear();
  for (int k = 0; k < cx.folds; ++k) {
    const double b0 = cx.base[best][k], b1 = held[best][k];
    const double n = static_cast<double>(std::count(cx.fold_of.begin(), cx.fold_of.end(), k));
    const double sys = b0 - n * cx.floor[best];
    f.fold_explained.push_back(sys > 0 ? (b0 - b1) / sys : 0.0);
  }
}

/// The verdict's candidate refitted from its screened optimum with a small step (the screening's
/// budget can stop a two-parameter fit short: E+zeta 8 % off in zeta, which the next round then
/// explains by another effect), together with the parameters of the effects the model already
/// has (found in earlier rounds, fitted then without this one), from their values, within
/// 0.5..2 of them: a viscous friction fitted before a delay was known absorbed part of the
/// delay. The finding's parameters, its model file and score_fit become the refit's if it scores
/// better; `refitted` lists the changed values of the earlier effects.
void polish(Context& cx, const Candidate& c, const DiagnoseOptions& opt, Finding& f) {
  const std::vector<EffectSpec> existing = cx.model->effect_list();
  Candidate j = c;
  struct Slot {
    size_t effect, parameter;
  };
  std::vector<Slot> slots;
  for (size_t e = 0; e < existing.size(); ++e)
    for (size_t p = 0; p < existing[e].parameters.size(); ++p) {
      const auto& [name, v] = existing[e].parameters[p];
      if (!(v > 0)) continue;
      const EffectSpec& s = existing[e];
      j.names.push_back(s.type + (s.input.empty() ? "" : "(" + s.input + ")") +
                        (s.sensor.empty() ? "" : "(" + s.sensor + ")") + "." + name);
      j.x0.push_back(v);
      j.lo.push_back(0.5 * v);
      j.hi.push_back(2 * v);
      slots.push_back({e, p});
    }
  const size_t n = c.names.size();
  if (n == 0 && slots.empty()) return;
  for (size_t i = 0; i < n; ++i) j.x0[i] = f.parameters[i].second;  // from the candidate's own fit
  auto refitted = [existing, slots, n](const std::vector<double>& x) {
    std::vector<EffectSpec> out = existing;
    for (size_t k = 0; k < slots.size(); ++k)
      out[slots[k].effect].parameters[slots[k].parameter].second = x[n + k];
    return out;
  };
  j.change = [c, n, refitted](const std::vector<double>& x) {
    ModelChange m = c.change(std::vector<double>(x.begin(), x.begin() + static_cast<long>(n)));
    m.existing = refitted(x);
    return m;
  };
  if (c.refine)
    j.refine = [c, n, refitted](const std::vector<double>& x, const DataComparison& cmp,
                                std::vector<std::pair<std::string, double>>* extra,
                                ModelChange* change) {
      const double cost = c.refine(std::vector<double>(x.begin(), x.begin() + static_cast<long>(n)),
                                   cmp, extra, change);
      change->existing = refitted(x);
      return cost;
    };
  std::vector<double> x;
  int evals = 0;
  const Evaluation best = fit_candidate(cx, j, opt.max_evaluations, &x, &evals, true);
  f.evaluations += evals;
  if (!std::isfinite(best.cost)) return;
  try {
    const std::string yaml = model_file_with(cx.root, bare_model(*cx.model), best.change.add,
                                             best.change.set, best.change.existing);
    Validation v = validate(*load_model_text(yaml, cx.origin), cx.data, cx.vo);
    if (!(v.score < f.score_fit)) return;  // the joint fit is no better: keep the candidate's
    f.model_yaml = yaml;
    f.score_fit = v.score;
    for (size_t i = 0; i < n; ++i) f.parameters[i].second = x[i];
    f.flags =
        fit_flags(*cx.model, c, std::vector<double>(x.begin(), x.begin() + static_cast<long>(n)));
    for (size_t i = n; i < f.parameters.size(); ++i)  // extra (refined) parameters
      for (const auto& [k, val] : best.extra)
        if (k == f.parameters[i].first) f.parameters[i].second = val;
    f.refitted.clear();
    for (size_t k = 0; k < slots.size(); ++k) f.refitted.emplace_back(j.names[n + k], x[n + k]);
  } catch (const std::exception&) {
    // the joint model does not validate: keep the candidate's own fit
  }
}

/// One finding per effect and target; sensor effects: the best sensor's; ranked best first
/// (cross-validated ones first: only they can be the verdict); the series of the first three.
void rank_findings(Diagnosis& D) {
  std::vector<size_t> order;
  for (size_t i = 0; i < D.findings.size(); ++i) {
    const Finding& f = D.findings[i];
    bool best = true;
    if (f.effect == "sensor_offset" || f.effect == "sensor_gain")
      for (size_t j = 0; j < D.findings.size(); ++j)
        if (j != i && D.findings[j].effect == f.effect &&
            (D.findings[j].ranked > f.ranked || (D.findings[j].ranked == f.ranked && j < i)))
          best = false;
    if (best) order.push_back(i);
  }
  std::stable_sort(order.begin(), order.end(), [&](size_t a, size_t b) {
    const Finding &fa = D.findings[a], &fb = D.findings[b];
    if (fa.cross_validated != fb.cross_validated) return fa.cross_validated;
    return fa.ranked > fb.ranked;  // ties: in the order they were proposed
  });
  std::vector<Finding> ranked;
  std::vector<std::pair<std::string, DataComparison>> after;
  for (size_t i : order) {
    ranked.push_back(std::move(D.findings[i]));
    if (after.size() < 3) after.push_back(std::move(D.after[i]));
  }
  D.findings = std::move(ranked);
  D.after = std::move(after);
}

std::string channel_text(const ChannelEvidence& e) {
  const std::string unit = e.unit == "1" || e.unit == "-" || e.unit.empty() ? "" : " " + e.unit;
  return e.channel + " (residual RMS " + g3(std::sqrt(e.before)) + " -> " +
         g3(std::sqrt(std::max(e.after, 0.0))) + unit + ", noise floor " + g3(std::sqrt(e.floor)) +
         ": " + pct(e.explained) + " of the systematic residual, " +
         std::to_string(e.folds_better) + " folds better)";
}

void verdict(Diagnosis& D, const DiagnoseOptions& opt) {
  for (Finding& f : D.findings) {
    if (!f.cross_validated || !passes(f, opt, D.folds)) continue;
    D.verdict = f.effect;
    std::string chans;
    for (const ChannelEvidence& e : f.channels)
      if (e.evidence) {
        D.evidence_channels.push_back(e.channel);
        chans += (chans.empty() ? "" : "; ") + channel_text(e);
      }
    D.verdict_reason = f.evidence + "; held out over " + std::to_string(D.folds) +
                       " folds it removes the residual above the noise floor in " + chans;
    if (&f != &D.findings.front()) std::swap(f, D.findings.front());
    return;
  }
  D.verdict = "none";
  if (D.findings.empty()) {
    D.verdict_reason = "no candidate could be fitted";
    return;
  }
  const Finding& f = D.findings.front();
  const ChannelEvidence* best = nullptr;
  for (const ChannelEvidence& e : f.channels)
    if (!best || e.explained > best->explained) best = &e;
  D.verdict_reason = "no candidate removes " + pct(opt.min_explained) +
                     " of a channel's residual above its noise floor, held out and harming no "
                     "channel (best: " +
                     f.effect + (best ? ", " + channel_text(*best) : "") +
                     "): what is left is noise, what the model already has, or something none of "
                     "the candidates describes";
}

}  // namespace

std::string finding_label(const Finding& f) {
  return f.target.empty() ? f.effect : f.effect + " (" + f.target + ")";
}

Diagnosis diagnose(const std::string& model_yaml, const std::string& origin,
                   const Measurement& data, const DiagnoseOptions& opt) {
  auto say = [&](const std::string& s) {
    if (opt.progress) opt.progress(s);
  };
  if (opt.folds < 2 || opt.folds > 20)
    throw InputError("diagnose: --folds " + std::to_string(opt.folds) + ": expected 2 to 20 folds");
  Context cx;
  const Field root = Field::load_string(model_yaml, origin);
  cx.root = root.node();
  cx.origin = origin;
  cx.data = data;
  cx.vo = opt.validate;
  cx.vo.score_mask.clear();
  cx.model = load_model(root);
  const Eigen::Index N = data.t.size();
  const double t0 = data.t(0), t_end = data.t(N - 1), span = t_end - t0;
  // A block holds at least kMinBlockSamples samples; by default record/50, at least 0.2 s, and
  // short enough for two blocks per fold on a record shorter than 2 s.
  const double dt = span / static_cast<double>(N - 1);
  const double shortest = kMinBlockSamples * dt;
  const double block =
      opt.block > 0
          ? opt.block
          : std::max(shortest, std::min(std::max(0.2, span / 50), span / (2.0 * opt.folds)));
  checked_count(span / block, 2.0 * opt.folds, std::min(kMaxBlocks, span / shortest), "blocks",
                "diagnose: --block " + num_text(block) + " s on a record of " + num_text(span) +
                    " s with " + std::to_string(opt.folds) + " folds",
                "choose a --block between " + num_text(std::max(span / kMaxBlocks, shortest)) +
                    " s (" + std::to_string(kMinBlockSamples) + " samples) and " +
                    num_text(span / (2.0 * opt.folds)) + " s");
  Diagnosis D;
  D.folds = cx.folds = opt.folds;
  cx.fold_of.resize(static_cast<size_t>(N));
  for (Eigen::Index k = 0; k < N; ++k) {
    const long b = std::min(static_cast<long>(std::floor((data.t(k) - t0) / block)),
                            static_cast<long>(std::ceil(span / block)) - 1);
    cx.fold_of[k] = static_cast<int>(b % opt.folds);
  }
  for (long b = 0; b * block < span; ++b)
    D.blocks.push_back(
        {t0 + b * block, std::min(t0 + (b + 1) * block, t_end), static_cast<int>(b % opt.folds)});
  cx.fit.assign(static_cast<size_t>(N), 1);
  say("diagnose: baseline comparison and noise floor (" + std::to_string(N) + " samples, " +
      std::to_string(D.blocks.size()) + " blocks of " + num_text(block) + " s in " +
      std::to_string(opt.folds) + " folds)");
  D.baseline = validate(*cx.model, data, cx.vo);
  D.noise_floor = cx.floor = noise_floor(*cx.model, data, cx.vo, D.baseline.comparison);
  cx.base = fold_sums(D.baseline.comparison, cx.fold_of, cx.folds);
  for (const Channel& ch : D.baseline.comparison.channels) {
    cx.channels.emplace_back(ch.name, ch.unit);
    const double mean = ch.measured.mean();
    const double var = (ch.measured.array() - mean).square().mean();
    cx.ref.push_back(var > 0 ? std::sqrt(var) : std::max(ch.measured.norm(), 1e-300));
  }
  const std::vector<Candidate> cands =
      propose_candidates({*cx.model, data, D.baseline, cx.fit, data.rate_hz()});
  cx.candidates = &cands;
  say("diagnose: fitting " + std::to_string(cands.size()) + " candidates");
  for (Screened& r : screen_all(cx, cands, opt)) {
    if (!r.finding) continue;
    D.findings.push_back(std::move(*r.finding));
    D.after.push_back(std::move(r.after));
  }
  // Cross-validate the best screened candidates (by their in-sample explained share).
  std::vector<size_t> order(D.findings.size());
  for (size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::stable_sort(order.begin(), order.end(),
                   [&](size_t a, size_t b) { return D.findings[a].ranked > D.findings[b].ranked; });
  order.erase(std::remove_if(order.begin(), order.end(),
                             [&](size_t i) {  // cannot reach the rule held out
                               return D.findings[i].explained < 0.5 * opt.min_explained;
                             }),
              order.end());
  for (size_t r = 0; r < order.size() && static_cast<int>(r) < opt.cross_validate; ++r) {
    Finding& f = D.findings[order[r]];
    say("diagnose: cross-validating " + f.effect + (f.target.empty() ? "" : " (" + f.target + ")") +
        " over " + std::to_string(opt.folds) + " folds");
    cross_validate(cx, cands[f.candidate], opt, f);
    passes(f, opt, cx.folds);
  }
  for (Finding& f : D.findings)
    f.improvement =
        D.baseline.score > 0 ? (D.baseline.score - f.score_after) / D.baseline.score : 0.0;
  rank_findings(D);
  verdict(D, opt);
  if (D.verdict != "none") {
    say("diagnose: refitting " + D.verdict +
        (cx.model->effect_list().empty() ? "" : " with the model's effects"));
    polish(cx, cands[D.findings.front().candidate], opt, D.findings.front());
  }
  say("diagnose: verdict " + D.verdict);
  return D;
}

}  // namespace flexinv

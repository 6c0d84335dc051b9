#include "solvers/estimation/estimate.hpp"

#include <algorithm>
#include <cmath>
#include <set>

#include "problems/errors.hpp"
#include "problems/signal.hpp"
#include "problems/text.hpp"
#include "solvers/identification/noise_floor.hpp"

namespace flexinv {

namespace {

struct Run {
  Mat x, sigma_x, y, sigma_y;
  Vec nis, innov_sq;
  double mean_nis = 0;
  double held_ratio = 0;  ///< mean over held-out sensors of e² / (σ_ŷ² + σ²)
  bool finite = true;
};

/// A measured sensor the estimator does not use: its estimate is checked against it.
struct HeldOut {
  int sensor, column;
  double sigma;
};

/// The estimator over the whole record; `full` also records every sensor and σ.
Run run(std::shared_ptr<const Model> model, const Measurement& data, const EstimatorConfig& cfg,
        const std::vector<int>& columns, const std::vector<HeldOut>& held, double burn_in,
        bool full, EstimateResult* design) {
  Estimator est(model, cfg);
  if (design) {
    design->substeps = est.substeps();
    design->error_spectral_radius = est.error_spectral_radius();
    design->lipschitz_margin = est.lipschitz_margin();
  }
  const Eigen::Index n = data.t.size();
  const int N = est.n(), ny = model->ny(), m = static_cast<int>(columns.size());
  Run r;
  r.nis = Vec::Zero(n);
  r.innov_sq = Vec::Zero(m);
  if (full) {
    r.x = Mat::Zero(n, N), r.sigma_x = Mat::Zero(n, N);
    r.y = Mat::Zero(n, ny), r.sigma_y = Mat::Zero(n, ny);
  }
  Vec u(std::max(1, model->nu())), y(m), ys(ny), sy(ny);
  double sum = 0;
  long counted = 0, held_counted = 0;
  Vec held_sum = Vec::Zero(static_cast<Eigen::Index>(held.size()));
  // (the calibration runs check the held-out sensors on every 8th sample: the same statistic)
  const int every = full ? 1 : 8;
  for (Eigen::Index k = 0; k < n; ++k) {
    const double t = data.t(k) - data.t(0);
    for (int i = 0; i < model->nu(); ++i) u[i] = data.u(k, i);
    for (int i = 0; i < m; ++i) y[i] = data.y(k, columns[i]);
    est.step(t, u.data(), y.data());
    if (!est.x().allFinite() || !std::isfinite(est.nis())) {
      r.finite = false;
      return r;
    }
    r.nis(k) = est.nis();
    if (t >= burn_in) {
      sum += est.nis();
      ++counted;
      r.innov_sq += est.innovation().cwiseAbs2();
    }
    const bool check = !held.empty() && t >= burn_in && k % every == 0;
    if (full || check) est.sensors(t, u.data(), ys, sy);
    if (check) {
      for (size_t j = 0; j < held.size(); ++j) {
        const double e = data.y(k, held[j].column) - ys[held[j].sensor];
        const double s2 = sy[held[j].sensor] * sy[held[j].sensor] + held[j].sigma * held[j].sigma;
        held_sum(static_cast<Eigen::Index>(j)) += e * e / s2;
      }
      ++held_counted;
    }
    if (full) {
      r.x.row(k) = est.x().transpose();
      if (cfg.method == EstimatorMethod::ekf)
        r.sigma_x.row(k) = est.P().diagonal().cwiseMax(0.0).cwiseSqrt().transpose();
      r.y.row(k) = ys.transpose();
      r.sigma_y.row(k) = sy.transpose();
    }
  }
  r.mean_nis = counted ? sum / double(counted) : 0.0;
  if (held_counted) r.held_ratio = held_sum.mean() / double(held_counted);
  if (counted) r.innov_sq /= double(counted);
  return r;
}

}  // namespace

EstimateResult estimate(std::shared_ptr<const Model> model, const Measurement& data,
                        const EstimateOptions& opt) {
  const Model& md = *model;
  EstimateResult res;
  res.method = estimator_method_name(opt.method);
  if (opt.use.empty())
    throw InputError("estimate: --use names no sensor (the measured ones, e.g. --use " +
                     (md.ny() ? md.sensors()[0].name : std::string("theta_hub")) + ")");
  EstimatorConfig cfg;
  cfg.method = opt.method;
  cfg.rate_hz = data.rate_hz();
  cfg.decay_rate = opt.decay_rate;
  cfg.substeps = opt.substeps;
  cfg.q0 = opt.q0;
  cfg.v0 = opt.v0;
  cfg.initial_sigma = opt.initial_sigma;
  std::vector<int> columns;
  for (const std::string& name : opt.use) {
    const int s = md.sensor_index(name);
    if (s < 0) {
      std::string have;
      for (const Sensor& x : md.sensors()) have += (have.empty() ? "" : ", ") + x.name;
      throw InputError("estimate: --use " + name + ": " + md.name() + " has no sensor '" + name +
                       "' (its sensors: " + have + ")");
    }
    int c = -1;
    for (size_t j = 0; j < data.sensor_index.size(); ++j)
      if (data.sensor_index[j] == s) c = static_cast<int>(j);
    if (c < 0)
      throw InputError(data.origin + ": no column '" + name + "', which --use says is measured");
    cfg.use.push_back(s);
    columns.push_back(c);
  }
  // measurement noise: given, or the column's white-noise floor (at least its quantisation)
  for (const auto& [name, value] : opt.sigma) {
    if (std::find(opt.use.begin(), opt.use.end(), name) == opt.use.end())
      throw InputError("estimate: --sigma " + name + "=" + num_text(value) + ": '" + name +
                       "' is not one of the --use sensors");
  }
  auto column_sigma = [&](int c, std::string& source) {
    const Vec col = data.y.col(c);
    const double white = white_noise_sigma(col);
    const double q = quantisation_step(col) / std::sqrt(12.0);
    double sigma = std::max(white, q);
    source = q >= white && q > 0 ? "data (quantisation q/√12)" : "data (white-noise floor)";
    if (!(sigma > 0)) {
      // a noise-free column (simulated): a floor of 1e-6 of its RMS keeps the filter regular
      sigma = 1e-6 * std::max(1e-12, std::sqrt(col.squaredNorm() / double(col.size())));
      source = "data has no noise: 1e-6 of its RMS";
    }
    return sigma;
  };
  for (size_t i = 0; i < opt.use.size(); ++i) {
    double sigma = 0;
    std::string source;
    for (const auto& [name, value] : opt.sigma)
      if (name == opt.use[i]) sigma = value, source = "given";
    if (source.empty()) sigma = column_sigma(columns[i], source);
    cfg.sigma.push_back(sigma);
    res.sigma.push_back(sigma);
    res.sigma_source.push_back(source);
  }
  res.use = opt.use;
  // the measured sensors the estimator does not use: held out, to check (and calibrate) it
  std::vector<HeldOut> held;
  for (size_t c = 0; c < data.sensor_index.size(); ++c) {
    const int s = data.sensor_index[c];
    if (std::find(cfg.use.begin(), cfg.use.end(), s) != cfg.use.end()) continue;
    std::string source;
    held.push_back({s, static_cast<int>(c), column_sigma(static_cast<int>(c), source)});
    res.held_out.push_back(md.sensors()[s].name);
  }
  // process noise: given, or by innovation consistency (EKF's mean NIS = number of sensors)
  const double m = static_cast<double>(opt.use.size());
  if (!(data.t(data.t.size() - 1) - data.t(0) > opt.burn_in))
    throw InputError("estimate: --burn-in " + num_text(opt.burn_in) + " s leaves no sample of " +
                     data.origin + " (" + num_text(data.t(data.t.size() - 1) - data.t(0)) +
                     " s long) for the consistency statistics");
  if (!(opt.model_error >= 0 && std::isfinite(opt.model_error)))
    throw InputError("estimate: --model-error " + num_text(opt.model_error) +
                     ": expected a finite relative error >= 0");
  if (opt.process_noise >= 0) {
    cfg.process_noise = opt.process_noise;
  } else {
    res.process_noise_estimated = true;
    EstimatorConfig probe = cfg;
    probe.method = EstimatorMethod::ekf;
    auto excess = [&](double log_gamma) {
      probe.process_noise = std::pow(10.0, log_gamma);
      Run r;
      try {
        r = run(model, data, probe, columns, held, opt.burn_in, false, nullptr);
      } catch (const InputError&) {
        r.finite = false;  // no filter at this γ (a nearly singular design): too little noise
      }
      if (opt.progress)
        opt.progress("estimate: process noise " + num_text(probe.process_noise) + " W: " +
                     (r.finite ? "mean NIS " + num_text(r.mean_nis) +
                                     (held.empty() ? "" : ", held out " + num_text(r.held_ratio))
                               : std::string("the filter diverged")));
      // consistent on the innovations and on the held-out sensors
      return r.finite ? std::log(std::max(r.mean_nis / m, held.empty() ? 0.0 : r.held_ratio))
                      : 1e300;  // diverged: far too little noise
    };
    double lo = -16, hi = 4;
    if (excess(hi) > 0) {
      lo = hi;  // even 1e4 W leaves the innovations too large: take the largest
      res.process_noise_bound = "upper";
    } else if (excess(lo) < 0) {
      hi = lo;  // the model needs no process noise at all: take the smallest
      res.process_noise_bound = "lower";
    } else {
      for (int it = 0; it < 14; ++it) {
        const double mid = 0.5 * (lo + hi);
        (excess(mid) > 0 ? lo : hi) = mid;
      }
    }
    cfg.process_noise = std::pow(10.0, hi);  // the consistent end of the bracket
    // No model is exact, whatever the data can show: at least the noise of a white force error
    // of model_error × each input's RMS along its column b: the smallest γ with γ M ⪰
    // (ε u_rms)² b bᵀ / rate, i.e. (ε u_rms)² bᵀ M⁻¹ b / rate (invariant to the input's scale).
    const Vec q0 = opt.q0.size() ? opt.q0 : md.initial_q();
    const Vec z = Vec::Zero(md.nq()), uz = Vec::Zero(md.nu());
    Mat Ru;
    md.residual_jacobians(0.0, q0, z, z, uz, nullptr, nullptr, nullptr, &Ru);
    const Eigen::LDLT<Mat> M(md.mass_matrix(q0));
    double floor = 0;
    for (int i = 0; i < md.nu(); ++i) {
      const double u_rms = std::sqrt(data.u.col(i).squaredNorm() / double(data.u.rows()));
      const Vec b = Ru.col(i);
      const double bMb = b.dot(M.solve(b));
      if (bMb > 0 && std::isfinite(bMb))
        floor += std::pow(opt.model_error * u_rms, 2) * bMb / data.rate_hz();
    }
    res.process_noise_floor = floor;
    if (floor > cfg.process_noise) cfg.process_noise = floor, res.process_noise_from_floor = true;
  }
  res.process_noise = cfg.process_noise;
  res.decay_rate = opt.method == EstimatorMethod::high_gain ? opt.decay_rate : 0.0;
  Run r = run(model, data, cfg, columns, held, opt.burn_in, true, &res);
  if (!r.finite)
    throw InputError("estimate: the " + res.method + " estimate of " + md.name() + " on " +
                     data.origin + " is not finite (the estimator diverged)");
  res.t = data.t;
  res.u = data.u;
  res.x = std::move(r.x);
  res.sigma_x = std::move(r.sigma_x);
  res.y = std::move(r.y);
  res.sigma_y = std::move(r.sigma_y);
  res.nis = std::move(r.nis);
  res.mean_nis = r.mean_nis;
  res.held_out_ratio = r.held_ratio;
  for (Eigen::Index i = 0; i < r.innov_sq.size(); ++i)
    res.innovation_rms.push_back(std::sqrt(r.innov_sq(i)));
  return res;
}

std::vector<std::string> estimate_columns(const Model& model, const EstimateResult& r) {
  std::vector<std::string> cols{"t"}, state;
  for (const std::string& u : model.inputs()) cols.push_back(u);
  for (const std::string& c : model.coordinates()) state.push_back(c);
  for (const std::string& c : model.coordinates()) state.push_back(c + "_dot");
  std::set<std::string> taken(state.begin(), state.end());
  taken.insert(model.inputs().begin(), model.inputs().end());
  std::vector<std::string> sensors;
  for (const Sensor& s : model.sensors())
    sensors.push_back(taken.count(s.name) || s.name == "t" || s.name == "nis" ? "sensor_" + s.name
                                                                              : s.name);
  cols.insert(cols.end(), state.begin(), state.end());
  cols.insert(cols.end(), sensors.begin(), sensors.end());
  if (r.method == "ekf") {
    for (const std::string& c : state) cols.push_back("sigma_" + c);
    for (const std::string& c : sensors) cols.push_back("sigma_" + c);
    cols.push_back("nis");
  }
  return cols;
}

void write_estimate_csv(const std::string& path, const Model& model, const EstimateResult& r) {
  const std::vector<std::string> cols = estimate_columns(model, r);
  const Eigen::Index n = r.t.size(), N = r.x.cols(), ny = r.y.cols(), nu = r.u.cols();
  Mat out(n, static_cast<Eigen::Index>(cols.size()));
  out.col(0) = r.t;
  out.middleCols(1, nu) = r.u;
  out.middleCols(1 + nu, N) = r.x;
  out.middleCols(1 + nu + N, ny) = r.y;
  if (r.method == "ekf") {
    out.middleCols(1 + nu + N + ny, N) = r.sigma_x;
    out.middleCols(1 + nu + 2 * N + ny, ny) = r.sigma_y;
    out.col(out.cols() - 1) = r.nis;
  }
  write_csv(path, cols, out);
}

}  // namespace flexinv

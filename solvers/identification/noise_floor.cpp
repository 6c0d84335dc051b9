#include "solvers/identification/noise_floor.hpp"

#include <algorithm>
#include <cmath>
#include <random>

namespace flexinv {

namespace {

double median(std::vector<double> x) {
  if (x.empty()) return 0;
  const size_t m = x.size() / 2;
  std::nth_element(x.begin(), x.begin() + static_cast<long>(m), x.end());
  return x[m];
}

}  // namespace

double quantisation_step(const Vec& y) {
  std::vector<double> d;
  for (Eigen::Index k = 1; k < y.size(); ++k)
    if (y(k) != y(k - 1)) d.push_back(std::abs(y(k) - y(k - 1)));
  if (d.size() < 10) return 0;
  const double q = *std::min_element(d.begin(), d.end());
  long multiples = 0;
  for (double x : d) multiples += std::abs(x / q - std::round(x / q)) < 0.01;
  return multiples >= static_cast<long>(0.95 * static_cast<double>(d.size())) ? q : 0.0;
}

double white_noise_sigma(const Vec& y) {
  const Eigen::Index n = y.size();
  if (n < 8) return 0;
  std::vector<double> d4(static_cast<size_t>(n - 4));
  for (Eigen::Index k = 0; k + 4 < n; ++k)
    d4[k] = y(k) - 4 * y(k + 1) + 6 * y(k + 2) - 4 * y(k + 3) + y(k + 4);
  const double med = median(d4);
  for (double& x : d4) x = std::abs(x - med);
  const double sigma = 1.4826 * median(d4) / std::sqrt(70.0);
  // A quantised signal's error only changes when its count does (a resting encoder has a
  // constant error, which no derivative sees): q²/12 on the share of samples that change.
  const double q = quantisation_step(y);
  if (q == 0) return sigma;
  long changes = 0;
  for (Eigen::Index k = 1; k < n; ++k) changes += y(k) != y(k - 1);
  const double moving = static_cast<double>(changes) / static_cast<double>(n - 1);
  return std::max(sigma, q * std::sqrt(moving / 12.0));
}

std::vector<double> noise_floor(const Model& model, const Measurement& data,
                                const ValidateOptions& opt, const DataComparison& baseline) {
  // Own noise of each measured column.
  std::vector<double> column_sigma(data.sensor_index.size());
  for (size_t c = 0; c < column_sigma.size(); ++c)
    column_sigma[c] = white_noise_sigma(data.y.col(static_cast<Eigen::Index>(c)));
  auto column_of = [&](const std::string& sensor) {
    for (size_t c = 0; c < data.sensor_index.size(); ++c)
      if (model.sensors()[data.sensor_index[c]].name == sensor) return static_cast<int>(c);
    return -1;
  };
  // The driving columns perturbed by white noise of their σ: what that does to each residual.
  Measurement noisy = data;
  std::mt19937_64 rng(20261221);
  std::normal_distribution<double> normal(0.0, 1.0);
  for (const std::string& s : baseline.driving_sensors) {
    const int c = column_of(s);
    if (c < 0) continue;
    for (Eigen::Index k = 0; k < noisy.y.rows(); ++k)
      noisy.y(k, c) += column_sigma[c] * normal(rng);
  }
  const DataComparison perturbed = compare_to_measurement(model, noisy, opt);
  std::vector<double> floor(baseline.channels.size(), 0.0);
  for (size_t i = 0; i < baseline.channels.size(); ++i) {
    const Channel& b = baseline.channels[i];
    const Channel& p = perturbed.channels.at(i);
    const Vec change = (p.model - p.measured) - (b.model - b.measured);
    floor[i] = change.squaredNorm() / static_cast<double>(std::max<Eigen::Index>(1, change.size()));
    if (b.kind == "sensor") {
      const int c = column_of(b.name);
      if (c >= 0) floor[i] += column_sigma[c] * column_sigma[c];
    }
  }
  return floor;
}

}  // namespace flexinv

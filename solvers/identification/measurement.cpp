#include "solvers/identification/measurement.hpp"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <limits>

#include "problems/errors.hpp"
#include "problems/modes.hpp"
#include "problems/signal.hpp"
#include "problems/text.hpp"

namespace flexinv {

namespace {
constexpr double kMaxMeasuredMagnitude = 1e100;
}  // namespace

namespace {
std::string lower(std::string s) {
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}
}  // namespace

Measurement load_measurement(const std::string& csv_path, const Model& model) {
  Table tab = read_csv(csv_path);
  // A column named as an input or a sensor but for its case is meant for it: it would be left
  // out without a word (names are case-sensitive).
  std::vector<std::string> names = model.inputs();
  for (const Sensor& s : model.sensors()) names.push_back(s.name);
  for (const std::string& col : tab.columns)
    for (const std::string& name : names)
      if (col != name && lower(col) == lower(name) && tab.find(name) < 0)
        throw InputError(csv_path + ": column '" + col + "' differs from the model's '" + name +
                         "' only in case: names are case-sensitive (rename the column)");
  Measurement m;
  m.origin = csv_path;
  const int tc = tab.require("t");
  const Eigen::Index n = tab.data.rows();
  if (n < 64)
    throw InputError(csv_path + ": " + std::to_string(n) + " rows; at least 64 samples are needed");
  m.t = tab.data.col(tc);
  std::vector<double> steps(static_cast<size_t>(n - 1));
  for (Eigen::Index i = 1; i < n; ++i) steps[i - 1] = m.t(i) - m.t(i - 1);
  std::nth_element(steps.begin(), steps.begin() + steps.size() / 2, steps.end());
  const double dt = steps[steps.size() / 2];  // the median step: one gap does not hide the others
  if (!(dt > 0)) throw InputError(csv_path + ": column t must increase");
  for (Eigen::Index i = 1; i < n; ++i)
    if (std::abs(m.t(i) - m.t(i - 1) - dt) > 0.01 * dt)
      throw InputError(csv_path + ": row " + std::to_string(i + 2) + ": t = " + num_text(m.t(i)) +
                       ": the data must be uniformly sampled (expected a step of " + num_text(dt) +
                       " s); resample it first");
  m.u.resize(n, model.nu());
  for (int k = 0; k < model.nu(); ++k) {
    const int c = tab.find(model.inputs()[k]);
    if (c < 0)
      throw InputError(csv_path + ": no column '" + model.inputs()[k] +
                       "': the data must hold every model input (the recorded command)" +
                       tab.missing_hint(model.inputs()[k]));
    m.u.col(k) = tab.data.col(c);
  }
  for (int s = 0; s < model.ny(); ++s)
    if (tab.find(model.sensors()[s].name) >= 0) m.sensor_index.push_back(s);
  if (m.sensor_index.empty()) {
    std::vector<std::string> sensors;
    for (const Sensor& s : model.sensors()) sensors.push_back(s.name);
    throw InputError(csv_path + ": none of the model's sensors (" + join(sensors) +
                     ") is a column of the data (columns present: " + shown_header(tab.columns) +
                     ")");
  }
  m.y.resize(n, static_cast<Eigen::Index>(m.sensor_index.size()));
  for (size_t j = 0; j < m.sensor_index.size(); ++j)
    m.y.col(static_cast<Eigen::Index>(j)) =
        tab.data.col(tab.find(model.sensors()[m.sensor_index[j]].name));
  if (!m.y.allFinite() || !m.u.allFinite())
    throw InputError(csv_path + ": the data holds non-finite values");
  // A sensor that never changes (dead, disconnected, a column filled in) shows nothing to
  // compare, and any effect would be "found" to explain the model's motion it does not show.
  for (size_t j = 0; j < m.sensor_index.size(); ++j) {
    const auto c = m.y.col(static_cast<Eigen::Index>(j));
    if (c.maxCoeff() == c.minCoeff())
      throw InputError(csv_path + ": column '" + model.sensors()[m.sensor_index[j]].name +
                       "' is constant (" + num_text(c(0)) + " in all " + std::to_string(n) +
                       " rows): a dead or disconnected sensor shows nothing to compare; fix the "
                       "recording, or remove the column (its sensor is then not compared)");
  }
  // Sampled below twice the model's lowest mode, the data cannot show it: a logger's time in
  // milliseconds reads as a recording 1000 times slower (0.5 Hz for 500 Hz).
  const double rate = 1.0 / dt;
  double lowest = std::numeric_limits<double>::infinity();
  for (const ModeInfo& mode : modal_analysis(model, model.initial_q()))
    if (!mode.rigid && !mode.unstable && !mode.overdamped && std::isfinite(mode.freq_hz) &&
        mode.freq_hz > 0)
      lowest = std::min(lowest, mode.freq_hz);
  if (rate < 2 * lowest)
    throw InputError(csv_path + ": sampled at " + num_text(rate, 4) + " Hz (a step of " +
                     num_text(dt) + " s), below twice the model's lowest mode (" +
                     num_text(lowest, 4) +
                     " Hz): the data cannot show it; is column t in "
                     "seconds? (a time in milliseconds reads as 1000 times slower)");
  // Squares and sums of larger values overflow: no measurement is that large in SI units.
  for (const Mat* x : {&m.u, &m.y}) {
    Eigen::Index i = 0, j = 0;
    if (x->cwiseAbs().maxCoeff(&i, &j) > kMaxMeasuredMagnitude)
      throw InputError(csv_path + ": row " + std::to_string(i + 2) + ": a value of " +
                       num_text((*x)(i, j)) + ", beyond the |x| <= " +
                       num_text(kMaxMeasuredMagnitude) + " a measurement can have (check units)");
  }
  return m;
}

Measurement time_window(const Measurement& m, double from, double to) {
  const Eigen::Index n = m.t.size();
  if (!(from < to))
    throw InputError(m.origin + ": --from " + num_text(from) + " s must be before --to " +
                     num_text(to) + " s");
  Eigen::Index a = 0, b = n;
  while (a < n && m.t(a) < from) ++a;
  while (b > a && m.t(b - 1) > to) --b;
  if (b - a < 64)
    throw InputError(m.origin + ": the window " + num_text(from) + " .. " + num_text(to) +
                     " s holds " + std::to_string(b - a) + " samples (at least 64 are needed); " +
                     "the data span " + num_text(m.t(0)) + " .. " + num_text(m.t(n - 1)) + " s");
  if (a == 0 && b == n) return m;
  Measurement w = m;
  w.t = m.t.segment(a, b - a);
  w.u = m.u.middleRows(a, b - a);
  w.y = m.y.middleRows(a, b - a);
  return w;
}

}  // namespace flexinv

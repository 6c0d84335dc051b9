#include "problems/path.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <filesystem>
#include <limits>
#include <numbers>
#include <sstream>
#include <stdexcept>
#include <vector>

#include "problems/jet.hpp"
#include "problems/limits.hpp"
#include "problems/signal.hpp"
#include "problems/text.hpp"

namespace flexinv {

namespace {

using J = Jet<kPathMaxOrder>;

const std::vector<std::string> kPathTypes = {"rest_to_rest", "waypoints",   "line",   "circle",
                                             "figure_eight", "oscillation", "samples"};

std::string fmt(double x) {
  std::ostringstream os;
  os.precision(4);
  os << x;
  return os.str();
}

std::string fmt_list(const std::vector<double>& v) {
  std::ostringstream os;
  os.precision(12);
  os << "[";
  for (size_t i = 0; i < v.size(); ++i) os << (i ? ", " : "") << v[i];
  os << "]";
  return os.str();
}

void check_order(int max_order) {
  if (max_order < 0 || max_order > kPathMaxOrder)
    throw std::invalid_argument("Path::eval: max_order " + std::to_string(max_order) +
                                " outside 0.." + std::to_string(kPathMaxOrder));
}

// A point with one coordinate per output. The message quotes the list itself, since
// value_text() would only say "(a list of 3)".
Eigen::VectorXd read_point(const Field& f, int dim, const std::string& unit = "") {
  std::vector<double> v = f.numbers(unit);
  if (static_cast<int>(v.size()) != dim) {
    throw InputError(f.where() + " = " + fmt_list(v) + ": expected " + std::to_string(dim) +
                     " numbers (one per output), got " + std::to_string(v.size()));
  }
  return Eigen::Map<Eigen::VectorXd>(v.data(), dim);
}

int read_step_order(const Field& f) {
  if (!f.has("order")) return 9;
  Field o = f["order"];
  int k = o.integer();
  if (k < 7 || k > 2 * kPathMaxOrder + 1 || k % 2 == 0)
    o.fail("must be an odd degree 7.." + std::to_string(2 * kPathMaxOrder + 1) +
           " (degree 2p+1 of the smooth-step polynomial, continuous up to derivative p)");
  return k;
}

// ---------------------------------------------------------------------------------------------
// Polynomial smooth steps (coefficients low to high, see path.hpp).

// σ of degree 2p+1 (continuity p): σ(τ) = τ^{p+1} Σ_{j=0..p} C(p+j, j) (1−τ)^j, whose derivatives
// 1..p vanish at τ = 0 and τ = 1; p = 3 gives σ7, p = 4 gives σ9.
std::vector<double> step_coefficients(int degree) {
  const int p = (degree - 1) / 2;
  std::vector<double> c(degree + 1, 0.0);
  double binom_pj = 1.0;  // C(p+j, j)
  for (int j = 0; j <= p; ++j) {
    if (j > 0) binom_pj = binom_pj * (p + j) / j;
    // τ^{p+1} (1−τ)^j = Σ_i C(j, i) (−1)^i τ^{p+1+i}
    double binom_ji = 1.0;
    for (int i = 0; i <= j; ++i) {
      if (i > 0) binom_ji = binom_ji * (j - i + 1) / i;
      c[p + 1 + i] += binom_pj * binom_ji * (i % 2 ? -1.0 : 1.0);
    }
  }
  return c;
}
// ∫₀^τ σ9: the distance covered while the speed ramps up; equals 1/2 at τ = 1 by symmetry.
constexpr std::array<double, 11> kStep9Integral = {0, 0, 0, 0, 0, 0, 21, -60, 67.5, -35, 7};

template <size_t M>
J horner(const std::array<double, M>& a, const J& x) {
  J r(a[M - 1]);
  for (size_t i = M - 1; i-- > 0;) r = r * x + a[i];
  return r;
}

// The derivative polynomials of a smooth step: for k = 0..kPathMaxOrder, c[k][i] = a_{i+k}
// (i+k)!/i! is the coefficient of τ^i in d^k σ/dτ^k, i < size[k] (0 beyond the degree).
struct StepDerivatives {
  std::array<std::array<double, 2 * kPathMaxOrder + 2>, kPathMaxOrder + 1> c{};
  std::array<int, kPathMaxOrder + 1> size{};
};
const StepDerivatives& step_table(int order) {
  static const std::array<StepDerivatives, kPathMaxOrder + 1> table = [] {
    std::array<StepDerivatives, kPathMaxOrder + 1> t;
    for (int p = 3; p <= kPathMaxOrder; ++p) {
      const std::vector<double> a = step_coefficients(2 * p + 1);
      const int deg = static_cast<int>(a.size()) - 1;
      for (int k = 0; k <= kPathMaxOrder && k <= deg; ++k) {
        t[p].size[k] = deg - k + 1;
        for (int i = 0; i + k <= deg; ++i) {
          double c = a[i + k];
          for (int j = 0; j < k; ++j) c *= (i + k - j);
          t[p].c[k][i] = c;
        }
      }
    }
    return t;
  }();
  return table[(order - 1) / 2];
}

// d^k/dt^k σ(t/T), k = 0..max_order, by Horner on each derivative polynomial (tabulated once):
// O(degree · order), much cheaper than jets of the full order.
void smooth_step_derivatives(int order, double t, double T, int max_order, double* d) {
  const StepDerivatives& D = step_table(order);
  const double tau = t / T;
  double scale = 1.0;  // 1/T^k
  for (int k = 0; k <= max_order; ++k, scale /= T) {
    double r = 0;
    for (int i = D.size[k]; i-- > 0;) r = r * tau + D.c[k][i];
    d[k] = r * scale;
  }
}

// Internal base: lets require_continuity phrase advice specific to the path type.
class PathBase : public Path {
 public:
  virtual std::string type_name() const = 0;
  virtual std::string smoothness_hint(int needed) const = 0;
};

std::string step_hint(int, int needed) {
  return "choose order: " + std::to_string(2 * needed + 1) +
         ", whose smooth step is continuous up to derivative " + std::to_string(needed);
}

// ---------------------------------------------------------------------------------------------

class RestToRest : public PathBase {
 public:
  RestToRest(Eigen::VectorXd start, Eigen::VectorXd end, double duration, int order)
      : start_(std::move(start)), end_(std::move(end)), T_(duration), order_(order) {}

  int dim() const override { return static_cast<int>(start_.size()); }
  double duration() const override { return T_; }
  int continuity() const override { return (order_ - 1) / 2; }
  std::string type_name() const override { return "rest_to_rest"; }
  std::string smoothness_hint(int needed) const override { return step_hint(order_, needed); }
  std::string describe() const override {
    return "rest_to_rest of " + std::to_string(dim()) + " coordinates over " + fmt(T_) +
           " s (order " + std::to_string(order_) + ")";
  }

  void eval(double t, int max_order, Eigen::MatrixXd& out) const override {
    check_order(max_order);
    out.setZero(dim(), max_order + 1);
    if (t <= 0) {
      out.col(0) = start_;
    } else if (t >= T_) {
      out.col(0) = end_;
    } else {
      std::array<double, kPathMaxOrder + 1> ds;
      smooth_step_derivatives(order_, t, T_, max_order, ds.data());
      for (int k = 0; k <= max_order; ++k) out.col(k) = ds[k] * (end_ - start_);
      out.col(0) += start_;
    }
  }

 private:
  Eigen::VectorXd start_, end_;
  double T_;
  int order_;
};

// Seed 002's oscillating motion: a rest-to-rest step with a sine of the same step on top,
// y = y0 + (y1 − y0) σ(τ) + A sin(2π n σ(τ)). σ's derivatives 1..p vanish at both ends, so
// those of the composite do too: continuous up to derivative p, like the step.
class Oscillation : public PathBase {
 public:
  Oscillation(Eigen::VectorXd start, Eigen::VectorXd end, Eigen::VectorXd amplitude, double cycles,
              double duration, int order)
      : start_(std::move(start)),
        end_(std::move(end)),
        amp_(std::move(amplitude)),
        cycles_(cycles),
        T_(duration),
        order_(order) {}

  int dim() const override { return static_cast<int>(start_.size()); }
  double duration() const override { return T_; }
  int continuity() const override { return (order_ - 1) / 2; }
  std::string type_name() const override { return "oscillation"; }
  std::string smoothness_hint(int needed) const override { return step_hint(order_, needed); }
  std::string describe() const override {
    return "oscillation of " + std::to_string(dim()) + " coordinates over " + fmt(T_) + " s (" +
           fmt(cycles_) + " cycles, order " + std::to_string(order_) + ")";
  }

  void eval(double t, int max_order, Eigen::MatrixXd& out) const override {
    check_order(max_order);
    out.setZero(dim(), max_order + 1);
    if (t <= 0 || t >= T_) {
      out.col(0) = t <= 0 ? start_ : end_;
      return;
    }
    std::array<double, kPathMaxOrder + 1> ds{};
    smooth_step_derivatives(order_, t, T_, kPathMaxOrder, ds.data());
    J sigma;  // σ(t) as a jet in t, then sin(2π n σ) by jet arithmetic
    double fact = 1;
    for (int k = 0; k <= kPathMaxOrder; ++k) {
      if (k > 0) fact *= k;
      sigma.c[static_cast<size_t>(k)] = ds[static_cast<size_t>(k)] / fact;
    }
    J s, c;
    sincos(sigma * (2 * std::numbers::pi * cycles_), s, c);
    for (int k = 0; k <= max_order; ++k)
      out.col(k) = ds[static_cast<size_t>(k)] * (end_ - start_) + s.derivative(k) * amp_;
    out.col(0) += start_;
  }

 private:
  Eigen::VectorXd start_, end_, amp_;
  double cycles_, T_;
  int order_;
};

class Waypoints : public PathBase {
 public:
  Waypoints(std::vector<Eigen::VectorXd> points, std::vector<double> durations, double dwell,
            int order)
      : points_(std::move(points)), durations_(std::move(durations)), dwell_(dwell), order_(order) {
    double t = 0;
    for (double d : durations_) {
      starts_.push_back(t);
      t += d + dwell_;
    }
    total_ = t - dwell_;  // no dwell after the last point: the path simply ends there
  }

  int dim() const override { return static_cast<int>(points_[0].size()); }
  double duration() const override { return total_; }
  int continuity() const override { return (order_ - 1) / 2; }
  std::string type_name() const override { return "waypoints"; }
  std::string smoothness_hint(int needed) const override { return step_hint(order_, needed); }
  std::string describe() const override {
    return "waypoints: " + std::to_string(points_.size()) + " points, " +
           std::to_string(durations_.size()) + " segments, " + fmt(total_) + " s (order " +
           std::to_string(order_) + ", dwell " + fmt(dwell_) + " s)";
  }

  void eval(double t, int max_order, Eigen::MatrixXd& out) const override {
    check_order(max_order);
    out.setZero(dim(), max_order + 1);
    if (t <= 0) {
      out.col(0) = points_.front();
      return;
    }
    if (t >= total_) {
      out.col(0) = points_.back();
      return;
    }
    size_t i = std::upper_bound(starts_.begin(), starts_.end(), t) - starts_.begin() - 1;
    double local = t - starts_[i];
    if (local >= durations_[i]) {  // dwelling at point i+1
      out.col(0) = points_[i + 1];
      return;
    }
    std::array<double, kPathMaxOrder + 1> ds;
    smooth_step_derivatives(order_, local, durations_[i], max_order, ds.data());
    for (int k = 0; k <= max_order; ++k) out.col(k) = ds[k] * (points_[i + 1] - points_[i]);
    out.col(0) += points_[i];
  }

 private:
  std::vector<Eigen::VectorXd> points_;
  std::vector<double> durations_;
  double dwell_;
  int order_;
  std::vector<double> starts_;  // start time of every segment
  double total_ = 0;
};

// ---------------------------------------------------------------------------------------------
// Distance profile s(t) from 0 to L: smooth speed ramp up, cruise, mirrored ramp down.

class SpeedProfile {
 public:
  SpeedProfile(double length, double max_speed, double accel_time) : L_(length), Ta_(accel_time) {
    if (L_ >= max_speed * Ta_) {
      vc_ = max_speed;
      Tc_ = L_ / max_speed - Ta_;
    } else {  // too short to reach max_speed: lower the cruise speed, keep the ramp time
      vc_ = L_ / Ta_;
      Tc_ = 0;
    }
    T_ = 2 * Ta_ + Tc_;
  }
  static double default_accel_time(double length, double max_speed) {
    return std::min(0.5, length / (3 * max_speed));
  }

  double duration() const { return T_; }
  double cruise_speed() const { return vc_; }
  double accel_time() const { return Ta_; }

  J at(double t) const {
    if (t <= 0) return J(0.0);
    if (t >= T_) return J(L_);
    if (t < Ta_) return (vc_ * Ta_) * horner(kStep9Integral, J::variable(t) / Ta_);
    if (t <= Ta_ + Tc_) return 0.5 * vc_ * Ta_ + vc_ * (J::variable(t) - Ta_);
    // Ramp down: s(t) = L - s_up(T - t), seeded with slope -1 so the jet carries the signs.
    return L_ - (vc_ * Ta_) * horner(kStep9Integral, J::affine(T_ - t, -1.0) / Ta_);
  }

 private:
  double L_, Ta_;
  double vc_ = 0, Tc_ = 0, T_ = 0;
};

// Common part of the planar curves: a profile and a curve p(s) evaluated on jets.
class ProfiledCurve : public PathBase {
 public:
  explicit ProfiledCurve(SpeedProfile profile) : profile_(profile) {}
  int dim() const override { return 2; }
  double duration() const override { return profile_.duration(); }
  int continuity() const override { return 5; }
  std::string smoothness_hint(int needed) const override {
    return "line, circle and figure_eight are continuous up to derivative 5; rest_to_rest and "
           "waypoints with order: " +
           std::to_string(2 * needed + 1) + " are continuous up to derivative " +
           std::to_string(needed);
  }
  void eval(double t, int max_order, Eigen::MatrixXd& out) const override {
    check_order(max_order);
    out.resize(2, max_order + 1);
    J x, y;
    curve(profile_.at(t), x, y);
    for (int k = 0; k <= max_order; ++k) {
      out(0, k) = x.derivative(k);
      out(1, k) = y.derivative(k);
    }
  }

 protected:
  virtual void curve(const J& s, J& x, J& y) const = 0;
  SpeedProfile profile_;
};

class Line : public ProfiledCurve {
 public:
  Line(Eigen::Vector2d start, Eigen::Vector2d end, double max_speed, double accel_time)
      : ProfiledCurve(SpeedProfile((end - start).norm(), max_speed, accel_time)),
        start_(start),
        end_(end),
        dir_((end - start).normalized()) {}
  std::string type_name() const override { return "line"; }
  std::string describe() const override {
    return "line from (" + fmt(start_.x()) + ", " + fmt(start_.y()) + ") to (" + fmt(end_.x()) +
           ", " + fmt(end_.y()) + "): " + fmt((end_ - start_).norm()) + " m at up to " +
           fmt(profile_.cruise_speed()) + " m/s, ramps " + fmt(profile_.accel_time()) + " s, " +
           fmt(duration()) + " s";
  }

 protected:
  void curve(const J& s, J& x, J& y) const override {
    x = start_.x() + dir_.x() * s;
    y = start_.y() + dir_.y() * s;
  }

 private:
  Eigen::Vector2d start_, end_, dir_;
};

class Circle : public ProfiledCurve {
 public:
  Circle(Eigen::Vector2d center, double radius, double start_angle, double sweep, double max_speed,
         double accel_time)
      : ProfiledCurve(SpeedProfile(radius * std::abs(sweep), max_speed, accel_time)),
        c_(center),
        r_(radius),
        a0_(start_angle),
        sweep_(sweep) {}
  std::string type_name() const override { return "circle"; }
  std::string describe() const override {
    return "circle of radius " + fmt(r_) + " m around (" + fmt(c_.x()) + ", " + fmt(c_.y()) +
           "): sweep " + fmt(sweep_) + " rad at up to " + fmt(profile_.cruise_speed()) +
           " m/s, ramps " + fmt(profile_.accel_time()) + " s, " + fmt(duration()) + " s";
  }

 protected:
  void curve(const J& s, J& x, J& y) const override {
    J angle = a0_ + (sweep_ < 0 ? -1.0 : 1.0) / r_ * s;
    J sn, cs;
    sincos(angle, sn, cs);
    x = c_.x() + r_ * cs;
    y = c_.y() + r_ * sn;
  }

 private:
  Eigen::Vector2d c_;
  double r_, a0_, sweep_;
};

class FigureEight : public ProfiledCurve {
 public:
  // The profile runs in the curve parameter φ: length 2π·loops, peak rate max_speed/(√2·a).
  FigureEight(Eigen::Vector2d center, double a, double loops, double max_speed, double accel_time)
      : ProfiledCurve(SpeedProfile(2 * std::numbers::pi * loops,
                                   max_speed / (std::numbers::sqrt2 * a), accel_time)),
        c_(center),
        a_(a),
        loops_(loops),
        max_speed_(max_speed) {}
  std::string type_name() const override { return "figure_eight"; }
  std::string describe() const override {
    return "figure_eight of size " + fmt(a_) + " m around (" + fmt(c_.x()) + ", " + fmt(c_.y()) +
           "): " + fmt(loops_) + " loop(s) at up to " +
           fmt(std::min(max_speed_, profile_.cruise_speed() * std::numbers::sqrt2 * a_)) +
           " m/s, ramps " + fmt(profile_.accel_time()) + " s, " + fmt(duration()) + " s";
  }

 protected:
  void curve(const J& phi, J& x, J& y) const override {
    x = c_.x() + a_ * sin(phi);
    y = c_.y() + 0.5 * a_ * sin(2.0 * phi);
  }

 private:
  Eigen::Vector2d c_;
  double a_, loops_, max_speed_;
};

// ---------------------------------------------------------------------------------------------
// CSV reading: header row, comma separated, '#' comment lines and blank lines skipped.

// `file_field` is the YAML field that named the file: every message starts with it.
void check_cells(const CsvCells& t, const std::string& shown, const Field& file_field) {
  if (t.header.empty()) file_field.fail(shown + " is empty (expected a header row of names)");
  if (const std::string hint = separator_hint(t.header); !hint.empty())
    file_field.fail(shown + " line " + std::to_string(t.header_line) + ": the header" + hint);
  for (size_t i = 0; i < t.rows.size(); ++i)
    if (t.rows[i].size() != t.header.size())
      file_field.fail(shown + " line " + std::to_string(t.line[i]) + " has " +
                      std::to_string(t.rows[i].size()) + " cells but the header has " +
                      std::to_string(t.header.size()) + " (" + shown_header(t.header) + ")");
}

CsvCells read_csv(const std::string& path, const std::string& shown, const Field& file_field) {
  CsvCells t;
  std::string why;
  if (!read_csv_cells(path, t, why))
    file_field.fail("the data file '" + path + "': " + why +
                    " (relative names are resolved against the directory of the request file)");
  check_cells(t, shown, file_field);
  return t;
}

// ---------------------------------------------------------------------------------------------
// P-spline on uniform knots (degree 7). Knots t0 + (j - 7)h, j = 0..nseg+14, give
// n = nseg + 7 basis functions; on knot interval l the nonzero ones are B_l..B_{l+7}.

constexpr int kDeg = 7;
constexpr int kMaxCoefficients = 400;

// The 8 nonzero uniform B-spline basis values at local coordinate u in [0, 1] of an interval
// (Cox–de Boor triangle; on uniform knots every denominator equals the current degree j).
// Templated so that a jet u gives exact derivatives of the basis.
template <class T>
std::array<T, kDeg + 1> uniform_basis(const T& u) {
  std::array<T, kDeg + 1> N;
  std::array<T, kDeg + 1> left, right;
  N[0] = T(1.0);
  for (int j = 1; j <= kDeg; ++j) {
    left[j] = u + double(j - 1);
    right[j] = double(j) - u;
    T saved(0.0);
    for (int r = 0; r < j; ++r) {
      T temp = N[r] / double(j);
      N[r] = saved + right[r + 1] * temp;
      saved = left[j - r] * temp;
    }
    N[j] = saved;
  }
  return N;
}

struct SplineGrid {
  double t0, h;
  int nseg;
  int n() const { return nseg + kDeg; }
  // Interval index and local coordinate of x (clamped to the fitted range).
  void locate(double x, int& l, double& u) const {
    double v = (x - t0) / h;
    l = std::clamp(static_cast<int>(std::floor(v)), 0, nseg - 1);
    u = v - l;
  }
};

// Banded LDLᵀ of a symmetric matrix with half-bandwidth b (only the band of A is read).
// Returns false if a pivot is not positive.
bool banded_ldlt(const Eigen::MatrixXd& A, int b, Eigen::MatrixXd& L, Eigen::VectorXd& d) {
  const int n = static_cast<int>(A.rows());
  L.setIdentity(n, n);
  d.resize(n);
  for (int j = 0; j < n; ++j) {
    double dj = A(j, j);
    for (int k = std::max(0, j - b); k < j; ++k) dj -= L(j, k) * L(j, k) * d(k);
    if (!(dj > 0)) return false;
    d(j) = dj;
    for (int i = j + 1; i <= std::min(j + b, n - 1); ++i) {
      double s = A(i, j);
      for (int k = std::max(0, i - b); k < j; ++k) s -= L(i, k) * L(j, k) * d(k);
      L(i, j) = s / dj;
    }
  }
  return true;
}

// Σ_{|i-j|<=b} (A⁻¹)_ij G_ij from the banded factors, via the Takahashi recurrence
//   S_ij = δ_ij/d_i - Σ_{k=i+1..i+b} L_ki S_kj  (j >= i),
// which needs only entries of S = A⁻¹ inside the band: O(n b²) instead of O(n³).
double band_trace_inverse_times(const Eigen::MatrixXd& L, const Eigen::VectorXd& d, int b,
                                const Eigen::MatrixXd& G) {
  const int n = static_cast<int>(d.size());
  Eigen::MatrixXd S = Eigen::MatrixXd::Zero(n, n);
  for (int i = n - 1; i >= 0; --i) {
    const int kmax = std::min(i + b, n - 1);
    for (int j = kmax; j >= i; --j) {
      double s = (i == j) ? 1.0 / d(i) : 0.0;
      for (int k = i + 1; k <= kmax; ++k) s -= L(k, i) * (k <= j ? S(k, j) : S(j, k));
      S(i, j) = s;
    }
  }
  double tr = 0;
  for (int i = 0; i < n; ++i) {
    tr += S(i, i) * G(i, i);
    for (int j = i + 1; j <= std::min(i + b, n - 1); ++j) tr += 2 * S(i, j) * G(i, j);
  }
  return tr;
}

void banded_solve(const Eigen::MatrixXd& L, const Eigen::VectorXd& d, int b, Eigen::VectorXd& x) {
  const int n = static_cast<int>(d.size());
  for (int i = 0; i < n; ++i)
    for (int k = std::max(0, i - b); k < i; ++k) x(i) -= L(i, k) * x(k);
  for (int i = 0; i < n; ++i) x(i) /= d(i);
  for (int i = n - 1; i >= 0; --i)
    for (int k = i + 1; k <= std::min(i + b, n - 1); ++k) x(i) -= L(k, i) * x(k);
}

struct SplineFit {
  SplineGrid grid;
  Eigen::MatrixXd coef;        // n × dim
  std::vector<double> lambda;  // per coordinate
  std::vector<double> edf;     // effective degrees of freedom tr H, per coordinate
};

// Fits every column of Y (m × dim) at times t. lambda < 0 means "choose by GCV".
SplineFit fit_pspline(const std::vector<double>& t, const Eigen::MatrixXd& Y, double lambda,
                      const Field& where) {
  const int m = static_cast<int>(t.size());
  const int dim = static_cast<int>(Y.cols());
  SplineFit fit;
  int nseg = static_cast<int>(std::lround(m / 4.0));
  nseg = std::clamp(nseg, 1, kMaxCoefficients - kDeg);
  fit.grid = {t.front(), (t.back() - t.front()) / nseg, nseg};
  const int n = fit.grid.n();
  const int band = kDeg;  // BᵀB has half-bandwidth 7, DᵀD (4th differences) only 4

  // Basis rows, the Gram matrix BᵀB and Bᵀy, accumulated sample by sample (B stays implicit,
  // so memory is O(m) even for long recordings).
  std::vector<int> first(m);
  std::vector<std::array<double, kDeg + 1>> rows(m);
  Eigen::MatrixXd G = Eigen::MatrixXd::Zero(n, n);
  Eigen::MatrixXd Bty = Eigen::MatrixXd::Zero(n, dim);
  for (int s = 0; s < m; ++s) {
    double u;
    fit.grid.locate(t[s], first[s], u);
    rows[s] = uniform_basis(u);
    for (int a = 0; a <= kDeg; ++a) {
      for (int b = 0; b <= kDeg; ++b) G(first[s] + a, first[s] + b) += rows[s][a] * rows[s][b];
      Bty.row(first[s] + a) += rows[s][a] * Y.row(s);
    }
  }
  // Penalty DᵀD with D the 4th-difference operator (rows 1, -4, 6, -4, 1).
  const std::array<double, 5> d4 = {1, -4, 6, -4, 1};
  Eigen::MatrixXd P = Eigen::MatrixXd::Zero(n, n);
  for (int r = 0; r + 4 < n; ++r)
    for (int a = 0; a < 5; ++a)
      for (int b = 0; b < 5; ++b) P(r + a, r + b) += d4[a] * d4[b];
  // A ridge far below rounding of the data term keeps the factorisation defined when the
  // samples leave a basis function (almost) unsupported and λ = 0.
  const double ridge = 1e-12 * G.trace() / n;

  std::vector<double> lambdas;
  if (lambda >= 0) {
    lambdas = {lambda};
  } else {
    // Relative to the natural scale trace(BᵀB)/trace(DᵀD) the optimum lies far inside
    // 1e-8..1e12 for any realistic data; 8 points per decade resolve the flat GCV minimum.
    const double scale = G.trace() / std::max(P.trace(), 1.0);
    for (int e = -64; e <= 96; ++e) lambdas.push_back(scale * std::pow(10.0, e / 8.0));
  }

  fit.coef.resize(n, dim);
  fit.lambda.assign(dim, 0.0);
  fit.edf.assign(dim, 0.0);
  std::vector<double> best(dim, std::numeric_limits<double>::infinity());
  Eigen::MatrixXd A, L;
  Eigen::VectorXd d, c;
  for (double lam : lambdas) {
    A = G + lam * P;
    A.diagonal().array() += ridge;
    if (!banded_ldlt(A, band, L, d)) continue;
    const double trH = lambdas.size() > 1 ? band_trace_inverse_times(L, d, band, G) : 0.0;
    if (lambdas.size() > 1 && m - trH < 1e-6 * m) continue;  // interpolation: GCV undefined
    for (int col = 0; col < dim; ++col) {
      c = Bty.col(col);
      banded_solve(L, d, band, c);
      double score = 0;
      if (lambdas.size() > 1) {
        // Residuals summed directly: yᵀy - 2cᵀBᵀy + cᵀGc would cancel catastrophically for
        // data with a large offset and small noise.
        double rss = 0;
        for (int s = 0; s < m; ++s) {
          double f = 0;
          for (int a = 0; a <= kDeg; ++a) f += rows[s][a] * c(first[s] + a);
          rss += (Y(s, col) - f) * (Y(s, col) - f);
        }
        score = m * rss / ((m - trH) * (m - trH));
      }
      if (score < best[col]) {
        best[col] = score;
        fit.coef.col(col) = c;
        fit.lambda[col] = lam;
        fit.edf[col] = trH;
      }
    }
  }
  for (int col = 0; col < dim; ++col) {
    if (!std::isfinite(best[col])) {
      where.fail("the samples do not determine a smooth fit (too few distinct times for the " +
                 std::to_string(n) + " spline coefficients); give smoothing: > 0");
    }
  }
  return fit;
}

class Samples : public PathBase {
 public:
  Samples(SplineFit fit, double duration, std::string file, std::vector<std::string> columns,
          int rows, bool gcv, double amplitude)
      : fit_(std::move(fit)),
        T_(duration),
        file_(std::move(file)),
        columns_(std::move(columns)),
        rows_(rows),
        gcv_(gcv) {
    start_ = spline(fit_.grid.t0);
    end_ = spline(fit_.grid.t0 + T_);
    // The hold before and after is at rest, so derivative k is continuous only if the fit's
    // derivatives 1..k vanish at both ends (to a tolerance relative to the data's size).
    continuity_ = 0;
    for (int k = 1; k <= kPathMaxOrder; ++k) {
      const double tol = 1e-9 * amplitude / std::pow(T_, k);
      bool rest = true;
      for (int i = 0; i < dim(); ++i)
        rest = rest && std::abs(start_[i].derivative(k)) <= tol &&
               std::abs(end_[i].derivative(k)) <= tol;
      if (!rest) break;
      continuity_ = k;
    }
  }

  int dim() const override { return static_cast<int>(fit_.coef.cols()); }
  double duration() const override { return T_; }
  int continuity() const override { return continuity_; }
  std::string type_name() const override { return "samples"; }
  std::string smoothness_hint(int) const override {
    return "the fitted data does not start and end at rest; extend the data with constant "
           "samples at both ends, or use a synthetic path type";
  }
  std::string describe() const override {
    std::string lam;
    std::string edf;
    for (size_t i = 0; i < fit_.lambda.size(); ++i) {
      lam += (i ? ", " : "") + fmt(fit_.lambda[i]);
      edf += (i ? ", " : "") + fmt(fit_.edf[i]);
    }
    return "samples from " + file_ + ": " + std::to_string(rows_) + " rows of " + join(columns_) +
           " over " + fmt(T_) + " s, " + std::to_string(fit_.grid.n()) +
           " spline coefficients, smoothing " + lam +
           (gcv_ ? " (GCV; effective parameters " + edf + ")" : "");
  }

  void eval(double t, int max_order, Eigen::MatrixXd& out) const override {
    check_order(max_order);
    out.setZero(dim(), max_order + 1);
    if (t < 0 || t > T_) {
      const std::vector<J>& hold = t < 0 ? start_ : end_;
      for (int i = 0; i < dim(); ++i) out(i, 0) = hold[i].value();
      return;
    }
    std::vector<J> y = spline(fit_.grid.t0 + t);
    for (int i = 0; i < dim(); ++i)
      for (int k = 0; k <= max_order; ++k) out(i, k) = y[i].derivative(k);
  }

 private:
  std::vector<J> spline(double x) const {
    int l;
    double u;
    fit_.grid.locate(x, l, u);
    // du/dt = 1/h, so seeding the jet with that slope turns basis derivatives into time ones.
    std::array<J, kDeg + 1> N = uniform_basis(J::affine(u, 1.0 / fit_.grid.h));
    std::vector<J> y(dim(), J(0.0));
    for (int i = 0; i < dim(); ++i)
      for (int a = 0; a <= kDeg; ++a) y[i] += fit_.coef(l + a, i) * N[a];
    return y;
  }

  SplineFit fit_;
  double T_;
  std::string file_;
  std::vector<std::string> columns_;
  int rows_;
  bool gcv_;
  std::vector<J> start_, end_;
  int continuity_ = 0;
};

// ---------------------------------------------------------------------------------------------
// Parsers.

/// The peak speed and ramp time of a profiled curve whose profile runs over `length` (metres, or
/// the figure-eight's parameter), a profile rate of 1 being `speed_per_rate` m/s: from
/// `max_speed` [m/s], or from `duration` [s], the cruise speed that makes the path last exactly
/// that long (T = T_a + length / rate; default T_a = min(0.5 s, T/4), as max_speed's default).
struct ProfileSpeed {
  double max_speed, accel_time;
};
ProfileSpeed read_profile_speed(const Field& f, double length, double speed_per_rate) {
  if (f.has("max_speed") && f.has("duration"))
    f["duration"].fail("give either max_speed: or duration:, not both");
  if (f.has("duration")) {
    Field df = f["duration"];
    const double T = df.positive("s");
    const double Ta = f.has("accel_time") ? f["accel_time"].positive("s") : std::min(0.5, T / 4);
    if (T < 2 * Ta)
      df.fail("is shorter than the ramps up and down (2 accel_time = " + fmt(2 * Ta) +
              " s): lengthen it or shorten accel_time");
    return {length / (T - Ta) * speed_per_rate, Ta};
  }
  if (!f.has("max_speed"))
    throw InputError(f.where() + ": missing max_speed: [m/s] (or duration: [s], the path's)");
  const double vmax = f["max_speed"].positive("m/s");
  return {vmax, f.has("accel_time")
                    ? f["accel_time"].positive("s")
                    : SpeedProfile::default_accel_time(length, vmax / speed_per_rate)};
}

void require_planar(const Field& f, int dim) {
  if (dim != 2) {
    f.required("type").fail(
        "is a planar path (x, y) and needs a request with 2 outputs; this "
        "request has " +
        std::to_string(dim));
  }
}

std::unique_ptr<Path> parse_rest_to_rest(const Field& f, int dim) {
  f.only_keys({"type", "start", "end", "duration", "order"});
  Eigen::VectorXd start = read_point(f.required("start"), dim);
  Eigen::VectorXd end = read_point(f.required("end"), dim);
  double T = f.required("duration").positive("s");
  return std::make_unique<RestToRest>(start, end, T, read_step_order(f));
}

std::unique_ptr<Path> parse_oscillation(const Field& f, int dim) {
  f.only_keys({"type", "start", "end", "amplitude", "cycles", "duration", "order"});
  Eigen::VectorXd start = read_point(f.required("start"), dim);
  Eigen::VectorXd end = f.has("end") ? read_point(f["end"], dim) : start;
  Eigen::VectorXd amp = read_point(f.required("amplitude"), dim);
  const double cycles = f.required("cycles").positive();
  const double T = f.required("duration").positive("s");
  const int order = f.has("order") ? read_step_order(f) : 7;
  return std::make_unique<Oscillation>(start, end, amp, cycles, T, order);
}

std::unique_ptr<Path> parse_waypoints(const Field& f, int dim) {
  f.only_keys({"type", "points", "durations", "duration", "dwell", "order"});
  Field pf = f.required("points");
  std::vector<Field> items = pf.items();
  if (items.size() < 2) pf.fail("needs at least 2 points (start and end)");
  std::vector<Eigen::VectorXd> points;
  for (const Field& item : items) points.push_back(read_point(item, dim));
  const size_t segments = points.size() - 1;

  std::vector<double> durations;
  if (f.has("durations") && f.has("duration"))
    f["duration"].fail("give either durations: (one per segment) or duration:, not both");
  if (f.has("durations")) {
    Field df = f["durations"];
    for (const Field& item : df.items()) durations.push_back(item.positive("s"));
    if (durations.size() != segments) {
      throw InputError(df.where() + " = " + fmt_list(durations) + ": expected " +
                       std::to_string(segments) + " durations (one per segment between the " +
                       std::to_string(points.size()) + " points), got " +
                       std::to_string(durations.size()));
    }
  } else if (f.has("duration")) {
    durations.assign(segments, f["duration"].positive("s"));
  } else {
    throw InputError(f.where() +
                     ": missing durations: [..] (one per segment) or duration: "
                     "(the same for every segment) [s]");
  }
  double dwell = f.non_negative_or("dwell", 0.0, "s");
  return std::make_unique<Waypoints>(points, durations, dwell, read_step_order(f));
}

std::unique_ptr<Path> parse_line(const Field& f, int dim) {
  require_planar(f, dim);
  f.only_keys({"type", "start", "end", "max_speed", "duration", "accel_time"});
  Eigen::Vector2d start = read_point(f.required("start"), 2, "m");
  Field ef = f.required("end");
  Eigen::Vector2d end = read_point(ef, 2, "m");
  if ((end - start).norm() == 0) {
    throw InputError(ef.where() + " = " + fmt_list({end.x(), end.y()}) +
                     ": coincides with start; a line needs two distinct points");
  }
  const ProfileSpeed sp = read_profile_speed(f, (end - start).norm(), 1.0);
  return std::make_unique<Line>(start, end, sp.max_speed, sp.accel_time);
}

std::unique_ptr<Path> parse_circle(const Field& f, int dim) {
  require_planar(f, dim);
  f.only_keys({"type", "center", "radius", "start_angle", "turns", "angle", "max_speed", "duration",
               "accel_time"});
  Eigen::Vector2d center = read_point(f.required("center"), 2, "m");
  double r = f.required("radius").positive("m");
  double a0 = f.number_or("start_angle", 0.0, "rad");
  double sweep = 2 * std::numbers::pi;
  if (f.has("turns") && f.has("angle")) f["angle"].fail("give either turns: or angle:, not both");
  if (f.has("turns")) sweep = 2 * std::numbers::pi * f["turns"].positive();
  if (f.has("angle")) {
    Field af = f["angle"];
    sweep = af.number("rad");
    if (sweep == 0) af.fail("must not be 0 (total swept angle; negative means clockwise) [rad]");
  }
  const ProfileSpeed sp = read_profile_speed(f, r * std::abs(sweep), 1.0);
  return std::make_unique<Circle>(center, r, a0, sweep, sp.max_speed, sp.accel_time);
}

std::unique_ptr<Path> parse_figure_eight(const Field& f, int dim) {
  require_planar(f, dim);
  f.only_keys({"type", "center", "a", "loops", "max_speed", "duration", "accel_time"});
  Eigen::Vector2d center = read_point(f.required("center"), 2, "m");
  double a = f.required("a").positive("m");
  double loops = f.positive_or("loops", 1.0);
  // The profile runs in the parameter (length 2π·loops, rate v_max/(√2 a)).
  const ProfileSpeed sp =
      read_profile_speed(f, 2 * std::numbers::pi * loops, std::numbers::sqrt2 * a);
  return std::make_unique<FigureEight>(center, a, loops, sp.max_speed, sp.accel_time);
}

std::unique_ptr<Path> parse_samples(const Field& f, int dim) {
  f.only_keys({"type", "file", "data", "columns", "smoothing", "time_column"});
  // `data:` is the file's content as text (what `flexinv request` sends: a server reads no
  // client's files); `file:` then only names it in messages.
  const bool inline_data = f.has("data");
  // (messages name the file where the request gives one: "path.file = run.csv: …")
  Field file_field = inline_data && !f.has("file") ? f["data"] : f.required("file");
  const std::string name = f.has("file") ? f["file"].text() : "the samples in data:";
  CsvCells table;
  if (inline_data) {
    const std::string& text = f["data"].text();
    if (static_cast<double>(text.size()) > resource_limits().max_csv_bytes)
      throw InputError(file_field.where() + ": " + format_bytes(static_cast<double>(text.size())) +
                       " of samples, above the limit of " +
                       format_bytes(resource_limits().max_csv_bytes) + " for a CSV file");
    std::istringstream in(text);
    parse_csv_cells(in, table);
    check_cells(table, name, file_field);
  } else {
    std::filesystem::path path(name);
    const std::string& origin = f.file();
    if (path.is_relative() && !origin.empty() && origin.front() != '<')
      path = std::filesystem::path(origin).parent_path() / path;
    table = read_csv(path.string(), name, file_field);
  }

  auto column_index = [&](const std::string& col) -> int {
    const int i = header_index(table.header, col);
    if (i == -2)
      file_field.fail(name + " line " + std::to_string(table.header_line) + ": the column " +
                      shown_cell(col) + " appears twice in the header");
    return i;
  };
  std::string time_name = "t";
  if (f.has("time_column")) time_name = f["time_column"].text();
  const int time_col = column_index(time_name);
  if (time_col < 0) {
    std::string msg = "no time column '" + time_name + "' in " + name +
                      " (columns present: " + shown_header(table.header) + ")";
    if (f.has("time_column")) f["time_column"].fail(msg);
    throw InputError(f.where() + ": " + msg + "; name it with time_column:");
  }

  std::vector<std::string> names;
  std::vector<int> cols;
  if (f.has("columns")) {
    Field cf = f["columns"];
    std::vector<Field> items = cf.is_sequence() ? cf.items() : std::vector<Field>{cf};
    for (const Field& item : items) {
      std::string col = item.text();
      int idx = column_index(col);
      if (idx < 0)
        item.fail("no such column in " + name + " (columns present: " + shown_header(table.header) +
                  ")");
      names.push_back(col);
      cols.push_back(idx);
    }
    if (static_cast<int>(cols.size()) != dim) {
      throw InputError(cf.where() + " = [" + join(names) + "]: expected " + std::to_string(dim) +
                       " column names (one per output), got " + std::to_string(cols.size()));
    }
  } else {
    for (int i = 0; i < static_cast<int>(table.header.size()); ++i) {
      if (i == time_col) continue;
      names.push_back(table.header[i]);
      cols.push_back(i);
    }
    if (static_cast<int>(cols.size()) != dim) {
      throw InputError(f.where() + ": " + name + " has " + std::to_string(cols.size()) +
                       " data columns (" + shown_header(names) + ") but the request has " +
                       std::to_string(dim) + " outputs; choose them with columns: [..]");
    }
  }

  const int m = static_cast<int>(table.rows.size());
  if (m < 10) {
    file_field.fail(name + " has " + std::to_string(m) +
                    " data rows; at least 10 samples are needed to fit a smooth path");
  }
  auto cell = [&](int row, int col) {
    const std::string& s = table.rows[row][col];
    size_t used = 0;
    double x = 0;
    try {
      x = std::stod(s, &used);
    } catch (...) {
      used = 0;
    }
    if (s.empty() || used != s.size() || !std::isfinite(x)) {
      file_field.fail(name + " line " + std::to_string(table.line[row]) + " (data row " +
                      std::to_string(row + 1) + "), column " + shown_cell(table.header[col]) +
                      ": " + shown_cell(s) + " is not a finite number");
    }
    return x;
  };
  std::vector<double> t(m);
  Eigen::MatrixXd Y(m, dim);
  double amplitude = 0;
  for (int r = 0; r < m; ++r) {
    t[r] = cell(r, time_col);
    if (r > 0 && !(t[r] > t[r - 1])) {
      file_field.fail(name + " line " + std::to_string(table.line[r]) + " (data row " +
                      std::to_string(r + 1) + "): " + time_name + " = " + table.rows[r][time_col] +
                      " is not greater than the previous time " + table.rows[r - 1][time_col] +
                      "; time must increase strictly");
    }
    for (int i = 0; i < dim; ++i) {
      Y(r, i) = cell(r, cols[i]);
      amplitude = std::max(amplitude, std::abs(Y(r, i)));
    }
  }

  double lambda = -1;  // GCV
  if (f.has("smoothing")) lambda = f["smoothing"].non_negative();
  SplineFit fit = fit_pspline(t, Y, lambda, file_field);
  return std::make_unique<Samples>(std::move(fit), t.back() - t.front(), name, names, m, lambda < 0,
                                   std::max(amplitude, 1e-300));
}

}  // namespace

std::unique_ptr<Path> parse_path(const Field& field, int dim) {
  if (dim < 1) throw std::invalid_argument("parse_path: dim must be >= 1");
  if (!field.is_map()) field.fail("expected a map with type: (one of: " + join(kPathTypes) + ")");
  const std::string type = field.required("type").one_of(kPathTypes);
  if (type == "rest_to_rest") return parse_rest_to_rest(field, dim);
  if (type == "waypoints") return parse_waypoints(field, dim);
  if (type == "line") return parse_line(field, dim);
  if (type == "circle") return parse_circle(field, dim);
  if (type == "figure_eight") return parse_figure_eight(field, dim);
  if (type == "oscillation") return parse_oscillation(field, dim);
  return parse_samples(field, dim);
}

void require_continuity(const Path& p, int needed, const std::string& where,
                        const std::string& why) {
  const int have = p.continuity();
  if (have >= needed) return;
  const auto* known = dynamic_cast<const PathBase*>(&p);
  const std::string type = known ? known->type_name() : "'" + p.describe() + "'";
  std::string hint = known ? known->smoothness_hint(needed) : "choose a smoother path";
  if (needed > kPathMaxOrder)
    hint = "no path type delivers derivatives beyond " + std::to_string(kPathMaxOrder);
  throw InputError(where + ": path of type " + type + " is continuous only up to derivative " +
                   std::to_string(have) + "; " + (why.empty() ? "the method" : why) +
                   " needs derivative " + std::to_string(needed) + " (" + hint + ")");
}

}  // namespace flexinv

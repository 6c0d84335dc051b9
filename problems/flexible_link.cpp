#include "problems/flexible_link.hpp"

#include <Eigen/Eigenvalues>
#include <cmath>
#include <limits>
#include <stdexcept>

#include "problems/effects.hpp"
#include "problems/errors.hpp"

namespace flexinv {

FlexibleLink::FlexibleLink(FlexibleLinkParams p) : p_(std::move(p)), fe_(p_.beam) {
  const int n = p_.modes;
  const BeamAttachments att{p_.J_hub, p_.m_tip, p_.J_tip};
  Phi_ = fe_.pinned_mode_shapes(att, n);
  Mat Mf, Kf;
  fe_.pinned_matrices(att, Mf, Kf);
  Mat T = Mat::Zero(fe_.ndof() + 1, n + 1);
  T(0, 0) = 1.0;
  T.bottomRightCorner(fe_.ndof(), n) = Phi_;
  M_ = T.transpose() * Mf * T;
  K_ = T.transpose() * Kf * T;
  M_ = 0.5 * (M_ + M_.transpose());
  K_ = 0.5 * (K_ + K_.transpose());
  K_.row(0).setZero();  // the rigid rotation is exactly stiffness-free
  K_.col(0).setZero();

  Eigen::GeneralizedSelfAdjointEigenSolver<Mat> es(K_, M_);
  const Mat& V = es.eigenvectors();  // M-orthonormal
  omega_ = es.eigenvalues().tail(n).cwiseMax(0.0).cwiseSqrt();
  Vec c = Vec::Zero(n + 1);
  c.tail(n) = 2.0 * p_.zeta * omega_;
  D_ = M_ * V * c.asDiagonal() * V.transpose() * M_;
  D_ = 0.5 * (D_ + D_.transpose());

  name_ = p_.name;
  type_ = "flexible_link";
  coordinates_ = {"theta"};
  coordinate_units_ = {"rad"};
  for (int i = 1; i <= n; ++i) {
    coordinates_.push_back("eta" + std::to_string(i));
    coordinate_units_.push_back("m");
  }
  inputs_ = {p_.input};
  input_units_ = {"N m"};
  sensors_ = p_.sensors;
  q0_ = Vec::Zero(n + 1);
  v0_ = Vec::Zero(n + 1);

  const int ns = static_cast<int>(sensors_.size());
  Cq_ = Mat::Zero(ns, n + 1);
  Cv_ = Mat::Zero(ns, n + 1);
  Ca_ = Mat::Zero(ns, n + 1);
  const double L = p_.beam.L;
  Eigen::RowVectorXd wL = deflection_row(L, 0);
  for (int s = 0; s < ns; ++s) {
    Sensor& S = sensors_[s];
    if (S.kind == "hub_angle") {
      Cq_(s, 0) = 1.0;
      S.unit = "rad";
      S.level = Level::position;
    } else if (S.kind == "hub_velocity") {
      Cv_(s, 0) = 1.0;
      S.unit = "rad/s";
      S.level = Level::velocity;
    } else if (S.kind == "tip_deflection") {
      Cq_.block(s, 1, 1, n) = wL;
      S.unit = "m";
      S.level = Level::position;
    } else if (S.kind == "tip_angle") {
      Cq_(s, 0) = 1.0;
      Cq_.block(s, 1, 1, n) = wL / L;
      S.unit = "rad";
      S.level = Level::position;
    } else if (S.kind == "strain") {
      Cq_.block(s, 1, 1, n) = 0.5 * p_.h * deflection_row(S.x, 2);
      S.unit = "1";
      S.level = Level::position;
    } else if (S.kind == "tip_acceleration") {
      Ca_(s, 0) = L;
      Ca_.block(s, 1, 1, n) = wL;
      S.unit = "m/s^2";
      S.level = Level::acceleration;
    } else {
      throw std::invalid_argument("FlexibleLink: unknown sensor kind " + S.kind);
    }
  }
}

Eigen::RowVectorXd FlexibleLink::deflection_row(double x, int k) const {
  return fe_.shape(x, k) * Phi_;
}

template <class S>
void FlexibleLink::residual_t(double, const S* q, const S* v, const S* a, const S* u, S* r) const {
  const int n = static_cast<int>(M_.rows());
  for (int i = 0; i < n; ++i) {
    S acc(0.0);
    for (int j = 0; j < n; ++j) acc += M_(i, j) * a[j] + D_(i, j) * v[j] + K_(i, j) * q[j];
    r[i] = acc;
  }
  r[0] -= u[0];
}

template <class S>
void FlexibleLink::outputs_t(const S* q, const S* v, const S* a, S* y) const {
  const int n = static_cast<int>(M_.rows());
  for (int s = 0; s < Cq_.rows(); ++s) {
    S acc(0.0);
    for (int j = 0; j < n; ++j) {
      if (Cq_(s, j) != 0.0) acc += Cq_(s, j) * q[j];
      if (Cv_(s, j) != 0.0) acc += Cv_(s, j) * v[j];
      if (Ca_(s, j) != 0.0) acc += Ca_(s, j) * a[j];
    }
    y[s] = acc;
  }
}

double FlexibleLink::kinetic_energy(const Vec&, const Vec& v) const { return 0.5 * v.dot(M_ * v); }
double FlexibleLink::potential_energy(const Vec& q) const { return 0.5 * q.dot(K_ * q); }
double FlexibleLink::elastic_energy(const Vec& q) const { return potential_energy(q); }

Mat FlexibleLink::rigid_embedding() const {
  Mat T = Mat::Zero(nq(), 1);
  T(0, 0) = 1.0;
  return T;
}

std::vector<TruncationEntry> FlexibleLink::truncation() const {
  // Steady angular acceleration α = 1 rad/s² with the hub driven: the elastic coordinates see the
  // inertial load −M_eθ α and deflect statically, K_ee e = −M_eθ.
  const BeamAttachments att{p_.J_hub, p_.m_tip, p_.J_tip};
  Mat Mf, Kf;
  fe_.pinned_matrices(att, Mf, Kf);
  const int nd = fe_.ndof(), n = p_.modes;
  Vec w_full = Kf.bottomRightCorner(nd, nd).ldlt().solve(-Mf.block(1, 0, nd, 1));
  Vec eta = K_.bottomRightCorner(n, n).ldlt().solve(-M_.block(1, 0, n, 1));
  std::vector<TruncationEntry> out;
  for (const Sensor& S : sensors_) {
    int k;
    double x, scale = 1.0;
    if (S.kind == "tip_deflection" || S.kind == "tip_angle") {
      k = 0;
      x = p_.beam.L;
      if (S.kind == "tip_angle") scale = 1.0 / p_.beam.L;  // elastic part w(L)/L
    } else if (S.kind == "strain") {
      k = 2;
      x = S.x;
      scale = 0.5 * p_.h;  // the strain (h/2) w'', as the sensor reads it
    } else {
      continue;
    }
    TruncationEntry e;
    e.sensor = S.name;
    e.full = scale * fe_.shape(x, k).dot(w_full);
    e.reduced = scale * deflection_row(x, k).dot(eta);
    e.rel_error = std::abs(e.reduced - e.full) / std::max(std::abs(e.full), 1e-300);
    out.push_back(e);
  }
  return out;
}

std::vector<ModelParameter> FlexibleLink::parameters() const {
  using K = ModelParameter::Kind;
  const double inf = std::numeric_limits<double>::infinity();
  // The diagnosis searches stiffness, hub and payload inertia over 0.1..10 of the nominal value
  // (log scale), and the damping ratio from 0 to 0.5 (whatever the nominal ζ, also from 0).
  auto around = [](double v, double lo, double hi) {
    return v > 0 ? std::pair<double, double>(lo * v, hi * v) : std::pair<double, double>(0, 0);
  };
  auto p = [&](const std::string& n, const std::string& unit, double v, double min, bool open,
               double max, K kind, std::pair<double, double> search) {
    ModelParameter m;
    m.name = n;
    m.path = "parameters." + n;
    m.unit = unit;
    m.value = v;
    m.min = min;
    m.min_open = open;
    m.max = max;
    m.kind = kind;
    m.search_min = search.first;
    m.search_max = search.second;
    return m;
  };
  const double z = p_.zeta;
  std::vector<ModelParameter> out = {
      p("E", "Pa", p_.beam.E, 0, true, inf, K::stiffness, around(p_.beam.E, 0.1, 10)),
      p("I", "m^4", p_.beam.I, 0, true, inf, K::geometry, {0, 0}),
      p("rho", "kg/m", p_.beam.rho, 0, true, inf, K::mass, {0, 0}),
      p("L", "m", p_.beam.L, 0, true, inf, K::geometry, {0, 0}),
      p("J_hub", "kg m^2", p_.J_hub, 0, false, inf, K::inertia, around(p_.J_hub, 0.1, 10)),
      p("m_tip", "kg", p_.m_tip, 0, false, inf, K::mass, around(p_.m_tip, 0.1, 10)),
      p("J_tip", "kg m^2", p_.J_tip, 0, false, inf, K::inertia, {0, 0}),
      p("zeta", "-", z, 0, false, 1, K::damping, {0.0, 0.5}),
      p("h", "m", p_.h, 0, false, inf, K::geometry, {0, 0})};
  out[4].actuator_input = 0;  // the hub carries the motor
  // Engineering solids: polymers (PE ≈ 0.5 GPa) to tungsten (411 GPa); structural damping of a
  // bare metal or composite link stays below ζ ≈ 0.2.
  out[0].plausible_min = 0.5e9;
  out[0].plausible_max = 4.2e11;
  out[0].plausible_why = "Young's modulus of engineering solids, polymers to tungsten";
  out[7].plausible_max = 0.2;
  out[7].plausible_min = 0;
  out[7].plausible_why = "modal damping of a link structure";
  return out;
}

std::shared_ptr<Model> FlexibleLink::with_parameters(
    const std::vector<std::pair<std::string, double>>& values) const {
  FlexibleLinkParams p = p_;
  const std::vector<ModelParameter> list = parameters();
  for (const auto& [name, x] : values) {
    checked_parameter(*this, list, name, x);
    double* field = name == "E"       ? &p.beam.E
                    : name == "I"     ? &p.beam.I
                    : name == "rho"   ? &p.beam.rho
                    : name == "L"     ? &p.beam.L
                    : name == "J_hub" ? &p.J_hub
                    : name == "m_tip" ? &p.m_tip
                    : name == "J_tip" ? &p.J_tip
                    : name == "zeta"  ? &p.zeta
                                      : &p.h;
    *field = x;
  }
  for (const Sensor& s : p.sensors)
    if (s.kind == "strain" && (s.x > p.beam.L || !(p.h > 0)))
      throw InputError("model " + name_ + ": strain sensor " + s.name +
                       " needs 0 <= x <= L and h > 0");
  return with_effects(std::make_shared<FlexibleLink>(p), effect_list());
}

std::optional<Spring> FlexibleLink::spring(int) const {
  const int n = nq() - 1;
  Spring s;
  s.what = "the beam";
  for (int i = 1; i <= n; ++i) s.coords.push_back(i);
  s.K = K_.bottomRightCorner(n, n);
  s.amplitude = deflection_row(p_.beam.L, 0);
  s.beam = true;
  return s;
}

#define FLEXINV_MODEL_CLASS FlexibleLink
#include "problems/model_instantiate.inc"

}  // namespace flexinv

#include "problems/spring_chain.hpp"

#include <limits>
#include <stdexcept>

#include "problems/effects.hpp"

namespace flexinv {

SpringChain::SpringChain(SpringChainParams p) : p_(std::move(p)) {
  const int n = static_cast<int>(p_.masses.size());
  if (n < 1 || static_cast<int>(p_.springs.size()) != n - 1)
    throw std::invalid_argument("SpringChain: need n masses and n-1 springs");
  if (p_.dampers.empty()) p_.dampers.assign(n - 1, 0.0);
  M_ = Mat::Zero(n, n);
  D_ = Mat::Zero(n, n);
  K_ = Mat::Zero(n, n);
  for (int i = 0; i < n; ++i) M_(i, i) = p_.masses[i];
  for (int i = 0; i + 1 < n; ++i) {
    const double k = p_.springs[i], c = p_.dampers[i];
    K_(i, i) += k, K_(i + 1, i + 1) += k, K_(i, i + 1) -= k, K_(i + 1, i) -= k;
    D_(i, i) += c, D_(i + 1, i + 1) += c, D_(i, i + 1) -= c, D_(i + 1, i) -= c;
  }
  name_ = p_.name;
  type_ = "spring_chain";
  for (int i = 1; i <= n; ++i) {
    coordinates_.push_back("x" + std::to_string(i));
    coordinate_units_.push_back("m");
  }
  inputs_ = {p_.input};
  input_units_ = {"N"};
  sensors_ = p_.sensors;
  for (Sensor& s : sensors_) {
    if (s.index < 0 || s.index >= n) throw std::invalid_argument("SpringChain: sensor mass index");
    if (s.kind == "position") {
      s.level = Level::position, s.unit = "m";
    } else if (s.kind == "velocity") {
      s.level = Level::velocity, s.unit = "m/s";
    } else if (s.kind == "acceleration") {
      s.level = Level::acceleration, s.unit = "m/s^2";
    } else {
      throw std::invalid_argument("SpringChain: unknown sensor kind " + s.kind);
    }
  }
  q0_ = Vec::Zero(n);
  v0_ = Vec::Zero(n);
}

template <class S>
void SpringChain::residual_t(double, const S* q, const S* v, const S* a, const S* u, S* r) const {
  const int n = static_cast<int>(M_.rows());
  for (int i = 0; i < n; ++i) r[i] = p_.masses[i] * a[i];
  for (int i = 0; i + 1 < n; ++i) {
    S f = p_.springs[i] * (q[i + 1] - q[i]) + p_.dampers[i] * (v[i + 1] - v[i]);
    r[i] -= f;
    r[i + 1] += f;
  }
  r[0] -= u[0];
}

template <class S>
void SpringChain::outputs_t(const S* q, const S* v, const S* a, S* y) const {
  for (size_t s = 0; s < sensors_.size(); ++s) {
    const Sensor& S_ = sensors_[s];
    y[s] = S_.level == Level::position   ? q[S_.index]
           : S_.level == Level::velocity ? v[S_.index]
                                         : a[S_.index];
  }
}

double SpringChain::kinetic_energy(const Vec&, const Vec& v) const { return 0.5 * v.dot(M_ * v); }
double SpringChain::potential_energy(const Vec& q) const { return 0.5 * q.dot(K_ * q); }
double SpringChain::elastic_energy(const Vec& q) const { return potential_energy(q); }
Mat SpringChain::rigid_embedding() const { return Mat::Ones(nq(), 1); }

std::vector<ModelParameter> SpringChain::parameters() const {
  std::vector<ModelParameter> out;
  auto add = [&](const std::string& list, size_t i, const std::string& unit, double v, bool open,
                 ModelParameter::Kind kind) {
    ModelParameter m;
    m.name = m.path = list + "[" + std::to_string(i) + "]";
    m.unit = unit;
    m.value = v;
    m.min_open = open;
    m.max = std::numeric_limits<double>::infinity();
    m.kind = kind;
    out.push_back(m);
  };
  using K = ModelParameter::Kind;
  for (size_t i = 0; i < p_.masses.size(); ++i) add("masses", i, "kg", p_.masses[i], true, K::mass);
  for (size_t i = 0; i < p_.springs.size(); ++i)
    add("springs", i, "N/m", p_.springs[i], true, K::stiffness);
  for (size_t i = 0; i < p_.dampers.size(); ++i)
    add("dampers", i, "N s/m", p_.dampers[i], false, K::damping);
  return out;
}

std::shared_ptr<Model> SpringChain::with_parameters(
    const std::vector<std::pair<std::string, double>>& values) const {
  SpringChainParams p = p_;
  const std::vector<ModelParameter> list = parameters();
  for (const auto& [name, x] : values) {
    checked_parameter(*this, list, name, x);
    const size_t b = name.find('['), i = std::stoul(name.substr(b + 1));
    const std::string what = name.substr(0, b);
    (what == "masses" ? p.masses : what == "springs" ? p.springs : p.dampers)[i] = x;
  }
  return with_effects(std::make_shared<SpringChain>(p), effect_list());
}

#define FLEXINV_MODEL_CLASS SpringChain
#include "problems/model_instantiate.inc"

}  // namespace flexinv

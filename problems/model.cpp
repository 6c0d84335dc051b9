#include "problems/model.hpp"

#include <array>
#include <cmath>
#include <limits>
#include <stdexcept>

#include "problems/errors.hpp"
#include "problems/text.hpp"

namespace flexinv {

std::array<double, 2> Model::constraint_violation(const Vec&, const Vec&) const { return {0, 0}; }

int Model::sensor_index(const std::string& n) const {
  for (int i = 0; i < ny(); ++i)
    if (sensors_[i].name == n) return i;
  return -1;
}

int Model::input_index(const std::string& n) const {
  for (int i = 0; i < nu(); ++i)
    if (inputs_[i] == n) return i;
  return -1;
}

const ModelParameter& checked_parameter(const Model& model, const std::vector<ModelParameter>& list,
                                        const std::string& name, double value) {
  std::vector<std::string> names;
  for (const ModelParameter& p : list) {
    names.push_back(p.name);
    if (p.name != name) continue;
    const bool ok =
        std::isfinite(value) && (p.min_open ? value > p.min : value >= p.min) && value <= p.max;
    if (!ok)
      throw InputError("model " + model.name() + ": parameter " + name + " = " + num_text(value) +
                       ": must be " + (p.min_open ? "> " : ">= ") + num_text(p.min) +
                       (std::isfinite(p.max) ? " and <= " + num_text(p.max) : "") +
                       (p.unit.empty() ? "" : " [" + p.unit + "]"));
    return p;
  }
  throw InputError("model " + model.name() + " (" + model.type() + ") has no parameter " + name +
                   " (its parameters: " + join(names) + ")");
}

ModelParameter physical_parameter(const std::string& path, const std::string& unit, double value,
                                  bool positive, ModelParameter::Kind kind, bool searched) {
  ModelParameter m;
  m.name = path;
  m.path = path;
  m.unit = unit;
  m.value = value;
  m.min = 0;
  m.min_open = positive;
  m.max = std::numeric_limits<double>::infinity();
  m.kind = kind;
  if (searched && value > 0) {
    m.search_min = 0.1 * value;
    m.search_max = 10 * value;
  }
  return m;
}

std::vector<ModelParameter> beam_parameters(const std::string& name_prefix,
                                            const std::string& path_prefix, double E, double rho,
                                            double zeta) {
  using K = ModelParameter::Kind;
  ModelParameter e = physical_parameter("E", "Pa", E, true, K::stiffness, true);
  e.plausible_min = 0.5e9;
  e.plausible_max = 4.2e11;
  e.plausible_why = "Young's modulus of engineering solids, polymers to tungsten";
  ModelParameter r = physical_parameter("rho", "kg/m", rho, true, K::mass, true);
  ModelParameter z = physical_parameter("zeta", "-", zeta, false, K::damping, false);
  z.max = 1;
  z.search_min = 0;
  z.search_max = 0.5;
  z.plausible_max = 0.2;
  z.plausible_why = "modal damping of a link structure";
  std::vector<ModelParameter> out = {e, r, z};
  for (ModelParameter& m : out) {
    m.path = path_prefix + m.name;
    m.name = name_prefix + m.name;
  }
  return out;
}

std::shared_ptr<Model> Model::with_parameters(
    const std::vector<std::pair<std::string, double>>& values) const {
  if (values.empty()) throw std::logic_error("with_parameters: no parameter given");
  throw InputError("model " + name_ + " (" + type_ + "): it has no parameter " +
                   values.front().first);
}

std::optional<Spring> Model::spring(int) const { return std::nullopt; }

// The public conveniences check their argument sizes (a wrong size is a programming error).
void Model::check_sizes(const char* where, std::initializer_list<std::pair<const Vec*, int>> args,
                        const char* names) const {
  int i = 0;
  for (const auto& [x, n] : args) {
    if (x->size() != n) {
      const std::string which(1, names[i]);
      throw std::invalid_argument(
          std::string("Model::") + where + ": wrong argument size: " + which + " has " +
          std::to_string(x->size()) + " entries, model " + name_ + " expects " + std::to_string(n));
    }
    ++i;
  }
}

Vec Model::residual(double t, const Vec& q, const Vec& v, const Vec& a, const Vec& u) const {
  check_sizes("residual", {{&q, nq()}, {&v, nq()}, {&a, nq()}, {&u, nu()}}, "qvau");
  Vec r(nq());
  residual(t, q.data(), v.data(), a.data(), u.data(), r.data());
  return r;
}

Vec Model::outputs(const Vec& q, const Vec& v, const Vec& a) const {
  check_sizes("outputs", {{&q, nq()}, {&v, nq()}, {&a, nq()}}, "qva");
  Vec y(ny());
  outputs(q.data(), v.data(), a.data(), y.data());
  return y;
}

namespace {
std::vector<Dual1> lift(const Vec& x) {
  std::vector<Dual1> d(x.size());
  for (int i = 0; i < x.size(); ++i) d[i] = Dual1(x[i], 0.0);
  return d;
}
}  // namespace

void Model::residual_jacobians(double t, const Vec& q, const Vec& v, const Vec& a, const Vec& u,
                               Mat* dq, Mat* dv, Mat* da, Mat* du) const {
  check_sizes("residual_jacobians", {{&q, nq()}, {&v, nq()}, {&a, nq()}, {&u, nu()}}, "qvau");
  const int n = nq(), m = nu();
  std::vector<Dual1> Q = lift(q), V = lift(v), A = lift(a), U = lift(u), R(n);
  // One forward pass per seeded column: cheap for the sizes of these models and exact.
  auto sweep = [&](std::vector<Dual1>& X, Mat* J, int cols) {
    if (!J) return;
    J->resize(n, cols);
    for (int j = 0; j < cols; ++j) {
      X[j].d = 1.0;
      residual(t, Q.data(), V.data(), A.data(), U.data(), R.data());
      X[j].d = 0.0;
      for (int i = 0; i < n; ++i) (*J)(i, j) = R[i].d;
    }
  };
  sweep(Q, dq, n);
  sweep(V, dv, n);
  sweep(A, da, n);
  sweep(U, du, m);
}

Mat Model::mass_matrix(const Vec& q) const {
  Mat M;
  Vec z = Vec::Zero(nq()), uz = Vec::Zero(nu());
  residual_jacobians(0.0, q, z, z, uz, nullptr, nullptr, &M, nullptr);
  return M;
}

Vec Model::accelerations(double t, const Vec& q, const Vec& v, const Vec& u) const {
  check_sizes("accelerations", {{&q, nq()}, {&v, nq()}, {&u, nu()}}, "qvu");
  Vec z = Vec::Zero(nq());
  Vec r0 = residual(t, q, v, z, u);
  return mass_matrix(q).ldlt().solve(-r0);
}

void Model::output_jacobians(const Vec& q, const Vec& v, const Vec& a, Mat* dq, Mat* dv,
                             Mat* da) const {
  check_sizes("output_jacobians", {{&q, nq()}, {&v, nq()}, {&a, nq()}}, "qva");
  const int n = nq(), p = ny();
  std::vector<Dual1> Q = lift(q), V = lift(v), A = lift(a), Y(p);
  auto sweep = [&](std::vector<Dual1>& X, Mat* J) {
    if (!J) return;
    J->resize(p, n);
    for (int j = 0; j < n; ++j) {
      X[j].d = 1.0;
      outputs(Q.data(), V.data(), A.data(), Y.data());
      X[j].d = 0.0;
      for (int i = 0; i < p; ++i) (*J)(i, j) = Y[i].d;
    }
  };
  sweep(Q, dq);
  sweep(V, dv);
  sweep(A, da);
}

// ------------------------------------------------------------------------------------------------

RigidModel::RigidModel(std::shared_ptr<const Model> flexible) : flex_(std::move(flexible)) {
  T_ = flex_->rigid_embedding();
  name_ = flex_->name() + " (rigid)";
  type_ = flex_->type();
  for (int j = 0; j < T_.cols(); ++j) {
    int i = 0;
    while (i < T_.rows() && T_(i, j) == 0.0) ++i;
    if (i == T_.rows()) throw std::invalid_argument("rigid embedding has a zero column");
    coordinates_.push_back(flex_->coordinates()[i]);
    coordinate_units_.push_back(flex_->coordinate_units()[i]);
  }
  inputs_ = flex_->inputs();
  input_units_ = flex_->input_units();
  sensors_ = flex_->sensors();
  // Least-squares projection of the flexible initial state onto the rigid coordinates.
  Mat pinv = (T_.transpose() * T_).ldlt().solve(T_.transpose());
  q0_ = pinv * flex_->initial_q();
  v0_ = pinv * flex_->initial_v();
}

template <class S>
void RigidModel::residual_t(double t, const S* q, const S* v, const S* a, const S* u, S* r) const {
  const int n = static_cast<int>(T_.rows()), k = static_cast<int>(T_.cols());
  std::array<S, kMaxCoordinates> Q, V, A, R;
  Q.fill(S(0.0)), V.fill(S(0.0)), A.fill(S(0.0));
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < k; ++j) {
      if (T_(i, j) == 0.0) continue;
      Q[i] += T_(i, j) * q[j];
      V[i] += T_(i, j) * v[j];
      A[i] += T_(i, j) * a[j];
    }
  flex_->residual(t, Q.data(), V.data(), A.data(), u, R.data());
  for (int j = 0; j < k; ++j) {
    r[j] = S(0.0);
    for (int i = 0; i < n; ++i)
      if (T_(i, j) != 0.0) r[j] += T_(i, j) * R[i];
  }
}

template <class S>
void RigidModel::outputs_t(const S* q, const S* v, const S* a, S* y) const {
  const int n = static_cast<int>(T_.rows()), k = static_cast<int>(T_.cols());
  std::array<S, kMaxCoordinates> Q, V, A;
  Q.fill(S(0.0)), V.fill(S(0.0)), A.fill(S(0.0));
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < k; ++j) {
      if (T_(i, j) == 0.0) continue;
      Q[i] += T_(i, j) * q[j];
      V[i] += T_(i, j) * v[j];
      A[i] += T_(i, j) * a[j];
    }
  flex_->outputs(Q.data(), V.data(), A.data(), y);
}

double RigidModel::kinetic_energy(const Vec& q, const Vec& v) const {
  return flex_->kinetic_energy(T_ * q, T_ * v);
}
double RigidModel::potential_energy(const Vec& q) const { return flex_->potential_energy(T_ * q); }
double RigidModel::elastic_energy(const Vec& q) const { return flex_->elastic_energy(T_ * q); }
Mat RigidModel::rigid_embedding() const { return Mat::Identity(T_.cols(), T_.cols()); }

#define FLEXINV_MODEL_CLASS RigidModel
#include "problems/model_instantiate.inc"

}  // namespace flexinv

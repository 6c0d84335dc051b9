#include "solvers/inversion/servo_constraints.hpp"

#include <Eigen/SVD>
#include <array>
#include <cmath>
#include <sstream>
#include <stdexcept>
#include <string>

#include "problems/errors.hpp"
#include "problems/text.hpp"

namespace flexinv {

namespace {

template <class S>
struct JetTraits;
template <int N>
struct JetTraits<Jet<N>> {
  static constexpr int degree = N;
  static constexpr bool dual = false;
  static double value(const Jet<N>& s, int k) { return s.c[k]; }
  static double deriv(const Jet<N>&, int) { return 0.0; }
  static void add(Jet<N>& s, int k, double v, double) { s.c[k] += v; }
};
template <int N>
struct JetTraits<Dual<Jet<N>>> {
  static constexpr int degree = N;
  static constexpr bool dual = true;
  static double value(const Dual<Jet<N>>& s, int k) { return s.v.c[k]; }
  static double deriv(const Dual<Jet<N>>& s, int k) { return s.d.c[k]; }
  static void add(Dual<Jet<N>>& s, int k, double v, double d) {
    s.v.c[k] += v;
    s.d.c[k] += d;
  }
};

double factorial(int k) {
  double f = 1.0;
  for (int i = 2; i <= k; ++i) f *= i;
  return f;
}

// The jets of q(τ), q̇(τ), q̈(τ) from x (seeded along dx if dual) and the acceleration
// coefficients α_0..α_last (columns of av; dual parts ad), truncated at the jets' degree: what
// every order and the sensors are evaluated on.
template <class S, class AV>
void motion_jets(int n, const Eigen::Ref<const Vec>& x, const Vec* dx, const AV& av, const AV& ad,
                 int last, S* Q, S* V, S* A) {
  using T = JetTraits<S>;
  auto seed = [&](int i) { return dx ? (*dx)[i] : 0.0; };
  for (int i = 0; i < n; ++i) {
    Q[i] = V[i] = A[i] = S(0.0);
    T::add(Q[i], 0, x[i], seed(i));
    T::add(Q[i], 1, x[n + i], seed(n + i));
    T::add(V[i], 0, x[n + i], seed(n + i));
    for (int j = 0; j <= last && j <= T::degree; ++j) {
      T::add(A[i], j, av(i, j), ad(i, j));
      if (j + 1 <= T::degree) T::add(V[i], j + 1, av(i, j) / (j + 1), ad(i, j) / (j + 1));
      if (j + 2 <= T::degree) {
        const double s = 1.0 / ((j + 1) * (j + 2));
        T::add(Q[i], j + 2, av(i, j) * s, ad(i, j) * s);
      }
    }
  }
}

}  // namespace

// Taylor coefficients of the motion from x under constant u (see the header), and the sensors on
// them. With dual jets, (dx, du) is the seeded direction and the dual parts are the directional
// derivatives. The dual part of α_k needs a second pass: after the first the value is exact but
// the dual part lacks the term of M's own derivative, which the second pass's residual supplies
// (the residual is linear in α_k, so two Newton steps are exact) — unless the values are given
// (`alpha`, from plain jets at the same point: jacobian() computes them once for all columns),
// when the first pass's residual already carries that term and one pass is exact.
//
// Cost: M(q_0) once, order 0 in plain numbers, order k >= 1 of plain jets by the residual along
// the motion on jets of degree k + 1 (degree 8 beyond order 2; the time derivative in the
// equations of motion is then the jet's own, Model::residual_along), of dual jets on jets of the
// low degree SR (coefficient k of the residual needs only coefficients <= k; SR is unused for
// plain jets), and only the sensors see the full degree SO.
template <class SR, class SO>
void ServoConstraints::jets(In x, In u, const Vec* dx, const Vec* du, SO* y, Instant* at,
                            const SmallLU* mass, Alpha* alpha) const {
  using TR = JetTraits<SR>;
  using TO = JetTraits<SO>;
  static_assert(TR::dual == TO::dual, "residual and sensor jets must both be dual or plain");
  constexpr bool dual = TR::dual;
  using C = std::conditional_t<dual, Dual1, double>;
  // Plain numbers for order 0: double, or Dual1 carrying the seeded direction.
  auto make = [](double v, [[maybe_unused]] double d) -> C {
    if constexpr (dual)
      return Dual1(v, d);
    else
      return v;
  };
  auto cval = [](const C& c) -> double {
    if constexpr (dual)
      return c.v;
    else
      return c;
  };
  auto cder = []([[maybe_unused]] const C& c) -> double {
    if constexpr (dual)
      return c.d;
    else
      return 0.0;
  };
  const Model& M = *model_;
  const int n = M.nq(), m = M.nu();
  auto seed_x = [&](int i) { return dx ? (*dx)[i] : 0.0; };
  auto seed_u = [&](int j) { return du ? (*du)[j] : 0.0; };
  // Fixed-capacity workspaces for the Taylor coefficients (the mass matrix still allocates; its
  // LU reuses the caller's Instant).
  using Column = Eigen::Matrix<double, Eigen::Dynamic, 1, 0, kMaxCoordinates, 1>;
  Alpha av = Alpha::Zero(n, std::max(depth_, 1)), ad = av;  // α_k: value, dual part
  // Dual jets from known values: one pass per order (the first already has the exact value).
  const bool known = dual && alpha && alpha->rows() == n && alpha->cols() == av.cols();
  if (known) av = *alpha;
  const int passes = dual && !known ? 2 : 1;
  auto motion = [&]<class S>(S* Q, S* V, S* A, int last) {
    motion_jets(n, x, dx, av, ad, last, Q, V, A);
  };
  if (depth_ > 0) {
    // M(q_0) by automatic differentiation: a difference r(a = e_j) − r(a = 0) would carry the
    // round-off of the large static terms (k/J_m of a stiff joint) into every coefficient.
    SmallLU local;
    SmallLU& own = at ? at->M : local;  // factorised in place of the caller's previous one
    // α_0 alone (depth 1, plain jets) with the caller's factors from positions within 1e-6
    // (relative) of these: iterative refinement, each pass one residual where M(q) costs one
    // per coordinate; M's change contracts it by about that distance per pass.
    bool refine = false;
    if (!mass && !dual && depth_ == 1 && at && at->qM.size() == n && at->a_last.size() == n) {
      double far = 0;
      for (int i = 0; i < n; ++i)
        far = std::max(far, std::abs(x[i] - at->qM[i]) / (1 + std::abs(x[i])));
      refine = far <= 1e-6;
    }
    auto factorise = [&] {
      own.compute(M.mass_matrix(x.head(n)));
      if (at) at->qM = x.head(n);
    };
    if (!mass && !refine) factorise();
    if (refine) av.col(0) = at->a_last;
    const SmallLU& lu = mass ? *mass : own;
    Column rv(n), rd(n);
    auto correct = [&](int k) {
      lu.solve_in_place(rv);
      av.col(k) -= rv;
      if (dual) {
        lu.solve_in_place(rd);
        ad.col(k) -= rd;
      }
    };
    // Order 0 in plain (dual) numbers.
    with_scratch<C>(4 * n + m, [&](C* buf) {
      C *q = buf, *v = buf + n, *a = buf + 2 * n, *r = buf + 3 * n, *uu = buf + 4 * n;
      for (int i = 0; i < n; ++i) {
        q[i] = make(x[i], seed_x(i));
        v[i] = make(x[n + i], seed_x(n + i));
      }
      for (int j = 0; j < m; ++j) uu[j] = make(u[j], seed_u(j));
      double last = INFINITY;
      for (int pass = 0; pass < (refine ? 5 : passes); ++pass) {
        for (int i = 0; i < n; ++i) a[i] = make(av(i, 0), ad(i, 0));
        M.residual(0.0, q, v, a, uu, r);
        for (int i = 0; i < n; ++i) rv[i] = cval(r[i]), rd[i] = cder(r[i]);
        correct(0);
        if (!refine) continue;
        // Done when the next correction (this one times the contraction seen) is below
        // round-off; after four passes that did not get there, exact factors and one more.
        const double step = rv.cwiseAbs().maxCoeff(),
                     scale = 1e-16 * (1 + av.col(0).cwiseAbs().maxCoeff());
        if (step <= scale || (std::isfinite(last) && step * step <= scale * last)) break;
        last = step;
        if (pass == 3) factorise();
      }
    });
    if constexpr (!dual) {
      // Plain jets: order k along the motion on jets of degree k + 1 (Model::residual_along
      // gives coefficients 0..K−1; degree 8 beyond order 2).
      auto along = [&]<int K>(int k) {
        with_scratch<Jet<K>>(4 * n + m, [&](Jet<K>* buf) {
          Jet<K>*Q = buf, *V = buf + n, *A = buf + 2 * n, *R = buf + 3 * n, *U = buf + 4 * n;
          for (int j = 0; j < m; ++j) U[j] = Jet<K>(u[j]);
          motion(Q, V, A, k);
          M.residual_along(0.0, Q, V, A, U, R);
          for (int i = 0; i < n; ++i) rv[i] = R[i].c[k];
        });
        correct(k);
      };
      // depth_ <= kMaxRelativeDegree − 1 (relative degree plus sensor level <= 8), so k < 8.
      static_assert(kMaxRelativeDegree <= 8, "orders beyond 7 need jets above degree 8");
      // Order 1 of a model without its own residual_along: r's first Taylor coefficient is its
      // derivative along (v, α_0, α_1 = 0), one Dual1 evaluation (cheaper than a Taylor2 one:
      // the Sawyer's servo residual 3.2 → 2.2 µs).
      auto first_order = [&] {
        with_scratch<Dual1>(4 * n + m, [&](Dual1* buf) {
          Dual1 *Q = buf, *V = buf + n, *A = buf + 2 * n, *R = buf + 3 * n, *U = buf + 4 * n;
          for (int i = 0; i < n; ++i) {
            Q[i] = Dual1(x[i], x[n + i]);
            V[i] = Dual1(x[n + i], av(i, 0));
            A[i] = Dual1(av(i, 0), 0.0);
          }
          for (int j = 0; j < m; ++j) U[j] = Dual1(u[j], 0.0);
          M.residual(0.0, Q, V, A, U, R);
          for (int i = 0; i < n; ++i) rv[i] = R[i].d;
        });
        correct(1);
      };
      const bool own_along = M.has_own_residual_along();
      for (int k = 1; k < depth_; ++k) {
        if (k == 1 && !own_along)
          first_order();
        else if (k == 1)
          along.template operator()<2>(k);
        else if (k == 2)
          along.template operator()<3>(k);
        else
          along.template operator()<8>(k);
      }
    } else if (depth_ > 1) {
      // Dual jets: orders 1..depth−1 on jets of degree SR.
      with_scratch<SR>(4 * n + m, [&](SR* buf) {
        SR *Q = buf, *V = buf + n, *A = buf + 2 * n, *R = buf + 3 * n, *U = buf + 4 * n;
        for (int j = 0; j < m; ++j) {
          U[j] = SR(0.0);
          TR::add(U[j], 0, u[j], seed_u(j));
        }
        for (int k = 1; k < depth_; ++k)
          for (int pass = 0; pass < passes; ++pass) {  // one or two: see above
            motion(Q, V, A, k);
            M.residual(0.0, Q, V, A, U, R);
            for (int i = 0; i < n; ++i) rv[i] = TR::value(R[i], k), rd[i] = TR::deriv(R[i], k);
            correct(k);
          }
      });
    }
    if (at) at->a = at->a_last = av.col(0);
    if (!dual && alpha) *alpha = av;
  }
  // The sensors on jets of the full degree.
  with_scratch<SO>(3 * n, [&](SO* buf) {
    SO *Q = buf, *V = buf + n, *A = buf + 2 * n;
    motion(Q, V, A, depth_ - 1);
    M.outputs(Q, V, A, y);
  });
}

ServoConstraints::ServoConstraints(std::shared_ptr<const Model> model, std::vector<int> outputs,
                                   const Vec& x, const Vec& u)
    : model_(std::move(model)), out_(std::move(outputs)) {
  if (model_->nu() < 1 || static_cast<int>(out_.size()) != model_->nu())
    throw std::invalid_argument("ServoConstraints: one output per input is needed");
  for (int o : out_)
    if (o < 0 || o >= model_->ny()) throw std::invalid_argument("ServoConstraints: no such sensor");
  // Every evaluation below computes all of the model's sensors on dual Taylor jets: where the
  // model can drop the others (a multibody's deflection-scaled sensors close its loops again),
  // work on that copy, whose sensors are the outputs in order.
  if (model_->ny() > model_->nu())
    if (std::shared_ptr<const Model> only = model_->with_sensors(out_)) {
      model_ = std::move(only);
      for (int i = 0; i < static_cast<int>(out_.size()); ++i) out_[static_cast<size_t>(i)] = i;
    }
  const Model& M = *model_;
  const int n = M.nq(), m = M.nu(), nx = 2 * n;
  // Sensitivities of every Taylor coefficient of every sensor to u and to x, on dual jets of
  // degree 4 first (relative degrees up to 4: every arm) and of the highest degree only if an
  // output is not found there. Both give the same coefficients up to order 4.
  const int ny = M.ny();
  Mat decoupling(m, m);
  auto detect = [&](auto residual_jet, auto jet) {
    using JR = decltype(residual_jet);
    using J = decltype(jet);
    constexpr int deg = JetTraits<J>::degree;
    depth_ = deg - 1;
    Mat su = Mat::Zero(ny, deg + 1), sx = su;
    std::vector<J> Y(ny);
    Mat decoupling_all(ny * (deg + 1), m);
    for (int c = 0; c < nx + m; ++c) {
      Vec dx = Vec::Zero(nx), du = Vec::Zero(m);
      (c < nx ? dx[c] : du[c - nx]) = 1.0;
      jets<JR, J>(x, u, &dx, &du, Y.data());
      for (int s = 0; s < ny; ++s)
        for (int k = 0; k <= deg; ++k) {
          const double d = std::abs(Y[s].d.c[k]);
          if (c < nx) {
            sx(s, k) = std::max(sx(s, k), d);
          } else {
            su(s, k) = std::max(su(s, k), d);
            decoupling_all(s * (deg + 1) + k, c - nx) = Y[s].d.c[k] * factorial(k);
          }
        }
    }
    rel_.assign(m, -1);
    bool all = true;
    for (int i = 0; i < m; ++i) {
      const Sensor& S = M.sensors()[out_[i]];
      const int valid = deg + 1 - static_cast<int>(S.level);  // orders 0..valid-1
      for (int k = 0; k < valid && rel_[i] < 0; ++k)
        // Structural zeros come out as 0 or round-off; a real dependence is many orders larger
        // than the round-off of the state sensitivity of the same coefficient.
        if (su(out_[i], k) > 1e-10 * sx(out_[i], k) && su(out_[i], k) > 0) rel_[i] = k;
      if (rel_[i] < 0) {
        all = false;
        if (deg == kMaxRelativeDegree)
          throw InfeasibleError("output " + S.name + " does not depend on the inputs up to its " +
                                std::to_string(valid - 1) + "th derivative: the servo " +
                                "constraint cannot be realised (relative degree above " +
                                std::to_string(valid - 1) + " or an unactuated output)");
        continue;
      }
      decoupling.row(i) = decoupling_all.row(out_[i] * (deg + 1) + rel_[i]);
    }
    return all;
  };
  static_assert(kMaxRelativeDegree == 8, "the detection below uses DTaylor8 as the deepest jet");
  if (!detect(DTaylor2{}, DTaylor4{})) detect(DTaylor8{}, DTaylor8{});
  Eigen::JacobiSVD<Mat> svd(decoupling);
  const Vec sv = svd.singularValues();
  if (sv.minCoeff() <= 1e-10 * sv.maxCoeff()) {
    std::string names;
    for (int i = 0; i < m; ++i) names += (i ? ", " : "") + M.sensors()[out_[i]].name;
    throw InfeasibleError("outputs " + names + " have no well-defined relative degree: their " +
                          "decoupling matrix (∂y^(r)/∂u) is singular at the start of the path " +
                          "(two outputs driven by the same input combination)");
  }
  p_ = 0;
  rmax_ = 0;
  int need = 0;
  for (int i = 0; i < m; ++i) {
    p_ += rel_[i];
    rmax_ = std::max(rmax_, rel_[i]);
    need = std::max(need, rel_[i] + static_cast<int>(M.sensors()[out_[i]].level));
  }
  depth_ = std::max(need - 1, 0);
}

template <class F>
void ServoConstraints::with_sensor_degree(F&& f) const {
  if (second_degree())
    f(Taylor2{});
  else if (third_degree())
    f(Taylor3{});
  else if (low_degree())
    f(Taylor4{});
  else
    f(Taylor8{});
}

template <class SO>
ServoConstraints::Derivatives ServoConstraints::derivatives_of(const SO* Y) const {
  Derivatives D = Derivatives::Zero(m(), rmax_ + 1);
  for (int i = 0; i < m(); ++i)
    for (int k = 0; k <= rel_[i]; ++k) D(i, k) = Y[out_[i]].c[k] * factorial(k);
  return D;
}

void ServoConstraints::servo_rows(const Derivatives& D, const Mat& Yd, Eigen::Ref<Vec> r) const {
  int row = 0;
  for (int i = 0; i < m(); ++i)
    for (int k = 0; k < rel_[i]; ++k) r[row++] = D(i, k) - Yd(i, k);
  for (int i = 0; i < m(); ++i) r[row++] = D(i, rel_[i]) - Yd(i, rel_[i]);
}

ServoConstraints::Derivatives ServoConstraints::output_derivatives(In x, In u, Instant* at) const {
  Derivatives D;
  with_sensor_degree([&]<class SO>(SO) {
    with_scratch<SO>(model_->ny(), [&](SO* Y) {
      // (the residual's jet type is unused for plain jets: the orders pick their own)
      jets<Taylor2, SO>(x, u, nullptr, nullptr, Y, at);
      D = derivatives_of(Y);
    });
  });
  return D;
}

Vec ServoConstraints::residual(const Mat& Yd, In x, In u, Instant* at) const {
  Vec r(p_ + m());
  residual(Yd, x, u, r, at);
  return r;
}

void ServoConstraints::residual(const Mat& Yd, In x, In u, Eigen::Ref<Vec> r, Instant* at) const {
  if (at) at->a.resize(0);
  servo_rows(output_derivatives(x, u, at), Yd, r);
}

ServoConstraints::Alpha ServoConstraints::coefficients(In x, In u, Instant* at) const {
  Alpha alpha;
  with_sensor_degree([&]<class SO>(SO) {
    with_scratch<SO>(model_->ny(), [&](SO* Y) {
      jets<Taylor2, SO>(x, u, nullptr, nullptr, Y, at, nullptr, &alpha);
    });
  });
  return alpha;
}

Vec ServoConstraints::motion_coefficients(In x, In u, Instant* at) const {
  const int n = model_->nq();
  const Alpha alpha = coefficients(x, u, at);
  Vec a(n * depth_);
  for (int k = 0; k < depth_; ++k) a.segment(k * n, n) = alpha.col(k);
  return a;
}

void ServoConstraints::joint_residual(const Mat& Yd, In x, In u, In alpha,
                                      Eigen::Ref<Vec> g) const {
  const Model& M = *model_;
  const int n = M.nq(), m = M.nu(), d = depth_, r0 = p_ + this->m();
  if (alpha.size() != n * d || g.size() != r0 + n * d)
    throw std::invalid_argument(
        "ServoConstraints::joint_residual: " + std::to_string(alpha.size()) + " coefficients and " +
        std::to_string(g.size()) + " rows where " + std::to_string(n * d) + " and " +
        std::to_string(r0 + n * d) + " are expected");
  // (d = 0: no column of α is read, last = −1 below)
  const Eigen::Map<const Alpha> av(d > 0 ? alpha.data() : nullptr, n, d);
  // r_0..r_{d−1}: the residual along the motion on jets of degree d (coefficients 0..d−1), in
  // plain numbers for d = 1, on degree-8 jets beyond 3.
  auto along = [&]<class J>(J) {
    with_scratch<J>(4 * n + m, [&](J* buf) {
      J *Q = buf, *V = buf + n, *A = buf + 2 * n, *R = buf + 3 * n, *U = buf + 4 * n;
      motion_jets(n, x, nullptr, av, av, d - 1, Q, V, A);
      for (int j = 0; j < m; ++j) U[j] = J(u[j]);
      M.residual_along(0.0, Q, V, A, U, R);
      for (int k = 0; k < d; ++k)
        for (int i = 0; i < n; ++i) g[r0 + k * n + i] = R[i].c[k];
    });
  };
  if (d == 1)
    M.residual(0.0, x.data(), x.data() + n, alpha.data(), u.data(), g.data() + r0);
  else if (d == 2)
    along(Taylor2{});
  else if (d == 3)
    along(Taylor3{});
  else if (d > 3)
    along(Taylor8{});
  // The sensors on jets of the full degree.
  with_sensor_degree([&]<class SO>(SO) {
    with_scratch<SO>(3 * n + M.ny(), [&](SO* buf) {
      SO *Q = buf, *V = buf + n, *A = buf + 2 * n, *Y = buf + 3 * n;
      motion_jets(n, x, nullptr, av, av, d - 1, Q, V, A);
      M.outputs(Q, V, A, Y);
      servo_rows(derivatives_of(Y), Yd, g.head(r0));
    });
  });
}

template <class SO>
void ServoConstraints::jacobian_column(Mat& J, int c, const SO* Y) const {
  int row = 0;  // rows [φ; ψ]: the dual parts of the outputs' Taylor coefficients, as y^(k)
  for (int i = 0; i < m(); ++i)
    for (int k = 0; k < rel_[i]; ++k) J(row++, c) = Y[out_[i]].d.c[k] * factorial(k);
  for (int i = 0; i < m(); ++i) J(row++, c) = Y[out_[i]].d.c[rel_[i]] * factorial(rel_[i]);
}

Mat ServoConstraints::jacobian(const Vec& x, const Vec& u) const {
  const int nx = this->nx(), m = this->m();
  Mat J(p_ + m, nx + m);
  auto column = [&](int c, const auto& Y) { jacobian_column(J, c, Y.data()); };
  const bool second = second_degree(), small = low_degree();
  // M(q_0) and the values of the acceleration coefficients are the same for every column:
  // computed once, by plain jets (each column then needs one dual pass per order).
  Instant at;
  Alpha alpha = coefficients(x, u, &at);
  const SmallLU* Mq = depth_ > 0 ? &at.M : nullptr;
  Alpha* values = depth_ > 0 ? &alpha : nullptr;
  std::vector<DTaylor2> Y2(second ? model_->ny() : 0);
  std::vector<DTaylor4> Y4(small && !second ? model_->ny() : 0);
  std::vector<DTaylor8> Y8(small ? 0 : model_->ny());
  Vec dx = Vec::Zero(nx), du = Vec::Zero(m);
  for (int c = 0; c < nx + m; ++c) {
    (c < nx ? dx[c] : du[c - nx]) = 1.0;
    if (second) {
      jets<DTaylor2, DTaylor2>(x, u, &dx, &du, Y2.data(), nullptr, Mq, values);
      column(c, Y2);
    } else if (small) {
      jets<DTaylor2, DTaylor4>(x, u, &dx, &du, Y4.data(), nullptr, Mq, values);
      column(c, Y4);
    } else {
      jets<DTaylor8, DTaylor8>(x, u, &dx, &du, Y8.data(), nullptr, Mq, values);
      column(c, Y8);
    }
    (c < nx ? dx[c] : du[c - nx]) = 0.0;
  }
  return J;
}

Mat ServoConstraints::jacobian(const Vec& x, const Vec& a, const Mat& Rq, const Mat& Rv,
                               const Mat& Ra, const Mat& Ru) const {
  if (!(depth_ == 1 && second_degree())) return Mat();
  const Model& M = *model_;
  const int n = M.nq(), nx = 2 * n, m = this->m();
  Mat R(n, nx + m);
  R << Rq, Rv, Ru;
  const Mat D = Ra.partialPivLu().solve(-R);  // ∂α_0/∂(x, u)
  Mat J(p_ + m, nx + m);
  std::vector<DTaylor2> Y(M.ny());
  with_scratch<DTaylor2>(3 * n, [&](DTaylor2* buf) {
    DTaylor2 *Q = buf, *V = buf + n, *A = buf + 2 * n;
    for (int c = 0; c < nx + m; ++c) {
      // The motion's jets q + v τ + α_0 τ²/2, v + α_0 τ, α_0 along (e_c, D_c).
      for (int i = 0; i < n; ++i) {
        const double dq = c == i ? 1.0 : 0.0, dv = c == n + i ? 1.0 : 0.0, da = D(i, c);
        Q[i] = V[i] = A[i] = DTaylor2(0.0);
        Q[i].v.c = {x[i], x[n + i], 0.5 * a[i]};
        Q[i].d.c = {dq, dv, 0.5 * da};
        V[i].v.c = {x[n + i], a[i], 0.0};
        V[i].d.c = {dv, da, 0.0};
        A[i].v.c[0] = a[i];
        A[i].d.c[0] = da;
      }
      M.outputs(Q, V, A, Y.data());
      jacobian_column(J, c, Y.data());
    }
  });
  return J;
}

RestState rest_state(const Model& model, const std::vector<int>& outputs, double t, const Vec& y_d,
                     const Vec& guess) {
  const int n = model.nq(), m = model.nu();
  const Vec zero = Vec::Zero(n);
  auto F = [&](const Vec& z) {
    Vec q = z.head(n), u = z.tail(m);
    Vec f(n + m);
    f.head(n) = model.residual(t, q, zero, zero, u);
    Vec y = model.outputs(q, zero, zero);
    for (int i = 0; i < m; ++i) f[n + i] = y[outputs[i]] - y_d[i];
    return f;
  };
  Vec z(n + m);
  z << guess, Vec::Zero(m);
  Vec f = F(z);
  bool converged = false;
  for (int it = 0; it < 60 && !converged; ++it) {
    Mat Rq, Ru, Yq;
    Vec q = z.head(n), u = z.tail(m);
    model.residual_jacobians(t, q, zero, zero, u, &Rq, nullptr, nullptr, &Ru);
    model.output_jacobians(q, zero, zero, &Yq, nullptr, nullptr);
    Mat J = Mat::Zero(n + m, n + m);
    J.topLeftCorner(n, n) = Rq;
    J.topRightCorner(n, m) = Ru;
    for (int i = 0; i < m; ++i) J.block(n + i, 0, 1, n) = Yq.row(outputs[i]);
    Vec dz = J.colPivHouseholderQr().solve(-f);
    double step = 1.0;
    Vec zn, fn;
    for (int ls = 0; ls < 30; ++ls, step *= 0.5) {
      zn = z + step * dz;
      fn = F(zn);
      if (fn.allFinite() && fn.norm() < f.norm()) break;
    }
    if (!(fn.norm() < f.norm())) {
      converged = f.cwiseAbs().maxCoeff() <= 1e-12 * (1 + z.cwiseAbs().maxCoeff());
      break;
    }
    converged = (zn - z).cwiseAbs().maxCoeff() <= 1e-13 * (1 + zn.cwiseAbs().maxCoeff()) ||
                fn.cwiseAbs().maxCoeff() <= 1e-14 * (1 + zn.cwiseAbs().maxCoeff());
    z = zn;
    f = fn;
  }
  if (!converged || f.cwiseAbs().maxCoeff() > 1e-9 * (1 + z.cwiseAbs().maxCoeff())) {
    std::ostringstream os;
    os.precision(6);
    os << "no rest configuration of " << model.name() << " puts the outputs at " << vec_text(y_d)
       << " at t = " << t << " s (the start of the path is out of reach or singular; the "
       << "closest misses the equations by " << f.cwiseAbs().maxCoeff() << ")";
    throw InfeasibleError(os.str());
  }
  return {z.head(n), z.tail(m)};
}

}  // namespace flexinv

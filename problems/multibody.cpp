#include "problems/multibody.hpp"

#include <Eigen/Eigenvalues>
#include <Eigen/LU>
#include <Eigen/QR>
#include <algorithm>
#include <atomic>
#include <bit>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <sstream>
#include <stdexcept>

#include "problems/errors.hpp"
#include "problems/text.hpp"

namespace flexinv {

namespace {

constexpr int kMaxBodies = 16;
constexpr int kMaxLoopRows = 8;

// Derivative order an AD scalar carries: one Newton step with the Jacobian at the solution
// makes one more order of q_d exact.
template <class S>
struct AdOrder {
  static constexpr int value = 0;
};
template <class T>
struct AdOrder<Dual<T>> {
  static constexpr int value = 1 + AdOrder<T>::value;
};
template <int N>
struct AdOrder<Jet<N>> {
  static constexpr int value = N;
};

template <class S>
S dot(const Eigen::RowVectorXd& row, const S* x) {
  S s = 0.0;
  for (Eigen::Index i = 0; i < row.size(); ++i) s += row(i) * x[i];
  return s;
}

// A x = b for a small m × m A (row-major, overwritten), partial pivoting on the values.
template <class S>
void small_solve(int m, S* A, S* b) {
  for (int k = 0; k < m; ++k) {
    int p = k;
    for (int i = k + 1; i < m; ++i)
      if (std::abs(value_of(A[i * m + k])) > std::abs(value_of(A[p * m + k]))) p = i;
    if (p != k) {
      for (int j = 0; j < m; ++j) std::swap(A[k * m + j], A[p * m + j]);
      std::swap(b[k], b[p]);
    }
    const S inv = 1.0 / A[k * m + k];
    for (int i = k + 1; i < m; ++i) {
      const S f = A[i * m + k] * inv;
      for (int j = k + 1; j < m; ++j) A[i * m + j] -= f * A[k * m + j];
      b[i] -= f * b[k];
    }
  }
  for (int k = m - 1; k >= 0; --k) {
    S s = b[k];
    for (int j = k + 1; j < m; ++j) s -= A[k * m + j] * b[j];
    b[k] = s / A[k * m + k];
  }
}

}  // namespace

// --- construction -------------------------------------------------------------------------

PlanarMultibody::Geom PlanarMultibody::geom(const MbPoint& p) const {
  Geom g;
  g.body = p.body;
  g.x = p.x;
  g.y = p.y;
  if (p.body >= 0 && p_.bodies[p.body].beam) {
    const Beam& B = beams_[p.body];
    g.y = 0;
    g.w = B.fe->shape(p.x, 0) * B.Phi;
    g.s = B.fe->shape(p.x, 1) * B.Phi;
    g.k = B.fe->shape(p.x, 2) * B.Phi;
  }
  return g;
}

void PlanarMultibody::build_beams() {
  const int nb = static_cast<int>(p_.bodies.size());
  beams_.assign(nb, Beam{});
  for (int b = 0; b < nb; ++b) {
    const MbBody& body = p_.bodies[b];
    if (!body.beam) continue;
    Beam& B = beams_[b];
    B.fe = std::make_shared<BeamFE>(body.props);
    const BeamFE& fe = *B.fe;
    const int nw = fe.ndof();
    const bool pinned = p_.joints[parent_joint_[b]].type == MbJoint::Type::revolute;
    const int off = pinned ? 1 : 0;  // unknowns [θ, w] (pinned) or [w] (clamped)
    Mat M, K;
    fe.pinned_matrices(BeamAttachments{}, M, K);
    if (!pinned) {
      M = M.bottomRightCorner(nw, nw).eval();
      K = K.bottomRightCorner(nw, nw).eval();
    }
    const int n = nw + off;
    auto transverse = [&](double x) {  // row: transverse displacement at x
      Eigen::RowVectorXd t = Eigen::RowVectorXd::Zero(n);
      if (pinned) t(0) = x;
      t.tail(nw) = fe.shape(x, 0);
      return t;
    };
    auto rotation = [&](double x) {
      Eigen::RowVectorXd t = Eigen::RowVectorXd::Zero(n);
      if (pinned) t(0) = 1;
      t.tail(nw) = fe.shape(x, 1);
      return t;
    };
    // Rigid bodies fixed to the beam: masses of the basis problem.
    for (const MbJoint& j : p_.joints) {
      if (j.type != MbJoint::Type::fixed || j.at.body != b || p_.bodies[j.child].beam) continue;
      const MbBody& c = p_.bodies[j.child];
      const Eigen::RowVectorXd t = transverse(j.at.x), r = rotation(j.at.x);
      M += c.mass * t.transpose() * t +
           (c.inertia + c.mass * (c.cx * c.cx + c.cy * c.cy)) * r.transpose() * r;
    }
    // Loop points on the beam: transverse supports.
    std::vector<Eigen::RowVectorXd> supports;
    for (const MbLoop& l : p_.loops)
      for (const MbPoint* pt : {&l.a, &l.b})
        if (pt->body == b) supports.push_back(transverse(pt->x));
    Mat Z = Mat::Identity(n, n);
    if (!supports.empty()) {
      Mat G(static_cast<Eigen::Index>(supports.size()), n);
      for (size_t i = 0; i < supports.size(); ++i)
        G.row(static_cast<Eigen::Index>(i)) = supports[i];
      Eigen::FullPivLU<Mat> lu(G);
      Z = lu.kernel();
    }
    Eigen::GeneralizedSelfAdjointEigenSolver<Mat> es(Z.transpose() * K * Z, Z.transpose() * M * Z);
    const Vec lam = es.eigenvalues();
    const double top = lam.cwiseAbs().maxCoeff();
    int first = 0;
    while (first < lam.size() && lam(first) < 1e-10 * top) ++first;  // rigid-body modes
    if (first + body.modes > lam.size())
      throw InputError("model " + p_.name + ": body " + body.name + ": the beam's basis problem " +
                       "has only " + std::to_string(lam.size() - first) +
                       " flexible modes (more elements)");
    B.Phi.resize(nw, body.modes);
    B.omega.resize(body.modes);
    const double rhoL = body.props.rho * body.props.L;
    const Eigen::RowVectorXd NL = fe.shape(body.props.L, 0);
    for (int i = 0; i < body.modes; ++i) {
      Vec phi = (Z * es.eigenvectors().col(first + i)).tail(nw);
      double s = std::sqrt(rhoL / phi.dot(fe.M_ww() * phi));
      if (NL.dot(phi) < 0) s = -s;
      B.Phi.col(i) = s * phi;
      B.omega(i) = std::sqrt(std::max(lam(first + i), 0.0));
    }
    B.m = rhoL;
    B.c1 = fe.first_moment();
    B.J0 = fe.J0();
    B.a = B.Phi.transpose() * fe.a();
    B.b = B.Phi.transpose() * fe.b();
    B.M = B.Phi.transpose() * fe.M_ww() * B.Phi;
    B.K = B.Phi.transpose() * fe.K_ww() * B.Phi;
    B.D = Mat::Zero(body.modes, body.modes);
    // Modal damping of the basis problem: its mode i has stiffness K_ii and modal mass
    // K_ii / ω_i² (Φᵀ K Φ is diagonal), so 2 ζ ω_i · K_ii / ω_i² gives it the ratio ζ.
    for (int i = 0; i < body.modes; ++i) B.D(i, i) = 2 * body.zeta * B.K(i, i) / B.omega(i);
  }
}

PlanarMultibody::PlanarMultibody(PlanarMultibodyParams p) : p_(std::move(p)) {
  static std::atomic<std::uint64_t> count{0};
  id_ = ++count;
  name_ = p_.name;
  type_ = "planar_multibody";
  const int nb = static_cast<int>(p_.bodies.size());
  if (nb < 1 || nb > kMaxBodies)
    throw InputError("model " + p_.name + ": 1 to " + std::to_string(kMaxBodies) +
                     " bodies are supported");
  if (2 * static_cast<int>(p_.loops.size()) > kMaxLoopRows)
    throw InputError("model " + p_.name + ": at most " + std::to_string(kMaxLoopRows / 2) +
                     " loops are supported");
  m_ = 2 * static_cast<int>(p_.loops.size());
  parent_joint_.assign(nb, -1);
  for (size_t j = 0; j < p_.joints.size(); ++j)
    parent_joint_[p_.joints[j].child] = static_cast<int>(j);
  std::vector<std::string> units;
  for (const MbJoint& j : p_.joints) {
    if (j.type == MbJoint::Type::fixed) {
      jq_.push_back(-1);
      continue;
    }
    jq_.push_back(static_cast<int>(full_names_.size()));
    full_names_.push_back(j.name);
    units.push_back(j.type == MbJoint::Type::revolute ? "rad" : "m");
  }
  eta_.assign(nb, -1);
  for (int b = 0; b < nb; ++b) {
    if (!p_.bodies[b].beam) continue;
    eta_[b] = static_cast<int>(full_names_.size());
    for (int k = 1; k <= p_.bodies[b].modes; ++k) {
      full_names_.push_back(p_.bodies[b].name + "_eta" + std::to_string(k));
      units.push_back("m");
    }
  }
  nf_ = static_cast<int>(full_names_.size());
  if (nf_ > kMaxCoordinates)
    throw InputError("model " + p_.name + ": " + std::to_string(nf_) + " coordinates; at most " +
                     std::to_string(kMaxCoordinates) + " are supported");
  build_beams();
  for (const MbJoint& j : p_.joints) joint_at_.push_back(geom(j.at));
  for (const MbLoop& l : p_.loops) loop_at_.push_back({geom(l.a), geom(l.b)});
  for (size_t i = 0; i < p_.sensors.size(); ++i)
    sensor_at_.push_back(i < p_.sensor_points.size() ? geom(p_.sensor_points[i]) : Geom{});
  qf0_ = Vec::Zero(nf_);
  for (size_t j = 0; j < p_.joints.size(); ++j)
    if (jq_[j] >= 0) qf0_(jq_[j]) = p_.joints[j].initial;
  choose_partition();
  assemble_initial();
  z_of_full_.assign(nf_, -1);
  for (size_t i = 0; i < indep_.size(); ++i) {
    z_of_full_[indep_[i]] = static_cast<int>(i);
    coordinates_.push_back(full_names_[indep_[i]]);
    coordinate_units_.push_back(units[indep_[i]]);
  }
  for (size_t j = 0; j < p_.joints.size(); ++j) {
    if (!p_.joints[j].active) continue;
    input_joint_.push_back(jq_[j]);
    input_units_.push_back(p_.joints[j].type == MbJoint::Type::revolute ? "N m" : "N");
  }
  inputs_ = p_.inputs;
  if (inputs_.size() != input_joint_.size())
    throw std::invalid_argument("PlanarMultibody: one input name per active joint");
  sensors_ = p_.sensors;
  for (size_t i = 0; i < indep_.size(); ++i)
    z_is_eta_.push_back(std::find(jq_.begin(), jq_.end(), indep_[i]) == jq_.end());
  // Per sensor its kind (no string compares per call), and the level of kinematics the
  // sensors need: an independent joint reads z itself, the end-effector needs positions only.
  static const std::vector<std::pair<std::string, MbSensor>> names = {
      {"joint_position", MbSensor::joint_position},
      {"joint_velocity", MbSensor::joint_velocity},
      {"joint_acceleration", MbSensor::joint_acceleration},
      {"point_x", MbSensor::point_x},
      {"point_y", MbSensor::point_y},
      {"point_vx", MbSensor::point_vx},
      {"point_vy", MbSensor::point_vy},
      {"point_ax", MbSensor::point_ax},
      {"point_ay", MbSensor::point_ay},
      {"angle", MbSensor::angle},
      {"strain", MbSensor::strain},
      {"deflection", MbSensor::deflection}};
  for (const Sensor& s : sensors_) {
    const auto it =
        std::find_if(names.begin(), names.end(), [&](const auto& e) { return e.first == s.kind; });
    if (it == names.end())
      throw std::invalid_argument("PlanarMultibody: unknown sensor kind " + s.kind);
    kinds_.push_back(it->second);
    const bool joint = s.kind.rfind("joint_", 0) == 0;
    if (!(joint && z_of_full_[jq_[s.index]] >= 0))
      output_level_ = std::max(output_level_, static_cast<int>(s.level));
  }
  q0_.resize(static_cast<Eigen::Index>(indep_.size()));
  for (size_t i = 0; i < indep_.size(); ++i) q0_(static_cast<Eigen::Index>(i)) = qf0_(indep_[i]);
  v0_ = Vec::Zero(q0_.size());
}

void PlanarMultibody::choose_partition() {
  if (m_ == 0) {
    for (int i = 0; i < nf_; ++i) indep_.push_back(i);
    return;
  }
  const Mat C = constraint_jacobian(qf0_);
  // Redundant loops: the first loop whose rows add less than full rank, by name.
  for (size_t l = 1; l <= p_.loops.size(); ++l) {
    Eigen::ColPivHouseholderQR<Mat> qr(C.topRows(2 * static_cast<Eigen::Index>(l)));
    qr.setThreshold(1e-9);
    if (qr.rank() < 2 * static_cast<Eigen::Index>(l))
      throw InputError("model " + p_.name + ": loop " + p_.loops[l - 1].name +
                       " is redundant: its constraints repeat those of the joints and loops "
                       "before it at the initial configuration (remove it, or make one of its "
                       "points a different joint)");
  }
  std::vector<int> passive;
  for (size_t j = 0; j < p_.joints.size(); ++j)
    if (jq_[j] >= 0 && !p_.joints[j].active) passive.push_back(jq_[j]);
  Mat Cp(m_, static_cast<Eigen::Index>(passive.size()));
  for (size_t k = 0; k < passive.size(); ++k)
    Cp.col(static_cast<Eigen::Index>(k)) = C.col(passive[k]);
  Eigen::ColPivHouseholderQR<Mat> qr(Cp);
  qr.setThreshold(1e-9);
  if (qr.rank() < m_)
    throw InputError("model " + p_.name + ": the loops cannot be closed by the passive joints " +
                     "alone (" + std::to_string(qr.rank()) + " of " + std::to_string(m_) +
                     " loop equations independent in them at the initial configuration): make "
                     "joints of each loop passive, or move the initial configuration off a "
                     "singular pose");
  std::vector<bool> is_dep(nf_, false);
  for (int k = 0; k < m_; ++k) {
    const int col = passive[qr.colsPermutation().indices()(k)];
    dep_.push_back(col);
    is_dep[col] = true;
  }
  std::sort(dep_.begin(), dep_.end());
  for (int i = 0; i < nf_; ++i)
    if (!is_dep[i]) indep_.push_back(i);
}

void PlanarMultibody::assemble_initial() {
  if (m_ == 0) return;
  Vec q = qf0_;
  det_sign0_ = 0;  // any assembly mode: this is where it is chosen
  close_loops_double(q.data());
  if (!q.allFinite()) {
    const Vec c = constraints(qf0_);
    int worst = 0;
    for (int i = 0; i < m_; ++i)
      if (std::abs(c(i)) > std::abs(c(worst))) worst = i;
    std::ostringstream os;
    os << "model " << p_.name << ": loop " << p_.loops[worst / 2].name
       << " does not close: at the initial configuration its points are "
       << num_text(std::hypot(c(2 * (worst / 2)), c(2 * (worst / 2) + 1)))
       << " m apart and no angles of the passive joints";
    for (int d : dep_) os << " " << full_names_[d];
    os << " bring them together (check the lengths, the points and the initial values)";
    throw InputError(os.str());
  }
  qf0_ = q;
  const Mat C = constraint_jacobian(qf0_);
  Mat Cd(m_, m_);
  for (int k = 0; k < m_; ++k) Cd.col(k) = C.col(dep_[k]);
  det_sign0_ = Cd.determinant() < 0 ? -1 : 1;
}

// --- kinematics ---------------------------------------------------------------------------

template <class S>
PlanarMultibody::Frame<S> PlanarMultibody::point(const Geom& g, const Frame<S>& F, const S* q,
                                                 const S* v, const S* a, int level) const {
  Frame<S> P = F;
  S ry = g.y, ryd = 0.0, rydd = 0.0, sl = 0.0, sld = 0.0, sldd = 0.0;
  const int e = g.body >= 0 ? eta_[g.body] : -1;
  if (e >= 0) {
    ry = dot(g.w, q + e);
    sl = dot(g.s, q + e);
    if (level >= 1) {
      ryd = dot(g.w, v + e);
      sld = dot(g.s, v + e);
    }
    if (level >= 2) {
      rydd = dot(g.w, a + e);
      sldd = dot(g.s, a + e);
    }
  }
  const S Rx = F.c * g.x - F.s * ry, Ry = F.s * g.x + F.c * ry;
  P.px = F.px + Rx;
  P.py = F.py + Ry;
  P.phi = F.phi + sl;
  if (level >= 1) {
    const S Rdx = -F.s * ryd, Rdy = F.c * ryd;
    P.vx = F.vx - F.om * Ry + Rdx;
    P.vy = F.vy + F.om * Rx + Rdy;
    P.om = F.om + sld;
    if (level >= 2) {
      const S om2 = F.om * F.om;
      P.ax = F.ax - F.al * Ry - om2 * Rx - 2.0 * F.om * Rdy - F.s * rydd;
      P.ay = F.ay + F.al * Rx - om2 * Ry + 2.0 * F.om * Rdx + F.c * rydd;
      P.al = F.al + sldd;
    }
  }
  return P;
}

template <class S>
void PlanarMultibody::forward(const S* q, const S* v, const S* a, int level, Frame<S>* B) const {
  for (size_t j = 0; j < p_.joints.size(); ++j) {
    const MbJoint& J = p_.joints[j];
    const Frame<S> P = point_at(joint_at_[j], B, q, v, a, level);
    Frame<S>& C = B[J.child];
    const int k = jq_[j];
    C = P;
    C.phi = P.phi + J.angle;
    if (J.type == MbJoint::Type::revolute) {
      C.phi += q[k];
      if (level >= 1) C.om += v[k];
      if (level >= 2) C.al += a[k];
    }
    sincos(C.phi, C.s, C.c);
    if (J.type != MbJoint::Type::prismatic) continue;
    const S& s = q[k];
    const S &ex = C.c, &ey = C.s;
    C.px += s * ex;
    C.py += s * ey;
    if (level >= 1) {
      const S& sd = v[k];
      C.vx += sd * ex - s * P.om * ey;
      C.vy += sd * ey + s * P.om * ex;
      if (level >= 2) {
        const S& sdd = a[k];
        const S om2 = P.om * P.om;
        C.ax += sdd * ex - 2.0 * sd * P.om * ey - s * P.al * ey - s * om2 * ex;
        C.ay += sdd * ey + 2.0 * sd * P.om * ex + s * P.al * ex - s * om2 * ey;
      }
    }
  }
}

template <class S>
void PlanarMultibody::add_point_force(const Geom& g, const Frame<S>* B, const S* q, const S& Fx,
                                      const S& Fy, const S& Mphi, S* acc, S* r) const {
  const int b = g.body;
  if (b < 0) return;
  const Frame<S>& F = B[b];
  const int e = eta_[b];
  const S ry = e >= 0 ? dot(g.w, q + e) : S(g.y);
  const S Rx = F.c * g.x - F.s * ry, Ry = F.s * g.x + F.c * ry;
  acc[3 * b] += Fx;
  acc[3 * b + 1] += Fy;
  acc[3 * b + 2] += Rx * Fy - Ry * Fx + Mphi;
  if (e >= 0) {
    const S fy = F.c * Fy - F.s * Fx;  // transverse (body y) component
    for (Eigen::Index i = 0; i < g.w.size(); ++i) r[e + i] += g.w(i) * fy + g.s(i) * Mphi;
  }
}

template <class S>
void PlanarMultibody::reverse(const S* q, const Frame<S>* B, S* acc, S* r) const {
  for (int j = static_cast<int>(p_.joints.size()) - 1; j >= 0; --j) {
    const MbJoint& J = p_.joints[j];
    const int b = J.child, k = jq_[j];
    const S Fx = acc[3 * b], Fy = acc[3 * b + 1];
    S M = acc[3 * b + 2];
    if (J.type == MbJoint::Type::revolute) r[k] += M;
    if (J.type == MbJoint::Type::prismatic) {
      const S &ex = B[b].c, &ey = B[b].s;
      r[k] += ex * Fx + ey * Fy;
      M += q[k] * (ex * Fy - ey * Fx);
    }
    add_point_force(joint_at_[j], B, q, Fx, Fy, M, acc, r);
  }
}

template <class S>
PlanarMultibody::Frame<S> PlanarMultibody::point_at(const Geom& g, const Frame<S>* B, const S* q,
                                                    const S* v, const S* a, int level) const {
  if (g.body >= 0) return point(g, B[g.body], q, v, a, level);
  Frame<S> ground{};  // the world frame at rest
  ground.c = 1.0;
  return point(g, ground, q, v, a, level);
}

template <class S>
void PlanarMultibody::loop_difference(const S* q, const S* v, const S* a, int level,
                                      const Frame<S>* B, S* c) const {
  for (size_t l = 0; l < loop_at_.size(); ++l) {
    const Frame<S> Pa = point_at(loop_at_[l][0], B, q, v, a, level);
    const Frame<S> Pb = point_at(loop_at_[l][1], B, q, v, a, level);
    c[2 * l] = level == 0 ? Pa.px - Pb.px : Pa.ax - Pb.ax;
    c[2 * l + 1] = level == 0 ? Pa.py - Pb.py : Pa.ay - Pb.ay;
  }
}

template <class S>
void PlanarMultibody::jacobian_rows(const S* q, const Frame<S>* B, S* C) const {
  const int nb = static_cast<int>(p_.bodies.size());
  ScratchArray<S, 3 * kMaxBodies> acc(3 * nb);
  for (size_t l = 0; l < loop_at_.size(); ++l)
    for (int d = 0; d < 2; ++d) {
      S* row = C + (2 * l + d) * nf_;
      for (int i = 0; i < nf_; ++i) row[i] = 0.0;
      for (int i = 0; i < 3 * nb; ++i) acc[i] = 0.0;
      const S fx = d == 0 ? 1.0 : 0.0, fy = d == 1 ? 1.0 : 0.0, zero = 0.0;
      add_point_force(loop_at_[l][0], B, q, fx, fy, zero, acc.data(), row);
      add_point_force(loop_at_[l][1], B, q, S(-fx), S(-fy), zero, acc.data(), row);
      reverse(q, B, acc.data(), row);
    }
}

void PlanarMultibody::close_loops_double(double* q, double* W) const {
  if (m_ == 0) return;
  std::array<Frame<double>, kMaxBodies> B;
  std::array<double, kMaxLoopRows> c;
  std::array<double, kMaxLoopRows * kMaxCoordinates> C;
  // Newton on q_d from the q_d already in qq; true if converged on the initial assembly mode.
  auto newton = [&](double* qq, int maxit) {
    double det = 0;
    for (int it = 0; it < maxit; ++it) {
      forward<double>(qq, nullptr, nullptr, 0, B.data());
      loop_difference<double>(qq, nullptr, nullptr, 0, B.data(), c.data());
      jacobian_rows(qq, B.data(), C.data());
      Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, kMaxLoopRows, kMaxLoopRows> Cd(m_,
                                                                                              m_);
      Eigen::Matrix<double, Eigen::Dynamic, 1, 0, kMaxLoopRows, 1> rhs(m_);
      for (int i = 0; i < m_; ++i) {
        rhs(i) = -c[i];
        for (int k = 0; k < m_; ++k) Cd(i, k) = C[i * nf_ + dep_[k]];
      }
      const auto lu = Cd.partialPivLu();
      det = lu.determinant();
      if (!(std::abs(det) > 0)) return false;
      const auto dx = lu.solve(rhs).eval();
      double step = 0, size = 1;
      for (int k = 0; k < m_; ++k) {
        qq[dep_[k]] += dx(k);
        step = std::max(step, std::abs(dx(k)));
        size = std::max(size, std::abs(qq[dep_[k]]));
      }
      if (!std::isfinite(step)) return false;
      if (step <= 1e-14 * size) {
        forward<double>(qq, nullptr, nullptr, 0, B.data());
        loop_difference<double>(qq, nullptr, nullptr, 0, B.data(), c.data());
        double worst = 0;
        for (int i = 0; i < m_; ++i) worst = std::max(worst, std::abs(c[i]));
        return worst <= 1e-11 && (det_sign0_ == 0 || (det < 0 ? -1 : 1) == det_sign0_);
      }
    }
    return false;
  };
  // The last few closures, per thread, by the model and the bit pattern of q's independent
  // entries: every directional pass of a Jacobian (and every Taylor order) closes the loops at
  // the same values. A hit returns exactly what the computation gives (it always starts from
  // the initial assembly), so results never depend on the memo.
  struct Memo {
    std::uint64_t model = 0;
    std::array<double, kMaxCoordinates> q;
    std::array<double, kMaxLoopRows * kMaxLoopRows> W;  // C_d⁻¹ at the solution
  };
  thread_local std::array<Memo, 8> memo;
  thread_local unsigned next = 0;
  for (const Memo& e : memo) {
    if (e.model != id_) continue;
    bool same = true;
    for (int i : indep_)
      same = same && std::bit_cast<std::uint64_t>(e.q[i]) == std::bit_cast<std::uint64_t>(q[i]);
    if (!same) continue;
    for (int d : dep_) q[d] = e.q[d];
    if (W)
      for (int i = 0; i < m_ * m_; ++i) W[i] = e.W[i];
    return;
  }
  auto remember = [&] {
    Memo& e = memo[next++ & 7u];
    e.model = id_;
    for (int i = 0; i < nf_; ++i) e.q[i] = q[i];
    forward<double>(q, nullptr, nullptr, 0, B.data());
    jacobian_rows(q, B.data(), C.data());
    Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor, kMaxLoopRows,
                  kMaxLoopRows>
        Cd(m_, m_);
    for (int i = 0; i < m_; ++i)
      for (int k = 0; k < m_; ++k) Cd(i, k) = C[i * nf_ + dep_[k]];
    const auto Wd = Cd.inverse().eval();
    for (int i = 0; i < m_; ++i)
      for (int k = 0; k < m_; ++k) e.W[i * m_ + k] = Wd(i, k);
    if (W)
      for (int i = 0; i < m_ * m_; ++i) W[i] = e.W[i];
  };
  std::array<double, kMaxCoordinates> t;
  for (int i = 0; i < nf_; ++i) t[i] = q[i];
  for (int d : dep_) t[d] = qf0_(d);
  if (newton(t.data(), 40)) {
    for (int d : dep_) q[d] = t[d];
    remember();
    return;
  }
  // Continuation from the assembled initial configuration along the straight line in z.
  for (int steps : {16, 128}) {
    for (int i = 0; i < nf_; ++i) t[i] = qf0_(i);
    bool ok = true;
    for (int s = 1; s <= steps && ok; ++s) {
      const double f = static_cast<double>(s) / steps;
      for (int i : indep_) t[i] = qf0_(i) + f * (q[i] - qf0_(i));
      ok = newton(t.data(), 40);
    }
    if (ok) {
      for (int d : dep_) q[d] = t[d];
      remember();
      return;
    }
  }
  for (int d : dep_) q[d] = NAN;
}

template <class T>
struct IsDual : std::false_type {};
template <class T>
struct IsDual<Dual<T>> : std::true_type {};

template <class S>
void PlanarMultibody::close_loops(S* q) const {
  if (m_ == 0) return;
  if constexpr (std::is_same_v<S, double>) {
    close_loops_double(q);
  } else if constexpr (IsDual<S>::value) {
    // The value part closed on its own (a cheaper scalar), then the derivative part, which is
    // linear: C(q) q' = 0, i.e. q'_d = −G q'_i with G = C_d⁻¹ C_i at the closed value (in its
    // scalar). The directional passes of a Jacobian share the value part: the last closures and
    // their G are kept per thread (by the model and the value's bits; a hit is what the
    // computation gives, so results never depend on it).
    using T = decltype(S{}.v);
    const int ni = static_cast<int>(indep_.size());
    struct ValueMemo {
      std::uint64_t model = 0;
      std::array<T, kMaxCoordinates> key, closed;
      std::array<T, kMaxLoopRows * kMaxCoordinates> G;  // m × ni, row-major
      bool finite = false;
    };
    // Two entries: a model with deflection-scaled sensors closes its loops at two values per pass.
    thread_local std::array<ValueMemo, 2> memos;
    thread_local unsigned next = 0;
    ValueMemo* memo = nullptr;
    for (ValueMemo& e : memos) {
      bool hit = e.model == id_;
      for (int k = 0; k < ni && hit; ++k)
        hit = std::memcmp(&e.key[k], &q[indep_[k]].v, sizeof(T)) == 0;
      if (hit) memo = &e;
    }
    if (!memo) {
      memo = &memos[next++ & 1u];
      memo->model = 0;
      ScratchArray<T, kMaxCoordinates> qv(nf_);
      for (int i = 0; i < nf_; ++i) qv[i] = q[i].v;
      close_loops<T>(qv.data());
      for (int i = 0; i < nf_; ++i) memo->closed[i] = qv[i];
      memo->finite = std::isfinite(value_of(qv[dep_[0]]));
      if (memo->finite) {
        ScratchArray<Frame<T>, kMaxBodies> B(static_cast<int>(p_.bodies.size()));
        forward<T>(qv.data(), nullptr, nullptr, 0, B.data());
        ScratchArray<T, kMaxLoopRows * kMaxCoordinates> C(m_ * nf_);
        jacobian_rows<T>(qv.data(), B.data(), C.data());
        // G = C_d⁻¹ C_i, by C_d⁻¹ (m solves of the small system) times C_i.
        ScratchArray<T, kMaxLoopRows * kMaxLoopRows> Cd(m_ * m_), W(m_ * m_);
        ScratchArray<T, kMaxLoopRows> col(m_);
        for (int c = 0; c < m_; ++c) {
          for (int i = 0; i < m_; ++i) {
            col[i] = i == c ? T(1.0) : T(0.0);
            for (int k = 0; k < m_; ++k) Cd[i * m_ + k] = C[i * nf_ + dep_[k]];
          }
          small_solve(m_, Cd.data(), col.data());
          for (int k = 0; k < m_; ++k) W[k * m_ + c] = col[k];
        }
        for (int k = 0; k < m_; ++k)
          for (int c = 0; c < ni; ++c) {
            T g = 0.0;
            for (int i = 0; i < m_; ++i) g += W[k * m_ + i] * C[i * nf_ + indep_[c]];
            memo->G[k * ni + c] = g;
          }
      }
      for (int k = 0; k < ni; ++k) memo->key[k] = q[indep_[k]].v;
      memo->model = id_;
    }
    for (int d : dep_) q[d].v = memo->closed[d];
    if (!memo->finite) {
      for (int d : dep_) q[d].d = T(std::nan(""));
      return;
    }
    for (int k = 0; k < m_; ++k) {
      T r = 0.0;
      for (int c = 0; c < ni; ++c) r -= memo->G[k * ni + c] * q[indep_[c]].d;
      q[dep_[k]].d = r;
    }
  } else {
    std::array<double, kMaxCoordinates> qv;
    std::array<double, kMaxLoopRows * kMaxLoopRows> W;
    for (int i = 0; i < nf_; ++i) qv[i] = value_of(q[i]);
    close_loops_double(qv.data(), W.data());
    for (int d : dep_) q[d] = qv[d];
    if (!std::isfinite(qv[dep_[0]])) return;
    ScratchArray<Frame<S>, kMaxBodies> B(static_cast<int>(p_.bodies.size()));
    ScratchArray<S, kMaxLoopRows> c(m_);
    for (int it = 0; it < AdOrder<S>::value; ++it) {
      forward<S>(q, nullptr, nullptr, 0, B.data());
      loop_difference<S>(q, nullptr, nullptr, 0, B.data(), c.data());
      for (int k = 0; k < m_; ++k) {
        S dx = 0.0;
        for (int i = 0; i < m_; ++i) dx += W[k * m_ + i] * c[i];
        q[dep_[k]] -= dx;
      }
    }
  }
}

template <class S>
void PlanarMultibody::full_from_reduced(const S* z, const S* zd, const S* zdd, S* q, S* v, S* a,
                                        Frame<S>* B, S* C, int level) const {
  for (size_t i = 0; i < indep_.size(); ++i) {
    q[indep_[i]] = z[i];
    v[indep_[i]] = zd[i];
    a[indep_[i]] = zdd[i];
  }
  if (m_ == 0) {
    forward(q, v, a, level, B);
    return;
  }
  close_loops(q);
  for (int d : dep_) v[d] = a[d] = 0.0;
  forward<S>(q, nullptr, nullptr, 0, B);
  if (level == 0) return;
  jacobian_rows(q, B, C);
  ScratchArray<S, kMaxLoopRows * kMaxLoopRows> A(m_ * m_);
  ScratchArray<S, kMaxLoopRows> rhs(m_);
  auto solve_dependent = [&](S* x) {  // x[dep] = −C_d⁻¹ rhs
    for (int i = 0; i < m_; ++i)
      for (int k = 0; k < m_; ++k) A[i * m_ + k] = C[i * nf_ + dep_[k]];
    small_solve(m_, A.data(), rhs.data());
    for (int k = 0; k < m_; ++k) x[dep_[k]] = -rhs[k];
  };
  for (int i = 0; i < m_; ++i) {
    S s = 0.0;
    for (int j = 0; j < nf_; ++j) s += C[i * nf_ + j] * v[j];
    rhs[i] = s;
  }
  solve_dependent(v);
  if (level == 1) {
    forward(q, v, a, 1, B);
    return;
  }
  forward(q, v, a, 2, B);  // accelerations with a_d = 0: c̈ = C_z z̈ + Ċ v
  loop_difference(q, v, a, 2, B, rhs.data());
  solve_dependent(a);
  forward(q, v, a, 2, B);
}

// --- equations of motion ------------------------------------------------------------------

template <class S>
void PlanarMultibody::full_residual_t(const S* q, const S* v, const S* a, const S* u,
                                      const Frame<S>* B, S* r) const {
  const int nb = static_cast<int>(p_.bodies.size());
  const double g = p_.gravity;
  for (int i = 0; i < nf_; ++i) r[i] = 0.0;
  ScratchArray<S, 3 * kMaxBodies> acc(3 * nb);
  for (int b = 0; b < nb; ++b) {
    const MbBody& body = p_.bodies[b];
    const Frame<S>& F = B[b];
    if (!body.beam) {
      const S Rcx = F.c * body.cx - F.s * body.cy, Rcy = F.s * body.cx + F.c * body.cy;
      const S om2 = F.om * F.om;
      const S Gx = body.mass * (F.ax - F.al * Rcy - om2 * Rcx);
      const S Gy = body.mass * (F.ay + F.al * Rcx - om2 * Rcy + g);
      acc[3 * b] = Gx;
      acc[3 * b + 1] = Gy;
      acc[3 * b + 2] = body.inertia * F.al + Rcx * Gy - Rcy * Gx;
      continue;
    }
    const Beam& Bm = beams_[b];
    const int e = eta_[b], k = body.modes;
    const S ayg = F.ay + g;
    const S atx = F.c * F.ax + F.s * ayg, aty = F.c * ayg - F.s * F.ax;  // Rᵀ(p̈ − g), local
    S Ae = 0.0, Aed = 0.0, Aedd = 0.0, Bedd = 0.0;
    for (int i = 0; i < k; ++i) {
      Ae += Bm.a(i) * q[e + i];
      Aed += Bm.a(i) * v[e + i];
      Aedd += Bm.a(i) * a[e + i];
      Bedd += Bm.b(i) * a[e + i];
    }
    const S om2 = F.om * F.om;
    const S Flx = Bm.m * atx - F.al * Ae - om2 * Bm.c1 - 2.0 * F.om * Aed;
    const S Fly = Bm.m * aty + F.al * Bm.c1 - om2 * Ae + Aedd;
    acc[3 * b] = F.c * Flx - F.s * Fly;
    acc[3 * b + 1] = F.s * Flx + F.c * Fly;
    acc[3 * b + 2] = Bm.c1 * aty - Ae * atx + Bm.J0 * F.al + Bedd;
    for (int i = 0; i < k; ++i) {
      S s = Bm.a(i) * aty + Bm.b(i) * F.al;
      for (int j = 0; j < k; ++j)
        s += Bm.M(i, j) * a[e + j] + Bm.K(i, j) * q[e + j] + Bm.D(i, j) * v[e + j];
      r[e + i] = s;
    }
  }
  reverse(q, B, acc.data(), r);
  for (size_t j = 0; j < p_.joints.size(); ++j)
    if (p_.joints[j].damping > 0) r[jq_[j]] += p_.joints[j].damping * v[jq_[j]];
  for (size_t i = 0; i < input_joint_.size(); ++i) r[input_joint_[i]] -= u[i];
}

template <class S>
void PlanarMultibody::residual_t(double, const S* z, const S* zd, const S* zdd, const S* u,
                                 S* r) const {
  with_scratch<S>(4 * nf_ + m_ * nf_, [&](S* w) {
    S *q = w, *v = w + nf_, *a = w + 2 * nf_, *rf = w + 3 * nf_, *C = w + 4 * nf_;
    ScratchArray<Frame<S>, kMaxBodies> B(static_cast<int>(p_.bodies.size()));
    full_from_reduced(z, zd, zdd, q, v, a, B.data(), C);
    full_residual_t(q, v, a, u, B.data(), rf);
    if (m_ > 0) {  // λ = −C_d⁻ᵀ r_d; r_f + Cᵀλ
      ScratchArray<S, kMaxLoopRows * kMaxLoopRows> A(m_ * m_);
      ScratchArray<S, kMaxLoopRows> lam(m_);
      for (int i = 0; i < m_; ++i) {
        lam[i] = -rf[dep_[i]];
        for (int k = 0; k < m_; ++k) A[i * m_ + k] = C[k * nf_ + dep_[i]];
      }
      small_solve(m_, A.data(), lam.data());
      for (int k = 0; k < m_; ++k)
        for (int j = 0; j < nf_; ++j) rf[j] += C[k * nf_ + j] * lam[k];
    }
    for (size_t i = 0; i < indep_.size(); ++i) r[i] = rf[indep_[i]];
  });
}

namespace {
template <class S>
S pick(MbSensor kind, const PlanarMultibody::Frame<S>& P) {
  switch (kind) {
    case MbSensor::point_x:
      return P.px;
    case MbSensor::point_y:
      return P.py;
    case MbSensor::point_vx:
      return P.vx;
    case MbSensor::point_vy:
      return P.vy;
    case MbSensor::point_ax:
      return P.ax;
    case MbSensor::point_ay:
      return P.ay;
    default:
      return P.phi;
  }
}
}  // namespace

template <class S>
void PlanarMultibody::outputs_t(const S* z, const S* zd, const S* zdd, S* y) const {
  with_scratch<S>(9 * nf_ + 2 * m_ * nf_, [&](S* w) {  // q v a C | z ż z̈, q v a, C scaled
    S *q = w, *v = w + nf_, *a = w + 2 * nf_, *C = w + 3 * nf_;
    ScratchArray<Frame<S>, kMaxBodies> B(static_cast<int>(p_.bodies.size()));
    full_from_reduced(z, zd, zdd, q, v, a, B.data(), C, output_level_);
    // The mechanism with its deflections scaled (seed 001's λ-output): one state per scale.
    S *zs = C + m_ * nf_, *qs = zs + 3 * nf_, *Cs = qs + 3 * nf_;
    ScratchArray<Frame<S>, kMaxBodies> Bs(static_cast<int>(p_.bodies.size()));
    double scaled = 1.0;
    for (size_t i = 0; i < sensors_.size(); ++i) {
      const Sensor& s = sensors_[i];
      const MbSensor kind = kinds_[i];
      if (kind == MbSensor::joint_position || kind == MbSensor::joint_velocity ||
          kind == MbSensor::joint_acceleration) {
        const int c = jq_[s.index];
        y[i] = kind == MbSensor::joint_position   ? q[c]
               : kind == MbSensor::joint_velocity ? v[c]
                                                  : a[c];
        continue;
      }
      const Geom& g = sensor_at_[i];
      if (kind == MbSensor::strain || kind == MbSensor::deflection) {
        const S w2 = dot(kind == MbSensor::strain ? g.k : g.w, q + eta_[g.body]);
        y[i] = kind == MbSensor::strain ? S(0.5 * p_.bodies[g.body].h * w2) : w2;
        continue;
      }
      const double scale = p_.deflection_scale.empty() ? 1.0 : p_.deflection_scale[i];
      if (scale == 1.0) {
        y[i] = pick(kind, point_at(g, B.data(), q, v, a, static_cast<int>(s.level)));
        continue;
      }
      if (scale != scaled) {
        const int nz = nq();
        for (int k = 0; k < nz; ++k) {
          const double f = z_is_eta_[k] ? scale : 1.0;
          zs[k] = f * z[k];
          zs[nz + k] = f * zd[k];
          zs[2 * nz + k] = f * zdd[k];
        }
        full_from_reduced(zs, zs + nz, zs + 2 * nz, qs, qs + nf_, qs + 2 * nf_, Bs.data(), Cs,
                          output_level_);
        scaled = scale;
      }
      y[i] =
          pick(kind, point_at(g, Bs.data(), qs, qs + nf_, qs + 2 * nf_, static_cast<int>(s.level)));
    }
  });
}

// --- double-valued conveniences -----------------------------------------------------------

void PlanarMultibody::full_state(const Vec& z, const Vec& zd, const Vec& zdd, Vec& q, Vec& v,
                                 Vec& a) const {
  check_sizes("PlanarMultibody::full_state", {{&z, nq()}, {&zd, nq()}, {&zdd, nq()}}, "z, zd, zdd");
  q.resize(nf_);
  v.resize(nf_);
  a.resize(nf_);
  std::vector<double> C(static_cast<size_t>(m_ * nf_ + 1));
  std::array<Frame<double>, kMaxBodies> B;
  full_from_reduced(z.data(), zd.data(), zdd.data(), q.data(), v.data(), a.data(), B.data(),
                    C.data());
}

std::array<double, 2> PlanarMultibody::constraint_violation(const Vec& z, const Vec& zd) const {
  if (m_ == 0) return {0, 0};
  Vec q, v, a;
  full_state(z, zd, Vec::Zero(nq()), q, v, a);
  if (!q.allFinite() || !v.allFinite()) return {INFINITY, INFINITY};
  return {constraints(q).cwiseAbs().maxCoeff(), (constraint_jacobian(q) * v).cwiseAbs().maxCoeff()};
}

Vec PlanarMultibody::constraints(const Vec& q) const {
  if (q.size() != nf_) throw std::invalid_argument("PlanarMultibody::constraints: size of q");
  std::array<Frame<double>, kMaxBodies> B;
  forward<double>(q.data(), nullptr, nullptr, 0, B.data());
  Vec c(m_);
  loop_difference<double>(q.data(), nullptr, nullptr, 0, B.data(), c.data());
  return c;
}

Vec PlanarMultibody::constraint_acceleration(const Vec& q, const Vec& v, const Vec& a) const {
  check_sizes("PlanarMultibody::constraint_acceleration", {{&q, nf_}, {&v, nf_}, {&a, nf_}},
              "q, v, a");
  std::array<Frame<double>, kMaxBodies> B;
  forward(q.data(), v.data(), a.data(), 2, B.data());
  Vec c(m_);
  loop_difference(q.data(), v.data(), a.data(), 2, B.data(), c.data());
  return c;
}

Mat PlanarMultibody::constraint_jacobian(const Vec& q) const {
  if (q.size() != nf_)
    throw std::invalid_argument("PlanarMultibody::constraint_jacobian: size of q");
  std::array<Frame<double>, kMaxBodies> B;
  forward<double>(q.data(), nullptr, nullptr, 0, B.data());
  std::vector<double> C(static_cast<size_t>(m_ * nf_ + 1));
  jacobian_rows(q.data(), B.data(), C.data());
  Mat J(m_, nf_);
  for (int i = 0; i < m_; ++i)
    for (int j = 0; j < nf_; ++j) J(i, j) = C[static_cast<size_t>(i * nf_ + j)];
  return J;
}

Vec PlanarMultibody::full_residual(double, const Vec& q, const Vec& v, const Vec& a,
                                   const Vec& u) const {
  check_sizes("PlanarMultibody::full_residual", {{&q, nf_}, {&v, nf_}, {&a, nf_}, {&u, nu()}},
              "q, v, a, u");
  std::array<Frame<double>, kMaxBodies> B;
  forward(q.data(), v.data(), a.data(), 2, B.data());
  Vec r(nf_);
  full_residual_t(q.data(), v.data(), a.data(), u.data(), B.data(), r.data());
  return r;
}

Vec PlanarMultibody::multipliers(double t, const Vec& z, const Vec& zd, const Vec& zdd,
                                 const Vec& u) const {
  Vec q, v, a;
  full_state(z, zd, zdd, q, v, a);
  const Vec r = full_residual(t, q, v, a, u);
  const Mat C = constraint_jacobian(q);
  Mat Cd(m_, m_);
  Vec rd(m_);
  for (int k = 0; k < m_; ++k) {
    Cd.col(k) = C.col(dep_[k]);
    rd(k) = r(dep_[k]);
  }
  return Cd.transpose().partialPivLu().solve(-rd);
}

Mat PlanarMultibody::mass_matrix(const Vec& z) const {
  const int n = nq(), nb = static_cast<int>(p_.bodies.size());
  check_sizes("PlanarMultibody::mass_matrix", {{&z, n}}, "z");
  // The closed configuration and its body frames (positions only: v = a = 0), and C there.
  std::array<double, kMaxCoordinates> q, v, a, zero{}, uf{};
  ScratchArray<Frame<double>, kMaxBodies> B(nb);
  full_from_reduced<double>(z.data(), zero.data(), zero.data(), q.data(), v.data(), a.data(),
                            B.data(), nullptr, 0);
  Mat R = Mat::Zero(nf_, n);  // ∂q_f/∂z
  for (int i = 0; i < n; ++i) R(indep_[i], i) = 1;
  if (m_ > 0) {
    std::array<double, kMaxLoopRows * kMaxCoordinates> C;  // m × n_f, row-major
    jacobian_rows(q.data(), B.data(), C.data());
    Mat Cd(m_, m_), Cz(m_, n);
    for (int k = 0; k < m_; ++k) {
      for (int j = 0; j < m_; ++j) Cd(k, j) = C[k * nf_ + dep_[j]];
      for (int i = 0; i < n; ++i) Cz(k, i) = C[k * nf_ + indep_[i]];
    }
    const Mat X = -Cd.partialPivLu().solve(Cz);
    for (int k = 0; k < m_; ++k) R.row(dep_[k]) = X.row(k);
  }
  // M_f R column by column: the full residual at rest is affine in a, so each column is the
  // residual at a = R e_i less the one at a = 0 (the same frames' positions every time).
  Vec r0(nf_), ri(nf_);
  forward<double>(q.data(), zero.data(), zero.data(), 2, B.data());
  full_residual_t<double>(q.data(), zero.data(), zero.data(), uf.data(), B.data(), r0.data());
  Mat MR(nf_, n);
  for (int i = 0; i < n; ++i) {
    const double* ai = R.col(i).data();
    forward<double>(q.data(), zero.data(), ai, 2, B.data());
    full_residual_t<double>(q.data(), zero.data(), ai, uf.data(), B.data(), ri.data());
    MR.col(i) = ri - r0;
  }
  Mat M = R.transpose() * MR;
  return 0.5 * (M + M.transpose());
}

double PlanarMultibody::kinetic_energy(const Vec& z, const Vec& zd) const {
  Vec q, v, a;
  full_state(z, zd, Vec::Zero(nq()), q, v, a);
  std::array<Frame<double>, kMaxBodies> B;
  forward(q.data(), v.data(), a.data(), 1, B.data());
  double T = 0;
  for (size_t b = 0; b < p_.bodies.size(); ++b) {
    const MbBody& body = p_.bodies[b];
    const Frame<double>& F = B[b];
    if (!body.beam) {
      const double Rcx = F.c * body.cx - F.s * body.cy, Rcy = F.s * body.cx + F.c * body.cy;
      const double vx = F.vx - F.om * Rcy, vy = F.vy + F.om * Rcx;
      T += 0.5 * body.mass * (vx * vx + vy * vy) + 0.5 * body.inertia * F.om * F.om;
      continue;
    }
    const Beam& Bm = beams_[b];
    const int e = eta_[b], k = body.modes;
    const Eigen::Map<const Vec> eta(q.data() + e, k), etad(v.data() + e, k);
    const double vlx = F.c * F.vx + F.s * F.vy, vly = F.c * F.vy - F.s * F.vx;
    const double Ae = Bm.a.dot(eta), Aed = Bm.a.dot(etad);
    T += 0.5 * Bm.m * (F.vx * F.vx + F.vy * F.vy) + vlx * (-F.om * Ae) +
         vly * (F.om * Bm.c1 + Aed) + 0.5 * Bm.J0 * F.om * F.om + F.om * Bm.b.dot(etad) +
         0.5 * etad.dot(Bm.M * etad);
  }
  return T;
}

double PlanarMultibody::potential_energy(const Vec& z) const {
  Vec q, v, a;
  const Vec zero = Vec::Zero(nq());
  full_state(z, zero, zero, q, v, a);
  std::array<Frame<double>, kMaxBodies> B;
  forward<double>(q.data(), nullptr, nullptr, 0, B.data());
  double V = elastic_energy(z);
  for (size_t b = 0; b < p_.bodies.size(); ++b) {
    const MbBody& body = p_.bodies[b];
    const Frame<double>& F = B[b];
    if (!body.beam) {
      V += p_.gravity * body.mass * (F.py + F.s * body.cx + F.c * body.cy);
      continue;
    }
    const Beam& Bm = beams_[b];
    const double Ae = Bm.a.dot(Eigen::Map<const Vec>(q.data() + eta_[b], body.modes));
    V += p_.gravity * (Bm.m * F.py + F.s * Bm.c1 + F.c * Ae);
  }
  return V;
}

double PlanarMultibody::elastic_energy(const Vec& z) const {
  double V = 0;
  for (size_t b = 0; b < p_.bodies.size(); ++b) {
    if (!p_.bodies[b].beam) continue;
    const int e = z_of_full_[eta_[b]];  // η are never dependent
    const Eigen::Map<const Vec> eta(z.data() + e, p_.bodies[b].modes);
    V += 0.5 * eta.dot(beams_[b].K * eta);
  }
  return V;
}

Mat PlanarMultibody::rigid_embedding() const {
  std::vector<int> cols;
  for (size_t i = 0; i < indep_.size(); ++i)
    if (!z_is_eta_[i]) cols.push_back(static_cast<int>(i));
  Mat T = Mat::Zero(nq(), static_cast<Eigen::Index>(cols.size()));
  for (size_t k = 0; k < cols.size(); ++k) T(cols[k], static_cast<Eigen::Index>(k)) = 1;
  return T;
}

#define FLEXINV_MODEL_CLASS PlanarMultibody
#include "problems/model_instantiate.inc"

}  // namespace flexinv

#include "problems/spatial_arm.hpp"

#include <array>
#include <stdexcept>
#include <type_traits>

#include "problems/effects.hpp"
#include "problems/errors.hpp"

namespace flexinv {

// The vector algebra of the sweeps (a named namespace: SpatialArm::Kin, a class member, holds
// these types, which an anonymous namespace would give internal linkage).
namespace spatial_detail {

// Joints of one chain the stack buffers hold (the 7-joint arms of labs with room to spare).
constexpr int kMaxSpatialJoints = 16;

template <class S>
struct V3 {
  S x, y, z;
};
template <class S>
FLEXINV_AD_INLINE V3<S> operator+(const V3<S>& a, const V3<S>& b) {
  return {a.x + b.x, a.y + b.y, a.z + b.z};
}
template <class S>
FLEXINV_AD_INLINE V3<S> operator-(const V3<S>& a, const V3<S>& b) {
  return {a.x - b.x, a.y - b.y, a.z - b.z};
}
template <class S, class T>
FLEXINV_AD_INLINE V3<S> scaled(const V3<S>& a, const T& s) {
  return {a.x * s, a.y * s, a.z * s};
}
template <class S>
FLEXINV_AD_INLINE V3<S> cross(const V3<S>& a, const V3<S>& b) {
  return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
}
template <class S>
FLEXINV_AD_INLINE S dot3(const V3<S>& a, const V3<S>& b) {
  return a.x * b.x + a.y * b.y + a.z * b.z;
}
// Row-major 3 × 3.
template <class S>
struct M3 {
  std::array<S, 9> m;
  const S& operator()(int i, int j) const { return m[3 * i + j]; }
  S& operator()(int i, int j) { return m[3 * i + j]; }
};
template <class S>
FLEXINV_AD_INLINE V3<S> mul(const M3<S>& R, const V3<S>& a) {
  return {R(0, 0) * a.x + R(0, 1) * a.y + R(0, 2) * a.z,
          R(1, 0) * a.x + R(1, 1) * a.y + R(1, 2) * a.z,
          R(2, 0) * a.x + R(2, 1) * a.y + R(2, 2) * a.z};
}
template <class S>
FLEXINV_AD_INLINE V3<S> mul(const M3<S>& R, const Eigen::Vector3d& a) {
  return {R(0, 0) * a.x() + R(0, 1) * a.y() + R(0, 2) * a.z(),
          R(1, 0) * a.x() + R(1, 1) * a.y() + R(1, 2) * a.z(),
          R(2, 0) * a.x() + R(2, 1) * a.y() + R(2, 2) * a.z()};
}
template <class S>
M3<S> mul(const M3<S>& A, const Eigen::Matrix3d& B) {
  M3<S> C;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) C(i, j) = A(i, 0) * B(0, j) + A(i, 1) * B(1, j) + A(i, 2) * B(2, j);
  return C;
}
template <class S>
M3<S> mul(const M3<S>& A, const M3<S>& B) {
  M3<S> C;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) C(i, j) = A(i, 0) * B(0, j) + A(i, 1) * B(1, j) + A(i, 2) * B(2, j);
  return C;
}
// R (body axes) I Rᵀ applied to w: R (I (Rᵀ w)).
template <class S>
FLEXINV_AD_INLINE V3<S> inertia_times(const M3<S>& R, const Eigen::Matrix3d& I, const V3<S>& w) {
  const V3<S> b = {R(0, 0) * w.x + R(1, 0) * w.y + R(2, 0) * w.z,
                   R(0, 1) * w.x + R(1, 1) * w.y + R(2, 1) * w.z,
                   R(0, 2) * w.x + R(1, 2) * w.y + R(2, 2) * w.z};
  const V3<S> Ib = {I(0, 0) * b.x + I(0, 1) * b.y + I(0, 2) * b.z,
                    I(1, 0) * b.x + I(1, 1) * b.y + I(1, 2) * b.z,
                    I(2, 0) * b.x + I(2, 1) * b.y + I(2, 2) * b.z};
  return mul(R, Ib);
}
// Rotation by angle θ about the unit axis a (Rodrigues).
template <class S>
M3<S> rotation(const Eigen::Vector3d& a, const S& theta) {
  S s, c;
  sincos(theta, s, c);
  const S k = S(1.0) - c;
  M3<S> R;
  R(0, 0) = c + k * (a.x() * a.x());
  R(0, 1) = k * (a.x() * a.y()) - s * a.z();
  R(0, 2) = k * (a.x() * a.z()) + s * a.y();
  R(1, 0) = k * (a.y() * a.x()) + s * a.z();
  R(1, 1) = c + k * (a.y() * a.y());
  R(1, 2) = k * (a.y() * a.z()) - s * a.x();
  R(2, 0) = k * (a.z() * a.x()) - s * a.y();
  R(2, 1) = k * (a.z() * a.y()) + s * a.x();
  R(2, 2) = c + k * (a.z() * a.z());
  return R;
}
// A · Rot(a, θ): about ±z (URDF's usual joint axis) by its two columns, else the full product.
template <class S>
M3<S> rotated(const M3<S>& A, const Eigen::Vector3d& a, const S& theta) {
  if (a.x() != 0 || a.y() != 0) return mul(A, rotation(a, theta));
  S s, c;
  sincos(theta, s, c);
  if (a.z() < 0) s = -s;
  M3<S> R;
  for (int i = 0; i < 3; ++i) {
    R(i, 0) = A(i, 0) * c + A(i, 1) * s;
    R(i, 1) = A(i, 1) * c - A(i, 0) * s;
    R(i, 2) = A(i, 2);
  }
  return R;
}
template <class S>
FLEXINV_AD_INLINE V3<S> zero3() {
  return {S(0.0), S(0.0), S(0.0)};
}

/// kMaxSpatialJoints + 1 slots of T, not initialised: kinematics() writes every entry it fills (the
/// base and the arm's bodies, to the level asked) before anything reads it, so an arm of three
/// joints does not zero sixteen bodies' AD scalars on every call. T is trivially copyable (an
/// implicit-lifetime type: the storage holds one as soon as it is written).
template <class T>
struct Slots {
  static_assert(std::is_trivially_copyable_v<T> && std::is_trivially_destructible_v<T>);
  Slots() {}  // NOLINT: leaves the slots uninitialised on purpose
  T& operator[](size_t i) { return data[i]; }
  const T& operator[](size_t i) const { return data[i]; }
  union {
    T data[kMaxSpatialJoints + 1];
  };
};

}  // namespace spatial_detail

using namespace spatial_detail;

template <class S>
struct SpatialArm::Kin {
  // Per body, world frame: orientation, origin, angular velocity and acceleration, the origin's
  // velocity and acceleration (the base accelerating upwards by g: gravity), and the joint axes.
  Slots<M3<S>> R;
  Slots<V3<S>> p, w, al, v, acc, e;
};

SpatialArm::SpatialArm(SpatialArmParams p) : p_(std::move(p)) {
  name_ = p_.name;
  type_ = "spatial_arm";
  const int n = joints();
  if (n < 1) throw std::invalid_argument("SpatialArm: at least one joint");
  if (n > kMaxSpatialJoints)
    throw InputError("model " + name_ + ": " + std::to_string(n) + " moving joints; at most " +
                     std::to_string(kMaxSpatialJoints) + " are supported (lock some)");
  if (static_cast<int>(p_.bodies.size()) != n + 1)
    throw std::invalid_argument("SpatialArm: one body per joint plus the base");
  if (static_cast<int>(p_.inputs.size()) != n)
    throw std::invalid_argument("SpatialArm: one input per joint");
  for (int i = 0; i < n; ++i) {
    const SpatialJoint& J = p_.joints[static_cast<size_t>(i)];
    const std::string unit = J.type == SpatialJoint::Type::revolute ? "rad" : "m";
    idx_theta_.push_back(nq());
    coordinates_.push_back(J.name);
    coordinate_units_.push_back(unit);
    idx_motor_.push_back(J.elastic ? nq() : -1);
    if (J.elastic) {
      coordinates_.push_back(J.name + "_motor");
      coordinate_units_.push_back(unit);
    }
    input_units_.push_back(J.type == SpatialJoint::Type::revolute ? "N m" : "N");
  }
  if (nq() > kMaxCoordinates) throw InputError("model " + name_ + ": too many coordinates");
  inputs_ = p_.inputs;
  sensors_ = p_.sensors;
  q0_ = Vec::Zero(nq());
  v0_ = Vec::Zero(nq());
  for (int i = 0; i < n; ++i) {
    const SpatialJoint& J = p_.joints[static_cast<size_t>(i)];
    q0_[idx_theta_[i]] = J.initial;
    if (J.elastic) q0_[idx_motor_[i]] = J.gear_ratio * J.initial;
  }
  // With gravity, an elastic joint starts deflected by its share of the static load: the motor
  // angle that holds the initial link angle at rest (k δ = gravity torque).
  if (p_.gravity != 0) {
    const Vec z = Vec::Zero(nq()), u = Vec::Zero(nu());
    const Vec r = residual(0.0, q0_, z, z, u);
    for (int i = 0; i < n; ++i) {
      const SpatialJoint& J = p_.joints[static_cast<size_t>(i)];
      if (J.elastic) q0_[idx_motor_[i]] += J.gear_ratio * r[idx_theta_[i]] / J.stiffness;
    }
  }
}

template <class S>
void SpatialArm::kinematics(const S* q, const S* v, const S* a, int level, Kin<S>& k) const {
  const int n = joints();
  for (int i = 0; i < 9; ++i) k.R[0].m[static_cast<size_t>(i)] = S(i % 4 == 0 ? 1.0 : 0.0);
  k.p[0] = k.w[0] = k.al[0] = k.v[0] = zero3<S>();
  k.acc[0] = {S(0.0), S(0.0), S(p_.gravity)};
  for (int i = 0; i < n; ++i) {
    const SpatialJoint& J = p_.joints[static_cast<size_t>(i)];
    const int b = i + 1;
    const S& th = q[idx_theta_[i]];
    const M3<S> Rj = mul(k.R[i], J.R);
    const V3<S> e = mul(Rj, J.axis);
    k.e[static_cast<size_t>(i)] = e;
    V3<S> d = mul(k.R[i], J.p);
    const bool rev = J.type == SpatialJoint::Type::revolute;
    if (rev) {
      k.R[b] = rotated(Rj, J.axis, th);
    } else {
      k.R[b] = Rj;
      d = d + scaled(e, th);
    }
    k.p[b] = k.p[i] + d;
    if (level < 1) continue;
    const S& thd = v[idx_theta_[i]];
    const V3<S> wd = cross(k.w[i], d);
    k.v[b] = k.v[i] + wd;
    k.w[b] = k.w[i];
    if (rev)
      k.w[b] = k.w[b] + scaled(e, thd);
    else
      k.v[b] = k.v[b] + scaled(e, thd);
    if (level < 2) continue;
    const S& thdd = a[idx_theta_[i]];
    const V3<S> we = cross(k.w[i], scaled(e, thd));
    k.acc[b] = k.acc[i] + cross(k.al[i], d) + cross(k.w[i], wd);
    k.al[b] = k.al[i];
    if (rev) {
      k.al[b] = k.al[b] + scaled(e, thdd) + we;
    } else {
      k.acc[b] = k.acc[b] + scaled(we, 2.0) + scaled(e, thdd);
    }
  }
}

template <class S>
void SpatialArm::residual_t(double, const S* q, const S* v, const S* a, const S* u, S* r) const {
  const int n = joints();
  Kin<S> k;
  kinematics(q, v, a, 2, k);
  // Backward sweep: force f and moment n (about the joint's child origin) each joint transmits.
  V3<S> f = zero3<S>(), m = zero3<S>(), p_child = zero3<S>();
  for (int b = n; b >= 1; --b) {
    const SpatialBody& B = p_.bodies[static_cast<size_t>(b)];
    const V3<S> c = mul(k.R[b], B.com);
    const V3<S> ac = k.acc[b] + cross(k.al[b], c) + cross(k.w[b], cross(k.w[b], c));
    const V3<S> F = scaled(ac, B.mass);
    const V3<S> Iw = inertia_times(k.R[b], B.inertia, k.w[b]);
    const V3<S> Nb = inertia_times(k.R[b], B.inertia, k.al[b]) + cross(k.w[b], Iw);
    // m about p_b: own N + c × F + child's moment + (p_child − p_b) × f_child.
    m = m + Nb + cross(c, F) + (b < n ? cross(p_child - k.p[b], f) : zero3<S>());
    f = f + F;
    p_child = k.p[b];
    const int i = b - 1;
    const SpatialJoint& J = p_.joints[static_cast<size_t>(i)];
    const V3<S>& e = k.e[static_cast<size_t>(i)];
    const S tau = J.type == SpatialJoint::Type::revolute ? dot3(e, m) : dot3(e, f);
    const int it = idx_theta_[i];
    const double G = J.gear_ratio;
    if (!J.elastic) {
      r[it] =
          tau + (J.motor_inertia * G * G) * a[it] + (J.motor_viscous * G * G) * v[it] - G * u[i];
      continue;
    }
    const int im = idx_motor_[i];
    const S spring =
        J.stiffness * (q[im] * (1.0 / G) - q[it]) + J.damping * (v[im] * (1.0 / G) - v[it]);
    r[it] = tau - spring;
    r[im] = J.motor_inertia * a[im] + J.motor_viscous * v[im] + spring * (1.0 / G) - u[i];
  }
}

Mat SpatialArm::mass_matrix(const Vec& q) const {
  // The composite-rigid-body algorithm on the world kinematics (positions once): column j is
  // what every joint i <= j transmits when joint j alone accelerates at unit rate (v = 0), i.e.
  // the inertial force and moment of the bodies beyond j, C_j, moving as one rigid body — about
  // the axis through joint j's origin o_j (revolute) or along e_j (prismatic). In plain numbers,
  // exact like the AD one, and no large static terms (a stiff spring's k δ) to cancel.
  using E3 = Eigen::Vector3d;
  const int n = nq(), nj = joints();
  Mat M = Mat::Zero(n, n);
  {
    Kin<double> k;
    kinematics(q.data(), static_cast<const double*>(nullptr), static_cast<const double*>(nullptr),
               0, k);
    auto e3 = [](const V3<double>& v) { return E3(v.x, v.y, v.z); };
    // C_j's mass, first moment Σ m c and inertia about the world origin, from the tip down.
    std::array<double, kMaxSpatialJoints> mass{};
    std::array<E3, kMaxSpatialJoints> first;
    std::array<Eigen::Matrix3d, kMaxSpatialJoints> inertia;
    double mc = 0;
    E3 hc = E3::Zero();
    Eigen::Matrix3d Ic = Eigen::Matrix3d::Zero();
    for (int b = nj; b >= 1; --b) {
      const SpatialBody& B = p_.bodies[static_cast<size_t>(b)];
      Eigen::Matrix3d R;
      for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) R(r, c) = k.R[b](r, c);
      const E3 c = e3(k.p[b]) + R * B.com;
      mc += B.mass;
      hc += B.mass * c;
      Ic += R * B.inertia * R.transpose() +
            B.mass * (c.squaredNorm() * Eigen::Matrix3d::Identity() - c * c.transpose());
      mass[b - 1] = mc, first[b - 1] = hc, inertia[b - 1] = Ic;
    }
    for (int j = 0; j < nj; ++j) {
      const E3 e = e3(k.e[static_cast<size_t>(j)]), o = e3(k.p[j + 1]);
      const double m = mass[j];
      const E3 h = first[j] - m * o;  // first moment about o
      E3 f, mo;                       // force, moment about o
      if (p_.joints[static_cast<size_t>(j)].type == SpatialJoint::Type::revolute) {
        // Inertia about o: I_O − 2 (h_O·o) 1 + h_O oᵀ + o h_Oᵀ + m (|o|² 1 − o oᵀ).
        const E3& hO = first[j];
        const Eigen::Matrix3d Io =
            inertia[j] - 2 * hO.dot(o) * Eigen::Matrix3d::Identity() + hO * o.transpose() +
            o * hO.transpose() +
            m * (o.squaredNorm() * Eigen::Matrix3d::Identity() - o * o.transpose());
        f = e.cross(h);
        mo = Io * e;
      } else {
        f = m * e;
        mo = h.cross(e);
      }
      for (int i = 0; i <= j; ++i) {
        const E3 ei = e3(k.e[static_cast<size_t>(i)]), oi = e3(k.p[i + 1]);
        const double Mij = p_.joints[static_cast<size_t>(i)].type == SpatialJoint::Type::revolute
                               ? ei.dot(mo + (o - oi).cross(f))
                               : ei.dot(f);
        M(idx_theta_[i], idx_theta_[j]) = M(idx_theta_[j], idx_theta_[i]) = Mij;
      }
    }
  }
  for (int i = 0; i < nj; ++i) {  // the rotors (Spong: their kinetic energy alone)
    const SpatialJoint& J = p_.joints[static_cast<size_t>(i)];
    if (J.elastic)
      M(idx_motor_[i], idx_motor_[i]) = J.motor_inertia;
    else
      M(idx_theta_[i], idx_theta_[i]) += J.motor_inertia * J.gear_ratio * J.gear_ratio;
  }
  return M;
}

template <class S>
void SpatialArm::outputs_t(const S* q, const S* v, const S* a, S* y) const {
  int level = 0;
  for (const Sensor& s : sensors_) level = std::max(level, static_cast<int>(s.level));
  Kin<S> k;
  kinematics(q, v, a, level, k);
  k.acc[0] = zero3<S>();  // sensors measure the motion, not the gravity trick: redo below
  if (level >= 2) {
    // The origins' accelerations without the base's upward g (it adds g to every origin).
    for (int b = 1; b <= joints(); ++b) k.acc[b].z = k.acc[b].z - p_.gravity;
  }
  for (size_t s = 0; s < sensors_.size(); ++s) {
    const Sensor& S_ = sensors_[s];
    const SpatialSensor kind = p_.kinds[s];
    if (kind <= SpatialSensor::spring_torque) {
      const SpatialJoint& J = p_.joints[static_cast<size_t>(S_.index)];
      const int it = idx_theta_[S_.index], im = idx_motor_[S_.index];
      switch (kind) {
        case SpatialSensor::joint_angle:
          y[s] = q[it];
          break;
        case SpatialSensor::joint_velocity:
          y[s] = v[it];
          break;
        case SpatialSensor::motor_angle:
          y[s] = q[im];
          break;
        case SpatialSensor::motor_velocity:
          y[s] = v[im];
          break;
        default:
          y[s] = J.stiffness * (q[im] * (1.0 / J.gear_ratio) - q[it]) +
                 J.damping * (v[im] * (1.0 / J.gear_ratio) - v[it]);
      }
      continue;
    }
    const int b = S_.index;
    if (kind == SpatialSensor::rotation) {
      // (R_body · F)(i, j) = Σ_k R(i, k) F(k, j).
      const auto [i, j] = p_.entries[s];
      const Eigen::Matrix3d& F = p_.frames[s];
      y[s] = k.R[b](i, 0) * F(0, j) + k.R[b](i, 1) * F(1, j) + k.R[b](i, 2) * F(2, j);
      continue;
    }
    const V3<S> c = mul(k.R[b], p_.points[s]);
    V3<S> val;
    if (kind <= SpatialSensor::point_z)
      val = k.p[b] + c;
    else if (kind <= SpatialSensor::point_vz)
      val = k.v[b] + cross(k.w[b], c);
    else
      val = k.acc[b] + cross(k.al[b], c) + cross(k.w[b], cross(k.w[b], c));
    const int axis = (static_cast<int>(kind) - static_cast<int>(SpatialSensor::point_x)) % 3;
    y[s] = axis == 0 ? val.x : axis == 1 ? val.y : val.z;
  }
}

Eigen::Vector3d SpatialArm::point(const Vec& q, int body, const Eigen::Vector3d& at) const {
  Kin<double> k;
  kinematics(q.data(), static_cast<const double*>(nullptr), static_cast<const double*>(nullptr), 0,
             k);
  const V3<double> c = mul(k.R[body], at);
  return {k.p[body].x + c.x, k.p[body].y + c.y, k.p[body].z + c.z};
}

double SpatialArm::total_mass() const {
  double m = 0;
  for (const SpatialBody& B : p_.bodies) m += B.mass;
  return m;
}

Eigen::Vector3d SpatialArm::center_of_mass(const Vec& q) const {
  Eigen::Vector3d c = Eigen::Vector3d::Zero();
  for (size_t b = 0; b < p_.bodies.size(); ++b)
    c += p_.bodies[b].mass * point(q, static_cast<int>(b), p_.bodies[b].com);
  return c / total_mass();
}

double SpatialArm::kinetic_energy(const Vec& q, const Vec& v) const {
  Kin<double> k;
  kinematics(q.data(), v.data(), static_cast<const double*>(nullptr), 1, k);
  double T = 0;
  for (int b = 1; b <= joints(); ++b) {
    const SpatialBody& B = p_.bodies[static_cast<size_t>(b)];
    const V3<double> c = mul(k.R[b], B.com);
    const V3<double> vc = k.v[b] + cross(k.w[b], c);
    T += 0.5 * B.mass * dot3(vc, vc) + 0.5 * dot3(k.w[b], inertia_times(k.R[b], B.inertia, k.w[b]));
  }
  for (int i = 0; i < joints(); ++i) {
    const SpatialJoint& J = p_.joints[static_cast<size_t>(i)];
    if (J.elastic)
      T += 0.5 * J.motor_inertia * v[idx_motor_[i]] * v[idx_motor_[i]];
    else
      T +=
          0.5 * J.motor_inertia * J.gear_ratio * J.gear_ratio * v[idx_theta_[i]] * v[idx_theta_[i]];
  }
  return T;
}

double SpatialArm::elastic_energy(const Vec& q) const {
  double V = 0;
  for (int i = 0; i < joints(); ++i) {
    const SpatialJoint& J = p_.joints[static_cast<size_t>(i)];
    if (!J.elastic) continue;
    const double d = q[idx_motor_[i]] / J.gear_ratio - q[idx_theta_[i]];
    V += 0.5 * J.stiffness * d * d;
  }
  return V;
}

double SpatialArm::potential_energy(const Vec& q) const {
  double V = elastic_energy(q);
  if (p_.gravity == 0) return V;
  for (size_t b = 1; b < p_.bodies.size(); ++b)
    V += p_.bodies[b].mass * p_.gravity * point(q, static_cast<int>(b), p_.bodies[b].com).z();
  return V;
}

Mat SpatialArm::rigid_embedding() const {
  Mat T = Mat::Zero(nq(), joints());
  for (int i = 0; i < joints(); ++i) {
    T(idx_theta_[i], i) = 1.0;
    if (idx_motor_[i] >= 0) T(idx_motor_[i], i) = p_.joints[static_cast<size_t>(i)].gear_ratio;
  }
  return T;
}

std::optional<Spring> SpatialArm::spring(int input) const {
  if (input < 0 || input >= joints() || idx_motor_[input] < 0) return std::nullopt;
  const SpatialJoint& J = p_.joints[static_cast<size_t>(input)];
  Spring s;
  s.what = "the spring of joint " + J.name;
  s.coords = {idx_motor_[input], idx_theta_[input]};
  s.amplitude = Eigen::RowVector2d(1.0 / J.gear_ratio, -1.0);
  s.K = J.stiffness * s.amplitude.transpose() * s.amplitude;
  return s;
}

std::shared_ptr<const Model> SpatialArm::with_sensors(const std::vector<int>& keep) const {
  SpatialArmParams p = p_;
  p.sensors.clear();
  p.kinds.clear();
  p.points.clear();
  p.frames.clear();
  p.entries.clear();
  for (int i : keep) {
    const size_t k = static_cast<size_t>(i);
    p.sensors.push_back(p_.sensors.at(k));
    p.kinds.push_back(p_.kinds.at(k));
    p.points.push_back(p_.points.at(k));
    p.frames.push_back(p_.frames.at(k));
    p.entries.push_back(p_.entries.at(k));
  }
  return std::make_shared<SpatialArm>(p);
}

std::vector<ModelParameter> SpatialArm::parameters() const {
  using K = ModelParameter::Kind;
  std::vector<ModelParameter> out;
  for (int i = 0; i < joints(); ++i) {
    const SpatialJoint& J = p_.joints[static_cast<size_t>(i)];
    const bool lin = J.type == SpatialJoint::Type::prismatic;
    auto add = [&](const char* what, const std::string& unit, double value, bool positive, K kind,
                   bool searched) {
      ModelParameter m = physical_parameter("joints[" + J.name + "]." + what, unit, value, positive,
                                            kind, searched);
      m.path = "joints." + J.name + "." + what;
      if (kind == K::inertia) m.actuator_input = i;
      out.push_back(m);
    };
    if (J.elastic) {
      add("stiffness", lin ? "N/m" : "N m/rad", J.stiffness, true, K::stiffness, true);
      add("damping", lin ? "N s/m" : "N m s/rad", J.damping, false, K::damping, true);
    }
    add("motor_inertia", "kg m^2", J.motor_inertia, J.elastic, K::inertia, true);
    add("motor_viscous", lin ? "N s/m" : "N m s/rad", J.motor_viscous, false, K::damping, false);
  }
  return out;
}

std::shared_ptr<Model> SpatialArm::with_parameters(
    const std::vector<std::pair<std::string, double>>& values) const {
  SpatialArmParams p = p_;
  const std::vector<ModelParameter> list = parameters();
  for (const auto& [name, x] : values) {
    checked_parameter(*this, list, name, x);
    for (SpatialJoint& J : p.joints) {
      const std::string j = "joints[" + J.name + "].";
      if (name == j + "stiffness") J.stiffness = x;
      if (name == j + "damping") J.damping = x;
      if (name == j + "motor_inertia") J.motor_inertia = x;
      if (name == j + "motor_viscous") J.motor_viscous = x;
    }
  }
  return with_effects(std::make_shared<SpatialArm>(p), effect_list());
}

#define FLEXINV_MODEL_CLASS SpatialArm
#include "problems/model_instantiate.inc"

}  // namespace flexinv

#include "problems/serial_arm.hpp"

#include <Eigen/Eigenvalues>
#include <array>
#include <cmath>
#include <limits>
#include <stdexcept>

namespace flexinv {

SerialArm::SerialArm(SerialArmParams p) : p_(std::move(p)) {
  const int n = links();
  if (n < 1 || static_cast<int>(p_.joints.size()) != n)
    throw std::invalid_argument("SerialArm: need as many joints as links");
  name_ = p_.name;
  type_ = "serial_arm";
  idx_theta_.assign(n, -1);
  idx_motor_.assign(n, -1);
  idx_eta_.assign(n, -1);
  flex_.resize(n);
  auto add = [&](const std::string& nm, const std::string& unit) {
    coordinates_.push_back(nm);
    coordinate_units_.push_back(unit);
    return static_cast<int>(coordinates_.size()) - 1;
  };
  // Mass outboard of each link's tip, and its rotary inertia about that tip with the arm
  // straight: attached there for the link's mode shapes. (The outboard links turn the tip with
  // them — the next joint's torque acts there —: with the rotary inertia in the basis, 2 modes
  // per link give the strain of 6 (tests/test_diagnose.cpp's two-link recording); without it,
  // 3 modes were 36 % (NRMSE) off the base strain of 6.)
  std::vector<double> outboard(n, p_.payload_mass), outboard_J(n, p_.payload_inertia);
  for (int i = n - 2; i >= 0; --i) {
    const ArmLink& L = p_.links[i + 1];
    outboard[i] =
        outboard[i + 1] + p_.joints[i + 1].mass + (L.flexible ? L.beam.rho * L.beam.L : L.mass);
    double J = 0, d = 0;  // about link i's tip; d: distance of joint k from it
    for (int k = i + 1; k < n; ++k) {
      const ArmLink& Lk = p_.links[k];
      const ArmJoint& Jk = p_.joints[k];
      J += Jk.mass * d * d;
      if (!Jk.elastic) J += Jk.motor_inertia * Jk.gear_ratio * Jk.gear_ratio;
      const double len = Lk.flexible ? Lk.beam.L : Lk.length;
      J += Lk.flexible ? Lk.beam.rho * (std::pow(d + len, 3) - std::pow(d, 3)) / 3.0
                       : Lk.mass * (d + Lk.com) * (d + Lk.com) + Lk.inertia;
      d += len;
    }
    outboard_J[i] = J + p_.payload_mass * d * d + p_.payload_inertia;
  }
  for (int i = 0; i < n; ++i) {
    const std::string s = std::to_string(i + 1);
    idx_theta_[i] = add("theta" + s, "rad");
    if (p_.joints[i].elastic) idx_motor_[i] = add("theta_m" + s, "rad");
    const ArmLink& L = p_.links[i];
    if (!L.flexible) continue;
    Flex& F = flex_[i];
    F.fe = std::make_shared<BeamFE>(L.beam);
    BeamAttachments att{0.0, outboard[i], outboard_J[i]};
    // Clamped-free shapes (the joint held, everything outboard at the tip): a pinned-free basis
    // on a massless joint has no curvature at the root, so a base strain gauge read ~0, and the
    // held-joint mode converged slowly with the mode count.
    F.Phi = F.fe->clamped_mode_shapes(att, L.modes);
    F.m = F.fe->mass();
    F.c1 = F.fe->first_moment();
    F.J0 = F.fe->J0();
    F.a = F.Phi.transpose() * F.fe->a();
    F.b = F.Phi.transpose() * F.fe->b();
    F.M = F.Phi.transpose() * F.fe->M_ww() * F.Phi;
    F.K = F.Phi.transpose() * F.fe->K_ww() * F.Phi;
    F.wL = F.fe->shape(L.beam.L, 0) * F.Phi;
    F.sL = F.fe->shape(L.beam.L, 1) * F.Phi;
    // Modal damping on the clamped-frame modes of the link with its tip load.
    Mat Mc = F.M + att.m_tip * F.wL.transpose() * F.wL + att.J_tip * F.sL.transpose() * F.sL;
    Eigen::GeneralizedSelfAdjointEigenSolver<Mat> es(F.K, Mc);
    F.omega = es.eigenvalues().cwiseMax(0.0).cwiseSqrt();
    Vec c = 2.0 * L.zeta * F.omega;
    F.D = Mc * es.eigenvectors() * c.asDiagonal() * es.eigenvectors().transpose() * Mc;
    F.D = 0.5 * (F.D + F.D.transpose());
    idx_eta_[i] = static_cast<int>(coordinates_.size());
    for (int k = 1; k <= L.modes; ++k) add("eta" + s + "_" + std::to_string(k), "m");
  }
  inputs_ = p_.inputs;
  input_units_.assign(n, "N m");
  B_ = Mat::Zero(nq(), n);
  for (int i = 0; i < n; ++i) {
    if (p_.joints[i].elastic)
      B_(idx_motor_[i], i) = 1.0;
    else
      B_(idx_theta_[i], i) = p_.joints[i].gear_ratio;
  }
  sensors_ = p_.sensors;
  for (Sensor& S : sensors_) {
    const std::string& k = S.kind;
    auto need = [&](bool ok, const char* what) {
      if (!ok) throw std::invalid_argument("SerialArm: sensor " + S.name + " needs " + what);
    };
    if (k == "joint_angle" || k == "joint_velocity" || k == "spring_torque" || k == "motor_angle" ||
        k == "motor_velocity") {
      need(S.index >= 0 && S.index < n, "a joint number");
      if (k != "joint_angle" && k != "joint_velocity")
        need(p_.joints[S.index].elastic, "an elastic joint");
      S.level =
          (k == "joint_velocity" || k == "motor_velocity") ? Level::velocity : Level::position;
      S.unit = k == "spring_torque" ? "N m" : (S.level == Level::velocity ? "rad/s" : "rad");
    } else if (k == "tip_x" || k == "tip_y") {
      S.level = Level::position, S.unit = "m";
    } else if (k == "tip_angle") {
      S.level = Level::position, S.unit = "rad";
    } else if (k == "link_deflection" || k == "strain") {
      need(S.index >= 0 && S.index < n && p_.links[S.index].flexible, "a flexible link number");
      S.level = Level::position, S.unit = k == "strain" ? "1" : "m";
    } else {
      throw std::invalid_argument("SerialArm: unknown sensor kind " + k);
    }
  }
  if (nq() > kMaxCoordinates)
    throw std::invalid_argument("SerialArm: " + std::to_string(nq()) + " coordinates; at most " +
                                std::to_string(kMaxCoordinates) + " are supported");
  sensor_rows_.resize(sensors_.size());
  kinds_.resize(sensors_.size());
  for (size_t s = 0; s < sensors_.size(); ++s) {
    const Sensor& Sn = sensors_[s];
    const std::string& k = Sn.kind;
    kinds_[s] = k == "joint_angle"      ? Kind::joint_angle
                : k == "joint_velocity" ? Kind::joint_velocity
                : k == "motor_angle"    ? Kind::motor_angle
                : k == "motor_velocity" ? Kind::motor_velocity
                : k == "spring_torque"  ? Kind::spring_torque
                : k == "tip_x"          ? Kind::tip_x
                : k == "tip_y"          ? Kind::tip_y
                : k == "tip_angle"      ? Kind::tip_angle
                                        : Kind::modal_row;
    if (Sn.kind == "strain")
      sensor_rows_[s] =
          0.5 * p_.links[Sn.index].h * flex_[Sn.index].fe->shape(Sn.x, 2) * flex_[Sn.index].Phi;
    else if (Sn.kind == "link_deflection")
      sensor_rows_[s] = flex_[Sn.index].wL;
  }
  q0_ = Vec::Zero(nq());
  v0_ = Vec::Zero(nq());
  std::vector<bool> motor_set(n, false);
  for (const auto& [nm, val] : p_.initial) {
    int j = -1;
    for (int c = 0; c < nq(); ++c)
      if (coordinates_[c] == nm) j = c;
    if (j < 0) throw std::invalid_argument("SerialArm: unknown initial coordinate " + nm);
    q0_[j] = val;
    for (int i = 0; i < n; ++i)
      if (idx_motor_[i] == j) motor_set[i] = true;
  }
  for (int i = 0; i < n; ++i)  // an unset motor starts with its spring relaxed
    if (idx_motor_[i] >= 0 && !motor_set[i])
      q0_[idx_motor_[i]] = p_.joints[i].gear_ratio * q0_[idx_theta_[i]];
}

template <class S>
SerialArm::ModalSums<S> SerialArm::modal_sums(int i, const S* q, const S* v) const {
  ModalSums<S> m{S(0.0), S(0.0), S(0.0), S(0.0), S(0.0), S(0.0), S(0.0)};
  if (!p_.links[i].flexible) return m;
  const Flex& F = flex_[i];
  const int e = idx_eta_[i];
  for (int k = 0; k < p_.links[i].modes; ++k) {
    m.w += F.wL[k] * q[e + k];
    m.wd += F.wL[k] * v[e + k];
    m.slope += F.sL[k] * q[e + k];
    m.sloped += F.sL[k] * v[e + k];
    m.wa += F.a[k] * q[e + k];
    m.wad += F.a[k] * v[e + k];
    m.bd += F.b[k] * v[e + k];
  }
  return m;
}

template <class S>
SerialArm::Frame<S> SerialArm::walk(const S* q, const S* v, S* T, S* Vg) const {
  // The frame velocities enter only the kinetic energy (no sensor reads them): without T the
  // walk is positions only, and a rigid link's exit point costs no products of scalars.
  const double g = p_.gravity;
  Frame<S> f{S(0.0), S(0.0), S(0.0), S(0.0), S(0.0), S(0.0)};
  S kin(0.0), pot(0.0);
  for (int i = 0; i < links(); ++i) {
    const ArmLink& L = p_.links[i];
    const ArmJoint& J = p_.joints[i];
    if (T) kin += 0.5 * J.mass * (f.vx * f.vx + f.vy * f.vy);
    if (Vg) pot += J.mass * g * f.py;
    f.phi += q[idx_theta_[i]];
    if (T) f.om += v[idx_theta_[i]];
    S s, c;
    sincos(f.phi, s, c);
    const ModalSums<S> ms = modal_sums(i, q, v);
    const S &w_tip = ms.w, &wd_tip = ms.wd, &wa = ms.wa;
    if (!L.flexible) {
      // centre of mass velocity: ṗ + ω R S (c, 0)
      if (T) {
        S vcx = f.vx - f.om * L.com * s, vcy = f.vy + f.om * L.com * c;
        kin += 0.5 * L.mass * (vcx * vcx + vcy * vcy) + 0.5 * L.inertia * f.om * f.om;
      }
      if (Vg) pot += L.mass * g * (f.py + L.com * s);
    } else {
      const Flex& F = flex_[i];
      const int e = idx_eta_[i], nm = L.modes;
      if (T) {
        S mdd(0.0);
        for (int k = 0; k < nm; ++k)
          for (int j = 0; j < nm; ++j) mdd += F.M(k, j) * v[e + k] * v[e + j];
        // origin velocity in the body frame
        S ux = c * f.vx + s * f.vy, uy = -s * f.vx + c * f.vy;
        kin += 0.5 * F.m * (ux * ux + uy * uy) - ux * f.om * wa + 0.5 * F.J0 * f.om * f.om +
               0.5 * mdd + uy * f.om * F.c1 + uy * ms.wad + f.om * ms.bd;
      }
      if (Vg) pot += g * (F.m * f.py + s * F.c1 + c * wa);
    }
    // origin of the next frame: p + R (L, w_tip), velocity ṗ + R (−ω w_tip, ω L + ẇ_tip)
    const double Ln = L.length;
    f.px += c * Ln;
    f.py += s * Ln;
    if (L.flexible) {
      f.px -= s * w_tip;
      f.py += c * w_tip;
    }
    if (T) {
      S dx = -f.om * w_tip, dy = f.om * Ln + wd_tip;
      f.vx += c * dx - s * dy;
      f.vy += s * dx + c * dy;
      f.om += ms.sloped;
    }
    f.phi += ms.slope;
  }
  if (T) {
    kin += 0.5 * p_.payload_mass * (f.vx * f.vx + f.vy * f.vy) +
           0.5 * p_.payload_inertia * f.om * f.om;
    for (int i = 0; i < links(); ++i) {
      const ArmJoint& J = p_.joints[i];
      if (J.elastic) {
        const S& wm = v[idx_motor_[i]];
        kin += 0.5 * J.motor_inertia * wm * wm;
      } else {
        const S& w = v[idx_theta_[i]];
        kin += 0.5 * J.motor_inertia * J.gear_ratio * J.gear_ratio * w * w;
      }
    }
    *T = kin;
  }
  if (Vg) *Vg = pot + p_.payload_mass * g * f.py;
  return f;
}

template <class S>
void SerialArm::energy_t(const S* q, const S* v, S& T, S& Vg) const {
  walk(q, v, &T, &Vg);
}

template <class S>
S SerialArm::elastic_t(const S* q) const {
  S V(0.0);
  for (int i = 0; i < links(); ++i) {
    const ArmJoint& J = p_.joints[i];
    if (J.elastic) {
      S d = q[idx_motor_[i]] / J.gear_ratio - q[idx_theta_[i]];
      V += 0.5 * J.stiffness * d * d;
    }
    if (p_.links[i].flexible) {
      const Flex& F = flex_[i];
      const int e = idx_eta_[i];
      for (int k = 0; k < F.K.rows(); ++k)
        for (int j = 0; j < F.K.cols(); ++j) V += 0.5 * F.K(k, j) * q[e + k] * q[e + j];
    }
  }
  return V;
}

template <class S>
S SerialArm::dissipation_t(const S*, const S* v) const {
  S R(0.0);
  for (int i = 0; i < links(); ++i) {
    const ArmJoint& J = p_.joints[i];
    if (J.elastic) {
      S d = v[idx_motor_[i]] / J.gear_ratio - v[idx_theta_[i]];
      R += 0.5 * J.damping * d * d + 0.5 * J.motor_viscous * v[idx_motor_[i]] * v[idx_motor_[i]];
    } else {
      R +=
          0.5 * J.motor_viscous * J.gear_ratio * J.gear_ratio * v[idx_theta_[i]] * v[idx_theta_[i]];
    }
    if (p_.links[i].flexible) {
      const Flex& F = flex_[i];
      const int e = idx_eta_[i];
      for (int k = 0; k < F.D.rows(); ++k)
        for (int j = 0; j < F.D.cols(); ++j) R += 0.5 * F.D(k, j) * v[e + k] * v[e + j];
    }
  }
  return R;
}

// Reverse sweep of the chain: the gradients of the Lagrangian L = T − V_g with respect to q and v,
// added to gq and gv. Written by hand as the adjoint of walk() — the recursion descends the chain
// with the forward kinematics of each link on its stack frame and, on the way back, carries the
// adjoints ("bars") of the frame (py, vx, vy, φ, ω) inboard; px appears in no energy. Evaluated
// on a time-dual scalar (q + εv, v + εa), the dual part of ∂L/∂v is d/dt ∂T/∂v: one sweep gives
// Lagrange's equations at the cost of about three walks, whatever the number of coordinates.
template <class Y>
SerialArm::FrameBar<Y> SerialArm::sweep(int i, const Frame<Y>& f, const Y* q, const Y* v, Y* gq,
                                        Y* gv) const {
  const double g = p_.gravity;
  if (i == links()) {  // payload at the tip
    return {Y(-p_.payload_mass * g), p_.payload_mass * f.vx, p_.payload_mass * f.vy, Y(0.0),
            p_.payload_inertia * f.om};
  }
  const ArmLink& L = p_.links[i];
  const ArmJoint& J = p_.joints[i];
  const int th = idx_theta_[i];
  const Y Phi = f.phi + q[th], Om = f.om + v[th];
  Y s, c;
  sincos(Phi, s, c);
  const ModalSums<Y> ms = modal_sums(i, q, v);
  const Y &w = ms.w, &wd = ms.wd, &slope = ms.slope, &sloped = ms.sloped, &wa = ms.wa,
          &wad = ms.wad, &bd = ms.bd;
  const int e = idx_eta_[i], nm = L.flexible ? L.modes : 0;
  const Flex& F = flex_[i];
  // Exit frame: p + R (L, w), velocity ṗ + R (−ω w, ω L + ẇ), as in walk(); the deflection
  // terms only for a flexible link (w = ẇ = 0 on a rigid one: a third fewer products).
  const double Ln = L.length;
  const Y dy = nm ? Om * Ln + wd : Om * Ln;
  Y dx;
  Frame<Y> n;
  n.py = f.py + s * Ln;
  n.vx = f.vx - s * dy;
  n.vy = f.vy + c * dy;
  if (nm) {
    dx = -Om * w;
    n.py += c * w;
    n.vx += c * dx;
    n.vy += s * dx;
  }
  n.phi = Phi + slope;
  n.om = Om + sloped;
  const FrameBar<Y> b = sweep(i + 1, n, q, v, gq, gv);
  // Adjoint of the exit frame.
  Y c_bar = b.vy * dy;
  Y s_bar = b.py * Ln - b.vx * dy;
  const Y dy_bar = b.vy * c - b.vx * s;
  Y Om_bar = b.om + dy_bar * Ln;
  Y w_bar;
  if (nm) {
    c_bar += b.py * w + b.vx * dx;
    s_bar += b.vy * dx;
    const Y dx_bar = b.vx * c + b.vy * s;
    Om_bar -= dx_bar * w;
    w_bar = b.py * c - dx_bar * Om;
  }
  FrameBar<Y> r{b.py, b.vx, b.vy, Y(0.0), Y(0.0)};
  // The link's own energy.
  if (!L.flexible) {
    const Y vcx = f.vx - Om * L.com * s, vcy = f.vy + Om * L.com * c;
    r.vx += L.mass * vcx;
    r.vy += L.mass * vcy;
    Om_bar += L.mass * L.com * (vcy * c - vcx * s) + L.inertia * Om;
    s_bar -= L.mass * L.com * (vcx * Om + g);
    c_bar += L.mass * L.com * vcy * Om;
    r.py -= L.mass * g;
  } else {
    const Y ux = c * f.vx + s * f.vy, uy = c * f.vy - s * f.vx;
    const Y ux_bar = -Om * wa, uy_bar = Om * F.c1 + wad;
    r.vx += F.m * f.vx + ux_bar * c - uy_bar * s;
    r.vy += F.m * f.vy + ux_bar * s + uy_bar * c;
    c_bar += ux_bar * f.vx + uy_bar * f.vy - g * wa;
    s_bar += ux_bar * f.vy - uy_bar * f.vx - g * F.c1;
    Om_bar += F.J0 * Om - ux * wa + uy * F.c1 + bd;
    r.py -= g * F.m;
    const Y wa_bar = -ux * Om - g * c;  // ∂L/∂(aᵀη); ∂L/∂(aᵀη̇) = uy, ∂L/∂(bᵀη̇) = ω
    for (int k = 0; k < nm; ++k) {
      Y mv(0.0);
      for (int j = 0; j < nm; ++j) mv += F.M(k, j) * v[e + j];
      gq[e + k] += F.wL[k] * w_bar + F.sL[k] * b.phi + F.a[k] * wa_bar;
      gv[e + k] += F.wL[k] * dy_bar + F.sL[k] * b.om + F.a[k] * uy + F.b[k] * Om + mv;
    }
  }
  const Y Phi_bar = b.phi + s_bar * c - c_bar * s;
  gq[th] += Phi_bar;
  gv[th] += Om_bar;
  r.phi = Phi_bar;
  r.om = Om_bar;
  // Point mass of the joint, at the entry frame.
  r.vx += J.mass * f.vx;
  r.vy += J.mass * f.vy;
  r.py -= J.mass * g;
  return r;
}

template <class Y>
void SerialArm::lagrangian_gradient(const Y* q, const Y* v, Y* gq, Y* gv) const {
  const int n = nq();
  for (int i = 0; i < n; ++i) gq[i] = gv[i] = Y(0.0);
  Frame<Y> f{Y(0.0), Y(0.0), Y(0.0), Y(0.0), Y(0.0), Y(0.0)};
  sweep(0, f, q, v, gq, gv);
  for (int i = 0; i < links(); ++i) {  // motor rotors
    const ArmJoint& J = p_.joints[i];
    if (J.elastic)
      gv[idx_motor_[i]] += J.motor_inertia * v[idx_motor_[i]];
    else
      gv[idx_theta_[i]] += J.motor_inertia * J.gear_ratio * J.gear_ratio * v[idx_theta_[i]];
  }
}

template <class S>
void SerialArm::residual_t(double, const S* q, const S* v, const S* a, const S* u, S* r) const {
  // r = d/dt ∂L/∂v − ∂L/∂q + ∂V_e/∂q + ∂R/∂v − B u, with L = T − V_g by one reverse sweep on
  // the time-dual scalar (q + εv, v + εa).
  using Y = Dual<S>;
  const int n = nq();
  with_scratch<Y>(4 * n, [&](Y* buf) {
    Y *Q = buf, *V = buf + n, *GQ = buf + 2 * n, *GV = buf + 3 * n;
    for (int j = 0; j < n; ++j) {
      Q[j] = Y(q[j], v[j]);
      V[j] = Y(v[j], a[j]);
    }
    lagrangian_gradient<Y>(Q, V, GQ, GV);
    for (int i = 0; i < n; ++i) r[i] = GV[i].d - GQ[i].v;
  });
  add_forces(q, v, u, r);
}

template <class J>
void SerialArm::residual_along_t(double, const J* q, const J* v, const J*, const J* u, J* r) const {
  // As residual_t, but q, v are jets of one motion in time: the sweep on them gives ∂L/∂v(τ) as
  // a jet, and its time derivative is the jet's coefficient shift (k+1) c_{k+1} — exact for
  // coefficients 0..K−1, which is all a caller may use (the top one is set to NaN).
  constexpr int K = static_cast<int>(std::tuple_size_v<decltype(J::c)>) - 1;
  const int n = nq();
  with_scratch<J>(2 * n, [&](J* buf) {
    J *GQ = buf, *GV = buf + n;
    lagrangian_gradient<J>(q, v, GQ, GV);
    for (int i = 0; i < n; ++i) {
      for (int k = 0; k < K; ++k) r[i].c[k] = (k + 1) * GV[i].c[k + 1] - GQ[i].c[k];
      r[i].c[K] = std::numeric_limits<double>::quiet_NaN();
    }
  });
  add_forces(q, v, u, r);
}

template <class S>
void SerialArm::add_forces(const S* q, const S* v, const S* u, S* r) const {
  const int n = nq();
  for (int i = 0; i < links(); ++i) {
    const ArmJoint& J = p_.joints[i];
    const int th = idx_theta_[i];
    if (J.elastic) {  // spring k and damper d on θ_m/N − θ; viscous friction on the rotor
      const int mo = idx_motor_[i];
      const S tau =
          J.stiffness * (q[mo] / J.gear_ratio - q[th]) + J.damping * (v[mo] / J.gear_ratio - v[th]);
      r[th] -= tau;
      r[mo] += tau / J.gear_ratio + J.motor_viscous * v[mo];
    } else {
      r[th] += J.motor_viscous * J.gear_ratio * J.gear_ratio * v[th];
    }
    if (p_.links[i].flexible) {  // modal stiffness and damping
      const Flex& F = flex_[i];
      const int e = idx_eta_[i];
      for (int k = 0; k < F.K.rows(); ++k)
        for (int j = 0; j < F.K.cols(); ++j)
          r[e + k] += F.K(k, j) * q[e + j] + F.D(k, j) * v[e + j];
    }
  }
  for (int i = 0; i < n; ++i)
    for (int k = 0; k < nu(); ++k)
      if (B_(i, k) != 0.0) r[i] -= B_(i, k) * u[k];
}

template <class S>
void SerialArm::outputs_t(const S* q, const S* v, const S*, S* y) const {
  Frame<S> f = walk<S>(q, v, nullptr, nullptr);
  for (size_t s = 0; s < sensors_.size(); ++s) {
    const int i = sensors_[s].index;
    switch (kinds_[s]) {
      case Kind::joint_angle:
        y[s] = q[idx_theta_[i]];
        break;
      case Kind::joint_velocity:
        y[s] = v[idx_theta_[i]];
        break;
      case Kind::motor_angle:
        y[s] = q[idx_motor_[i]];
        break;
      case Kind::motor_velocity:
        y[s] = v[idx_motor_[i]];
        break;
      case Kind::spring_torque: {
        const ArmJoint& J = p_.joints[i];
        y[s] = J.stiffness * (q[idx_motor_[i]] / J.gear_ratio - q[idx_theta_[i]]);
        break;
      }
      case Kind::tip_x:
        y[s] = f.px;
        break;
      case Kind::tip_y:
        y[s] = f.py;
        break;
      case Kind::tip_angle:
        y[s] = f.phi;
        break;
      case Kind::modal_row: {  // link deflection, strain
        const Eigen::RowVectorXd& row = sensor_rows_[s];
        S acc(0.0);
        for (int m = 0; m < row.size(); ++m) acc += row[m] * q[idx_eta_[i] + m];
        y[s] = acc;
        break;
      }
    }
  }
}

Mat SerialArm::mass_matrix(const Vec& q) const {
  // T is a quadratic form in v, so ∂L/∂v = ∂T/∂v = M(q) v: column j is ∂L/∂v at v = e_j, one
  // sweep in plain numbers per column — except a rotor behind an elastic joint, which enters T
  // only as ½ J_m v_m² (the sweep does not read its coordinate): its column is J_m e_m (half
  // the sweeps of a flexible-joint arm).
  const int n = nq();
  Mat M = Mat::Zero(n, n);
  auto rotor = [&](int j) {
    for (int i = 0; i < links(); ++i)
      if (p_.joints[i].elastic && idx_motor_[i] == j) return true;
    return false;
  };
  for (int i = 0; i < links(); ++i)
    if (p_.joints[i].elastic) M(idx_motor_[i], idx_motor_[i]) = p_.joints[i].motor_inertia;
  with_scratch<double>(3 * n, [&](double* buf) {
    double *V = buf, *GQ = buf + n, *GV = buf + 2 * n;
    for (int j = 0; j < n; ++j) {
      if (rotor(j)) continue;
      for (int i = 0; i < n; ++i) V[i] = i == j ? 1.0 : 0.0;
      lagrangian_gradient<double>(q.data(), V, GQ, GV);
      for (int i = 0; i < n; ++i) M(i, j) = GV[i];
    }
  });
  for (int j = 0; j < n; ++j)  // symmetric to round-off: made exactly so
    for (int i = 0; i < j; ++i) M(i, j) = M(j, i) = 0.5 * (M(i, j) + M(j, i));
  return M;
}

double SerialArm::kinetic_energy(const Vec& q, const Vec& v) const {
  double T = 0, Vg = 0;
  walk<double>(q.data(), v.data(), &T, &Vg);
  return T;
}

double SerialArm::potential_energy(const Vec& q) const {
  double Vg = 0;
  Vec z = Vec::Zero(nq());
  walk<double>(q.data(), z.data(), nullptr, &Vg);
  return Vg + elastic_t<double>(q.data());
}

double SerialArm::elastic_energy(const Vec& q) const { return elastic_t<double>(q.data()); }

Mat SerialArm::rigid_embedding() const {
  Mat T = Mat::Zero(nq(), links());
  for (int i = 0; i < links(); ++i) {
    T(idx_theta_[i], i) = 1.0;
    if (idx_motor_[i] >= 0) T(idx_motor_[i], i) = p_.joints[i].gear_ratio;
  }
  return T;
}

// The energies on the scalars the tests differentiate them with (Lagrange's equations by nested
// forward-mode duals, the reference for the reverse sweep).
template void SerialArm::energy_t<Dual2>(const Dual2*, const Dual2*, Dual2&, Dual2&) const;
template Dual1 SerialArm::elastic_t<Dual1>(const Dual1*) const;
template Dual1 SerialArm::dissipation_t<Dual1>(const Dual1*, const Dual1*) const;

#define FLEXINV_MODEL_CLASS SerialArm
#define FLEXINV_MODEL_HAS_ALONG
#include "problems/model_instantiate.inc"

}  // namespace flexinv

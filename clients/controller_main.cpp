// flexinv-controller — an example real-time client.
//
// Subscribes to one trajectory id on flexinv/trajectory (TRANSIENT_LOCAL: it may start after the
// trajectory was published), then plays it out at a fixed rate with PD feedback around the
// feedforward, against a plant simulation of the model (or of a different "truth" model):
//
//   u_i(t) = u_ff,i(t) + k_p (q_ref,j − q_j) + k_d (v_ref,j − v_j),   j = collocated coordinate
//
// (the coordinate input i acts on, from ∂r/∂u). The plant is integrated by classical RK4 in
// substeps of the control period, with M(q) assembled from residual evaluations (r is affine in
// the accelerations) and factorised in place. Everything the loop touches is allocated before it
// starts; a counting operator new proves it (`allocations_in_loop` must be 0). It reports the
// tracking error of every sensor the trajectory carries and the loop-timing jitter.
//
// With --observer ekf|high_gain (solvers/estimation/estimator.hpp) it also estimates the state
// from the plant's --use sensors (plus simulated --sensor-noise) in the same loop, after the
// input of the tick is known, allocation-free like the rest of the loop; every
// 1/--estimate-rate the estimate (coordinates, velocities, every sensor of --model, ±σ for the
// EKF) is copied into a preallocated ring that another thread publishes on flexinv/estimate
// (keyed by the trajectory id), and compared with the plant's sensors for the report.
//
// It plays only what is sane. Before the first tick (a refusal is exit code 3, with its reason):
// the trajectory's model hash equals that of --model; every value is finite; time increases at
// one uniform rate (--expect-rate if given); the duration is within --max-duration; inputs and
// their rates are within --max-input/--max-input-rate; and the trajectory satisfies --model's
// equations of motion (--max-residual). During playback a divergence guard stops it — inputs set
// to zero, exit code 3 — when a collocated coordinate leaves its reference by more than
// --max-tracking-error or an input leaves --max-input or is not finite.
#include <time.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <iostream>
#include <limits>
#include <new>
#include <nlohmann/json.hpp>
#include <random>
#include <thread>

#include "flexinv.h"
#include "problems/effects.hpp"
#include "problems/errors.hpp"
#include "problems/model_io.hpp"
#include "problems/text.hpp"
#include "problems/yaml_field.hpp"
#include "service/bus.hpp"
#include "service/codec.hpp"
#include "solvers/estimation/estimator.hpp"

// The loop thread's allocations are counted (DDS threads allocate on their own).
#include "clients/allocation_counter.hpp"
#include "clients/cli_checks.hpp"
#include "clients/network_options.hpp"

namespace {

using namespace flexinv;
using namespace flexinv::service;
using Clock = std::chrono::steady_clock;

struct Args {
  int domain = 0;
  std::string secure, trajectory_id, model, plant;
  Network net;
  double rate = 1000, bandwidth = 5, kp = -1, kd = -1, wait = 30;
  int substeps = 4;
  int estimate_subscribers = 0;  // wait for this many readers of the estimate before tick 0
  bool json = false;
  // what is played: checked before the first tick (docs/service.md, "The controller")
  double expect_rate = 0;  ///< [Hz] the trajectory's sample rate, 0 = any uniform rate
  double max_duration = 600;
  double max_input = std::numeric_limits<double>::infinity();
  double max_input_rate = std::numeric_limits<double>::infinity();
  double max_residual = 0.05;      ///< equations of motion along the trajectory, relative
  double max_tracking_error = -1;  ///< divergence guard; < 0: 0.2 × the reference's range + 0.01
  // the observer (none unless --observer)
  std::string observer;
  std::vector<std::string> use, sensor_noise, sigma;  ///< sensor_noise / sigma: name=value
  double estimate_rate = 100, process_noise = 1e-8, decay_rate = 20;
  unsigned noise_seed = 1;
};

// A refusal of the trajectory before the first tick: exit code 3, the reason on stderr.
struct Refused : std::runtime_error {
  using std::runtime_error::runtime_error;
};

// Plant integrator with preallocated workspace.
struct Plant {
  const Model& m;
  int n, nu;
  Vec q, v, u, zero, r0, col, k1q, k1v, k2q, k2v, k3q, k3v, k4q, k4v, tq, tv, y;
  Mat M;
  Eigen::LDLT<Mat> ldlt;
  explicit Plant(const Model& model)
      : m(model),
        n(model.nq()),
        nu(model.nu()),
        q(n),
        v(n),
        u(nu),
        zero(Vec::Zero(n)),
        r0(n),
        col(n),
        k1q(n),
        k1v(n),
        k2q(n),
        k2v(n),
        k3q(n),
        k3v(n),
        k4q(n),
        k4v(n),
        tq(n),
        tv(n),
        y(model.ny()),
        M(n, n),
        ldlt(n) {}
  // a = M(q)⁻¹ (−r(q, v, 0, u)), M column j = r(q, v, e_j, u) − r(q, v, 0, u)
  void accel(const Vec& qq, const Vec& vv, Vec& out) {
    m.residual(0.0, qq.data(), vv.data(), zero.data(), u.data(), r0.data());
    for (int j = 0; j < n; ++j) {
      zero[j] = 1.0;
      m.residual(0.0, qq.data(), vv.data(), zero.data(), u.data(), col.data());
      zero[j] = 0.0;
      M.col(j) = col - r0;
    }
    ldlt.compute(M);
    out = -r0;
    ldlt.solveInPlace(out);
  }
  void step(double h) {
    accel(q, v, k1v);
    k1q = v;
    tq = q + 0.5 * h * k1q, tv = v + 0.5 * h * k1v;
    accel(tq, tv, k2v);
    k2q = tv;
    tq = q + 0.5 * h * k2q, tv = v + 0.5 * h * k2v;
    accel(tq, tv, k3v);
    k3q = tv;
    tq = q + h * k3q, tv = v + h * k3v;
    accel(tq, tv, k4v);
    k4q = tv;
    q += (h / 6.0) * (k1q + 2 * k2q + 2 * k3q + k4q);
    v += (h / 6.0) * (k1v + 2 * k2v + 2 * k3v + k4v);
  }
};

int find_col(const Table2D& t, const std::string& name) {
  for (size_t i = 0; i < t.columns.size(); ++i)
    if (t.columns[i] == name) return static_cast<int>(i);
  return -1;
}

// Finite values everywhere, time strictly increasing at one rate (the expected one if given),
// and a bounded duration.
void check_samples(const Args& a, const Table2D& tr, int ct) {
  const Eigen::Index N = tr.data.rows();
  for (Eigen::Index k = 0; k < N; ++k)
    for (Eigen::Index c = 0; c < tr.data.cols(); ++c)
      if (!std::isfinite(tr.data(k, c)))
        throw Refused("trajectory " + a.trajectory_id + ": " + tr.columns[c] + " = " +
                      num_text(tr.data(k, c)) + " at row " + std::to_string(k) +
                      ": every value must be finite");
  const double t0 = tr.data(0, ct), t1 = tr.data(N - 1, ct), dt = (t1 - t0) / double(N - 1);
  if (!(t1 - t0 <= a.max_duration))
    throw Refused("trajectory " + a.trajectory_id + " lasts " + num_text(t1 - t0) +
                  " s, above --max-duration " + num_text(a.max_duration) + " s");
  for (Eigen::Index k = 1; k < N; ++k) {
    const double h = tr.data(k, ct) - tr.data(k - 1, ct);
    if (!(h > 0) || std::abs(h - dt) > 1e-6 * dt)
      throw Refused("trajectory " + a.trajectory_id + ": the time step at row " +
                    std::to_string(k) + " is " + num_text(h) +
                    " s; the samples must be uniform at " + num_text(dt) + " s (" +
                    num_text(1 / dt) + " Hz)");
  }
  if (a.expect_rate > 0 && std::abs(1 / dt - a.expect_rate) > 1e-6 * a.expect_rate)
    throw Refused("trajectory " + a.trajectory_id + " is sampled at " + num_text(1 / dt) +
                  " Hz, not at --expect-rate " + num_text(a.expect_rate) + " Hz");
}

// The bound on each input: --max-input, and the model's actuator_saturation limit where it has one.
std::vector<double> input_bounds(const Args& a, const Model& m) {
  const InputEffects ie = input_effects(m.effect_list(), m);
  std::vector<double> b(static_cast<size_t>(m.nu()), a.max_input);
  for (int i = 0; i < m.nu(); ++i) b[i] = std::min(b[i], ie.limit[i]);
  return b;
}

std::string bound_text(const Args& a, double bound) {
  return bound < a.max_input ? "the model's actuator_saturation limit " + num_text(bound)
                             : "--max-input " + num_text(bound);
}

// Inputs and their rates within the bounds.
void check_inputs(const Args& a, const Table2D& tr, const std::vector<int>& cu, const Model& m,
                  double dt) {
  const std::vector<double> bound = input_bounds(a, m);
  for (size_t i = 0; i < cu.size(); ++i) {
    const auto u = tr.data.col(cu[i]);
    Eigen::Index k = 0;
    if (u.cwiseAbs().maxCoeff(&k) > bound[i] * (1 + 1e-12))
      throw Refused("trajectory " + a.trajectory_id + ": input " + m.inputs()[i] + " = " +
                    num_text(u[k]) + " at row " + std::to_string(k) + ", above " +
                    bound_text(a, bound[i]));
    for (k = 1; k < u.size(); ++k)
      if (std::abs(u[k] - u[k - 1]) / dt > a.max_input_rate)
        throw Refused("trajectory " + a.trajectory_id + ": input " + m.inputs()[i] +
                      " changes at " + num_text((u[k] - u[k - 1]) / dt) + " /s at row " +
                      std::to_string(k) + ", above --max-input-rate " + num_text(a.max_input_rate));
  }
}

// The trajectory must satisfy the model's equations of motion, r(q, q̇, q̈, u) ≈ 0, with q̈ from
// central differences of q̇ (fourth order): the largest residual relative to the largest of the
// input forces and the rest of the equation. A trajectory of another model, or with scaled inputs,
// fails. (Skipped for rigid-body inversions, whose inputs are not meant to satisfy the flexible
// model, and for models whose actuators delay or saturate the commands.)
void check_equations(const Args& a, const Table2D& tr, const Model& m, const std::string& method,
                     int ct, const std::vector<int>& cu, double dt) {
  if (!(a.max_residual > 0) || method == "rigid" || !input_effects(m.effect_list(), m).empty())
    return;
  const int n = m.nq(), nu = m.nu();
  std::vector<int> cq(n), cv(n);
  for (int j = 0; j < n; ++j) {
    cq[j] = find_col(tr, m.coordinates()[j]);
    cv[j] = find_col(tr, m.coordinates()[j] + "_dot");
    if (cq[j] < 0 || cv[j] < 0)
      throw Refused("trajectory " + a.trajectory_id + " has no column '" + m.coordinates()[j] +
                    "' of --model " + a.model + ": was it computed for another model?");
  }
  const Eigen::Index N = tr.data.rows();
  Vec q(n), v(n), acc(n), u(nu), zero = Vec::Zero(nu), r(n), r0(n);
  double worst = 0, scale = 1e-12, worst_t = 0;
  for (Eigen::Index k = 2; k + 2 < N; ++k) {
    for (int j = 0; j < n; ++j) {  // fourth order: error (ω dt)⁴/30 of a mode's acceleration
      const auto V = [&](Eigen::Index i) { return tr.data(i, cv[j]); };
      q[j] = tr.data(k, cq[j]);
      v[j] = V(k);
      acc[j] = (-V(k + 2) + 8 * V(k + 1) - 8 * V(k - 1) + V(k - 2)) / (12 * dt);
    }
    for (int i = 0; i < nu; ++i) u[i] = tr.data(k, cu[i]);
    m.residual(tr.data(k, ct), q.data(), v.data(), acc.data(), u.data(), r.data());
    m.residual(tr.data(k, ct), q.data(), v.data(), acc.data(), zero.data(), r0.data());
    scale = std::max({scale, (r - r0).lpNorm<Eigen::Infinity>(), r0.lpNorm<Eigen::Infinity>()});
    if (r.lpNorm<Eigen::Infinity>() > worst)
      worst = r.lpNorm<Eigen::Infinity>(), worst_t = tr.data(k, ct);
  }
  if (worst > a.max_residual * scale)
    throw Refused("trajectory " + a.trajectory_id +
                  " does not satisfy the equations of motion of "
                  "--model " +
                  a.model + ": residual " + num_text(worst) + " at t = " + num_text(worst_t) +
                  " s, " + num_text(worst / scale) + " of the force scale " + num_text(scale) +
                  " (above --max-residual " + num_text(a.max_residual) +
                  "): scaled inputs, or computed for another model?");
}

// The observer of the loop: the estimator, the measured sensors of the plant, and the ring of
// estimates that the publisher thread drains (the loop never writes to DDS itself).
struct Observer {
  struct Slot {
    double t = 0;
    long tick = 0;
    Vec x, sigma_x, y, sigma_y;
  };
  std::unique_ptr<Estimator> est;
  std::vector<int> plant_use;                   ///< plant sensor index of each measured sensor
  std::vector<double> noise;                    ///< simulated noise σ of each
  std::vector<int> compare_est, compare_plant;  ///< sensors of both models, for the report
  bool needs_accel = false;
  Vec y_meas, ys, sy, plant_acc;
  std::vector<double> err_max, err_sq;
  long compared = 0, every = 10;
  std::vector<Slot> ring;
  std::atomic<long> head{0}, tail{0}, dropped{0};
  std::vector<double> step_us;
};

int run(const Args& a) {
  auto model = load_model_file(a.model);
  auto plant_model = a.plant.empty() ? model : load_model_file(a.plant);
  if (plant_model->inputs() != model->inputs())
    throw InputError(a.plant + ": the plant's inputs must be those of " + a.model);

  // 1. Wait for the trajectory (TRANSIENT_LOCAL: also one published before we started). Every
  // trajectory on the bus arrives (one sample per key: the newest); those with another id are
  // taken and dropped at once. (No content filter: Fast DDS 2.9's SQL filter evaluates on a
  // dynamic copy of each sample, which took minutes and gigabytes on a large trajectory and
  // stopped delivering new ones once a few were on the bus.)
  Bus bus(a.domain, a.net, "flexinv-controller", a.secure);
  auto* reader = bus.reader(bus.trajectory_topic(), keyed_reader_qos(Durability::transient_local));
  // (the estimate's writer now, so that subscribers are matched while the trajectory arrives)
  eprosima::fastdds::dds::DataWriter* estimate_writer =
      a.observer.empty()
          ? nullptr
          // (1024 deep: a reader may lag 10 s at 100 Hz before a reliable sample is replaced)
          : bus.writer(bus.estimate_topic(), writer_qos(false, 1024, Durability::volatile_));
  flexinv_msgs::Trajectory msg, sample;
  eprosima::fastdds::dds::SampleInfo info;
  const auto wait_until = Clock::now() + std::chrono::duration_cast<Clock::duration>(
                                             std::chrono::duration<double>(a.wait));
  bool got = false, emptied = false;
  while (!got && Clock::now() < wait_until) {
    const double left = std::chrono::duration<double>(wait_until - Clock::now()).count();
    const double slice = std::clamp(left, 0.0, 0.2);
    if (!reader->wait_for_unread_message(eprosima::fastrtps::Duration_t(slice))) continue;
    while (reader->take_next_sample(&sample, &info) == ReturnCode_t::RETCODE_OK) {
      if (!info.valid_data || sample.trajectory_id() != a.trajectory_id) continue;
      // (an empty trajectory is one the server no longer keeps on the bus: it may come again)
      emptied = sample.data().rows() == 0;
      if (!emptied) {
        msg = std::move(sample);
        got = true;
      }
    }
  }
  if (!got) {
    std::cerr << "error: no trajectory '" << a.trajectory_id << "' on domain " << a.domain
              << " within " << a.wait << " s"
              << (emptied ? ": it was published, but its data is no longer on the bus (a "
                            "server keeps the newest 32 trajectories there): request it again, "
                            "or export it from the store"
                          : "")
              << "\n";
    return 1;
  }
  // The estimate is volatile: a reader that must see it from tick 0 (a logger) is waited for.
  if (estimate_writer && a.estimate_subscribers > 0) {
    eprosima::fastdds::dds::PublicationMatchedStatus pm;
    for (;;) {
      estimate_writer->get_publication_matched_status(pm);
      if (pm.current_count >= a.estimate_subscribers) break;
      if (Clock::now() > wait_until) {
        std::cerr << "error: " << pm.current_count << " of " << a.estimate_subscribers
                  << " estimate subscriber(s) on domain " << a.domain << " within " << a.wait
                  << " s\n";
        return 1;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
  }
  const std::string expected_hash = model_hash(read_text_file(a.model));
  if (!msg.model_hash().empty() && msg.model_hash() != expected_hash)
    throw Refused("trajectory " + a.trajectory_id + " was computed for model '" + msg.model_name() +
                  "' (hash " + msg.model_hash().substr(0, 12) + "), not for --model " + a.model +
                  " (hash " + expected_hash.substr(0, 12) + ")");
  Table2D tr = from_msg(msg.data());
  const Eigen::Index N = tr.data.rows();
  const int ct = find_col(tr, "t");
  if (ct < 0 || N < 2)
    throw Refused("trajectory " + a.trajectory_id + ": no time column or fewer than 2 samples");
  const double t0 = tr.data(0, ct), t1 = tr.data(N - 1, ct), dt_tr = (t1 - t0) / double(N - 1);
  check_samples(a, tr, ct);

  // 2. Column maps.
  Plant P(*plant_model);
  const int n = P.n, nu = P.nu;
  std::vector<int> cu(nu);
  for (int i = 0; i < nu; ++i) {
    cu[i] = find_col(tr, model->inputs()[i]);
    if (cu[i] < 0)
      throw Refused("trajectory " + a.trajectory_id + " has no column '" + model->inputs()[i] +
                    "': was it computed for " + a.model + "?");
  }
  // collocated coordinate per input, from ∂r/∂u of the plant
  Mat Ru;
  Vec z = Vec::Zero(n), uz = Vec::Zero(nu);
  plant_model->residual_jacobians(0, plant_model->initial_q(), z, z, uz, nullptr, nullptr, nullptr,
                                  &Ru);
  std::vector<int> jq(nu), cq(nu), cv(nu);
  for (int i = 0; i < nu; ++i) {
    Ru.col(i).cwiseAbs().maxCoeff(&jq[i]);
    const std::string& cn = plant_model->coordinates()[jq[i]];
    cq[i] = find_col(tr, cn);
    cv[i] = find_col(tr, cn + "_dot");
    if (cq[i] < 0 || cv[i] < 0)
      throw Refused("trajectory " + a.trajectory_id + " has no column '" + cn +
                    "' (the coordinate input " + model->inputs()[i] + " acts on)");
  }
  // Default gains from the inertia of the collocated coordinate (the motor rotor for an elastic
  // joint, the whole link for a direct-drive hub): k_p = J ω², k_d = 2 ζ J ω with ζ = 0.7. Gains
  // tuned on the rigid inertia would make the loop around a light rotor stiff beyond what the
  // explicit plant integrator (and a real drive) can follow.
  Mat Mp = plant_model->mass_matrix(plant_model->initial_q());
  std::vector<double> kp(nu), kd(nu);
  const double w = 2 * M_PI * a.bandwidth;
  for (int i = 0; i < nu; ++i) {
    const double b = std::max(1e-300, std::abs(Ru(jq[i], i)));
    const double J = Mp(jq[i], jq[i]) / (b * b);
    kp[i] = a.kp >= 0 ? a.kp : J * w * w;
    kd[i] = a.kd >= 0 ? a.kd : 2 * 0.7 * J * w;
  }
  // initial plant state from the trajectory where names agree
  for (int j = 0; j < n; ++j) {
    const int c = find_col(tr, plant_model->coordinates()[j]);
    const int cd = find_col(tr, plant_model->coordinates()[j] + "_dot");
    P.q[j] = c >= 0 ? tr.data(0, c) : 0.0;
    P.v[j] = cd >= 0 ? tr.data(0, cd) : 0.0;
  }
  // sensors compared: position-level sensors of the plant present in the trajectory
  std::vector<int> ys, yc;
  for (int s = 0; s < plant_model->ny(); ++s) {
    if (plant_model->sensors()[s].level != Level::position) continue;
    const int c = find_col(tr, plant_model->sensors()[s].name);
    if (c >= 0) ys.push_back(s), yc.push_back(c);
  }
  std::vector<double> err_max(ys.size(), 0.0), err_sq(ys.size(), 0.0);
  // the observer, on --model, measuring the plant's --use sensors
  Observer obs;
  if (!a.observer.empty()) {
    EstimatorConfig c;
    c.method = parse_estimator_method(a.observer, "--observer");
    c.rate_hz = a.rate;
    c.process_noise = a.process_noise;
    c.decay_rate = a.decay_rate;
    if (a.use.empty()) throw InputError("--observer needs --use: the sensors it measures");
    std::vector<std::pair<std::string, double>> noise, sigma;
    for (const std::string& i : a.sensor_noise) noise.push_back(name_value(i, "--sensor-noise"));
    for (const std::string& i : a.sigma) sigma.push_back(name_value(i, "--sigma"));
    for (const auto& list : {noise, sigma})
      for (const auto& [name, v] : list)
        if (v < 0) throw InputError("--sensor-noise/--sigma " + name + ": a σ must be >= 0");
    for (const auto& list : {noise, sigma})
      for (const auto& [name, v] : list)
        if (std::find(a.use.begin(), a.use.end(), name) == a.use.end())
          throw InputError("--sensor-noise/--sigma " + name + ": not one of the --use sensors");
    for (const std::string& name : a.use) {
      const int se = model->sensor_index(name), sp = plant_model->sensor_index(name);
      if (se < 0 || sp < 0)
        throw InputError("--use " + name + ": " + (se < 0 ? a.model : a.plant) +
                         " has no sensor '" + name + "'");
      double sn = 0, sg = 0;
      for (const auto& [k, v] : noise)
        if (k == name) sn = v;
      for (const auto& [k, v] : sigma)
        if (k == name) sg = v;
      c.use.push_back(se);
      c.sigma.push_back(sg > 0 ? sg : sn > 0 ? sn : 1e-6);
      obs.plant_use.push_back(sp);
      obs.noise.push_back(sn);
      obs.needs_accel = obs.needs_accel || plant_model->sensors()[sp].level == Level::acceleration;
    }
    // the estimate starts where the trajectory does (the robot is there), in --model's terms
    c.q0 = model->initial_q();
    c.v0 = model->initial_v();
    for (int j = 0; j < model->nq(); ++j) {
      const int cq0 = find_col(tr, model->coordinates()[j]);
      const int cv0 = find_col(tr, model->coordinates()[j] + "_dot");
      if (cq0 >= 0) c.q0[j] = tr.data(0, cq0);
      if (cv0 >= 0) c.v0[j] = tr.data(0, cv0);
    }
    obs.est = std::make_unique<Estimator>(model, c);
    for (int s = 0; s < model->ny(); ++s) {
      const int sp = plant_model->sensor_index(model->sensors()[s].name);
      if (sp >= 0) obs.compare_est.push_back(s), obs.compare_plant.push_back(sp);
    }
    obs.err_max.assign(obs.compare_est.size(), 0.0);
    obs.err_sq.assign(obs.compare_est.size(), 0.0);
    obs.y_meas = Vec::Zero(static_cast<Eigen::Index>(c.use.size()));
    obs.ys = Vec::Zero(model->ny());
    obs.sy = Vec::Zero(model->ny());
    obs.plant_acc = Vec::Zero(n);
    if (!(a.estimate_rate > 0 && a.estimate_rate <= a.rate))
      throw InputError("--estimate-rate " + num_text(a.estimate_rate) +
                       ": expected a rate > 0 and at most --rate " + num_text(a.rate));
    obs.every = std::max(1L, std::lround(a.rate / a.estimate_rate));
    obs.ring.resize(256);
    for (auto& slot : obs.ring) {
      slot.x = Vec::Zero(obs.est->n());
      slot.sigma_x = Vec::Zero(obs.est->n());
      slot.y = Vec::Zero(model->ny());
      slot.sigma_y = Vec::Zero(model->ny());
    }
  }
  for (int i = 0; i < nu; ++i)
    if (!std::isfinite(kp[i]) || !std::isfinite(kd[i]))
      throw Refused("the gains of input " + model->inputs()[i] + " are not finite (kp " +
                    num_text(kp[i]) + ", kd " + num_text(kd[i]) + ")");
  check_inputs(a, tr, cu, *model, dt_tr);
  check_equations(a, tr, *model, msg.method(), ct, cu, dt_tr);
  // Divergence guard: the collocated coordinates must stay within this of their references.
  std::vector<double> guard(nu);
  for (int i = 0; i < nu; ++i) {
    const double range = tr.data.col(cq[i]).maxCoeff() - tr.data.col(cq[i]).minCoeff();
    guard[i] = a.max_tracking_error > 0 ? a.max_tracking_error : 0.2 * range + 0.01;
  }
  long stopped_at = -1;
  int stop_reason_input = -1;
  double stop_value = 0;

  // The publisher of the estimates: drains the ring the loop fills (allocations happen here).
  std::atomic<bool> loop_done{false};
  long published = 0;
  std::thread publisher;
  // (joined however the loop ends: an exception must not destroy a joinable thread)
  struct JoinAtExit {
    std::atomic<bool>& done;
    std::thread& thread;
    ~JoinAtExit() {
      done.store(true, std::memory_order_release);
      if (thread.joinable()) thread.join();
    }
  } join_at_exit{loop_done, publisher};
  if (obs.est) {
    publisher = std::thread([&] {
      flexinv_msgs::Estimate e;
      e.trajectory_id(a.trajectory_id);
      e.controller_id(host_process_id());
      e.method(a.observer);
      e.coordinate_names(model->coordinates());
      std::vector<std::string> sn;
      for (const Sensor& s : model->sensors()) sn.push_back(s.name);
      e.sensor_names(sn);
      const bool ekf = a.observer == "ekf";
      for (;;) {
        const bool last = loop_done.load(std::memory_order_acquire);
        const long h = obs.head.load(std::memory_order_acquire);
        for (long i = obs.tail.load(std::memory_order_relaxed); i < h; ++i) {
          const Observer::Slot& slot = obs.ring[static_cast<size_t>(i) % obs.ring.size()];
          e.t(slot.t);
          e.tick(static_cast<uint64_t>(slot.tick));
          e.x(std::vector<double>(slot.x.data(), slot.x.data() + slot.x.size()));
          e.y(std::vector<double>(slot.y.data(), slot.y.data() + slot.y.size()));
          if (ekf) {
            e.sigma_x(std::vector<double>(slot.sigma_x.data(),
                                          slot.sigma_x.data() + slot.sigma_x.size()));
            e.sigma_y(std::vector<double>(slot.sigma_y.data(),
                                          slot.sigma_y.data() + slot.sigma_y.size()));
          }
          estimate_writer->write(&e);
          ++published;
          obs.tail.store(i + 1, std::memory_order_release);
        }
        if (last && obs.tail.load() >= obs.head.load()) break;
        std::this_thread::sleep_for(std::chrono::milliseconds(2));
      }
    });
  }
  std::mt19937_64 noise_rng(a.noise_seed);
  std::normal_distribution<double> normal(0.0, 1.0);

  // 3. The loop: nothing below allocates.
  const double period = 1.0 / a.rate;
  const long ticks = static_cast<long>(std::floor((t1 - t0) / period)) + 1;
  std::vector<double> jitter_us(static_cast<size_t>(ticks), 0.0);
  if (obs.est) obs.step_us.assign(static_cast<size_t>(ticks), 0.0);
  std::vector<double> ff(nu), ref_q(nu), ref_v(nu);
  long overruns = 0;
  g_allocs = 0;
  g_count_allocs = true;
  timespec next;
  clock_gettime(CLOCK_MONOTONIC, &next);
  const timespec start = next;
  for (long k = 0; k < ticks; ++k) {
    const double t = t0 + k * period;
    // feedforward and references, linearly interpolated on the trajectory grid
    const double x = std::clamp((t - t0) / dt_tr, 0.0, double(N - 1));
    const Eigen::Index i0 = std::min<Eigen::Index>(static_cast<Eigen::Index>(x), N - 2);
    const double f = x - double(i0);
    for (int i = 0; i < nu; ++i) {
      ff[i] = (1 - f) * tr.data(i0, cu[i]) + f * tr.data(i0 + 1, cu[i]);
      ref_q[i] = (1 - f) * tr.data(i0, cq[i]) + f * tr.data(i0 + 1, cq[i]);
      ref_v[i] = (1 - f) * tr.data(i0, cv[i]) + f * tr.data(i0 + 1, cv[i]);
      P.u[i] = ff[i] + kp[i] * (ref_q[i] - P.q[jq[i]]) + kd[i] * (ref_v[i] - P.v[jq[i]]);
      const double e = std::abs(ref_q[i] - P.q[jq[i]]);
      if (!(e <= guard[i]) || !std::isfinite(P.u[i]) || std::abs(P.u[i]) > a.max_input) {
        // (the commanded input may exceed a saturation limit: the actuator clamps it; only
        // --max-input stops the playback)
        stopped_at = k;  // (the reason is formatted after the loop: no allocation here)
        stop_reason_input = i;
        stop_value = P.u[i];
      }
    }
    if (stopped_at >= 0) {
      P.u.setZero();
      break;
    }
    // compare the plant's position sensors with the trajectory at this tick (they do not depend
    // on the accelerations, so none are computed for them)
    plant_model->outputs(P.q.data(), P.v.data(), P.zero.data(), P.y.data());
    for (size_t s = 0; s < ys.size(); ++s) {
      const double ref = (1 - f) * tr.data(i0, yc[s]) + f * tr.data(i0 + 1, yc[s]);
      const double e = std::abs(P.y[ys[s]] - ref);
      err_max[s] = std::max(err_max[s], e);
      err_sq[s] += e * e;
    }
    if (obs.est) {
      // the plant's measured sensors at this tick (before its step), with the simulated noise;
      // the observer's own time (step, sensors, the copy into the ring) is what step_us counts
      timespec o0, o1;
      double spent_ns = 0;
      auto lap = [&] {
        clock_gettime(CLOCK_MONOTONIC, &o1);
        spent_ns += double(o1.tv_sec - o0.tv_sec) * 1e9 + double(o1.tv_nsec - o0.tv_nsec);
      };
      const double* acc = P.zero.data();
      if (obs.needs_accel) {
        P.accel(P.q, P.v, obs.plant_acc);
        acc = obs.plant_acc.data();
        plant_model->outputs(P.q.data(), P.v.data(), acc, P.y.data());
      }
      for (size_t j = 0; j < obs.plant_use.size(); ++j)
        obs.y_meas[static_cast<Eigen::Index>(j)] =
            P.y[obs.plant_use[j]] + (obs.noise[j] > 0 ? obs.noise[j] * normal(noise_rng) : 0.0);
      clock_gettime(CLOCK_MONOTONIC, &o0);
      obs.est->step(t - t0, P.u.data(), obs.y_meas.data());
      lap();
      if (k % obs.every == 0) {
        clock_gettime(CLOCK_MONOTONIC, &o0);
        obs.est->sensors(t - t0, P.u.data(), obs.ys, obs.sy);
        lap();
        if (!obs.needs_accel) {  // the plant's sensors with its accelerations, to compare
          P.accel(P.q, P.v, obs.plant_acc);
          plant_model->outputs(P.q.data(), P.v.data(), obs.plant_acc.data(), P.y.data());
        }
        for (size_t i = 0; i < obs.compare_est.size(); ++i) {
          const double e = std::abs(obs.ys[obs.compare_est[i]] - P.y[obs.compare_plant[i]]);
          obs.err_max[i] = std::max(obs.err_max[i], e);
          obs.err_sq[i] += e * e;
        }
        ++obs.compared;
        clock_gettime(CLOCK_MONOTONIC, &o0);
        const long h = obs.head.load(std::memory_order_relaxed);
        if (h - obs.tail.load(std::memory_order_acquire) < static_cast<long>(obs.ring.size())) {
          Observer::Slot& slot = obs.ring[static_cast<size_t>(h) % obs.ring.size()];
          slot.t = t;
          slot.tick = k;
          slot.x = obs.est->x();
          slot.sigma_x = obs.est->P().diagonal().cwiseMax(0.0).cwiseSqrt();
          slot.y = obs.ys;
          slot.sigma_y = obs.sy;
          obs.head.store(h + 1, std::memory_order_release);
        } else {
          obs.dropped.fetch_add(1, std::memory_order_relaxed);  // the publisher fell behind
        }
        lap();
      }
      obs.step_us[static_cast<size_t>(k)] = spent_ns / 1e3;
    }
    for (int sub = 0; sub < a.substeps; ++sub) P.step(period / a.substeps);
    // wait for the next tick
    next.tv_nsec += static_cast<long>(period * 1e9);
    while (next.tv_nsec >= 1000000000L) next.tv_nsec -= 1000000000L, ++next.tv_sec;
    timespec now;
    clock_gettime(CLOCK_MONOTONIC, &now);
    if (now.tv_sec > next.tv_sec || (now.tv_sec == next.tv_sec && now.tv_nsec > next.tv_nsec))
      ++overruns;
    else
      clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &next, nullptr);
    clock_gettime(CLOCK_MONOTONIC, &now);
    jitter_us[static_cast<size_t>(k)] =
        ((now.tv_sec - next.tv_sec) * 1e9 + (now.tv_nsec - next.tv_nsec)) / 1e3;
  }
  g_count_allocs = false;
  loop_done.store(true, std::memory_order_release);
  if (publisher.joinable()) publisher.join();
  // Reliable delivery needs the writer alive until its last samples are acknowledged: exiting
  // at once lost the final estimate to a subscriber on a loaded machine (CI).
  if (estimate_writer)
    estimate_writer->wait_for_acknowledgments(eprosima::fastrtps::Duration_t(2.0));
  std::string stop_reason;
  if (stopped_at >= 0) {
    const int i = stop_reason_input;
    const double tk = t0 + double(stopped_at) * period;
    stop_reason = "divergence guard at t = " + num_text(tk) + " s (tick " +
                  std::to_string(stopped_at) + "): input " + model->inputs()[i] + " = " +
                  num_text(stop_value) + ", coordinate " + plant_model->coordinates()[jq[i]] +
                  " = " + num_text(P.q[jq[i]]) + " (tracking bound " + num_text(guard[i]) +
                  ", input bound " + num_text(a.max_input) +
                  "); inputs set to zero and the playback stopped";
  }
  timespec end;
  clock_gettime(CLOCK_MONOTONIC, &end);
  const double wall = (end.tv_sec - start.tv_sec) + (end.tv_nsec - start.tv_nsec) / 1e9;

  // 4. Report (of the ticks played).
  const long played = stopped_at >= 0 ? stopped_at : ticks;
  std::vector<double> js(jitter_us.begin(), jitter_us.begin() + std::max(1L, played));
  std::sort(js.begin(), js.end());
  double mean = 0;
  for (double j : js) mean += j;
  mean /= double(js.size());
  nlohmann::json j;
  j["trajectory_id"] = a.trajectory_id;
  j["ticks"] = played;
  if (stopped_at >= 0) j["stopped"] = stop_reason;
  j["rate_hz"] = a.rate;
  j["wall_time_s"] = wall;
  j["overruns"] = overruns;
  j["jitter_us"] = {{"mean", mean},
                    {"p99", js[static_cast<size_t>(0.99 * double(js.size() - 1))]},
                    {"max", js.back()}};
  j["allocations_in_loop"] = g_allocs.load();
  j["gains"] = {{"kp", kp}, {"kd", kd}};
  for (size_t s = 0; s < ys.size(); ++s)
    j["tracking_error"][plant_model->sensors()[ys[s]].name] = {
        {"max", err_max[s]}, {"rms", std::sqrt(err_sq[s] / double(std::max(1L, played)))}};
  if (obs.est) {
    std::vector<double> st(obs.step_us.begin(), obs.step_us.begin() + std::max(1L, played));
    std::sort(st.begin(), st.end());
    double sm = 0;
    for (double x : st) sm += x;
    nlohmann::json o = {{"method", a.observer},
                        {"use", a.use},
                        {"substeps", obs.est->substeps()},
                        {"estimate_rate_hz", a.rate / double(obs.every)},
                        {"published", published},
                        {"dropped", obs.dropped.load()},
                        {"step_us",
                         {{"mean", sm / double(st.size())},
                          {"p99", st[static_cast<size_t>(0.99 * double(st.size() - 1))]},
                          {"max", st.back()}}}};
    for (size_t i = 0; i < obs.compare_est.size(); ++i)
      o["estimate_error"][model->sensors()[obs.compare_est[i]].name] = {
          {"max", obs.err_max[i]},
          {"rms", std::sqrt(obs.err_sq[i] / double(std::max(1L, obs.compared)))}};
    j["observer"] = o;
  }
  if (a.json) {
    std::cout << j.dump(2) << "\n";
  } else {
    std::printf("played %s: %ld ticks at %g Hz in %.3f s, %ld overruns\n", a.trajectory_id.c_str(),
                played, a.rate, wall, overruns);
    std::printf("jitter [us]: mean %.1f  p99 %.1f  max %.1f;  allocations in loop: %ld\n", mean,
                j["jitter_us"]["p99"].get<double>(), js.back(), g_allocs.load());
    for (size_t s = 0; s < ys.size(); ++s)
      std::printf("tracking %-12s max %.3e  rms %.3e\n", plant_model->sensors()[ys[s]].name.c_str(),
                  err_max[s], std::sqrt(err_sq[s] / double(std::max(1L, played))));
    if (obs.est) {
      std::printf("observer %s on %s: step mean %.1f us, p99 %.1f us; %ld estimates published\n",
                  a.observer.c_str(), join(a.use).c_str(),
                  j["observer"]["step_us"]["mean"].get<double>(),
                  j["observer"]["step_us"]["p99"].get<double>(), published);
      for (size_t i = 0; i < obs.compare_est.size(); ++i)
        std::printf("estimate %-12s max %.3e  rms %.3e\n",
                    model->sensors()[obs.compare_est[i]].name.c_str(), obs.err_max[i],
                    std::sqrt(obs.err_sq[i] / double(std::max(1L, obs.compared))));
    }
  }
  if (stopped_at >= 0) {
    std::cerr << "stopped: " << stop_reason << "\n";
    return 3;
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  // (as flexinv: ROS 2's discovery-server variable would send to an address not given here)
  ::unsetenv("ROS_DISCOVERY_SERVER");
  CLI::App app{"flexinv-controller: play a trajectory from the DDS service with PD feedback"};
  Args a;
  app.add_option("--trajectory", a.trajectory_id, "trajectory id to subscribe to")->required();
  app.add_option("--model", a.model, "model the trajectory was computed for (YAML)")
      ->required()
      ->check(CLI::ExistingFile);
  app.add_option("--plant", a.plant, "truth model to simulate (default: --model)")
      ->check(CLI::ExistingFile);
  app.add_option("--domain", a.domain, "DDS domain id")
      ->capture_default_str()
      ->check(CLI::Range(0, 232));
  flexinv::cli::add_network_options(&app, a.net);
  app.add_option("--secure", a.secure,
                 "DDS Security: this participant's directory from scripts/make-lab-pki")
      ->check(CLI::ExistingDirectory);
  app.add_option("--rate", a.rate, "control rate [Hz]")
      ->capture_default_str()
      ->check(flexinv::cli::number_in(10.0, 20000.0));
  app.add_option("--bandwidth", a.bandwidth, "PD bandwidth for the default gains [Hz]")
      ->capture_default_str()
      ->check(flexinv::cli::positive_number());
  app.add_option("--kp", a.kp, "proportional gain (overrides --bandwidth)")
      ->check(flexinv::cli::non_negative_number());
  app.add_option("--kd", a.kd, "derivative gain (overrides --bandwidth)")
      ->check(flexinv::cli::non_negative_number());
  app.add_option("--substeps", a.substeps, "RK4 substeps of the plant per tick")
      ->capture_default_str()
      ->check(CLI::Range(1, 100));
  app.add_option("--wait", a.wait, "wait this long for the trajectory [s]")
      ->capture_default_str()
      ->check(flexinv::cli::non_negative_number());
  app.add_flag("--json", a.json, "print the report as JSON");
  app.add_option("--expect-rate", a.expect_rate, "the trajectory's sample rate [Hz] (default: any)")
      ->check(flexinv::cli::non_negative_number());
  app.add_option("--max-duration", a.max_duration, "longest trajectory played [s]")
      ->capture_default_str()
      ->check(flexinv::cli::positive_number());
  app.add_option("--max-input", a.max_input,
                 "largest |input| played and commanded (default: the model's actuator_saturation "
                 "limits, where it has them)")
      ->check(flexinv::cli::positive_number());
  app.add_option("--max-input-rate", a.max_input_rate, "largest |d input / dt| played [1/s]")
      ->check(flexinv::cli::positive_number());
  app.add_option("--max-residual", a.max_residual,
                 "largest equation residual along the trajectory, relative (0: no check)")
      ->capture_default_str()
      ->check(flexinv::cli::non_negative_number());
  app.add_option("--max-tracking-error", a.max_tracking_error,
                 "divergence guard on the collocated coordinates (default: 0.2 x range + 0.01)")
      ->check(flexinv::cli::positive_number());
  app.add_option("--observer", a.observer,
                 "estimate the state in the loop: ekf | high_gain (docs/estimate.md)")
      ->check(CLI::IsMember({"ekf", "high_gain"}));
  app.add_option("--use", a.use, "the plant's sensors the observer measures (comma-separated)")
      ->delimiter(',');
  app.add_option("--sensor-noise", a.sensor_noise,
                 "white noise added to a measured sensor of the plant, name=σ")
      ->delimiter(',');
  app.add_option("--sigma", a.sigma,
                 "the observer's measurement σ of a sensor, name=σ (default: its --sensor-noise, "
                 "else 1e-6)")
      ->delimiter(',');
  app.add_option("--process-noise", a.process_noise, "the observer's process noise γ [W]")
      ->capture_default_str()
      ->check(flexinv::cli::positive_number());
  app.add_option("--decay-rate", a.decay_rate, "high_gain: prescribed error decay rate α [1/s]")
      ->capture_default_str()
      ->check(flexinv::cli::positive_number());
  app.add_option("--estimate-subscribers", a.estimate_subscribers,
                 "with --observer: wait (within --wait) for this many readers of flexinv/estimate "
                 "before the first tick, so that they receive every estimate")
      ->capture_default_str()
      ->check(CLI::Range(0, 1000));
  app.add_option("--estimate-rate", a.estimate_rate,
                 "publish the estimate on flexinv/estimate at this rate [Hz]")
      ->capture_default_str()
      ->check(flexinv::cli::positive_number());
  app.add_option("--noise-seed", a.noise_seed, "seed of the simulated sensor noise")
      ->capture_default_str();
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    int code = app.exit(e);
    if (code != 0) std::cerr << "hint: run 'flexinv-controller --help'\n";
    return code ? 2 : 0;
  }
  try {
    return run(a);
  } catch (const Refused& e) {
    std::cerr << "refused: " << e.what() << "\n";
    return 3;
  } catch (const flexinv::InputError& e) {
    std::cerr << "error: " << e.what() << "\n";
    return 2;
  } catch (const std::invalid_argument& e) {  // a network option (service/network.hpp)
    std::cerr << "error: " << e.what() << "\n";
    return 2;
  } catch (const std::exception& e) {
    std::cerr << "error: " << e.what() << "\n";
    return 1;
  }
}

// The DDS service with real processes on loopback, each test on its own domain id: bit-identical
// results, late-joining controllers, large trajectories, concurrency, error replies, killed
// clients and servers, crash safety of the store.
#include <gtest/gtest.h>

#include <atomic>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <thread>

#include <fastrtps/types/TypeObjectFactory.h>
#include "flexinv.h"
#include "problems/errors.hpp"
#include "problems/request.hpp"
#include "problems/signal.hpp"
#include "process.hpp"
#include "service/bus.hpp"
#include "service/client.hpp"
#include "service/codec.hpp"
#include "service/export.hpp"
#include "service/store.hpp"
#include "service_support.hpp"
#include "solvers/inversion/invert.hpp"

#include <hdf5.h>
#include <matio.h>
#include <sqlite3.h>

using namespace flexinv;
using namespace flexinv::service;
using flexinv::test::Process;
using namespace flexinv::test;

namespace {

// A temsrad request moving the tip to `end` (small and fast: 100 Hz, no replay).
flexinv_msgs::Request small_request(double end) {
  std::ostringstream y;
  y.precision(17);
  y << "model: " << ex("models/temsrad_arm.yaml") << "\nmethod: rigid\noutput: theta_tip\n"
    << "path: {type: rest_to_rest, start: [0], end: [" << end << "], duration: 0.5}\n"
    << "sample_rate: 100\noptions: {replay: false}\n";
  RequestParts parts = request_parts(Field::load_string(y.str(), "<test>"));
  flexinv_msgs::Request m;
  to_msg(parts, m);
  return m;
}

// A Spong-arm request whose size (and solve time) grows with duration × rate.
std::string spong_request(const std::string& path, double duration_s, int rate_hz,
                          bool replay = true) {
  std::ofstream(path) << "model: " << ex("models/spong_2link.yaml") << "\n"
                      << "method: rigid\noutput: [x_tip, y_tip]\n"
                      << "path: {type: rest_to_rest, start: [1.5, 0.2], end: [1.0, 0.8], duration: "
                      << duration_s << "}\npost_actuation: 1.0\nsample_rate: " << rate_hz << "\n"
                      << (replay ? "" : "options: {replay: false}\n");
  return path;
}

// A long Spong-arm request (30 s at 4 kHz) as a message, to have one in flight.
flexinv_msgs::Request long_request(const std::string& id) {
  RequestParts big = request_parts(Field::load_string(
      "model: " + ex("models/spong_2link.yaml") +
          "\nmethod: rigid\noutput: [x_tip, y_tip]\npath: {type: rest_to_rest, start: [1.5, 0.2], "
          "end: [1.0, 0.8], duration: 30}\nsample_rate: 4000\n",
      "<big>"));
  flexinv_msgs::Request m;
  to_msg(big, m);
  m.request_id(id);
  return m;
}

double last_value(const flexinv_msgs::Reply& r, const std::string& column) {
  Table2D t = from_msg(r.trajectory());
  for (size_t c = 0; c < t.columns.size(); ++c)
    if (t.columns[c] == column) return t.data(t.data.rows() - 1, static_cast<Eigen::Index>(c));
  return NAN;
}

// A rigid TEMSRAD request of `rows` samples (17 columns: 136 bytes a row), no replay.
flexinv_msgs::Request temsrad_rows(long rows, double end) {
  std::ostringstream y;
  y.precision(17);
  y << "model: " << ex("models/temsrad_arm.yaml") << "\nmethod: rigid\noutput: theta_tip\n"
    << "path: {type: rest_to_rest, start: [0], end: [" << end << "], duration: 1.0}\n"
    << "sample_rate: " << (rows - 1) << "\noptions: {replay: false}\n";
  RequestParts parts = request_parts(Field::load_string(y.str(), "<test>"));
  flexinv_msgs::Request m;
  to_msg(parts, m);
  return m;
}

// The data-sharing segments (/dev/shm/fast_datasharing_<GUID prefix>_<entity id>) of the
// participant `guid` that process `pid` maps: a writer's pool, a reader's notice segment.
std::set<std::string> pools_of(pid_t pid, const std::string& guid) {
  std::set<std::string> out;
  std::ifstream maps("/proc/" + std::to_string(pid) + "/maps");
  const std::string stem = "/dev/shm/fast_datasharing_" + guid + "_";
  for (std::string line; std::getline(maps, line);)
    if (const auto at = line.find(stem); at != std::string::npos)
      out.insert(line.substr(at, line.find(' ', at) - at));
  return out;
}

// The reply is "ok" and its trajectory the local solve of m, value by value.
bool same_as_local(const flexinv_msgs::Reply& r, const flexinv_msgs::Request& m) {
  InversionResult local = invert(load_request_parts(from_msg(m), "<local>"));
  Table2D t = from_msg(r.trajectory());
  Table2D l = table_of(local.trajectory);
  return r.status() == "ok" && t.columns == l.columns && t.data.rows() == l.data.rows() &&
         (t.data - l.data).cwiseAbs().maxCoeff() == 0.0;
}

}  // namespace

TEST(Service, RequestOverDdsIsBitIdenticalToSolveAndCached) {
  const int dom = 101;
  for (const char* f : {"lab.db", "lab.db-wal", "lab.db-shm"})
    std::filesystem::remove(tmp("ident", f));
  Process srv = server(dom, tmp("ident", "server.log"),
                       {"--store", tmp("ident", "lab.db"), "--workers", "2"});
  const std::string a = tmp("ident", "request.csv"), b = tmp("ident", "solve.csv"),
                    c = tmp("ident", "cached.csv");
  Process r1 = run({"request", ex("requests/spong_rigid.yaml"), "--domain", std::to_string(dom),
                    "-o", a, "--json", "--quiet"},
                   tmp("ident", "r1.log"));
  ASSERT_EQ(r1.wait(60), 0) << r1.output();
  Process s = run({"solve", ex("requests/spong_rigid.yaml"), "-o", b}, tmp("ident", "s.log"));
  ASSERT_EQ(s.wait(60), 0) << s.output();
  EXPECT_EQ(slurp(a), slurp(b)) << "the DDS trajectory differs from flexinv solve";
  EXPECT_GT(slurp(a).size(), 100000u);
  Process r2 = run({"request", ex("requests/spong_rigid.yaml"), "--domain", std::to_string(dom),
                    "-o", c, "--json", "--quiet"},
                   tmp("ident", "r2.log"));
  ASSERT_EQ(r2.wait(60), 0) << r2.output();
  EXPECT_NE(r2.output().find("\"cache_hit\": true"), std::string::npos) << r2.output();
  EXPECT_NE(r1.output().find("\"cache_hit\": false"), std::string::npos) << r1.output();
  EXPECT_EQ(slurp(c), slurp(b)) << "the stored trajectory differs from flexinv solve";
  srv.kill(SIGTERM);
  EXPECT_EQ(srv.wait(20), 0) << srv.output();
}

// The servo-constraint and stable inversions over DDS: bit-identical to flexinv solve, served
// again from the store (their summaries, with method-specific numbers, survive the round trip),
// and a non-minimum-phase dae request answered with its reason.
TEST(Service, DaeBvpAndOptimalOverDdsAreBitIdenticalCachedAndRefusedWithTheReason) {
  const int dom = 112;
  for (const char* f : {"lab.db", "lab.db-wal", "lab.db-shm"})
    std::filesystem::remove(tmp("servo", f));
  Process srv = server(dom, tmp("servo", "server.log"), {"--store", tmp("servo", "lab.db")});
  for (const std::string req : {"requests/temsrad_tip_bvp.yaml", "requests/temsrad_hub_dae.yaml",
                                "requests/temsrad_tip_optimal.yaml"}) {
    const std::string a = tmp("servo", "request.csv"), b = tmp("servo", "solve.csv"),
                      c = tmp("servo", "cached.csv");
    Process r1 = run({"request", ex(req), "--domain", std::to_string(dom), "-o", a, "--quiet"},
                     tmp("servo", "r1.log"));
    ASSERT_EQ(r1.wait(120), 0) << r1.output();
    Process s = run({"solve", ex(req), "-o", b}, tmp("servo", "s.log"));
    ASSERT_EQ(s.wait(120), 0) << s.output();
    EXPECT_EQ(slurp(a), slurp(b)) << req << ": the DDS trajectory differs from flexinv solve";
    Process r2 =
        run({"request", ex(req), "--domain", std::to_string(dom), "-o", c, "--json", "--quiet"},
            tmp("servo", "r2.log"));
    ASSERT_EQ(r2.wait(120), 0) << r2.output();
    EXPECT_NE(r2.output().find("\"cache_hit\": true"), std::string::npos) << r2.output();
    const bool servo = req.find("optimal") == std::string::npos;
    EXPECT_NE(r2.output().find(servo ? "\"internal_dynamics_dim\"" : "\"ipopt_iterations\""),
              std::string::npos)
        << r2.output();
    EXPECT_EQ(slurp(c), slurp(b)) << req << ": the stored trajectory differs";
  }
  Process bad = run(
      {"request", ex("requests/temsrad_tip_dae.yaml"), "--domain", std::to_string(dom), "--quiet"},
      tmp("servo", "bad.log"));
  EXPECT_EQ(bad.wait(120), 1) << bad.output();
  EXPECT_NE(bad.output().find("non-minimum phase"), std::string::npos) << bad.output();
  EXPECT_NE(bad.output().find("method: bvp"), std::string::npos) << bad.output();
  srv.kill(SIGTERM);
  EXPECT_EQ(srv.wait(20), 0) << srv.output();
}

// Each request through a server on domain `dom` and by flexinv solve: the same CSV, bit for bit.
static void expect_dds_equals_solve(int dom, const std::string& tag,
                                    const std::vector<std::string>& reqs) {
  Process srv = server(dom, tmp(tag, "server.log"));
  for (const std::string& req : reqs) {
    const std::string a = tmp(tag, "request.csv"), b = tmp(tag, "solve.csv");
    Process r = run({"request", ex(req), "--domain", std::to_string(dom), "-o", a, "--quiet"},
                    tmp(tag, "r.log"));
    ASSERT_EQ(r.wait(120), 0) << r.output();
    Process s = run({"solve", ex(req), "-o", b}, tmp(tag, "s.log"));
    ASSERT_EQ(s.wait(120), 0) << s.output();
    EXPECT_EQ(slurp(a), slurp(b)) << req << ": the DDS trajectory differs from flexinv solve";
  }
  srv.kill(SIGTERM);
  EXPECT_EQ(srv.wait(20), 0) << srv.output();
}

// A model with a kinematic loop (issue #19): the lambda robot's rigid and stable inversions.
TEST(Service, ClosedLoopLambdaRobotOverDdsIsBitIdenticalToSolve) {
  expect_dds_equals_solve(135, "lambda",
                          {"requests/lambda_line_rigid.yaml", "requests/lambda_line_bvp.yaml"});
}

// A spatial arm from a URDF (#20): the request carries the URDF (urdf_xml), the server needs no
// file — torques and motor commands.
TEST(Service, SpatialArmFromUrdfOverDdsIsBitIdenticalToSolve) {
  expect_dds_equals_solve(136, "sawyer",
                          {"requests/sawyer_dae.yaml", "requests/sawyer_pd_dae.yaml"});
}

TEST(Service, LateControllerReceivesThePublishedTrajectoryAndPlaysIt) {
  const int dom = 102;
  Process srv = server(dom, tmp("late", "server.log"));
  Process r = run({"request", ex("requests/temsrad_rigid.yaml"), "--domain", std::to_string(dom),
                   "--trajectory-id", "temsrad-late", "--quiet"},
                  tmp("late", "r.log"));
  ASSERT_EQ(r.wait(60), 0) << r.output();
  // The controller starts only now, after the trajectory was published.
  Process ctl({kController, "--domain", std::to_string(dom), "--trajectory", "temsrad-late",
               "--model", ex("models/temsrad_arm.yaml"), "--rate", "1000", "--json"},
              tmp("late", "ctl.log"));
  ASSERT_EQ(ctl.wait(60), 0) << ctl.output();
  auto j = nlohmann::json::parse(ctl.output().substr(ctl.output().find('{')));
  EXPECT_EQ(j["ticks"].get<long>(), 2001);  // 2 s of trajectory at 1 kHz
  EXPECT_EQ(j["allocations_in_loop"].get<long>(), 0);
  // Rigid feedforward on the flexible link: the hub follows closely, the tip rings.
  EXPECT_LT(j["tracking_error"]["theta_hub"]["max"].get<double>(), 0.05);
  EXPECT_GT(j["tracking_error"]["w_tip"]["max"].get<double>(), 1e-5);
  // An unknown trajectory id is a clear error after the wait.
  Process none({kController, "--domain", std::to_string(dom), "--trajectory", "nope", "--model",
                ex("models/temsrad_arm.yaml"), "--wait", "1"},
               tmp("late", "none.log"));
  EXPECT_EQ(none.wait(30), 1);
  EXPECT_NE(none.output().find("no trajectory 'nope' on domain 102"), std::string::npos);
}

// #21 online: the controller runs an observer in its loop (allocation-free, still counted),
// publishes the estimate on flexinv/estimate keyed by the trajectory id, and every published
// estimate reaches a subscriber with names, values and (EKF) ±σ; the estimated tip deflection,
// which the controller does not measure, follows the plant's within a few % of its swing. The
// loop's jitter with and without the observer is in the report (bench: not asserted).
TEST(Service, ControllerObserverPublishesItsEstimateOnTheBus) {
  const int dom = 137;
  Process srv = server(dom, tmp("observer", "server.log"));
  Process r = run({"request", ex("requests/temsrad_rigid.yaml"), "--domain", std::to_string(dom),
                   "--trajectory-id", "temsrad-observed", "--quiet"},
                  tmp("observer", "r.log"));
  ASSERT_EQ(r.wait(60), 0) << r.output();
  Bus bus(dom, "", "estimate-subscriber");
  auto* reader = bus.reader(bus.estimate_topic(), reader_qos(true, 0, Durability::volatile_));
  for (const std::string method : {"ekf", "high_gain"}) {
    Process ctl({kController,
                 "--domain",
                 std::to_string(dom),
                 "--trajectory",
                 "temsrad-observed",
                 "--model",
                 ex("models/temsrad_arm.yaml"),
                 "--rate",
                 "1000",
                 "--observer",
                 method,
                 "--use",
                 "theta_hub,eps_base",
                 "--sensor-noise",
                 "theta_hub=1e-5,eps_base=2e-7",
                 "--estimate-rate",
                 "100",
                 "--estimate-subscribers",
                 "1",
                 "--json"},
                tmp("observer", method + ".log"));
    ASSERT_EQ(ctl.wait(60), 0) << ctl.output();
    auto j = nlohmann::json::parse(ctl.output().substr(ctl.output().find('{')));
    EXPECT_EQ(j["allocations_in_loop"].get<long>(), 0);
    const auto& o = j["observer"];
    EXPECT_EQ(o["published"].get<long>(), 201);  // 2 s at 100 Hz, from tick 0
    EXPECT_EQ(o["dropped"].get<long>(), 0);
    const double swing = j["tracking_error"]["w_tip"]["max"].get<double>();  // rigid ff: rings
    EXPECT_LT(o["estimate_error"]["w_tip"]["max"].get<double>(), 0.05 * swing) << o.dump();
    std::printf("%s: step mean %.1f us p99 %.1f us; jitter p99 %.1f us; w_tip error %.2e of %.2e\n",
                method.c_str(), o["step_us"]["mean"].get<double>(),
                o["step_us"]["p99"].get<double>(), j["jitter_us"]["p99"].get<double>(),
                o["estimate_error"]["w_tip"]["max"].get<double>(), swing);
    // every published estimate, in order, on the bus
    flexinv_msgs::Estimate e;
    eprosima::fastdds::dds::SampleInfo info;
    long got = 0, last_tick = -1;
    bool ordered = true;
    const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(10);
    while (got < 201 && std::chrono::steady_clock::now() < until) {
      reader->wait_for_unread_message(eprosima::fastrtps::Duration_t(0.2));
      while (reader->take_next_sample(&e, &info) == ReturnCode_t::RETCODE_OK) {
        if (!info.valid_data || e.trajectory_id() != "temsrad-observed") continue;
        ++got;
        ordered = ordered && static_cast<long>(e.tick()) > last_tick;
        last_tick = static_cast<long>(e.tick());
        EXPECT_EQ(e.method(), method);
        EXPECT_EQ(e.coordinate_names().size() * 2, e.x().size());
        EXPECT_EQ(e.sensor_names().size(), e.y().size());
        EXPECT_EQ(e.sigma_y().size(), method == "ekf" ? e.y().size() : 0u);
      }
    }
    EXPECT_EQ(got, 201) << method;
    EXPECT_TRUE(ordered);
    EXPECT_EQ(last_tick, 2000);
  }
  // bad observer options: exit code 2 and the reason
  Process bad({kController, "--domain", std::to_string(dom), "--trajectory", "temsrad-observed",
               "--model", ex("models/temsrad_arm.yaml"), "--observer", "ekf", "--use", "elbow"},
              tmp("observer", "bad.log"));
  EXPECT_EQ(bad.wait(60), 2);
  EXPECT_NE(bad.output().find("has no sensor 'elbow'"), std::string::npos) << bad.output();
}

TEST(Service, EightMegabyteTrajectoryArrivesIntactWithProgress) {
  const int dom = 103;
  Process srv = server(dom, tmp("big", "server.log"));
  // with its replay, so that the solve lasts long enough to report progress on the way
  const std::string req = spong_request(tmp("big", "big.yaml"), 10.0, 5000, true);
  ClientOptions co;
  co.domain = dom;
  Client client(co);
  RequestParts parts = request_parts(Field::load_file(req));
  flexinv_msgs::Request m;
  to_msg(parts, m);
  std::vector<double> progress_times;
  const auto t0 = std::chrono::steady_clock::now();
  flexinv_msgs::Reply r = client.solve(m, 120, [&](const flexinv_msgs::Progress&) {
    progress_times.push_back(
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
  });
  const double took = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  ASSERT_EQ(r.status(), "ok") << r.message();
  const size_t bytes = r.trajectory().data().size() * sizeof(double);
  EXPECT_GT(bytes, 8u * 1000 * 1000);
  EXPECT_TRUE(same_as_local(r, m)) << "not the local computation, value by value";
  // progress when the solve starts, then every 0.25 s while it runs (solve, replay and transfer
  // take about 0.7 s here)
  ASSERT_GE(progress_times.size(), took > 1.0 ? 2u : 1u)
      << "a solve must report progress (took " << took << " s)";
  RecordProperty("solve_and_transfer_s", std::to_string(took));
  for (size_t i = 1; i < progress_times.size(); ++i)
    EXPECT_LT(progress_times[i] - progress_times[i - 1], 0.5);
}

// Issue #22: a megabyte reply goes by Fast DDS data sharing (flexinv/reply_shm) to a client of
// this host, one above kSharedReplyBytes as before; both bit-identical to the local solve. The
// pool a killed server leaves in /dev/shm is removed, the pool of a live one is not (and it
// keeps serving through it).
TEST(Service, MegabyteRepliesGoByDataSharingAndAKilledServersPoolIsRemoved) {
  const int dom = 113;
  Process a = server(dom, tmp("datasharing", "a.log"), {"--id", "srv-a"});
  std::set<std::string> pools_a;
  {
    ClientOptions co;
    co.domain = dom;
    Client cl(co);
    ASSERT_TRUE(cl.wait_for_servers(1, 30));
    for (int i = 0; i < 4; ++i) {
      flexinv_msgs::Request m = temsrad_rows(7352, 0.5 + 0.01 * i);  // 1.0 MB
      flexinv_msgs::Reply r = cl.solve(m, 60);
      EXPECT_TRUE(same_as_local(r, m)) << r.status() << ": " << r.message();
      EXPECT_GT(r.trajectory().data().size() * 8, 999'000u);
    }
    // (the first two go on flexinv/reply: the first has the server make the client's pool, the
    // second greets its reader — bus.hpp, server.cpp send_reply)
    const long shared = cl.traffic().shared_memory_replies;
    EXPECT_GE(shared, 2) << "megabyte replies did not come by data sharing";
    flexinv_msgs::Request big = temsrad_rows(40000, 0.4);  // 5.4 MB > kSharedReplyBytes
    flexinv_msgs::Reply r = cl.solve(big, 60);
    EXPECT_TRUE(same_as_local(r, big)) << r.status() << ": " << r.message();
    EXPECT_EQ(cl.traffic().shared_memory_replies, shared) << "a reply beyond the bound";
    EXPECT_EQ(cl.traffic().replies, 5);
    pools_a = pools_of(a.pid(), cl.servers().front().guid);
    ASSERT_FALSE(pools_a.empty()) << "the server maps no data-sharing pool";
    a.kill(SIGKILL);
    a.wait(10);
  }
  for (const auto& f : pools_a) EXPECT_TRUE(std::filesystem::exists(f)) << f << " (kill -9)";
  // a live server with a pool of its own
  Process b = server(dom, tmp("datasharing", "b.log"), {"--id", "srv-b"});
  ClientOptions co;
  co.domain = dom;
  Client cl(co);
  ASSERT_TRUE(cl.wait_for_servers(1, 30));
  for (int i = 0; i < 2; ++i) {
    flexinv_msgs::Request m = temsrad_rows(7352, 0.3 + 0.01 * i);
    EXPECT_TRUE(same_as_local(cl.solve(m, 60), m));
  }
  const std::set<std::string> pools_b = pools_of(b.pid(), cl.servers().front().guid);
  ASSERT_FALSE(pools_b.empty());
  std::this_thread::sleep_for(std::chrono::milliseconds(1500));
  EXPECT_GE(remove_stale_data_sharing_pools(1.0), static_cast<int>(pools_a.size()));
  for (const auto& f : pools_a) EXPECT_FALSE(std::filesystem::exists(f)) << f << " was left";
  for (const auto& f : pools_b) EXPECT_TRUE(std::filesystem::exists(f)) << f << " of a live server";
  const long before = cl.traffic().shared_memory_replies;
  flexinv_msgs::Request m = temsrad_rows(7352, 0.2);
  EXPECT_TRUE(same_as_local(cl.solve(m, 60), m));
  EXPECT_EQ(cl.traffic().shared_memory_replies, before + 1);
  b.kill(SIGTERM);
  EXPECT_EQ(b.wait(20), 0) << b.output();
  for (const auto& f : pools_b) EXPECT_FALSE(std::filesystem::exists(f)) << f << " after SIGTERM";
}

// A reply whose numbers are serialised from where they lie (write_shared_reply: a worker's memfd)
// arrives as the same Reply as one written with them in its matrix — every field, through a real
// data-sharing writer and reader of one participant (which Fast DDS may deliver within the
// process: the serialisation is what is checked here; server and client processes, where it goes
// by data sharing, in MegabyteRepliesGoByDataSharing… and the other megabyte tests); a reply
// whose matrix already has numbers is not written that way.
// The generated constructors' registration of every type object runs once per process
// (service/type_registration.cpp): a factory replaced after the first registration stays without
// flexinv's types however many messages are constructed then — where each constructor registered
// them again, a Reply's construction put them back. (In a process of its own: the factory of the
// test process is left alone.)
TEST(Service, GeneratedTypesRegisterTheirTypeObjectsOncePerProcess) {
  GTEST_FLAG_SET(death_test_style, "threadsafe");
  using eprosima::fastrtps::types::TypeObjectFactory;
  EXPECT_EXIT(
      {
        flexinv_msgs::Reply first;  // the first construction registers, as generated
        const bool registered = TypeObjectFactory::get_instance()->get_type_identifier(
                                    "flexinv_msgs::Reply") != nullptr;
        TypeObjectFactory::delete_instance();
        flexinv_msgs::Reply second;
        flexinv_msgs::Request request;
        const bool again = TypeObjectFactory::get_instance()->get_type_identifier(
                               "flexinv_msgs::Reply") != nullptr;
        std::exit(registered && !again ? 0 : 1 + int(registered) + 2 * int(again));
      },
      ::testing::ExitedWithCode(0), "");
}

TEST(Service, ARepliesNumbersSerialisedFromElsewhereArriveAsTheSameReply) {
  Bus bus(116, "", "rows-elsewhere");
  auto* w = bus.writer(bus.shared_reply_topic(), shared_reply_writer_qos());
  std::string why;
  ASSERT_TRUE(prepare_data_sharing_pool(w, &why)) << why;
  auto* rd = bus.reader(bus.shared_reply_topic(), shared_reply_reader_qos());
  for (int i = 0; i < 200; ++i) {
    eprosima::fastdds::dds::SubscriptionMatchedStatus sm;
    rd->get_subscription_matched_status(sm);
    if (sm.current_count > 0) {
      prepare_data_sharing_reader(sm.last_publication_handle);
      break;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  flexinv_msgs::Reply full;
  full.request_id("q-1");
  full.client_id("c");
  full.server_id("s");
  full.status("ok");
  full.message("a message of odd length: 5 bytes of padding follow");
  full.request_hash("0123456789abcdef");
  full.summary().method("rigid");
  full.summary().path_error_max(1.5e-9);
  flexinv_msgs::Matrix& m = full.trajectory();
  m.name("trajectory");
  m.columns({"t", "u", "q"});
  m.units({"s", "N m", "rad"});
  m.rows(1001);
  m.cols(3);
  for (int k = 0; k < 3003; ++k) m.data().push_back(std::sin(0.37 * k) + 1e-3 * k);
  auto receive = [&] {
    flexinv_msgs::Reply got;
    eprosima::fastdds::dds::SampleInfo info;
    for (int i = 0; i < 100; ++i) {
      rd->wait_for_unread_message(eprosima::fastrtps::Duration_t(0, 100'000'000));
      if (rd->take_next_sample(&got, &info) == ReturnCode_t::RETCODE_OK && info.valid_data)
        return got;
    }
    ADD_FAILURE() << "no reply by data sharing";
    return got;
  };
  ASSERT_TRUE(w->write(&full));
  const flexinv_msgs::Reply plain = receive();
  EXPECT_TRUE(plain == full);
  flexinv_msgs::Reply head = full;
  head.request_id("q-2");
  head.trajectory().data().clear();
  ASSERT_TRUE(fits_shared_reply(head, full.trajectory().data().size()));
  EXPECT_FALSE(fits_shared_reply(head, kSharedReplyBytes / 8));
  EXPECT_TRUE(w->wait_for_acknowledgments(eprosima::fastrtps::Duration_t(5, 0)) ==
              ReturnCode_t::RETCODE_OK);
  ASSERT_TRUE(write_shared_reply(w, head, full.trajectory().data().data(),
                                 full.trajectory().data().size()));
  flexinv_msgs::Reply by_rows = receive();
  EXPECT_EQ(by_rows.request_id(), "q-2");
  by_rows.request_id("q-1");
  EXPECT_TRUE(by_rows == full) << "the reply serialised from elsewhere differs";
  EXPECT_EQ(by_rows.trajectory().data(), full.trajectory().data());
  EXPECT_EQ(by_rows.message(), full.message());
  EXPECT_FALSE(write_shared_reply(w, full, full.trajectory().data().data(), 1))
      << "numbers in two places";
}

// Fast DDS 2.9 lost data-sharing samples under concurrent writes (docs/service.md, *Replies by
// data sharing*): 4 clients x 25 requests of 0.33 MB replies at once, each answered exactly once
// and right, many of them by data sharing.
TEST(Service, ConcurrentLargeRepliesByDataSharingAllArriveOnce) {
  const int dom = 114;
  Process srv =
      server(dom, tmp("dsconc", "server.log"), {"--workers", "2", "--queue", "8", "--quiet"});
  std::atomic<int> ok{0}, wrong{0}, extra{0};
  std::atomic<long> shared{0};
  constexpr int kEach = 25;
  auto client_thread = [&](int c) {
    ClientOptions co;
    co.domain = dom;
    Client cl(co);
    ASSERT_TRUE(cl.wait_for_servers(1, 30));
    const std::string sid = cl.servers().front().id;
    std::map<std::string, double> expect;
    std::map<std::string, flexinv_msgs::Request> sent;
    for (int i = 0; i < kEach; ++i) {
      const double end = 0.01 * (c * kEach + i + 1);
      flexinv_msgs::Request m = temsrad_rows(2400, end);
      m.request_id(cl.new_request_id());
      cl.send(m, sid);  // all at once: the queue overflows and answers busy
      expect[m.request_id()] = end;
      sent[m.request_id()] = m;
    }
    std::set<std::string> done;
    long busy = 0;
    const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(120);
    while (done.size() < expect.size() && std::chrono::steady_clock::now() < until) {
      auto r = cl.next_reply(1.0);
      if (!r) continue;
      if (r->status() == "busy") {  // retry later
        ++busy;
        std::this_thread::sleep_for(std::chrono::milliseconds(5));
        cl.send(sent[r->request_id()], sid);
        continue;
      }
      done.insert(r->request_id());
      const auto e = expect.find(r->request_id());
      if (e == expect.end() || r->status() != "ok" ||
          std::abs(last_value(*r, "theta_tip") - e->second) > 1e-12)
        ++wrong;
      else
        ++ok;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
    if (cl.traffic().replies != kEach + busy) ++extra;
    shared += cl.traffic().shared_memory_replies;
  };
  std::vector<std::thread> ts;
  for (int c = 0; c < 4; ++c) ts.emplace_back(client_thread, c);
  for (auto& t : ts) t.join();
  EXPECT_EQ(ok.load(), 4 * kEach);
  EXPECT_EQ(wrong.load(), 0);
  EXPECT_EQ(extra.load(), 0) << "clients that did not receive each reply exactly once";
  EXPECT_GE(shared.load(), 12) << "too few replies by data sharing to test it";
  RecordProperty("shared_memory_replies", std::to_string(shared.load()));
  EXPECT_TRUE(srv.alive());
}

TEST(Service, TwoHundredConcurrentRequestsFromFourClientsAllAnsweredOnce) {
  const int dom = 104;
  Process srv =
      server(dom, tmp("conc", "server.log"), {"--workers", "2", "--queue", "32", "--quiet"});
  std::atomic<int> wrong{0}, dup{0}, ok{0};
  auto client_thread = [&](int c) {
    ClientOptions co;
    co.domain = dom;
    Client cl(co);
    ASSERT_TRUE(cl.wait_for_servers(1, 20));
    std::map<std::string, double> expect;  // request id → requested end angle
    std::map<std::string, flexinv_msgs::Request> sent;
    const std::string sid = cl.servers().front().id;
    for (int i = 0; i < 50; ++i) {
      const double end = 0.01 * (c * 50 + i + 1);
      flexinv_msgs::Request m = small_request(end);
      m.request_id(cl.new_request_id());
      cl.send(m, sid);  // all at once: the queue overflows and answers busy
      expect[m.request_id()] = end;
      sent[m.request_id()] = m;
    }
    std::set<std::string> done;
    const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(120);
    while (done.size() < 50 && std::chrono::steady_clock::now() < until) {
      auto r = cl.next_reply(1.0);
      if (!r) continue;
      if (r->status() == "busy") {  // retry later
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
        cl.send(sent[r->request_id()], sid);
        continue;
      }
      if (done.count(r->request_id())) ++dup;
      done.insert(r->request_id());
      if (r->status() != "ok" ||
          std::abs(last_value(*r, "theta_tip") - expect[r->request_id()]) > 1e-12)
        ++wrong;
      else
        ++ok;
    }
  };
  std::vector<std::thread> ts;
  for (int c = 0; c < 4; ++c) ts.emplace_back(client_thread, c);
  for (auto& t : ts) t.join();
  EXPECT_EQ(ok.load(), 200);
  EXPECT_EQ(wrong.load(), 0);
  EXPECT_EQ(dup.load(), 0);
  EXPECT_TRUE(srv.alive());
}

// #22: replies only to their requester. 16 clients (each its own participant) send 20 requests
// each at once to one server; every client receives each of its 20 replies exactly once, right,
// and nothing of anyone else's: its replies and progress come in its own partition. A client on
// the shared partition (as before, and as another vendor's client) still gets its answer.
TEST(Service, SixteenClientsEachReceiveOnlyTheirOwnReplies) {
  const int dom = 138;
  // the clients start first: the server, started after them, has the highest participant id on
  // the domain and must still find every one (dds_profile.cpp: maxInitialPeersRange)
  std::atomic<int> created{0};
  constexpr int kClients = 16, kEach = 20;
  std::atomic<int> wrong{0}, missing{0}, foreign{0}, extra{0}, no_progress{0};
  auto client_thread = [&](int c) {
    ClientOptions co;
    co.domain = dom;
    Client cl(co);
    ++created;
    EXPECT_TRUE(cl.per_client_replies());
    ASSERT_TRUE(cl.wait_for_servers(1, 30)) << "client " << c;
    const std::string sid = cl.servers().front().id;
    std::map<std::string, double> expect;
    for (int i = 0; i < kEach; ++i) {
      const double end = 0.001 * (c * kEach + i + 1);
      flexinv_msgs::Request m = small_request(end);
      m.request_id(cl.new_request_id());
      cl.send(m, sid);
      expect[m.request_id()] = end;
    }
    std::set<std::string> done;
    const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(180);
    while (done.size() < expect.size() && std::chrono::steady_clock::now() < until) {
      auto r = cl.next_reply(1.0);
      if (!r) continue;
      done.insert(r->request_id());
      const auto e = expect.find(r->request_id());
      if (e == expect.end() || r->status() != "ok" ||
          std::abs(last_value(*r, "theta_tip") - e->second) > 1e-12)
        ++wrong;
    }
    missing += static_cast<int>(expect.size() - done.size());
    std::this_thread::sleep_for(std::chrono::milliseconds(500));  // anything late would show
    const ClientTraffic t = cl.traffic();
    foreign += static_cast<int>(t.foreign_replies + t.foreign_progress);
    // each reply exactly once (counted before the client drops repeats), and its progress
    if (t.replies != kEach) ++extra;
    if (t.progress < 1) ++no_progress;
  };
  std::vector<std::thread> ts;
  for (int c = 0; c < kClients; ++c) ts.emplace_back(client_thread, c);
  while (created.load() < kClients) std::this_thread::sleep_for(std::chrono::milliseconds(20));
  Process srv =
      server(dom, tmp("perclient", "server.log"), {"--workers", "2", "--queue", "400", "--quiet"});
  for (auto& t : ts) t.join();
  EXPECT_EQ(missing.load(), 0);
  EXPECT_EQ(wrong.load(), 0);
  EXPECT_EQ(foreign.load(), 0) << "replies or progress of other clients reached a client";
  EXPECT_EQ(extra.load(), 0) << "clients that did not receive each of their replies exactly once";
  EXPECT_EQ(no_progress.load(), 0) << "clients that received no progress";
  // the shared partition still answers (a client that does not ask for its own)
  ClientOptions co;
  co.domain = dom;
  co.per_client_replies = false;
  Client legacy(co);
  EXPECT_FALSE(legacy.per_client_replies());
  ASSERT_TRUE(legacy.wait_for_servers(1, 30));
  flexinv_msgs::Request m = small_request(0.5);
  m.request_id(legacy.new_request_id());
  legacy.send(m, legacy.servers().front().id);
  auto r = legacy.next_reply(60);
  ASSERT_TRUE(r.has_value());
  EXPECT_EQ(r->status(), "ok");
  EXPECT_NEAR(last_value(*r, "theta_tip"), 0.5, 1e-12);
  EXPECT_EQ(legacy.traffic().foreign_replies, 0);  // the per-client replies did not reach it
}

// FLEXINV_TRACE=DIR: the client, the server and its worker process each write the request's
// trace points to DIR/<pid>.trace, in the order the request goes through them (a megabyte's worker
// announcing its large result, 'F'), and scripts/trace_requests.py lines them up. The clients are
// `flexinv request` processes: this test process may have read FLEXINV_TRACE (unset) in an
// earlier test of the same binary, and a process reads it once.
TEST(Service, ATracedRequestShowsItsWayThroughClientServerAndWorkerInOrder) {
  const int dom = 118;
  const std::filesystem::path dir = std::filesystem::path(tmp("trace", "x")).parent_path() / "tr";
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  auto request_file = [&](const std::string& name, long rate) {
    const std::string path = tmp("trace", name + ".yaml");
    std::ofstream(path) << "model: " << ex("models/temsrad_arm.yaml")
                        << "\nmethod: rigid\noutput: theta_tip\npath: {type: rest_to_rest, start: "
                           "[0], end: [0.4], duration: 1.0}\nsample_rate: "
                        << rate << "\noptions: {replay: false}\n";
    return path;
  };
  const std::string small = request_file("small", 100), big = request_file("megabyte", 7351);
  ASSERT_EQ(::setenv("FLEXINV_TRACE", dir.c_str(), 1), 0);  // (for the processes started now)
  Process srv = server(dom, tmp("trace", "server.log"));
  // client pid -> "traced-small" / "traced-megabyte"
  std::map<std::string, std::string> client_of;
  for (const auto& [name, file] : {std::pair{"traced-small", small}, {"traced-megabyte", big}}) {
    Process cl =
        run({"request", "--domain", std::to_string(dom), "--quiet", "--timeout", "60", file},
            tmp("trace", std::string(name) + ".log"));
    EXPECT_EQ(cl.wait(90), 0) << cl.output();
    client_of[std::to_string(cl.pid()) + ".trace"] = name;
  }
  srv.kill(SIGTERM);
  EXPECT_EQ(srv.wait(20), 0) << srv.output();
  ::unsetenv("FLEXINV_TRACE");
  // request id -> its points in time order, from every process's file; a client's request id
  // named after the request it sent
  std::map<std::string, std::vector<std::pair<long long, std::string>>> points;
  std::map<std::string, std::string> name_of;
  int files = 0;
  for (const auto& f : std::filesystem::directory_iterator(dir)) {
    ++files;
    std::ifstream in(f.path());
    long long t;
    std::string point, id;
    while (in >> t >> point && std::getline(in, id)) {
      id = id.substr(id.find_first_not_of(' '));
      if (id.rfind("request ", 0) == 0) id = id.substr(8);
      points[id].push_back({t, point});
      if (auto c = client_of.find(f.path().filename().string()); c != client_of.end())
        name_of[id] = c->second;
    }
  }
  EXPECT_EQ(files, 4) << "two clients, server, worker";
  ASSERT_EQ(name_of.size(), 2u) << "one request from each client";
  // (the server's one worker idle: its DDS listener sends the request to it, no server thread
  // takes it from the queue first — no s.job; the requests come one after the other)
  const std::vector<std::string> way = {"c.send",   "s.request",   "s.to_worker", "w.request",
                                        "w.parsed", "w.solved",    "w.written",   "s.answer",
                                        "s.reply",  "c.available", "c.reply",     "c.return"};
  for (const auto& [id, name] : name_of) {
    auto& p = points[id];
    std::sort(p.begin(), p.end());
    std::vector<std::string> order;
    for (const auto& [t, point] : p)
      if (std::find(way.begin(), way.end(), point) != way.end() || point == "s.job")
        order.push_back(point);
    EXPECT_EQ(order, way) << name;
    const bool announced =
        std::any_of(p.begin(), p.end(), [](const auto& e) { return e.second == "s.finishing"; });
    EXPECT_EQ(announced, name == "traced-megabyte") << name << ": 'F' only for a large result";
  }
  Process script({"/usr/bin/python3",
                  std::string(FLEXINV_SOURCE_DIR) + "/scripts/trace_requests.py", dir.string()},
                 tmp("trace", "script.log"));
  EXPECT_EQ(script.wait(60), 0) << script.output();
  EXPECT_NE(script.output().find("2 requests traced from c.send to c.return"), std::string::npos)
      << script.output();
  EXPECT_NE(script.output().find("w.parsed -> w.solved"), std::string::npos) << script.output();
}

// `serve --isolation thread` (solves in the server's threads, no worker processes): the same
// replies as a local solve, small and megabyte-sized (by data sharing), with and without a
// trajectory id, a bad request answered with its reason, and the server serving on.
TEST(Service, SolvesInTheServersThreadsGiveTheSameRepliesAndBadRequestsTheirReasons) {
  const int dom = 117;
  Process srv =
      server(dom, tmp("thread", "server.log"), {"--isolation", "thread", "--workers", "2"});
  ClientOptions co;
  co.domain = dom;
  Client cl(co);
  ASSERT_TRUE(cl.wait_for_servers(1, 30));
  flexinv_msgs::Request small = small_request(0.3);
  EXPECT_TRUE(same_as_local(cl.solve(small, 60), small));
  for (int i = 0; i < 4; ++i) {
    flexinv_msgs::Request m = temsrad_rows(7352, 0.5 + 0.01 * i);  // 1.0 MB
    if (i == 3) m.trajectory_id("thread-mode-1mb");
    flexinv_msgs::Reply r = cl.solve(m, 60);
    EXPECT_TRUE(same_as_local(r, m)) << r.status() << ": " << r.message();
  }
  EXPECT_GE(cl.traffic().shared_memory_replies, 1) << "no megabyte reply came by data sharing";
  flexinv_msgs::Request bad = small_request(0.2);
  bad.path_yaml("{type: rest_to_rest, start: [0");
  flexinv_msgs::Reply r = cl.solve(bad, 60);
  EXPECT_EQ(r.status(), "invalid");
  EXPECT_NE(r.message().find("path: YAML syntax error"), std::string::npos) << r.message();
  flexinv_msgs::Request after = small_request(0.25);
  r = cl.solve(after, 60);
  EXPECT_TRUE(same_as_local(r, after)) << r.status() << ": " << r.message();
  EXPECT_TRUE(srv.alive());
  srv.kill(SIGTERM);
  EXPECT_EQ(srv.wait(20), 0) << srv.output();
}

TEST(Service, ErrorRepliesForBadRequestsAndTheServerKeepsServing) {
  const int dom = 105;
  Process srv = server(dom, tmp("err", "server.log"),
                       {"--model", "temsrad=" + ex("models/temsrad_arm.yaml")});
  ClientOptions co;
  co.domain = dom;
  Client cl(co);
  auto ask = [&](flexinv_msgs::Request m) { return cl.solve(m, 60); };
  // malformed: the path is not YAML
  flexinv_msgs::Request bad = small_request(0.2);
  bad.path_yaml("{type: rest_to_rest, start: [0");
  auto r = ask(bad);
  EXPECT_EQ(r.status(), "invalid");
  EXPECT_NE(r.message().find("path: YAML syntax error"), std::string::npos) << r.message();
  // unknown model name
  flexinv_msgs::Request unk = small_request(0.2);
  unk.model_yaml("");
  unk.model_name("osu");
  r = ask(unk);
  EXPECT_EQ(r.status(), "invalid");
  EXPECT_NE(r.message().find("model_name = osu: not registered on server"), std::string::npos)
      << r.message();
  EXPECT_NE(r.message().find("registered: temsrad"), std::string::npos) << r.message();
  // a registered model works
  flexinv_msgs::Request reg = small_request(0.3);
  reg.model_yaml("");
  reg.model_name("temsrad");
  r = ask(reg);
  EXPECT_EQ(r.status(), "ok") << r.message();
  // infeasible path
  RequestParts far = request_parts(Field::load_string(
      "model: " + ex("models/spong_2link.yaml") +
          "\nmethod: rigid\noutput: [x_tip, y_tip]\npath: {type: rest_to_rest, start: [1.5, 0.2], "
          "end: [3, 0], duration: 1}\n",
      "<far>"));
  flexinv_msgs::Request fm;
  to_msg(far, fm);
  r = ask(fm);
  EXPECT_EQ(r.status(), "infeasible");
  EXPECT_NE(r.message().find("path leaves the workspace at t = "), std::string::npos);
  // solver failure: the replay runs out of its step budget
  flexinv_msgs::Request sf = small_request(0.2);
  sf.options_yaml("{replay_max_steps: 2}");
  r = ask(sf);
  EXPECT_EQ(r.status(), "failed");
  EXPECT_NE(r.message().find("IDA_TOO_MUCH_WORK"), std::string::npos) << r.message();
  // and the server still serves
  r = ask(small_request(0.25));
  EXPECT_EQ(r.status(), "ok");
  EXPECT_NEAR(last_value(r, "theta_tip"), 0.25, 1e-12);
  EXPECT_TRUE(srv.alive());
}

TEST(Service, AClientKilledMidRequestDoesNotDisturbTheServer) {
  const int dom = 106;
  Process srv = server(dom, tmp("kill", "server.log"));
  const std::string req = spong_request(tmp("kill", "long.yaml"), 6.0, 4000);
  Process victim =
      run({"request", req, "--domain", std::to_string(dom)}, tmp("kill", "victim.log"));
  ASSERT_TRUE(victim.wait_for_output("%", 30)) << victim.output();  // progress shown: solving
  victim.kill(SIGKILL);
  victim.wait(10);
  Process next = run(
      {"request", ex("requests/temsrad_rigid.yaml"), "--domain", std::to_string(dom), "--quiet"},
      tmp("kill", "next.log"));
  EXPECT_EQ(next.wait(90), 0) << next.output();
  EXPECT_TRUE(srv.alive());
  srv.kill(SIGINT);
  EXPECT_EQ(srv.wait(30), 0);
  EXPECT_NE(srv.output().find("stopped after serving"), std::string::npos) << srv.output();
}

TEST(Service, ShutdownAnswersTheRequestInFlight) {
  const int dom = 107;
  Process srv = server(dom, tmp("shut", "server.log"));
  ClientOptions co;
  co.domain = dom;
  Client cl(co);
  ASSERT_TRUE(cl.wait_for_servers(1, 20));
  flexinv_msgs::Request m = long_request("in-flight");
  cl.send(m, cl.servers().front().id);
  // wait until it is being solved, then stop the server
  bool solving = false;
  auto r = cl.next_reply(30, [&](const flexinv_msgs::Progress& p) {
    if (!solving && p.request_id() == "in-flight") {
      solving = true;
      srv.kill(SIGTERM);
    }
  });
  for (int tries = 0; !r && solving && tries < 2; ++tries) r = cl.next_reply(30);  // (not forever)
  ASSERT_TRUE(solving) << "no progress from the server";
  ASSERT_TRUE(r) << "no answer after SIGTERM";
  EXPECT_EQ(r->request_id(), "in-flight");
  EXPECT_EQ(r->status(), "shutdown") << r->message();
  EXPECT_NE(r->message().find("shut down during the solve"), std::string::npos) << r->message();
  EXPECT_EQ(srv.wait(30), 0) << srv.output();
}

TEST(Service, TwoServersOneKilledDuringABatchOfFifty) {
  const int dom = 108;
  const std::string dir = std::filesystem::path(tmp("two", "x")).parent_path();
  std::filesystem::remove(dir + "/lab.db");
  Process a = server(dom, dir + "/a.log", {"--id", "srv-a"});
  Process b = server(dom, dir + "/b.log", {"--id", "srv-b"});
  Process batch = run({"batch", grid_jobs(dir, 50), "--store", dir + "/lab.db", "--domain",
                       std::to_string(dom), "--json"},
                      dir + "/batch.log");
  // let both servers take work, then kill one
  ASSERT_TRUE(a.wait_for_output("ok (", 60)) << a.output();
  ASSERT_TRUE(b.wait_for_output("ok (", 60)) << b.output();
  a.kill(SIGKILL);
  ASSERT_EQ(batch.wait(300), 0) << batch.output();
  auto j = nlohmann::json::parse(batch.output().substr(batch.output().find('{')));
  EXPECT_EQ(j["computed"].get<int>(), 50);
  EXPECT_EQ(j["failed"].get<int>(), 0);
  expect_stored_once(dir + "/lab.db", 50);
}

TEST(Service, StoreSurvivesKill9AndTheBatchResumes) {
  const int dom = 109;
  const std::string dir = std::filesystem::path(tmp("resume", "x")).parent_path();
  std::filesystem::remove(dir + "/lab.db");
  std::filesystem::remove(dir + "/lab.db-wal");
  std::filesystem::remove(dir + "/lab.db-shm");
  Process srv = server(dom, dir + "/server.log", {"--workers", "2"});
  const std::string jobs = grid_jobs(dir, 30, 3000);
  Process batch = run({"batch", jobs, "--store", dir + "/lab.db", "--domain", std::to_string(dom)},
                      dir + "/batch1.log");
  // kill -9 the batch while it writes results
  for (int i = 0; i < 600; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
    if (std::filesystem::exists(dir + "/lab.db")) {
      TrajectoryStore s(dir + "/lab.db");
      if (s.count() >= 8) break;
    }
  }
  batch.kill(SIGKILL);
  batch.wait(10);
  long before;
  {
    TrajectoryStore s(dir + "/lab.db");
    std::string why;
    EXPECT_TRUE(s.verify(&why)) << why;
    before = s.count();
  }
  ASSERT_GE(before, 8);
  ASSERT_LT(before, 30);
  Process again =
      run({"batch", jobs, "--store", dir + "/lab.db", "--domain", std::to_string(dom), "--json"},
          dir + "/batch2.log");
  ASSERT_EQ(again.wait(300), 0) << again.output();
  auto j = nlohmann::json::parse(again.output().substr(again.output().find('{')));
  EXPECT_EQ(j["already_stored"].get<long>(), before);
  EXPECT_EQ(j["computed"].get<long>(), 30 - before);
  TrajectoryStore s(dir + "/lab.db");
  EXPECT_EQ(s.count(), 30);
}

TEST(Store, ExportRoundTripsCsvHdf5AndMat) {
  const std::string dir = std::filesystem::path(tmp("export", "x")).parent_path();
  std::filesystem::remove(dir + "/lab.db");
  TrajectoryStore store(dir + "/lab.db");
  Request req = load_request_file(ex("requests/temsrad_rigid.yaml"));
  InversionResult res = invert(req);
  StoredTrajectory st;
  st.id = "temsrad";
  st.request_hash = "abc";
  st.method = "rigid";
  st.summary_json = "{}";
  st.table = table_of(res.trajectory);
  ASSERT_TRUE(store.insert(st));
  EXPECT_FALSE(store.insert(st)) << "the same request hash is stored once";
  auto back = store.find_by_id("temsrad");
  ASSERT_TRUE(back);
  EXPECT_EQ((back->table.data - st.table.data).cwiseAbs().maxCoeff(), 0.0);
  EXPECT_EQ(back->table.columns, st.table.columns);
  // csv
  export_trajectory(*back, "csv", dir + "/t.csv");
  Table csv = read_csv(dir + "/t.csv");
  EXPECT_EQ((csv.data - st.table.data).cwiseAbs().maxCoeff(), 0.0);
  // hdf5: read /columns/tau back
  export_trajectory(*back, "hdf5", dir + "/t.h5");
  hid_t f = H5Fopen((dir + "/t.h5").c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  ASSERT_GE(f, 0);
  hid_t d = H5Dopen2(f, "/columns/tau", H5P_DEFAULT);
  ASSERT_GE(d, 0);
  std::vector<double> tau(static_cast<size_t>(st.table.data.rows()));
  H5Dread(d, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, tau.data());
  H5Dclose(d);
  H5Fclose(f);
  const int ct = 1;  // tau follows t
  for (size_t i = 0; i < tau.size(); ++i) EXPECT_EQ(tau[i], st.table.data(i, ct));
  // mat: trajectory.theta_tip
  export_trajectory(*back, "mat", dir + "/t.mat");
  mat_t* mat = Mat_Open((dir + "/t.mat").c_str(), MAT_ACC_RDONLY);
  ASSERT_NE(mat, nullptr);
  matvar_t* v = Mat_VarRead(mat, "trajectory");
  ASSERT_NE(v, nullptr);
  matvar_t* th = Mat_VarGetStructFieldByName(v, "theta_tip", 0);
  ASSERT_NE(th, nullptr);
  const double* thd = static_cast<const double*>(th->data);
  const Eigen::Index last = st.table.data.rows() - 1;
  const auto col = std::find(st.table.columns.begin(), st.table.columns.end(), "theta_tip") -
                   st.table.columns.begin();
  EXPECT_EQ(thd[last], st.table.data(last, col));
  EXPECT_NEAR(thd[last], 0.5, 1e-12);
  Mat_VarFree(v);
  Mat_Close(mat);
  EXPECT_THROW(export_trajectory(*back, "xls", dir + "/t.xls"), InputError);
  // `flexinv export` without -o names the file after the id's last component only: an id is any
  // text a client chose ("../escaped" wrote ../escaped.csv, outside the working directory)
  st.id = "../escaped";
  st.request_hash = "def";
  ASSERT_TRUE(store.insert(st));
  std::filesystem::create_directories(dir + "/work");
  std::filesystem::remove(dir + "/escaped.csv");
  Process ex_run(
      {"/bin/sh", "-c", "cd " + dir + "/work && " + kBin + " export ../lab.db --id ../escaped"},
      dir + "/export.log");
  EXPECT_EQ(ex_run.wait(30), 0) << ex_run.output();
  EXPECT_TRUE(std::filesystem::exists(dir + "/work/escaped.csv")) << ex_run.output();
  EXPECT_FALSE(std::filesystem::exists(dir + "/escaped.csv"));
}

TEST(Service, CancelAndTimeLimitAreAnsweredExplicitly) {
  const int dom = 110;
  Process srv = server(dom, tmp("cancel", "server.log"), {"--workers", "1"});
  ClientOptions co;
  co.domain = dom;
  Client cl(co);
  ASSERT_TRUE(cl.wait_for_servers(1, 20));
  const std::string sid = cl.servers().front().id;
  flexinv_msgs::Request m = long_request("long-1");
  cl.send(m, sid);
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  cl.cancel("long-1");
  auto r = cl.next_reply(30);
  ASSERT_TRUE(r);
  EXPECT_EQ(r->request_id(), "long-1");
  EXPECT_EQ(r->status(), "cancelled") << r->message();
  // a time limit of 0.3 s on the same work
  m.request_id("long-2");
  m.time_limit_s(0.3);
  const auto t0 = std::chrono::steady_clock::now();
  cl.send(m, sid);
  r = cl.next_reply(30);
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status(), "timeout") << r->message();
  EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(), 5.0);
  EXPECT_TRUE(srv.alive());
}

// A client that gives up — its --timeout, Ctrl-C — cancels its request at the server, which
// stops solving it (a 7 s solve went on for nobody, and the next request waited behind it).
TEST(Service, AClientThatGivesUpCancelsItsRequestAtTheServer) {
  const int dom = 115;
  const std::string dir = std::filesystem::path(tmp("giveup", "x")).parent_path();
  Process srv = server(dom, dir + "/server.log", {"--workers", "1"});
  const std::string file = dir + "/long.yaml";
  std::ofstream(file) << "model: " << ex("models/spong_2link.yaml")
                      << "\nmethod: rigid\noutput: [x_tip, y_tip]\npath: {type: rest_to_rest, "
                         "start: [1.5, 0.2], end: [1.0, 0.8], duration: 30}\nsample_rate: 4000\n";
  Process timed =
      run({"request", file, "--domain", std::to_string(dom), "--timeout", "1"}, dir + "/timed.log");
  EXPECT_EQ(timed.wait(30), 1) << timed.output();
  EXPECT_NE(timed.output().find("no reply within 1 s; cancelled at the server"), std::string::npos)
      << timed.output();
  EXPECT_TRUE(srv.wait_for_output(": cancelled", 10)) << srv.output();
  // Ctrl-C while it solves: cancelled too, exit 130
  Process interrupted = run({"request", file, "--domain", std::to_string(dom)}, dir + "/int.log");
  ASSERT_TRUE(interrupted.wait_for_output("%", 30)) << interrupted.output();
  interrupted.kill(SIGINT);
  EXPECT_EQ(interrupted.wait(30), 130) << interrupted.output();
  EXPECT_NE(interrupted.output().find("interrupted: cancelled at the server"), std::string::npos)
      << interrupted.output();
  for (const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(10);
       std::chrono::steady_clock::now() < until;) {
    const std::string log = srv.output();
    size_t n = 0;
    for (size_t at = log.find(": cancelled"); at != std::string::npos;
         at = log.find(": cancelled", at + 1))
      ++n;
    if (n >= 2) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  std::string log = srv.output();
  EXPECT_NE(log.find(": cancelled", log.find(": cancelled") + 1), std::string::npos) << log;
  // killed (-9): it cannot say so, but once its participant's lease (3 s) has expired the server
  // cancels what it asked, and does not wait for its reader to answer nobody
  Process killed = run({"request", file, "--domain", std::to_string(dom)}, dir + "/killed.log");
  ASSERT_TRUE(killed.wait_for_output("%", 30)) << killed.output();
  killed.kill(SIGKILL);
  EXPECT_TRUE(srv.wait_for_output("has left: 1 of its requests dropped or cancelled", 15))
      << srv.output();
  EXPECT_TRUE(srv.wait_for_output("reaches nobody", 15)) << srv.output();
  log = srv.output();
  EXPECT_EQ(log.find(": ok ("), std::string::npos) << "none was solved to its end\n" << log;
  EXPECT_EQ(log.find("did not match within 5 s"), std::string::npos) << log;
  EXPECT_TRUE(srv.alive());
}

// A store that cannot take a trajectory (locked beyond its 10 s busy timeout) costs the archive
// that trajectory, not the client its answer: ok, with the reason it was not stored.
TEST(Service, AStoreThatCannotTakeTheTrajectoryStillAnswersOk) {
  const int dom = 119;
  const std::string dir = std::filesystem::path(tmp("locked", "x")).parent_path();
  std::filesystem::remove(dir + "/lab.db");
  Process srv = server(dom, dir + "/server.log", {"--store", dir + "/lab.db"});
  const std::string file = spong_request(dir + "/small.yaml", 0.5, 100, false);
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open((dir + "/lab.db").c_str(), &db), SQLITE_OK);
  ASSERT_EQ(sqlite3_exec(db, "BEGIN EXCLUSIVE", nullptr, nullptr, nullptr), SQLITE_OK);
  Process cl = run({"request", file, "--domain", std::to_string(dom), "-o", dir + "/out.csv"},
                   dir + "/client.log");
  EXPECT_EQ(cl.wait(60), 0) << cl.output();
  EXPECT_NE(cl.output().find("not stored in " + dir + "/lab.db"), std::string::npos) << cl.output();
  EXPECT_TRUE(std::filesystem::exists(dir + "/out.csv"));
  sqlite3_exec(db, "ROLLBACK", nullptr, nullptr, nullptr);
  sqlite3_close(db);
  // the same request again: solved (it was not stored), and stored now
  Process again =
      run({"request", file, "--domain", std::to_string(dom), "--json"}, dir + "/again.log");
  EXPECT_EQ(again.wait(60), 0) << again.output();
  EXPECT_NE(again.output().find("\"cache_hit\": false"), std::string::npos) << again.output();
  srv.kill(SIGTERM);
  EXPECT_EQ(srv.wait(20), 0) << srv.output();
  TrajectoryStore store(dir + "/lab.db", TrajectoryStore::Open::existing_for_reading);
  EXPECT_EQ(store.list().size(), 1u);
}

// Two servers given one --id both take every request sent to it: each says so, in its log.
TEST(Service, TwoServersWithOneIdEachSaySo) {
  const int dom = 135;
  const std::string dir = std::filesystem::path(tmp("twins", "x")).parent_path();
  Process a = server(dom, dir + "/a.log", {"--id", "twin", "--quiet"});
  Process b = server(dom, dir + "/b.log", {"--id", "twin", "--quiet"});
  for (Process* p : {&a, &b})
    EXPECT_TRUE(p->wait_for_output("WARNING: another server on domain 135 has the id twin", 20))
        << p->output();
  Process c = server(dom, dir + "/c.log", {"--id", "single", "--quiet"});
  std::this_thread::sleep_for(std::chrono::seconds(2));
  EXPECT_EQ(c.output().find("WARNING"), std::string::npos) << c.output();
}

TEST(Service, AClientWhoseServerDiesGetsTheAnswerFromAnother) {
  const int dom = 111;
  const std::string dir = std::filesystem::path(tmp("failover", "x")).parent_path();
  Process a = server(dom, dir + "/a.log", {"--id", "srv-a"});
  Process b = server(dom, dir + "/b.log", {"--id", "srv-b"});
  const std::string req = spong_request(dir + "/long.yaml", 8.0, 3000);
  Process cl = run({"request", req, "--domain", std::to_string(dom), "--json"}, dir + "/cl.log");
  // progress lines name the server doing the work: kill that one
  ASSERT_TRUE(cl.wait_for_output("[srv-", 30)) << cl.output();
  const bool on_a = cl.output().find("[srv-a]") != std::string::npos;
  (on_a ? a : b).kill(SIGKILL);
  const auto t0 = std::chrono::steady_clock::now();
  ASSERT_EQ(cl.wait(120), 0) << cl.output();
  const double took = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_NE(cl.output().find(on_a ? "\"server\": \"srv-b\"" : "\"server\": \"srv-a\""),
            std::string::npos)
      << cl.output();
  EXPECT_LT(took, 60.0);  // lease (3 s) + heartbeat timeout (2 s) + one solve
}

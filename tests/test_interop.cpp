// Another vendor's DDS against flexinv (issue #18): a client and a late-joining trajectory
// subscriber written against Eclipse Cyclone DDS (clients/examples/cyclone_client.c, types from
// idl/flexinv.idl by Cyclone's idlc, loopback only: tests/cyclone_loopback.xml) with a real
// flexinv server process.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <optional>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "problems/request.hpp"
#include "process.hpp"
#include "service/bus.hpp"
#include "service/client.hpp"
#include "service/codec.hpp"
#include "service_support.hpp"

using namespace flexinv::test;

namespace {

const std::string kCyclone = FLEXINV_CYCLONE_CLIENT;

Process cyclone(const std::vector<std::string>& args, const std::string& log) {
  // The child inherits the environment: Cyclone reads its configuration from CYCLONEDDS_URI.
  setenv("CYCLONEDDS_URI",
         ("file://" + std::string(FLEXINV_SOURCE_DIR) + "/tests/cyclone_loopback.xml").c_str(), 1);
  std::vector<std::string> a = {kCyclone};
  a.insert(a.end(), args.begin(), args.end());
  return Process(a, log);
}

/// The numbers of a `flexinv solve -o` CSV (after its header), row-major, as doubles.
std::vector<double> csv_numbers(const std::string& file) {
  std::ifstream in(file);
  std::string line;
  std::getline(in, line);  // header
  std::vector<double> v;
  while (std::getline(in, line)) {
    std::stringstream row(line);
    std::string cell;
    while (std::getline(row, cell, ',')) v.push_back(std::strtod(cell.c_str(), nullptr));
  }
  return v;
}

std::vector<double> doubles(const std::string& bin) {
  const std::string s = slurp(bin);
  std::vector<double> v(s.size() / sizeof(double));
  std::memcpy(v.data(), s.data(), v.size() * sizeof(double));
  return v;
}

TEST(Interop, ACycloneDdsClientIsAnsweredAndALateCycloneSubscriberGetsTheTrajectoryBitForBit) {
  const int dom = 131;
  Process srv = server(dom, tmp("cyclone", "server.log"));
  const std::string model = ex("models/temsrad_arm.yaml");
  const std::string path = "{type: rest_to_rest, start: [0.0], end: [0.5], duration: 1.0}";
  const std::string a = tmp("cyclone", "reply.bin"), b = tmp("cyclone", "late.bin");
  Process c = cyclone({"request", std::to_string(dom), model, "rigid", "theta_tip", path, "200",
                       "cyclone-trajectory", a},
                      tmp("cyclone", "client.log"));
  ASSERT_EQ(c.wait(90), 0) << c.output() << "\n--- server:\n" << srv.output();
  EXPECT_NE(c.output().find("status ok"), std::string::npos) << c.output();
  // The same request solved locally: the reply's doubles are the CSV's (17 digits round-trip).
  const std::string req = tmp("cyclone", "request.yaml"), csv = tmp("cyclone", "solve.csv");
  std::ofstream(req) << "model: " << model << "\nmethod: rigid\noutput: theta_tip\npath: " << path
                     << "\nsample_rate: 200\n";
  Process s = run({"solve", req, "-o", csv}, tmp("cyclone", "solve.log"));
  ASSERT_EQ(s.wait(60), 0) << s.output();
  const std::vector<double> expect = csv_numbers(csv), got = doubles(a);
  ASSERT_EQ(got.size(), expect.size());
  ASSERT_GT(got.size(), 200u);
  EXPECT_EQ(std::memcmp(got.data(), expect.data(), got.size() * sizeof(double)), 0);
  // A subscriber that joins after the reply (TRANSIENT_LOCAL) receives the same bytes.
  Process late = cyclone({"subscribe", std::to_string(dom), "cyclone-trajectory", b},
                         tmp("cyclone", "late.log"));
  ASSERT_EQ(late.wait(60), 0) << late.output();
  EXPECT_NE(late.output().find("method rigid"), std::string::npos) << late.output();
  EXPECT_EQ(slurp(b), slurp(a));
  // flexinv-controller plays a trajectory that a Cyclone DDS planner publishes (the CSV's,
  // with the model's hash).
  Process pub = cyclone({"publish", std::to_string(dom), "cyclone-planned",
                         flexinv::service::model_hash(slurp(model)), "rigid", csv, "30"},
                        tmp("cyclone", "publish.log"));
  ASSERT_TRUE(pub.wait_for_output("published cyclone-planned", 30)) << pub.output();
  Process ctl({kController, "--domain", std::to_string(dom), "--trajectory", "cyclone-planned",
               "--model", model, "--rate", "1000", "--json"},
              tmp("cyclone", "ctl.log"));
  ASSERT_EQ(ctl.wait(60), 0) << ctl.output();
  const auto j = nlohmann::json::parse(ctl.output().substr(ctl.output().find('{')));
  EXPECT_EQ(j["ticks"].get<long>(), 1001);  // 1 s played at 1 kHz
  EXPECT_LT(j["tracking_error"]["theta_hub"]["max"].get<double>(), 0.05);
  pub.kill(SIGTERM);
  // Fast DDS peers stay matched: flexinv's own client on the same server.
  const std::string f = tmp("cyclone", "fastdds.csv");
  Process r = run({"request", req, "--domain", std::to_string(dom), "-o", f, "--quiet"},
                  tmp("cyclone", "request.log"));
  ASSERT_EQ(r.wait(60), 0) << r.output();
  EXPECT_EQ(slurp(f), slurp(csv));
  srv.kill(SIGTERM);
  EXPECT_EQ(srv.wait(20), 0) << srv.output();
}

/// The request file `file` as a message.
flexinv_msgs::Request small_message(const std::string& file) {
  flexinv_msgs::Request m;
  flexinv::service::to_msg(flexinv::request_parts(flexinv::Field::load_file(file)), m);
  return m;
}

std::string script(const std::string& rel) { return std::string(FLEXINV_SOURCE_DIR) + "/" + rel; }

TEST(Security, OnlyParticipantsOfTheLabsCaWithTheirPermissionsTakePart) {
  // The lab's set-up from an empty directory by the one script; a server and a client with
  // their identities get the trajectory (bit for bit `flexinv solve`'s); a client whose
  // certificate comes from another CA is not matched (no server answers it); a client's
  // permissions do not let it write a trajectory (the writer is refused).
  const int dom = 132;
  const std::filesystem::path lab = tmp("secure", "lab"), other = tmp("secure", "other");
  std::filesystem::remove_all(lab);
  std::filesystem::remove_all(other);
  Process pki(std::vector<std::string>{script("scripts/make-lab-pki"), lab.string(), "server:srv1",
                                       "client:alice", "controller:rig1"},
              tmp("secure", "pki.log"));
  ASSERT_EQ(pki.wait(60), 0) << pki.output();
  Process pki2(
      std::vector<std::string>{script("scripts/make-lab-pki"), other.string(), "client:mallory"},
      tmp("secure", "pki2.log"));
  ASSERT_EQ(pki2.wait(60), 0) << pki2.output();
  for (const char* f : {"ca.pem", "cert.pem", "key.pem", "governance.p7s", "permissions.p7s"})
    EXPECT_TRUE(std::filesystem::is_regular_file(lab / "alice" / f)) << f;
  Process srv = server(dom, tmp("secure", "server.log"), {"--secure", (lab / "srv1").string()});
  const std::string req = tmp("secure", "request.yaml"), csv = tmp("secure", "solve.csv"),
                    got = tmp("secure", "alice.csv");
  std::ofstream(req) << "model: " << ex("models/temsrad_arm.yaml")
                     << "\nmethod: rigid\noutput: theta_tip\npath: {type: rest_to_rest, start: "
                        "[0.0], end: [0.5], duration: 1.0}\nsample_rate: 200\n";
  Process s = run({"solve", req, "-o", csv}, tmp("secure", "solve.log"));
  ASSERT_EQ(s.wait(60), 0) << s.output();
  Process alice = run({"request", req, "--domain", std::to_string(dom), "--secure",
                       (lab / "alice").string(), "-o", got, "--quiet", "--timeout", "60"},
                      tmp("secure", "alice.log"));
  ASSERT_EQ(alice.wait(90), 0) << alice.output() << "\n--- server:\n" << srv.output();
  EXPECT_EQ(slurp(got), slurp(csv));
  Process mallory = run({"request", req, "--domain", std::to_string(dom), "--secure",
                         (other / "mallory").string(), "--quiet", "--timeout", "8"},
                        tmp("secure", "mallory.log"));
  EXPECT_NE(mallory.wait(60), 0) << mallory.output();
  EXPECT_NE(mallory.output().find("no flexinv server answered"), std::string::npos)
      << mallory.output();
  // Without --secure nothing is matched either (unauthenticated participants are refused).
  Process plain =
      run({"request", req, "--domain", std::to_string(dom), "--quiet", "--timeout", "8"},
          tmp("secure", "plain.log"));
  EXPECT_NE(plain.wait(60), 0) << plain.output();
  {
    flexinv::service::Bus bus(dom, "", "alice-as-publisher", (lab / "alice").string());
    EXPECT_THROW(bus.writer(bus.trajectory_topic(),
                            flexinv::service::writer_qos(
                                false, 1, flexinv::service::Durability::transient_local)),
                 std::runtime_error);
  }
  // A batch with the client's identity fills its store through the secure server.
  const std::string db = tmp("secure", "batch.db");
  for (const char* f : {"", "-wal", "-shm"}) std::filesystem::remove(db + f);
  Process batch =
      run({"batch", ex("batch/temsrad_grid.yaml"), "--store", db, "--domain", std::to_string(dom),
           "--secure", (lab / "alice").string(), "--json", "--timeout", "120"},
          tmp("secure", "batch.log"));
  ASSERT_EQ(batch.wait(180), 0) << batch.output();
  EXPECT_NE(batch.output().find("\"failed\": 0"), std::string::npos) << batch.output();
  // So a controller waiting for the trajectory such a client would publish gets none.
  Process ctl(
      {kController, "--domain", std::to_string(dom), "--secure", (lab / "rig1").string(),
       "--trajectory", "alice-forged", "--model", ex("models/temsrad_arm.yaml"), "--wait", "2"},
      tmp("secure", "ctl.log"));
  EXPECT_EQ(ctl.wait(30), 1) << ctl.output();
  EXPECT_NE(ctl.output().find("no trajectory 'alice-forged'"), std::string::npos) << ctl.output();
  // Requests, cancels and trajectory ids are bound to their authenticated sender. Bob (another
  // authorised client) forges a cancel of Alice's running solve, with her client and request
  // ids: it is ignored and her solve completes. Bob asks for Alice's trajectory id: refused;
  // Alice's own new participant (the same certificate) may reuse it.
  {
    Process pki3(
        std::vector<std::string>{script("scripts/make-lab-pki"), lab.string(), "client:bob"},
        tmp("secure", "pki3.log"));
    ASSERT_EQ(pki3.wait(60), 0) << pki3.output();
    using namespace flexinv::service;
    ClientOptions ao, bo;
    ao.domain = bo.domain = dom;
    ao.secure_dir = (lab / "alice").string();
    bo.secure_dir = (lab / "bob").string();
    ao.client_id = "alice-1";
    bo.client_id = "alice-1";  // the same id: each is prefixed with its certificate's name
    Client a(ao), b(bo);
    EXPECT_EQ(a.id(), "alice.alice-1");
    EXPECT_EQ(b.id(), "bob.alice-1");
    EXPECT_TRUE(a.per_client_replies());
    ASSERT_TRUE(a.wait_for_servers(1, 20));
    ASSERT_TRUE(b.wait_for_servers(1, 20));
    // #22: replies come in each client's own partition, and the lab's permissions let Bob read
    // only his: a reader of Alice's partition is refused to him (here and by every peer).
    Bus bob_bus(dom, "", "bob-reader", (lab / "bob").string());
    EXPECT_THROW(bob_bus.reader_in(client_partition(a.id()), bob_bus.reply_topic(),
                                   reader_qos(true, 1, Durability::volatile_)),
                 std::runtime_error);
    EXPECT_THROW(bob_bus.reader_in(client_partition(a.id()), bob_bus.progress_topic(),
                                   reader_qos(false, 64, Durability::volatile_)),
                 std::runtime_error);
    EXPECT_NO_THROW(bob_bus.reader_in(client_partition(b.id()), bob_bus.reply_topic(),
                                      reader_qos(true, 1, Durability::volatile_)));
    // The shared partition (where a server answers clients that do not ask for their own, e.g.
    // other vendors' clients) Fast DDS 2.9 lets him read despite the permissions (it does not
    // check an entity in the default partition against partition rules): but no reply to
    // Alice's flexinv client is written there (checked below).
    auto* shared_reader =
        bob_bus.reader(bob_bus.reply_topic(), reader_qos(true, 1, Durability::volatile_));
    // Bob forges a cancel of Alice's solve with her client and request ids (by hand: his own
    // client would send his id).
    auto* forged_cancel =
        bob_bus.writer(bob_bus.cancel_topic(), writer_qos(true, 1, Durability::volatile_));
    flexinv::RequestParts big = flexinv::request_parts(flexinv::Field::load_string(
        "model: " + ex("models/spong_2link.yaml") +
            "\nmethod: rigid\noutput: [x_tip, y_tip]\npath: {type: rest_to_rest, start: [1.5, "
            "0.2], end: [1.0, 0.8], duration: 20}\nsample_rate: 4000\n",
        "<big>"));
    flexinv_msgs::Request m;
    to_msg(big, m);
    m.request_id("alice-long");
    m.trajectory_id("alice-trajectory");
    const std::string sid = a.servers().front().id;
    a.send(m, sid);
    std::this_thread::sleep_for(std::chrono::milliseconds(500));
    flexinv_msgs::Cancel forged;
    forged.request_id("alice-long");
    forged.client_id(a.id());
    for (int i = 0; i < 400; ++i) {  // (the secure handshake with the server takes a while)
      eprosima::fastdds::dds::PublicationMatchedStatus pm;
      forged_cancel->get_publication_matched_status(pm);
      if (pm.current_count > 0) break;
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    forged_cancel->write(&forged);
    auto r = a.next_reply(120);
    ASSERT_TRUE(r);
    EXPECT_EQ(r->request_id(), "alice-long");
    EXPECT_EQ(r->status(), "ok") << r->message();
    EXPECT_TRUE(srv.wait_for_output("ignored a cancel of alice-long", 5)) << srv.output();
    {
      flexinv_msgs::Reply seen;
      eprosima::fastdds::dds::SampleInfo info;
      int foreign = 0;
      while (shared_reader->take_next_sample(&seen, &info) == ReturnCode_t::RETCODE_OK)
        foreign += info.valid_data;
      EXPECT_EQ(foreign, 0) << "a reply to Alice reached Bob's reader of the shared partition";
    }
    flexinv_msgs::Request t = small_message(req);
    t.trajectory_id("alice-trajectory");
    t.request_id("bob-takeover");
    auto reply_to = [](Client& c, const std::string& id) {
      for (int i = 0; i < 10; ++i) {
        auto r = c.next_reply(30);
        if (!r || r->request_id() == id) return r;
      }
      return std::optional<flexinv_msgs::Reply>{};
    };
    b.send(t, sid);
    auto rb = reply_to(b, "bob-takeover");
    ASSERT_TRUE(rb);
    EXPECT_EQ(rb->status(), "invalid") << rb->message();
    EXPECT_NE(rb->message().find("belongs to another participant"), std::string::npos)
        << rb->message();
    Client a2(ao);
    ASSERT_TRUE(a2.wait_for_servers(1, 20));
    t.request_id("alice-again");
    a2.send(t, sid);
    auto ra = reply_to(a2, "alice-again");
    ASSERT_TRUE(ra);
    EXPECT_EQ(ra->status(), "ok") << ra->message();
  }
  srv.kill(SIGTERM);
  EXPECT_EQ(srv.wait(20), 0) << srv.output();
  // A missing identity file is named.
  std::filesystem::remove(lab / "alice" / "key.pem");
  Process broken = run({"request", req, "--domain", std::to_string(dom), "--secure",
                        (lab / "alice").string(), "--quiet", "--timeout", "5"},
                       tmp("secure", "broken.log"));
  EXPECT_NE(broken.wait(30), 0);
  EXPECT_NE(broken.output().find("no key.pem there"), std::string::npos) << broken.output();
}

TEST(Security, ASecureControllerPlaysTheServersTrajectoryAndTheWireCarriesNoPlaintext) {
  // Over UDP on loopback (no shared memory: tests/udp_loopback_profile.xml), captured by tcpdump:
  // a secure request, its reply and its trajectory played by a secure controller carry nothing
  // of the request in the clear, where an unsecured request on another domain does (the capture
  // sees the payloads).
  const int dom = 133, plain_dom = 134;
  const std::filesystem::path lab = tmp("wire", "lab");
  std::filesystem::remove_all(lab);
  Process pki(std::vector<std::string>{script("scripts/make-lab-pki"), lab.string(), "server:srv",
                                       "client:alice", "controller:rig"},
              tmp("wire", "pki.log"));
  ASSERT_EQ(pki.wait(60), 0) << pki.output();
  const std::string profile = script("tests/udp_loopback_profile.xml");
  // The model under a name found nowhere else: the marker to look for on the wire.
  auto model_named = [&](const std::string& name) {
    const std::string file = tmp("wire", name + ".yaml");
    std::string text = slurp(ex("models/temsrad_arm.yaml"));
    text.replace(text.find("name: temsrad-arm"), 17, "name: " + name);
    std::ofstream(file) << text;
    return file;
  };
  const std::string secret = "zebra-secret-7731", open_ = "okapi-plain-5512";
  auto request_of = [&](const std::string& model) {
    const std::string file =
        tmp("wire", "r-" + std::filesystem::path(model).stem().string() + ".yaml");
    std::ofstream(file) << "model: " << model
                        << "\nmethod: rigid\noutput: theta_tip\npath: {type: rest_to_rest, start: "
                           "[0.0], end: [0.5], duration: 1.0}\nsample_rate: 500\n";
    return file;
  };
  const std::string secret_model = model_named(secret), open_model = model_named(open_);
  const std::string cap = tmp("wire", "lo.pcap");
  Process dump(
      std::vector<std::string>{"/usr/bin/tcpdump", "-i", "lo", "-U", "-s", "0", "-w", cap, "udp"},
      tmp("wire", "tcpdump.log"));
  ASSERT_TRUE(dump.wait_for_output("listening on lo", 20)) << dump.output();
  Process srv = server(dom, tmp("wire", "server.log"),
                       {"--secure", (lab / "srv").string(), "--profile", profile});
  Process alice = run({"request", request_of(secret_model), "--domain", std::to_string(dom),
                       "--secure", (lab / "alice").string(), "--profile", profile,
                       "--trajectory-id", "wire-t", "--quiet", "--timeout", "60"},
                      tmp("wire", "alice.log"));
  ASSERT_EQ(alice.wait(90), 0) << alice.output() << "\n--- server:\n" << srv.output();
  Process ctl({kController, "--domain", std::to_string(dom), "--secure", (lab / "rig").string(),
               "--profile", profile, "--trajectory", "wire-t", "--model", secret_model, "--rate",
               "1000", "--json"},
              tmp("wire", "ctl.log"));
  ASSERT_EQ(ctl.wait(60), 0) << ctl.output();
  const auto j = nlohmann::json::parse(ctl.output().substr(ctl.output().find('{')));
  EXPECT_EQ(j["ticks"].get<long>(), 1001);  // 1 s of trajectory played at 1 kHz
  Process open_srv = server(plain_dom, tmp("wire", "open_server.log"), {"--profile", profile});
  // The control: an unsecured request must be seen in clear. Under load (ctest -j) tcpdump
  // can miss its few datagrams (kernel drops, or not yet written when stopped): wait until the
  // capture holds it, and ask again if it never arrives — the control proves the capture works,
  // it is not what is tested (that is the secret's absence from the whole capture).
  bool seen = false;
  for (int attempt = 0; attempt < 3 && !seen; ++attempt) {
    Process bob = run({"request", request_of(open_model), "--domain", std::to_string(plain_dom),
                       "--profile", profile, "--quiet", "--timeout", "60"},
                      tmp("wire", "bob" + std::to_string(attempt) + ".log"));
    ASSERT_EQ(bob.wait(90), 0) << bob.output();
    for (int i = 0; i < 50 && !seen; ++i) {
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
      seen = slurp(cap).find(open_) != std::string::npos;
    }
  }
  dump.kill(SIGINT);
  dump.wait(20);
  const std::string wire = slurp(cap);
  EXPECT_GT(wire.size(), 100000u);
  EXPECT_NE(wire.find(open_), std::string::npos) << "the capture saw no unsecured payload";
  EXPECT_EQ(wire.find(secret), std::string::npos) << "the secure request is on the wire in clear";
  srv.kill(SIGTERM);
  open_srv.kill(SIGTERM);
  EXPECT_EQ(srv.wait(20), 0) << srv.output();
  EXPECT_EQ(open_srv.wait(20), 0) << open_srv.output();
}

}  // namespace

// #22 several hosts: flexinv servers and clients in network namespaces of this machine
// (scripts/netns-lab: each "host" its own namespace and address, joined by veth pairs to a
// bridge; nothing outside the namespaces is touched, no address of the machine's own network is
// used). They find each other without multicast, through configured peers or Fast DDS's
// discovery server, and a batch spreads over every host and survives one of them disappearing.
#include <gtest/gtest.h>

#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>
#include <thread>
#include <vector>

#include "service/store.hpp"
#include "service_support.hpp"

using namespace flexinv::test;
using flexinv::service::TrajectoryStore;

namespace {

const std::string kLab = std::string(FLEXINV_SOURCE_DIR) + "/scripts/netns-lab";

int sh(const std::string& cmd) { return std::system(cmd.c_str()); }

// A lab of `n` hosts <name>-h0 … (scripts/netns-lab), taken down when it goes out of scope.
class NetnsLab {
 public:
  NetnsLab(std::string name, int n, int net) : name_(std::move(name)), net_(net) {
    ok_ = sh(kLab + " up " + name_ + " " + std::to_string(n) + " " + std::to_string(net) +
             " > /dev/null") == 0;
  }
  ~NetnsLab() { sh(kLab + " down " + name_); }
  // (the test fails, rather than skips, where namespaces cannot be made: CI runs as root)
  bool ok() const { return ok_; }
  std::string addr(int i) const {
    return "10.250." + std::to_string(net_) + "." + std::to_string(i + 1);
  }
  std::vector<std::string> on(int i, std::vector<std::string> argv) const {
    std::vector<std::string> a = {"/usr/sbin/ip", "netns", "exec",
                                  name_ + "-h" + std::to_string(i)};
    a.insert(a.end(), argv.begin(), argv.end());
    return a;
  }
  void cut(int i) const { sh(kLab + " cut " + name_ + " " + std::to_string(i)); }
  // The multicast groups host i's eth0 has joined (/proc/net/igmp, hex, space-separated).
  std::string multicast_groups(int i) const {
    const std::string out = tmp("multihost", "igmp" + std::to_string(i));
    sh("/usr/sbin/ip netns exec " + name_ + "-h" + std::to_string(i) +
       " awk '/^[0-9]/ {dev=$2} dev==\"eth0\" && length($1)==8 && $1 ~ /^[0-9A-F]+$/ {print $1}' "
       "/proc/net/igmp "
       "> " +
       out);
    std::ifstream in(out);
    std::string g, all;
    while (in >> g) all += (all.empty() ? "" : " ") + g;
    return all;
  }

 private:
  std::string name_;
  int net_;
  bool ok_ = false;
};

nlohmann::json json_of(const Process& p) {
  const std::string out = p.output();
  return nlohmann::json::parse(out.substr(out.find('{')));
}

}  // namespace

// Three server hosts and a client host with the discovery server; 300 jobs; once half are
// stored, host 2's link is cut and its namespace deleted (its server keeps running, cut off).
// The batch completes: 300 trajectories stored, each once; every host took work before the cut,
// none from host 2 after it; the jobs resent are at most those in flight on host 2.
TEST(MultiHost, ABatchOfThreeHundredOverThreeHostsSurvivesOneHostRemovedHalfway) {
  const int dom = 139;
  NetnsLab lab("fxinv139", 4, 139);
  ASSERT_TRUE(lab.ok()) << "scripts/netns-lab up failed: needs root (CAP_NET_ADMIN) and iproute2";
  const std::string dir = std::filesystem::path(tmp("multihost", "x")).parent_path();
  std::filesystem::remove(dir + "/lab.db");
  const std::string ds = lab.addr(0) + ":11811";
  Process discovery(
      lab.on(0, {"/usr/bin/fast-discovery-server", "-i", "0", "-l", lab.addr(0), "-p", "11811"}),
      dir + "/ds.log");
  ASSERT_TRUE(discovery.wait_for_output("Server is running", 20)) << discovery.output();
  std::vector<Process> servers;
  for (int h = 1; h <= 3; ++h) {
    servers.emplace_back(lab.on(h, {kBin, "serve", "--domain", std::to_string(dom), "--id",
                                    "srv-h" + std::to_string(h), "--address", lab.addr(h),
                                    "--discovery-server", ds}),
                         dir + "/srv" + std::to_string(h) + ".log");
    ASSERT_TRUE(servers.back().wait_for_output("serving on domain", 20)) << servers.back().output();
  }
  // No participant joined a multicast group: each host's interface is in 224.0.0.1 (all hosts,
  // the kernel's) and nothing else.
  for (int h = 0; h <= 3; ++h) EXPECT_EQ(lab.multicast_groups(h), "010000E0") << "host " << h;
  Process batch(
      lab.on(0, {kBin, "batch", grid_jobs(dir, 300, 200, 0.01), "--store", dir + "/lab.db",
                 "--domain", std::to_string(dom), "--address", lab.addr(0), "--discovery-server",
                 ds, "--servers", "3", "--json", "--timeout", "300"}),
      dir + "/batch.log");
  // half stored: remove host 2
  long at_cut = 0;
  for (int i = 0; i < 3000 && at_cut < 150; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
    if (std::filesystem::exists(dir + "/lab.db")) at_cut = TrajectoryStore(dir + "/lab.db").count();
    ASSERT_TRUE(batch.alive()) << batch.output();
  }
  ASSERT_GE(at_cut, 150) << batch.output();
  const std::string h2_before = servers[1].output();
  lab.cut(2);
  ASSERT_EQ(batch.wait(300), 0) << batch.output();
  auto j = json_of(batch);
  std::printf("batch: %s\n", j.dump().c_str());
  EXPECT_EQ(j["computed"].get<int>(), 300);
  EXPECT_EQ(j["failed"].get<int>(), 0);
  // every host took work
  for (const char* s : {"srv-h1", "srv-h2", "srv-h3"})
    EXPECT_GT(j["per_server"].value(s, 0), 0) << s << ": " << j.dump();
  // host 2 answered nothing after the cut (its replies stored are those before it)
  const auto count = [](const std::string& log) {
    long n = 0;
    for (size_t p = log.find(": ok ("); p != std::string::npos; p = log.find(": ok (", p + 1)) ++n;
    return n;
  };
  EXPECT_LE(j["per_server"].value("srv-h2", 0), count(servers[1].output()));
  EXPECT_GE(j["per_server"].value("srv-h2", 0), count(h2_before) - 2);
  // resent: only the jobs in flight on host 2 (two per worker)
  EXPECT_LE(j["resent"].get<int>(), 2) << j.dump();
  EXPECT_TRUE(servers[1].alive()) << "host 2's server was cut off, not killed";
  expect_stored_once(dir + "/lab.db", 300);
}

// Configured peers instead of a discovery server, also with DDS Security; and the network
// options' errors.
TEST(MultiHost, PeersFindEachOtherAcrossHostsAndBadNetworkOptionsAreRefused) {
  const int dom = 140;
  NetnsLab lab("fxinv140", 3, 140);
  ASSERT_TRUE(lab.ok()) << "scripts/netns-lab up failed: needs root (CAP_NET_ADMIN) and iproute2";
  const std::string peers = lab.addr(0) + "," + lab.addr(1) + "," + lab.addr(2);
  Process srv(lab.on(2, {kBin, "serve", "--domain", std::to_string(dom), "--address", lab.addr(2),
                         "--peers", peers, "--id", "srv-h2"}),
              tmp("peers", "srv.log"));
  ASSERT_TRUE(srv.wait_for_output("serving on domain", 20)) << srv.output();
  Process r(lab.on(0, {kBin, "request", ex("requests/temsrad_rigid.yaml"), "--domain",
                       std::to_string(dom), "--address", lab.addr(0), "--peers", peers, "--json",
                       "--quiet", "--timeout", "30"}),
            tmp("peers", "r.log"));
  ASSERT_EQ(r.wait(60), 0) << r.output();
  EXPECT_EQ(json_of(r)["server"], "srv-h2");
  // the loopback default does not reach another host
  Process local(lab.on(0, {kBin, "request", ex("requests/temsrad_rigid.yaml"), "--domain",
                           std::to_string(dom), "--quiet", "--timeout", "3"}),
                tmp("peers", "local.log"));
  EXPECT_EQ(local.wait(30), 1) << local.output();
  EXPECT_NE(local.output().find("no flexinv server answered"), std::string::npos) << local.output();
  struct Bad {
    std::vector<std::string> args;
    std::string says;
  };
  const std::vector<Bad> bad = {
      {{"--peers", "10.250.140.2"}, "--peers needs --address"},
      {{"--discovery-server", "10.250.140.1"}, "--discovery-server needs --address"},
      {{"--address", "host-a"}, "--address 'host-a': expected this host's unicast IPv4 address"},
      {{"--address", "10.250.140.1", "--peers", "10.250.140.2,nope"}, "--peers: 'nope' is not"},
      {{"--address", "10.250.140.1", "--discovery-server", "10.250.140.1:99999"},
       "port '99999' is not a number in 1..65535"},
      {{"--address", "10.250.140.1", "--peers", "10.250.140.2", "--discovery-server",
        "10.250.140.1"},
       "--peers and --discovery-server: give one"},
  };
  for (const auto& b : bad) {
    std::vector<std::string> a = {"request",   ex("requests/temsrad_rigid.yaml"),
                                  "--domain",  std::to_string(dom),
                                  "--timeout", "3"};
    a.insert(a.end(), b.args.begin(), b.args.end());
    Process p = run(a, tmp("peers", "bad.log"));
    EXPECT_EQ(p.wait(30), 2) << p.output();
    EXPECT_NE(p.output().find(b.says), std::string::npos) << p.output();
  }
  // DDS Security across hosts: with peers (a secure client of Fast DDS 2.9's discovery server
  // aborts in its SecurityManager: refused before anything is created)
  const std::filesystem::path pki = std::filesystem::path(tmp("peers", "lab"));
  std::filesystem::remove_all(pki);
  Process mk(std::vector<std::string>{std::string(FLEXINV_SOURCE_DIR) + "/scripts/make-lab-pki",
                                      pki.string(), "server:srv1", "client:alice"},
             tmp("peers", "pki.log"));
  ASSERT_EQ(mk.wait(60), 0) << mk.output();
  Process ssrv(
      lab.on(1, {kBin, "serve", "--domain", std::to_string(dom + 1), "--address", lab.addr(1),
                 "--peers", peers, "--id", "secure-h1", "--secure", (pki / "srv1").string()}),
      tmp("peers", "ssrv.log"));
  ASSERT_TRUE(ssrv.wait_for_output("serving on domain", 20)) << ssrv.output();
  Process sr(
      lab.on(0, {kBin, "request", ex("requests/temsrad_rigid.yaml"), "--domain",
                 std::to_string(dom + 1), "--address", lab.addr(0), "--peers", peers, "--secure",
                 (pki / "alice").string(), "--json", "--quiet", "--timeout", "30"}),
      tmp("peers", "sr.log"));
  ASSERT_EQ(sr.wait(60), 0) << sr.output() << "\n--- server:\n" << ssrv.output();
  EXPECT_EQ(json_of(sr)["server"], "secure-h1");
  Process sds = run({"request", ex("requests/temsrad_rigid.yaml"), "--domain",
                     std::to_string(dom + 1), "--address", "10.250.140.1", "--discovery-server",
                     "10.250.140.1", "--secure", (pki / "alice").string(), "--timeout", "3"},
                    tmp("peers", "sds.log"));
  EXPECT_EQ(sds.wait(30), 2) << sds.output();
  EXPECT_NE(sds.output().find("--secure with --discovery-server"), std::string::npos)
      << sds.output();
  // the controller takes the same options
  Process c({kController, "--trajectory", "x", "--model", ex("models/temsrad_arm.yaml"),
             "--address", "10.250.140.1", "--peers", "x"},
            tmp("peers", "ctl.log"));
  EXPECT_EQ(c.wait(30), 2) << c.output();
  EXPECT_NE(c.output().find("--peers: 'x' is not"), std::string::npos) << c.output();
}

// Service benchmark (real `flexinv serve` processes on loopback, domain 120+):
//   1. request→reply overhead beyond the solve for 10 KB, 1 MB and 8 MB trajectories (after a
//      warm-up of kSharedReplySamples + 2 requests of each size): the round
//      trip minus the server's own solve time, and the same request solved locally in this run as
//      the baseline; beside it, in the same run, a memcpy of the trajectory's bytes and a bare
//      Fast DDS round trip (a small Request out, a Reply of the same size back, from an echo
//      process on the same loopback profile: what DDS itself costs), by transport, by data
//      sharing, and by data sharing after sleeping as long as the server's solve (as every
//      process of a request's way has slept when its reply goes: what DDS costs then);
//   2. sustained requests/s for small single-link requests with 1 and 2 workers (pipelined, two
//      requests per worker in flight);
//   3. server RSS before and after 10 000 requests;
//   4. bytes of replies each client receives with 1, 4 and 16 clients, each sending 10 requests
//      (0.27 MB replies), replies in each client's own partition (#22) vs the shared partition
//      (every client receives every reply; the baseline, measured in the same run).
// Usage: flexinv_service_bench FLEXINV_BINARY [--requests N] [--isolation process|thread]
//        [--only overhead]   (section 1 alone)
//        [--baseline OTHER_FLEXINV]   (section 1 also for a server of another build, e.g. the
//        commit before a change, on its own domain: each timed request goes to both servers in
//        turn, so the two are measured in the same seconds of this VM's varying speed)
//        env FLEXINV_BENCH_SIZES=10000,1000000 (section 1's sizes in bytes), FLEXINV_BENCH_REPS=N
//        (its timed requests per size, 5 by default: the median is reported)
#include <signal.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <fcntl.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <functional>
#include <map>
#include <memory>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "problems/request.hpp"
#include "service/bus.hpp"
#include "service/client.hpp"
#include "service/codec.hpp"
#include "solvers/inversion/invert.hpp"

using namespace flexinv;
using namespace flexinv::service;
using Clock = std::chrono::steady_clock;

namespace {

std::string g_isolation = "process";  // the servers' --isolation

pid_t spawn_server(const std::string& bin, int domain, int workers) {
  pid_t p = fork();
  if (p == 0) {
    int fd = open("/dev/null", O_WRONLY);
    dup2(fd, 2);
    dup2(fd, 1);
    execl(bin.c_str(), bin.c_str(), "serve", "--domain", std::to_string(domain).c_str(),
          "--workers", std::to_string(workers).c_str(), "--queue", "1000", "--isolation",
          g_isolation.c_str(), "--quiet", nullptr);
    _exit(127);
  }
  return p;
}

void stop(pid_t p) {
  kill(p, SIGTERM);
  waitpid(p, nullptr, 0);
}

long rss_kb(pid_t p) {
  std::ifstream in("/proc/" + std::to_string(p) + "/status");
  std::string line;
  while (std::getline(in, line))
    if (line.rfind("VmRSS:", 0) == 0) return std::stol(line.substr(6));
  return -1;
}

RequestParts temsrad(long rows, double end = 0.5) {
  std::ostringstream y;
  y.precision(17);
  y << "model: " << FLEXINV_SOURCE_DIR << "/examples/models/temsrad_arm.yaml\nmethod: rigid\n"
    << "output: theta_tip\npath: {type: rest_to_rest, start: [0], end: [" << end
    << "], duration: 1.0}\nsample_rate: " << (rows - 1) << "\noptions: {replay: false}\n";
  return request_parts(Field::load_string(y.str(), "<bench>"));
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

// The bare DDS baseline: a process that answers each Request on `domain` with a Reply carrying
// `request.time_limit_s()` doubles (the size asked for), on the shared reply partition.
pid_t spawn_echo(int domain) {
  pid_t p = fork();
  if (p != 0) return p;
  prctl(PR_SET_PDEATHSIG, SIGKILL);
  {
    Bus bus(domain, "", "bench-echo");
    auto* w = bus.writer(bus.reply_topic(), writer_qos(true, 1, Durability::volatile_));
    auto* ws = bus.writer(bus.shared_reply_topic(), shared_reply_writer_qos());
    std::string why;
    if (!prepare_data_sharing_pool(ws, &why)) std::fprintf(stderr, "echo: %s\n", why.c_str());
    auto* r = bus.reader(bus.request_topic(), reader_qos(true, 1, Durability::volatile_));
    flexinv_msgs::Request q;
    flexinv_msgs::Reply a;
    eprosima::fastdds::dds::SampleInfo info;
    for (bool stop = false; !stop;) {
      r->wait_for_unread_message(eprosima::fastrtps::Duration_t(1, 0));
      while (!stop && r->take_next_sample(&q, &info) == ReturnCode_t::RETCODE_OK) {
        if (!info.valid_data) continue;
        // (the participant is deleted on the way out: its shared memory goes with it)
        if ((stop = q.request_id() == "stop")) break;
        a.request_id(q.request_id());
        a.trajectory().data().assign(static_cast<size_t>(q.time_limit_s()), 1.0);
        // per_client_reply: the data-sharing path (bus.hpp kSharedReplyTopic) where it fits
        (q.per_client_reply() && fits_shared_reply(a) ? ws : w)->write(&a);
      }
    }
  }
  _exit(0);
}

// Median round trip [ms] of 5 requests answered by the echo process with `doubles` doubles
// (after kSharedReplySamples untimed), on flexinv/reply or (`shared`) by data sharing.
// `idle`: each round trip after that long asleep, as a request's reply comes after its solve
// (on a VM, code run after a sleep of ~20 ms finds its caches cold: a request's parse took 75 us
// back to back and 270-300 us after a 20 ms sleep on the developers' VM).
double dds_round_trip(eprosima::fastdds::dds::DataWriter* w, eprosima::fastdds::dds::DataReader* r,
                      size_t doubles, int& n, bool shared,
                      std::chrono::microseconds idle = std::chrono::microseconds(0)) {
  std::vector<double> ms;
  flexinv_msgs::Request q;
  flexinv_msgs::Reply a;
  eprosima::fastdds::dds::SampleInfo info;
  for (int rep = 0; rep < 5 + kSharedReplySamples; ++rep) {
    q.request_id("echo-" + std::to_string(++n));
    q.time_limit_s(static_cast<double>(doubles));
    q.per_client_reply(shared);
    if (idle.count() > 0) std::this_thread::sleep_for(idle);
    const auto t0 = Clock::now();
    w->write(&q);
    for (bool got = false; !got;) {
      r->wait_for_unread_message(eprosima::fastrtps::Duration_t(5, 0));
      while (r->take_next_sample(&a, &info) == ReturnCode_t::RETCODE_OK)
        got = got || (info.valid_data && a.request_id() == q.request_id());
    }
    if (rep >= kSharedReplySamples)  // the first ones of each size: buffers of that size made
      ms.push_back(std::chrono::duration<double, std::milli>(Clock::now() - t0).count());
  }
  return median(ms);
}

// Sends n requests to one server, `in_flight` at a time (make(i, m) fills the i-th), and waits
// for every reply; the wall time [s].
double pipelined(Client& cl, const std::string& sid, long n, long in_flight,
                 const std::function<void(long, flexinv_msgs::Request&)>& make) {
  long sent = 0, done = 0;
  const auto t0 = Clock::now();
  while (done < n) {
    while (sent < n && sent - done < in_flight) {
      flexinv_msgs::Request m;
      make(sent, m);
      cl.send(m, sid);
      ++sent;
    }
    if (cl.next_reply(10.0)) ++done;
  }
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

// Median time [ms] to copy `bytes` into a buffer already touched (the best any copy can do).
double memcpy_ms(size_t bytes) {
  std::vector<char> a(bytes, 1), b(bytes, 0);
  std::vector<double> ms;
  for (int rep = 0; rep < 9; ++rep) {
    const auto t0 = Clock::now();
    std::memcpy(b.data(), a.data(), bytes);
    ms.push_back(std::chrono::duration<double, std::milli>(Clock::now() - t0).count());
  }
  volatile char sink = b[bytes / 2];
  (void)sink;
  return median(ms);
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) {
    std::fprintf(stderr,
                 "usage: %s FLEXINV_BINARY [--requests N] [--isolation process|thread] [--only "
                 "overhead] [--baseline OTHER_FLEXINV]\n",
                 argv[0]);
    return 2;
  }
  const std::string bin = argv[1];
  std::string baseline;  // another build's flexinv, measured beside it in section 1
  long n_rss = 10000;
  bool only_overhead = false;
  for (int i = 2; i + 1 < argc; i += 2) {
    if (std::strcmp(argv[i], "--requests") == 0) n_rss = std::stol(argv[i + 1]);
    if (std::strcmp(argv[i], "--isolation") == 0) g_isolation = argv[i + 1];
    if (std::strcmp(argv[i], "--baseline") == 0) baseline = argv[i + 1];
    if (std::strcmp(argv[i], "--only") == 0)
      only_overhead = std::strcmp(argv[i + 1], "overhead") == 0;
  }

  // 1. overhead vs size
  std::printf("## request -> reply overhead beyond the solve (1 worker, loopback)\n\n");
  if (!baseline.empty()) std::printf("baseline build: %s (domain 128)\n\n", baseline.c_str());
  std::printf(
      "| trajectory | rows | local solve [ms] | round trip [ms] | server solve [ms] | overhead "
      "[ms] | bare Fast DDS round trip [ms] | the same by data sharing [ms] | the same after "
      "a server solve's time asleep [ms] | memcpy [ms] |%s"
      "\n|---|---|---|---|---|---|---|---|---|---|%s\n",
      baseline.empty() ? "" : " baseline build's overhead [ms] | overhead / baseline's |",
      baseline.empty() ? "" : "---|---|");
  {
    pid_t echo = spawn_echo(119);  // (forked before this process has DDS threads)
    pid_t s = spawn_server(bin, 120, 1);
    const pid_t sb = baseline.empty() ? -1 : spawn_server(baseline, 128, 1);
    Bus echo_bus(119, "", "bench-echo-client");
    auto* echo_w =
        echo_bus.writer(echo_bus.request_topic(), writer_qos(true, 1, Durability::volatile_));
    auto* echo_r =
        echo_bus.reader(echo_bus.reply_topic(), reader_qos(true, 1, Durability::volatile_));
    auto* echo_rs = echo_bus.reader(echo_bus.shared_reply_topic(), shared_reply_reader_qos());
    for (int i = 0; i < 200; ++i) {  // matched both ways
      eprosima::fastdds::dds::PublicationMatchedStatus pm;
      eprosima::fastdds::dds::SubscriptionMatchedStatus sm;
      echo_w->get_publication_matched_status(pm);
      echo_r->get_subscription_matched_status(sm);
      eprosima::fastdds::dds::SubscriptionMatchedStatus ss;
      echo_rs->get_subscription_matched_status(ss);
      if (pm.current_count > 0 && sm.current_count > 0 && ss.current_count > 0) {
        prepare_data_sharing_reader(ss.last_publication_handle);
        break;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    int echo_n = 0;
    ClientOptions co;
    co.domain = 120;
    Client cl(co);
    cl.wait_for_servers(1, 20);
    std::unique_ptr<Client> cb;  // the baseline build's server's client
    if (sb > 0) {
      ClientOptions cbo;
      cbo.domain = 128;
      cb = std::make_unique<Client>(cbo);
      cb->wait_for_servers(1, 20);
    }
    const long bytes_per_row = 17 * 8;
    const char* reps_env = std::getenv("FLEXINV_BENCH_REPS");  // timed requests per size
    const int reps = reps_env ? std::max(1, std::atoi(reps_env)) : 5;
    const char* sizes_env = std::getenv("FLEXINV_BENCH_SIZES");  // e.g. "250000,1000000"
    std::vector<long> sizes = {10'000L, 1'000'000L, 8'000'000L};
    if (sizes_env) {
      sizes.clear();
      std::stringstream ss(sizes_env);
      for (std::string tok; std::getline(ss, tok, ',');) sizes.push_back(std::stol(tok));
    }
    for (long target : sizes) {
      const long rows = target / bytes_per_row;
      std::vector<double> rt, srv, local, over, over_base;
      // Warm-up, untimed: a client's first large reply has the server make its shared-memory
      // pool, the second greets its reader, and the next kSharedReplySamples land in fresh pool
      // samples and take 1-3 ms longer each (docs/service.md).
      for (int rep = 0; rep < kSharedReplySamples + 2; ++rep) {
        flexinv_msgs::Request m;
        to_msg(temsrad(rows, 0.4 + 1e-6 * rep), m);
        cl.solve(m, 60);
        if (cb) cb->solve(m, 60);
      }
      for (int rep = 0; rep < reps; ++rep) {
        RequestParts p = temsrad(rows, 0.5 + 1e-6 * rep);  // distinct requests
        auto t0 = Clock::now();
        InversionResult lr = invert(load_request_parts(p, "<bench>"));
        local.push_back(std::chrono::duration<double, std::milli>(Clock::now() - t0).count());
        flexinv_msgs::Request m;
        to_msg(p, m);
        auto timed = [&](Client& c, bool main) {
          const auto t = Clock::now();
          flexinv_msgs::Reply r = c.solve(m, 60);
          const double ms = std::chrono::duration<double, std::milli>(Clock::now() - t).count();
          (main ? over : over_base).push_back(ms - 1e3 * r.summary().solve_time_s());
          if (!main) return;
          rt.push_back(ms);
          srv.push_back(1e3 * r.summary().solve_time_s());
        };
        // (with a baseline: both servers in turn, which first alternating)
        if (cb && rep % 2 == 1) timed(*cb, false);
        timed(cl, true);
        if (cb && rep % 2 == 0) timed(*cb, false);
      }
      const size_t doubles = static_cast<size_t>(rows * bytes_per_row / 8);
      const double dds_ms = dds_round_trip(echo_w, echo_r, doubles, echo_n, false);
      const size_t shared_doubles = (kSharedReplyBytes - 4096) / 8;
      const bool fits = doubles <= shared_doubles;
      const std::string ds_ms =
          fits ? std::to_string(dds_round_trip(echo_w, echo_rs, doubles, echo_n, true)).substr(0, 5)
               : "-";
      // (what the service's reply meets: every process asleep for the solve's time before it)
      const auto idle = std::chrono::microseconds(static_cast<long>(1e3 * median(srv)));
      const std::string ds_idle_ms =
          fits ? std::to_string(dds_round_trip(echo_w, echo_rs, doubles, echo_n, true, idle))
                     .substr(0, 5)
               : "-";
      std::printf("| %.2f MB | %ld | %.3f | %.3f | %.3f | %.3f | %.3f | %s | %s | %.3f |",
                  rows * bytes_per_row / 1e6, rows, median(local), median(rt), median(srv),
                  median(over), dds_ms, ds_ms.c_str(), ds_idle_ms.c_str(), memcpy_ms(doubles * 8));
      if (cb) std::printf(" %.3f | %.2f |", median(over_base), median(over) / median(over_base));
      std::printf("\n");
    }
    stop(s);
    if (sb > 0) stop(sb);
    {
      flexinv_msgs::Request q;
      q.request_id("stop");
      echo_w->write(&q);
    }
    waitpid(echo, nullptr, 0);
  }

  if (only_overhead) return 0;

  // 2. sustained throughput
  std::printf(
      "\n## sustained small requests (TEMSRAD, 101 samples, no replay)\n\n| workers | requests | "
      "wall [s] | requests/s |\n|---|---|---|---|\n");
  std::map<int, double> rate;
  for (int workers : {1, 2}) {
    pid_t s = spawn_server(bin, 121 + workers, workers);
    ClientOptions co;
    co.domain = 121 + workers;
    Client cl(co);
    cl.wait_for_servers(1, 20);
    const std::string sid = cl.servers().front().id;
    const int N = 2000;
    const double wall = pipelined(cl, sid, N, 2 * workers, [](long i, flexinv_msgs::Request& m) {
      to_msg(temsrad(101, 0.1 + 1e-7 * double(i)), m);
    });
    rate[workers] = N / wall;
    std::printf("| %d | %d | %.2f | %.0f |\n", workers, N, wall, N / wall);
    stop(s);
  }
  std::printf("\nratio 2 workers / 1 worker: %.2f\n", rate[2] / rate[1]);

  // 2b. 1 MB replies with and without a trajectory id: what writing each to the trajectory topic
  // (after the reply) costs the solver thread.
  std::printf(
      "\n## 1 MB replies (7352 rows), 1 worker, 2 in flight: without / with a trajectory id\n\n"
      "| trajectory id | requests | wall [s] | requests/s |\n|---|---|---|---|\n");
  {
    pid_t s = spawn_server(bin, 124, 1);
    ClientOptions co;
    co.domain = 124;
    Client cl(co);
    cl.wait_for_servers(1, 20);
    const std::string sid = cl.servers().front().id;
    std::map<bool, double> r1;
    for (bool tid : {false, true, false, true}) {  // twice each, alternating; the second counts
      const int N = 30;
      r1[tid] = N / pipelined(cl, sid, N, 2, [tid](long i, flexinv_msgs::Request& m) {
                  to_msg(temsrad(7352, 0.2 + 1e-7 * double(i) + (tid ? 1e-3 : 0)), m);
                  if (tid) m.trajectory_id("bench-" + std::to_string(i % 4));
                });
    }
    for (bool tid : {false, true})
      std::printf("| %s | 30 | %.2f | %.1f |\n", tid ? "yes" : "no", 30 / r1[tid], r1[tid]);
    stop(s);
  }

  // 3. RSS before/after
  {
    pid_t s = spawn_server(bin, 125, 2);
    ClientOptions co;
    co.domain = 125;
    Client cl(co);
    cl.wait_for_servers(1, 20);
    const std::string sid = cl.servers().front().id;
    auto run = [&](long n, long offset) {
      pipelined(cl, sid, n, 4, [offset](long i, flexinv_msgs::Request& m) {
        to_msg(temsrad(101, 0.2 + 1e-8 * double(offset + i)), m);
      });
    };
    run(200, 0);  // warm up: pools and caches reach their working size
    const long before = rss_kb(s);
    run(n_rss, 1000000);
    const long after = rss_kb(s);
    std::printf(
        "\n## server RSS\n\nafter warm-up (200 requests): %ld kB; after %ld more requests: %ld kB "
        "(growth %+ld kB, %.2f bytes/request)\n",
        before, n_rss, after, after - before, 1024.0 * (after - before) / double(n_rss));
    stop(s);
  }
  // 4. per-client received bytes vs the number of clients
  std::printf(
      "\n## reply bytes received per client (10 requests each, 2000-row replies, 2 workers)\n\n"
      "| clients | own partition: MB per client | foreign replies | shared partition: MB per "
      "client | foreign replies | ratio shared/own |\n|---|---|---|---|---|---|\n");
  {
    pid_t s = spawn_server(bin, 126, 2);
    for (int clients : {1, 4, 16}) {
      double mb[2] = {0, 0};
      long foreign[2] = {0, 0};
      for (int shared = 0; shared < 2; ++shared) {
        std::vector<double> bytes(static_cast<size_t>(clients), 0.0);
        std::vector<long> fr(static_cast<size_t>(clients), 0);
        std::vector<std::thread> ts;
        std::atomic<int> ready{0};
        for (int c = 0; c < clients; ++c)
          ts.emplace_back([&, c] {
            ClientOptions co;
            co.domain = 126;
            co.per_client_replies = shared == 0;
            Client cl(co);
            cl.wait_for_servers(1, 30);
            // all clients listen before anyone asks: the shared partition then carries every
            // reply to every client
            ++ready;
            while (ready.load() < clients)
              std::this_thread::sleep_for(std::chrono::milliseconds(5));
            std::this_thread::sleep_for(std::chrono::milliseconds(300));
            const std::string sid = cl.servers().front().id;
            for (int i = 0; i < 10; ++i) {
              flexinv_msgs::Request m;
              to_msg(temsrad(2000, 0.3 + 1e-6 * (1000 * clients + 100 * c + i + 50000 * shared)),
                     m);
              cl.send(m, sid);
            }
            for (int done = 0; done < 10;)
              if (cl.next_reply(30.0)) ++done;
            std::this_thread::sleep_for(std::chrono::milliseconds(500));  // the others' last ones
            const ClientTraffic t = cl.traffic();
            bytes[static_cast<size_t>(c)] = t.reply_bytes;
            fr[static_cast<size_t>(c)] = t.foreign_replies;
          });
        for (auto& t : ts) t.join();
        double sum = 0;
        for (double b : bytes) sum += b;
        mb[shared] = sum / clients / 1e6;
        for (long f : fr) foreign[shared] += f;
      }
      std::printf("| %d | %.2f | %ld | %.2f | %ld | %.1f |\n", clients, mb[0], foreign[0], mb[1],
                  foreign[1], mb[1] / mb[0]);
    }
    stop(s);
  }
  return 0;
}

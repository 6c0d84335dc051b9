// `flexinv serve`, `request`, `batch`, `export`: the DDS service and the trajectory store.
#include <signal.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <deque>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>
#include <thread>

#include "clients/commands.hpp"
#include "problems/errors.hpp"
#include "problems/limits.hpp"
#include "problems/model_io.hpp"
#include "problems/signal.hpp"
#include "problems/text.hpp"
#include "service/client.hpp"
#include "service/codec.hpp"
#include "service/export.hpp"
#include "service/server.hpp"
#include "service/store.hpp"
#include "solvers/inversion/invert.hpp"
#include "solvers/inversion/summary_json.hpp"

namespace flexinv::cli {

using nlohmann::json;
using namespace flexinv::service;
using Clock = std::chrono::steady_clock;

namespace {

// Ctrl-C or SIGTERM while `request` or `batch` waits on servers: what it asked is cancelled at
// the servers, then it exits 130 (a second one ends it at once: the handler is reset).
std::atomic<bool> g_interrupted{false};
extern "C" void on_interrupt(int sig) {
  g_interrupted = true;
  ::signal(sig, SIG_DFL);
}
void catch_interrupts() {
  struct sigaction sa {};
  sa.sa_handler = on_interrupt;
  sa.sa_flags = SA_RESTART;
  sigemptyset(&sa.sa_mask);
  sigaction(SIGINT, &sa, nullptr);
  sigaction(SIGTERM, &sa, nullptr);
}
bool interrupted() { return g_interrupted.load(); }

int exit_code_of(const std::string& status) {
  if (status == "ok") return 0;
  if (status == "invalid") return 2;
  return 1;
}

// The reply's trajectory written exactly as `flexinv solve -o` writes it.
void write_reply_csv(const flexinv_msgs::Reply& r, const std::string& path) {
  Table2D t = from_msg(r.trajectory());
  write_csv(path, t.columns, t.data);
}

}  // namespace

// ------------------------------------------------------------------------------------------------
int run_serve(const ServeArgs& a) {
  return guarded([&] {
    ServerOptions o;
    o.domain = a.domain;
    o.workers = a.workers;
    o.queue_capacity = a.queue;
    o.store_path = a.store;
    o.network = a.net;
    o.secure_dir = a.secure;
    o.server_id = a.id;
    o.default_time_limit_s = a.time_limit;
    o.quiet = a.quiet;
    o.data_dirs = a.data_dirs;
    o.isolate = a.isolation == "process";
    for (const std::string& nm : a.models) {
      auto eq = nm.find('=');
      if (eq == std::string::npos || eq == 0)
        throw InputError("--model " + nm + ": expected NAME=FILE");
      // (checked now: a request naming it would otherwise fail only when it comes)
      const std::string file = nm.substr(eq + 1), text = read_text_file(file);
      load_model_text(text, file);
      o.models[nm.substr(0, eq)] = text;
    }
    // SIGINT/SIGTERM are taken by one thread (sigwait), so DDS threads never see them.
    sigset_t set;
    sigemptyset(&set);
    sigaddset(&set, SIGINT);
    sigaddset(&set, SIGTERM);
    pthread_sigmask(SIG_BLOCK, &set, nullptr);
    Server server(o);
    std::thread sig([&] {
      int s = 0;
      sigwait(&set, &s);
      if (!a.quiet) std::fprintf(stderr, "[%s] signal %d: shutting down\n", server.id().c_str(), s);
      server.stop();
    });
    server.run();
    sig.join();
    return 0;
  });
}

// ------------------------------------------------------------------------------------------------
int run_request(const RequestArgs& a) {
  return guarded([&] {
    check_distinct_files({{"REQUEST", a.request}, {"--output", a.output}});
    RequestParts parts = request_parts(Field::load_file(a.request));
    // Validate locally first: a bad request is reported with its file and field, as `solve` does.
    Request local = load_request_parts(parts, a.request);
    ClientOptions co;
    co.domain = a.domain;
    co.network = a.net;
    co.secure_dir = a.secure;
    Client client(co);
    flexinv_msgs::Request m;
    to_msg(parts, m);
    m.trajectory_id(a.trajectory_id);
    double last = -1;
    auto t0 = Clock::now();
    catch_interrupts();
    auto progress = [&](const flexinv_msgs::Progress& p) {
      if (a.quiet) return;
      double el = std::chrono::duration<double>(Clock::now() - t0).count();
      if (el - last < 0.2) return;
      last = el;
      std::fprintf(stderr, "\r[%s] %-8s %5.1f%%", p.server_id().c_str(), p.stage().c_str(),
                   100.0 * p.fraction());
    };
    flexinv_msgs::Reply r = client.solve(m, a.timeout, progress, interrupted);
    if (!a.quiet && last >= 0) std::fprintf(stderr, "\n");
    if (!a.output.empty() && (r.status() == "ok" || r.status() == "failed") &&
        r.trajectory().rows() > 0)
      write_reply_csv(r, a.output);
    Summary s = summary_of(r, local.outputs);
    if (a.json) {
      json j = summary_to_json(s);
      j["server"] = r.server_id();
      j["cache_hit"] = r.cache_hit();
      j["request_hash"] = r.request_hash();
      j["trajectory_id"] = r.trajectory_id();
      j["reply_status"] = r.status();
      std::cout << j.dump(2) << "\n";
    } else if ((r.status() == "ok" || r.status() == "failed") && !r.summary().method().empty()) {
      // (a failure before any solve, e.g. a worker killed, has no summary to print)
      print_summary(s, local.model->inputs());
      std::printf("server          %s%s\n", r.server_id().c_str(),
                  r.cache_hit() ? " (from the store)" : "");
      std::printf("trajectory id   %s\n", r.trajectory_id().c_str());
    }
    if (r.status() != "ok") std::cerr << r.status() << ": " << r.message() << "\n";
    return exit_code_of(r.status());
  });
}

// ------------------------------------------------------------------------------------------------
namespace {

// Sets a dotted key (path.end) in a YAML map, creating maps on the way.
void set_dotted(YAML::Node root, const std::string& key, const YAML::Node& value) {
  size_t dot = key.find('.');
  if (dot == std::string::npos) {
    root[key] = value;
    return;
  }
  YAML::Node child = root[key.substr(0, dot)];
  if (!child.IsMap()) {
    child = YAML::Node(YAML::NodeType::Map);
    root[key.substr(0, dot)] = child;
  }
  set_dotted(child, key.substr(dot + 1), value);
}

struct BatchJob {
  std::string name;
  std::string model_name;
  RequestParts parts;
  std::string hash;
};

std::vector<BatchJob> expand_jobs(const std::string& jobs_file) {
  Field root = Field::load_file(jobs_file);
  root.only_keys({"request", "jobs", "grid", "notes"});
  Field rf = root.required("request");
  YAML::Node base;
  std::string origin;
  if (rf.is_scalar()) {
    std::filesystem::path p(rf.text());
    if (p.is_relative()) p = std::filesystem::path(jobs_file).parent_path() / p;
    origin = p.string();
    base = Field::load_file(origin).node();
  } else {
    if (!rf.is_map()) rf.fail("expected a request file name or an inline request map");
    origin = jobs_file;
    base = rf.node();
  }
  // explicit jobs × grid
  std::vector<std::pair<std::string, std::vector<std::pair<std::string, YAML::Node>>>> variants;
  if (root.has("jobs")) {
    for (const Field& j : root["jobs"].items()) {
      if (!j.is_map()) j.fail("expected a map of dotted keys, e.g. {path.end: [0.3]}");
      std::string name;
      std::vector<std::pair<std::string, YAML::Node>> sets;
      for (auto it = j.node().begin(); it != j.node().end(); ++it) {
        if (!it->first.IsScalar() || (it->first.Scalar() == "name" && !it->second.IsScalar()))
          j.fail("expected dotted keys with values, and a name that is text");
        std::string k = it->first.Scalar();
        if (k == "name")
          name = it->second.Scalar();
        else
          sets.emplace_back(k, it->second);
      }
      variants.emplace_back(name, sets);
    }
  } else {
    variants.push_back({"", {}});
  }
  if (root.has("grid")) {
    Field g = root["grid"];
    if (!g.is_map()) g.fail("expected a map: dotted key -> list of values");
    // The job count (a product) in floating point before any job is made.
    double count = static_cast<double>(variants.size());
    for (auto it = g.node().begin(); it != g.node().end(); ++it)
      count *= it->second.IsSequence() ? static_cast<double>(it->second.size()) : 1.0;
    checked_count(count, 1, resource_limits().max_batch_jobs, "jobs",
                  g.where() + ": the product of the grid's value counts" +
                      (root.has("jobs") ? " times the jobs" : std::string()),
                  "split the batch into several files");
    for (auto it = g.node().begin(); it != g.node().end(); ++it) {
      if (!it->first.IsScalar()) g.fail("every key must be a dotted name");
      std::string k = it->first.Scalar();
      if (!it->second.IsSequence() || it->second.size() == 0)
        g[k].fail("expected a non-empty list of values");
      decltype(variants) next;
      for (const auto& [name, sets] : variants)
        for (size_t i = 0; i < it->second.size(); ++i) {
          auto s = sets;
          s.emplace_back(k, it->second[i]);
          next.emplace_back(name.empty() ? "" : name + "-" + std::to_string(i), s);
        }
      variants.swap(next);
    }
  }
  std::vector<BatchJob> out;
  std::set<std::string> seen;
  for (size_t i = 0; i < variants.size(); ++i) {
    YAML::Node n = YAML::Clone(base);
    for (const auto& [k, v] : variants[i].second) set_dotted(n, k, v);
    BatchJob job;
    job.name = variants[i].first;
    job.parts = request_parts(Field(n, origin));
    Request checked =
        load_request_parts(job.parts, origin + " (job " + std::to_string(i + 1) + ")");
    job.model_name = checked.model->name();
    job.hash = request_hash(job.parts);
    if (seen.insert(job.hash).second) out.push_back(std::move(job));
  }
  return out;
}

}  // namespace

int run_batch(const BatchArgs& a) {
  return guarded([&] {
    std::vector<BatchJob> jobs = expand_jobs(a.jobs);
    TrajectoryStore store(a.store);
    std::deque<size_t> pending;
    size_t stored_before = 0;
    for (size_t i = 0; i < jobs.size(); ++i) {
      if (store.contains_hash(jobs[i].hash))
        ++stored_before;
      else
        pending.push_back(i);
    }
    std::fprintf(stderr, "batch: %zu jobs, %zu already in %s, %zu to compute\n", jobs.size(),
                 stored_before, a.store.c_str(), pending.size());
    size_t done = 0, failed = 0, cache_hits = 0, resent = 0;
    double elapsed_s = 0;
    std::vector<std::string> failures;
    std::map<std::string, unsigned long long> per_server;
    if (!pending.empty()) {
      ClientOptions co;
      co.domain = a.domain;
      co.network = a.net;
      co.secure_dir = a.secure;
      Client client(co);
      if (!client.wait_for_servers(1, std::min(a.timeout, 30.0)))
        throw UnavailableError("no flexinv server on domain " + std::to_string(a.domain) +
                               " (is `flexinv serve` running, with the same --domain?)");
      // (a campaign over several hosts starts when they are all there; later ones join anyway)
      if (a.servers > 1 &&
          !client.wait_for_servers(static_cast<size_t>(a.servers), std::min(a.timeout, 60.0)))
        throw UnavailableError(
            std::to_string(client.servers().size()) + " of the " + std::to_string(a.servers) +
            " servers asked for (--servers) on domain " + std::to_string(a.domain) + " within " +
            num_text(std::min(a.timeout, 60.0)) + " s");
      struct Out {
        size_t job;
        std::string server;
      };
      std::map<std::string, Out> outstanding;    // request id → job
      std::map<size_t, std::string> request_of;  // job → request id (kept across resends)
      const auto t0 = Clock::now();
      const bool tty = isatty(2);
      double last_print = -1;
      const size_t total = pending.size();
      catch_interrupts();
      while (!pending.empty() || !outstanding.empty()) {
        // (the jobs in flight are cancelled at their servers: none solves on for nobody)
        const bool out_of_time =
            std::chrono::duration<double>(Clock::now() - t0).count() > a.timeout;
        if (out_of_time || interrupted()) {
          for (const auto& [rid, o] : outstanding) client.cancel(rid);
          const std::string left = std::to_string(pending.size() + outstanding.size()) +
                                   " jobs left, the " + std::to_string(outstanding.size()) +
                                   " in flight cancelled (run again to resume)";
          if (out_of_time) throw UnavailableError("batch: time limit reached with " + left);
          throw CancelledError("batch interrupted with " + left, false);
        }
        auto servers = client.servers();
        std::set<std::string> live;
        for (const auto& s : servers) live.insert(s.id);
        // Jobs of vanished servers go back to the queue.
        for (auto it = outstanding.begin(); it != outstanding.end();) {
          if (!live.count(it->second.server)) {
            pending.push_front(it->second.job);
            it = outstanding.erase(it);
            ++resent;
          } else {
            ++it;
          }
        }
        // Keep every server busy: up to 2 requests per worker in flight.
        for (const auto& s : servers) {
          size_t inflight = 0;
          for (const auto& [rid, o] : outstanding) inflight += o.server == s.id;
          while (!pending.empty() && inflight < 2 * std::max(1u, s.workers)) {
            size_t j = pending.front();
            pending.pop_front();
            if (!request_of.count(j)) request_of[j] = client.new_request_id();
            flexinv_msgs::Request m;
            to_msg(jobs[j].parts, m);
            m.request_id(request_of[j]);
            m.trajectory_id(jobs[j].name);
            client.send(m, s.id);
            outstanding[m.request_id()] = {j, s.id};
            ++inflight;
          }
        }
        if (auto r = client.next_reply(0.2)) {
          auto it = outstanding.find(r->request_id());
          if (it != outstanding.end()) {
            const size_t j = it->second.job;
            outstanding.erase(it);
            if (r->status() == "busy" || r->status() == "shutdown") {
              pending.push_back(j);
              ++resent;
            } else if (r->status() == "ok") {
              store.insert(make_stored(jobs[j].parts, r->request_hash(), jobs[j].name,
                                       jobs[j].model_name, summary_of(*r, jobs[j].parts.outputs),
                                       from_msg(r->trajectory())));
              ++done;
              cache_hits += r->cache_hit();
              ++per_server[r->server_id()];
            } else {
              ++failed;
              failures.push_back("job " + std::to_string(j + 1) +
                                 (jobs[j].name.empty() ? "" : " (" + jobs[j].name + ")") + ": " +
                                 r->status() + ": " + r->message());
            }
          }
        }
        const double el = std::chrono::duration<double>(Clock::now() - t0).count();
        if (el - last_print >= (tty ? 0.2 : 2.0)) {
          last_print = el;
          const int width = 30;
          const int filled =
              static_cast<int>(width * double(done + failed) / std::max<size_t>(1, total));
          std::fprintf(
              stderr, "%s[%.*s%*s] %zu/%zu done, %zu failed, %zu in flight, %zu server(s)%s",
              tty ? "\r" : "", filled, "##############################", width - filled, "",
              done + failed, total, failed, outstanding.size(), servers.size(), tty ? "" : "\n");
        }
      }
      if (tty) std::fprintf(stderr, "\n");
      elapsed_s = std::chrono::duration<double>(Clock::now() - t0).count();
    }
    json j = {{"jobs", jobs.size()},
              {"already_stored", stored_before},
              {"computed", done},
              {"failed", failed},
              {"server_cache_hits", cache_hits},
              {"resent", resent},
              {"elapsed_s", elapsed_s},
              {"requests_per_s", elapsed_s > 0 ? double(done + failed) / elapsed_s : 0.0},
              {"stored_total", store.count()},
              {"per_server", per_server},
              {"failures", failures}};
    if (a.json) {
      std::cout << j.dump(2) << "\n";
    } else {
      std::printf("batch: %zu jobs: %zu already stored, %zu computed, %zu failed; %ld in %s\n",
                  jobs.size(), stored_before, done, failed, store.count(), a.store.c_str());
      for (const auto& f : failures) std::printf("  %s\n", f.c_str());
    }
    return failed ? 1 : 0;
  });
}

// ------------------------------------------------------------------------------------------------
int run_export(const ExportArgs& a) {
  return guarded([&] {
    if (!std::filesystem::exists(a.store)) throw InputError(a.store + ": no such trajectory store");
    if (a.list && !a.id.empty())
      throw InputError("export: --list lists every trajectory; give --id without it to export one");
    TrajectoryStore store(a.store, TrajectoryStore::Open::existing_for_reading);
    if (a.list) {
      std::printf("%-20s %-10s %-20s %8s %5s  %s\n", "id", "method", "created", "rows", "cols",
                  "request hash");
      for (const auto& r : store.list())
        std::printf("%-20s %-10s %-20s %8ld %5ld  %s\n", r.id.c_str(), r.method.c_str(),
                    r.created_utc.c_str(), r.rows, r.cols, r.request_hash.c_str());
      return 0;
    }
    if (a.id.empty()) throw InputError("export: --id is required (use --list to see the ids)");
    auto t = store.find_by_id(a.id);
    if (!t) t = store.find_by_hash(a.id);
    if (!t)
      throw InputError(a.store + ": no trajectory with id or request hash '" + a.id +
                       "' (use --list)");
    // (an id is any text a client chose: as a file name only its last component, no "..")
    std::string out = a.output;
    if (out.empty()) {
      std::string name = std::filesystem::path(a.id).filename().string();
      if (name.empty() || name == "." || name == "..")
        throw InputError("export: --id " + a.id + " makes no file name: give -o FILE");
      out = name + "." + (a.format == "hdf5" ? "h5" : a.format);
    }
    check_distinct_files({{"STORE", a.store}, {"--output", out}});
    export_trajectory(*t, a.format, out);
    std::printf("exported %s (%ld x %ld) to %s\n", t->id.c_str(),
                static_cast<long>(t->table.data.rows()), static_cast<long>(t->table.data.cols()),
                out.c_str());
    return 0;
  });
}

}  // namespace flexinv::cli

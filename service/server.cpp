#include "service/server.hpp"

#include <malloc.h>
#include <sys/statvfs.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdio>
#include <deque>
#include <filesystem>
#include <functional>
#include <map>
#include <mutex>
#include <nlohmann/json.hpp>
#include <optional>
#include <set>
#include <sstream>
#include <thread>
#include <vector>

#include "flexinv.h"
#include "problems/errors.hpp"
#include "problems/limits.hpp"
#include "problems/text.hpp"
#include "service/bus.hpp"
#include "service/codec.hpp"
#include "service/store.hpp"
#include "service/trace.hpp"
#include "service/worker.hpp"
#include "solvers/inversion/invert.hpp"
#include "solvers/inversion/summary_json.hpp"

namespace flexinv::service {

using namespace eprosima::fastdds::dds;
using Clock = std::chrono::steady_clock;

namespace {

struct Job {
  flexinv_msgs::Request req;
  std::string client_prefix;  // GUID prefix of the requesting participant
  std::atomic<bool> cancel{false};
  std::mutex mu;
  std::string stage = "queued";
  double fraction = 0;
  bool large = false;         // its reply was large: give the memory back after it
  bool worker_woken = false;  // WorkerPool::wake told a worker of it (under Impl::mu, or by
                              // the listener's dispatch before it hands the job over)
  // What the server makes of the request before a worker gets it (Impl::prepare).
  struct Prepared {
    RequestParts parts;
    std::string model_name;  // a registered model's, else ""
    std::string hash;
    Clock::time_point t0;  // its time limit counts from here
  };
  // Sent to its slot's worker by the DDS listener itself (Impl::dispatch): the slot's thread
  // only waits for the answer. Written by the listener before it hands the job over (clearing
  // `dispatching` under Impl::mu), read by the slot's thread after.
  std::optional<Prepared> sent;
  bool dispatching = false;  // (under Impl::mu) being sent: its slot's thread waits
};
using JobPtr = std::shared_ptr<Job>;

}  // namespace

struct Server::Impl : public DataReaderListener, public DataWriterListener {
  ServerOptions o;
  std::string id;
  std::unique_ptr<Bus> bus;
  std::unique_ptr<TrajectoryStore> store;
  ModelCache models;                 // the same models arrive again and again: parse each once
  std::unique_ptr<WorkerPool> pool;  // o.isolate: one worker process per server thread
  DataWriter* reply_w = nullptr;
  DataWriter* progress_w = nullptr;
  DataWriter* status_w = nullptr;
  DataWriter* traj_w = nullptr;

  std::mutex mu;
  std::condition_variable cv;
  std::deque<JobPtr> queue;
  std::vector<JobPtr> running;
  std::vector<size_t> idle_slots;  // of the server threads waiting for a job
  std::vector<JobPtr> assigned;  // per slot: a job the listener gave that slot's thread (dispatch)
  std::set<std::pair<std::string, std::string>> active;  // (client, request) queued or running
  // With DDS Security: each trajectory id's owner, the authenticated identity that first asked
  // for it (identity_of).
  std::map<std::string, std::string> trajectory_owner;
  std::map<std::string, std::string> poison;  // request hash → how it ended a worker
  bool stopping = false;
  std::atomic<unsigned long long> served{0};
  std::vector<std::thread> workers;
  std::thread ticker;
  std::mutex traj_mu;
  std::deque<flexinv_msgs::Trajectory> published_keys;  // key-only samples, oldest first
  std::mutex match_mu;
  std::condition_variable match_cv;
  // participant prefixes of the reply readers each reply writer has matched
  std::map<const DataWriter*, std::multiset<std::string>> reply_readers;
  // participants whose reply readers matched and then all went: they have left (the newest
  // kMaxDeparted)
  static constexpr size_t kMaxDeparted = 1024;
  std::set<std::string> departed;
  std::set<std::string> twins;  // participants of other servers with this id (take_statuses)
  std::deque<std::string> departed_order;
  std::mutex stop_mu;
  std::condition_variable stop_cv;
  bool stop_requested = false;

  // The participant goes first: its listener threads call into the members declared after it.
  ~Impl() override {
    stop_replier();  // (run() stops it; a server destroyed without running has none)
    bus.reset();
  }

  explicit Impl(ServerOptions opt) : o(std::move(opt)) {
    id = o.server_id.empty() ? host_process_id() : o.server_id;
    if (o.workers < 1) throw InputError("serve: --workers must be >= 1");
    if (o.queue_capacity < 1) throw InputError("serve: --queue must be >= 1");
    spare_tables.resize(static_cast<size_t>(o.workers));
    assigned.resize(static_cast<size_t>(o.workers));
    if (!o.store_path.empty()) store = std::make_unique<TrajectoryStore>(o.store_path);
    if (o.isolate)
      pool = std::make_unique<WorkerPool>(static_cast<size_t>(o.workers), o.worker_executable);
    bus = std::make_unique<Bus>(o.domain, o.network, "flexinv-server-" + id, o.secure_dir);
    try {
      if (bus->shared_reply_topic()) {  // where this server uses data sharing
        const int stale = remove_stale_data_sharing_pools();
        if (stale > 0)
          log("removed " + std::to_string(stale) +
              " shared-memory reply pool(s) of killed servers from /dev/shm");
      }
      bus->reader(bus->request_topic(), reader_qos(true, 1, Durability::volatile_), this);
      bus->reader(bus->cancel_topic(), reader_qos(true, 1, Durability::volatile_), this);
      reply_w = bus->writer(bus->reply_topic(), writer_qos(true, 1, Durability::volatile_), this);
      progress_w = bus->writer(bus->progress_topic(), writer_qos(false, 64, Durability::volatile_));
      status_w =
          bus->writer(bus->status_topic(), writer_qos(false, 1, Durability::transient_local));
      // An id given on the command line may be given twice: both servers would then take every
      // request sent to it (each a request others sent to "their" server). Watched here, so that
      // each says so (the lab's permissions let a secure server publish status, not read it).
      if (!o.server_id.empty() && o.secure_dir.empty())
        bus->reader(bus->status_topic(), keyed_reader_qos(Durability::transient_local), this);
      // One sample per trajectory id; the server empties all but the newest
      // max_published_trajectories (publish_trajectory). A bound on the instances here made every
      // write beyond it fail once the bound was reached.
      DataWriterQos tq = writer_qos(false, 1, Durability::transient_local);
      tq.resource_limits().max_instances = 0;
      tq.resource_limits().max_samples_per_instance = 1;
      tq.resource_limits().max_samples = 0;
      traj_w = bus->writer(bus->trajectory_topic(), tq);
    } catch (...) {
      bus.reset();  // as in the destructor, which a throwing constructor does not reach
      throw;
    }
  }

  void log(const std::string& s, bool always = false) {
    if (!o.quiet || always) std::fprintf(stderr, "[%s] %s\n", id.c_str(), s.c_str());
  }

  // --- incoming ---------------------------------------------------------------------------
  // Called on a DDS thread, possibly while the readers are still being created: tell them apart
  // by type, not by pointer.
  void on_data_available(DataReader* r) override {
    const std::string type = r->type().get_type_name();
    if (type == "flexinv_msgs::Request")
      take_requests(r);
    else if (type == "flexinv_msgs::Cancel")
      take_cancels(r);
    else if (type == "flexinv_msgs::ServerStatus")
      take_statuses(r);
  }

  void take_statuses(DataReader* reader) {
    flexinv_msgs::ServerStatus st;
    SampleInfo info;
    while (reader->take_next_sample(&st, &info) == ReturnCode_t::RETCODE_OK) {
      if (!info.valid_data || st.server_id() != id || st.shutting_down() ||
          st.participant_guid() == bus->guid_prefix() ||
          !twins.insert(st.participant_guid()).second)
        continue;
      log("WARNING: another server on domain " + std::to_string(o.domain) + " has the id " + id +
              " (participant " + st.participant_guid() + "): both take every request sent to " +
              id + " and solve it twice; give each server its own --id",
          true);
    }
  }

  void take_requests(DataReader* reader) {
    flexinv_msgs::Request m;
    SampleInfo info;
    while (reader->take_next_sample(&m, &info) == ReturnCode_t::RETCODE_OK) {
      if (!info.valid_data) continue;
      if (!m.target_server().empty() && m.target_server() != id) continue;
      if (m.client_id().empty()) {
        log("dropped a request without client_id (cannot address a reply)");
        continue;
      }
      if (m.request_id().empty()) {
        defer_error(m, "invalid", "request_id is empty", prefix_of_writer(info));
        continue;
      }
      std::unique_lock<std::mutex> lk(mu);
      auto key = std::make_pair(m.client_id(), m.request_id());
      if (active.count(key)) continue;  // a retry of a request already queued or running here
      if (stopping) {
        lk.unlock();
        defer_error(m, "shutdown", "server " + id + " is shutting down", prefix_of_writer(info));
        continue;
      }
      if (static_cast<int>(queue.size()) >= o.queue_capacity) {
        lk.unlock();
        defer_error(m, "busy",
                    "server " + id + " queue is full (" + std::to_string(o.queue_capacity) +
                        " requests); retry later or on another server",
                    prefix_of_writer(info));
        continue;
      }
      if (!o.secure_dir.empty() && !m.trajectory_id().empty()) {
        const std::string who = identity_of(info);
        auto [it, fresh] = trajectory_owner.emplace(m.trajectory_id(), who);
        if (!fresh && it->second != who) {
          lk.unlock();
          log("refused trajectory id " + m.trajectory_id() + " to " + who + " (owned by " +
              it->second + ")");
          defer_error(m, "invalid",
                      "trajectory_id '" + m.trajectory_id() +
                          "' belongs to another participant (the first to ask for it); choose "
                          "another id",
                      prefix_of_writer(info));
          continue;
        }
      }
      trace_point("s.request", m.request_id());
      auto j = std::make_shared<Job>();
      j->req = m;
      j->client_prefix = prefix_of_writer(info);
      active.insert(key);
      if (m.per_client_reply() && !has_writers(m.client_id())) {
        // its client's writers, made while it waits and solves
        flexinv_msgs::Request ids;
        ids.client_id(m.client_id());
        ids.per_client_reply(true);
        defer([this, ids] { release_writers(acquire_writers(ids)); });
      }
      // With a server thread idle and nothing queued before it, this thread sends the request
      // to that thread's worker itself (dispatch): the worker parses and solves while the server
      // thread wakes up to wait for its answer, which takes a thread's wake-up (50-150 us on a
      // VM) and the request's preparation out of the request's way. The slot is the job's from
      // here (not idle, not to be given another job), and the job is running (cancel, shutdown).
      if (pool && !store && queue.empty() && !idle_slots.empty()) {
        const size_t slot = idle_slots.front();
        idle_slots.erase(idle_slots.begin());
        assigned[slot] = j;
        j->dispatching = true;
        running.push_back(j);
        lk.unlock();
        dispatch(*j, slot);  // (without it, the slot's thread prepares and sends it as queued)
        lk.lock();
        j->dispatching = false;
        lk.unlock();
        cv.notify_all();  // (the one thread of that slot among the idle ones)
        continue;
      }
      queue.push_back(j);
      // With one server thread idle, the one notify_one wakes: its worker process is told now,
      // so that it is awake by the time the request reaches it (WorkerPool::wake). (An idle slot's
      // thread leaves its worker alone until it takes a job: it registers idle under mu.)
      if (pool && idle_slots.size() == 1) {
        pool->wake(idle_slots.front());
        j->worker_woken = true;
      }
      cv.notify_one();
    }
  }

  // The request to slot `slot`'s worker, from the DDS listener (take_requests): only what is
  // quick and cannot block — a request of at most kDispatchBytes of text (its hash is quick, and
  // its frame fits the socket's buffer, so the send cannot wait for the worker), no samples file
  // to read (admit_files), no worker to start, no store (its look-up comes first). Whatever it
  // does not do, the slot's thread does as for a queued job, errors and their replies included.
  static constexpr size_t kDispatchBytes = 64 * 1024;
  void dispatch(Job& j, size_t slot) {
    try {
      const flexinv_msgs::Request& m = j.req;
      if (m.model_yaml().size() + m.path_yaml().size() + m.options_yaml().size() +
              m.method_options_yaml().size() >
          kDispatchBytes)
        return;
      if (yaml_may_name(m.path_yaml(), "file")) return;
      // (awake by the time the request is prepared: WorkerPool::wake)
      pool->wake(slot);
      j.worker_woken = true;
      Job::Prepared p = prepare(j.req, false);
      {
        std::lock_guard<std::mutex> lk(mu);
        if (poison.count(p.hash)) return;  // (refused by the slot's thread, with the reason)
      }
      const std::string origin = "request " + j.req.request_id();
      WorkerControl ctl;
      limit(ctl, j.req, time_limit_of(p.parts, origin), p.t0);
      if (j.cancel) return;  // (shutting down meanwhile: answered by the slot's thread)
      if (!pool->submit(slot, p.parts, origin, ctl, false, nullptr)) return;
      j.sent = std::move(p);
      std::lock_guard<std::mutex> lk(j.mu);
      j.stage = "start";  // (what the ticker's progress says until the slot's thread runs)
    } catch (...) {  // (InputError: the slot's thread replies with it; nothing leaves the listener)
    }
  }

  void take_cancels(DataReader* reader) {
    flexinv_msgs::Cancel c;
    SampleInfo info;
    while (reader->take_next_sample(&c, &info) == ReturnCode_t::RETCODE_OK) {
      if (!info.valid_data) continue;
      // Only the participant that sent a request may cancel it: a cancel naming another's
      // client and request id is ignored (with DDS Security the GUID prefix is authenticated).
      const std::string sender = prefix_of_writer(info);
      const std::vector<JobPtr> dropped =
          withdraw([&](const Job& j) {
            const bool match =
                j.req.request_id() == c.request_id() && j.req.client_id() == c.client_id();
            if (match && j.client_prefix != sender)
              log("ignored a cancel of " + c.request_id() + " from " + sender +
                  ", not its requester " + j.client_prefix);
            return match && j.client_prefix == sender;
          }).first;
      for (const JobPtr& d : dropped)
        defer_error(d->req, "cancelled", "cancelled before it started", d->client_prefix);
    }
  }

  // The queued jobs `which` picks leave the queue (returned: not started, not answered), its
  // running ones are told to stop (their slot's thread answers them); how many were stopped.
  std::pair<std::vector<JobPtr>, size_t> withdraw(const std::function<bool(const Job&)>& which) {
    std::lock_guard<std::mutex> lk(mu);
    std::vector<JobPtr> dropped;
    for (auto it = queue.begin(); it != queue.end();) {
      if (which(**it)) {
        active.erase({(*it)->req.client_id(), (*it)->req.request_id()});
        dropped.push_back(*it);
        it = queue.erase(it);
      } else {
        ++it;
      }
    }
    size_t stopped = 0;
    for (auto& j : running)
      if (which(*j) && !j->cancel.exchange(true)) ++stopped;
    return {std::move(dropped), stopped};
  }

  // --- work the listener hands off ---------------------------------------------------------
  // The DDS listener threads must not create entities (a per-client writer made inside
  // on_data_available stalled the participant's discovery: clients no longer found the server),
  // nor wait for a match: what they would send goes to the replier thread.
  std::mutex defer_mu;
  std::condition_variable defer_cv;
  std::deque<std::function<void()>> deferred;
  bool defer_stop = false;
  std::thread replier;

  void defer(std::function<void()> f) {
    {
      std::lock_guard<std::mutex> lk(defer_mu);
      if (!defer_stop) {
        // bounded: a flood of refusals must not grow the server (each may wait 5 s for a
        // reader that never comes)
        if (deferred.size() >= kMaxDeferred) {
          ++deferred_dropped;
          return;
        }
        deferred.push_back(std::move(f));
        defer_cv.notify_one();
        return;
      }
    }
    f();  // after the replier stopped (shutdown): on this thread, as before it existed
  }
  static constexpr size_t kMaxDeferred = 1024;
  unsigned long long deferred_dropped = 0;  // under defer_mu
  void defer_error(const flexinv_msgs::Request& m, const std::string& status,
                   const std::string& message, const std::string& prefix) {
    // (only what the reply needs: not the request's model and samples)
    flexinv_msgs::Request ids;
    ids.request_id(m.request_id());
    ids.client_id(m.client_id());
    ids.trajectory_id(m.trajectory_id());
    ids.per_client_reply(m.per_client_reply());
    defer([this, ids, status, message, prefix] { reply_error(ids, status, message, prefix); });
  }
  void reply_loop() {  // until stop_replier(), then what is left
    for (;;) {
      std::function<void()> f;
      {
        std::unique_lock<std::mutex> lk(defer_mu);
        defer_cv.wait(lk, [&] { return defer_stop || !deferred.empty(); });
        if (deferred.empty()) return;
        f = std::move(deferred.front());
        deferred.pop_front();
      }
      try {
        f();
      } catch (const std::exception& e) {
        log(std::string("replier: ") + e.what());
      }
    }
  }
  void stop_replier() {
    {
      std::lock_guard<std::mutex> lk(defer_mu);
      defer_stop = true;
    }
    defer_cv.notify_all();
    if (replier.joinable()) replier.join();
  }

  // --- outgoing ---------------------------------------------------------------------------
  void fill_ids(const flexinv_msgs::Request& m, flexinv_msgs::Reply& r) {
    r.request_id(m.request_id());
    r.client_id(m.client_id());
    r.server_id(id);
    r.trajectory_id(m.trajectory_id().empty() ? m.request_id() : m.trajectory_id());
  }

  static std::string prefix_of_writer(const SampleInfo& info) {
    std::ostringstream os;
    os << info.sample_identity.writer_guid().guidPrefix;
    return os.str();
  }

  // The authenticated identity of a secure participant: the first 6 bytes of its GUID prefix,
  // which DDS Security derives from the SHA-256 of its certificate's subject (the rest is per
  // participant): the same certificate from a new process is the same identity.
  static std::string identity_of(const SampleInfo& info) {
    std::ostringstream os;
    const auto& v = info.sample_identity.writer_guid().guidPrefix.value;
    for (int i = 0; i < 6; ++i) os << std::hex << static_cast<int>(v[i]) << '.';
    return os.str();
  }

  void on_publication_matched(DataWriter* w, const PublicationMatchedStatus& s) override {
    const std::string type = w->get_type().get_type_name();
    if (type != "flexinv_msgs::Reply" && type != kSharedReplyType) return;
    const std::string p = guid_prefix_of(s.last_subscription_handle);
    bool left = false;
    {
      std::lock_guard<std::mutex> lk(match_mu);
      track_match(reply_readers[w], s.last_subscription_handle, s.current_count_change);
      // A participant whose reply reader has gone from every writer has left (ended, killed:
      // its lease of 3 s expired): its replies are not waited for (wait_reader_of).
      left = s.current_count_change < 0 &&
             std::none_of(reply_readers.begin(), reply_readers.end(),
                          [&](const auto& r) { return r.second.count(p) > 0; }) &&
             departed.insert(p).second;
      if (left) {
        departed_order.push_back(p);
        if (departed_order.size() > kMaxDeparted) {
          departed.erase(departed_order.front());
          departed_order.pop_front();
        }
      }
      match_cv.notify_all();
    }
    if (left) drop_jobs_of(p);
  }

  // Nobody is there for the answers of a participant that has left (killed mid-request): its
  // queued requests are dropped and its running ones cancelled.
  void drop_jobs_of(const std::string& prefix) {
    const auto [dropped, stopped] =
        withdraw([&](const Job& j) { return j.client_prefix == prefix; });
    const size_t n = dropped.size() + stopped;
    if (n > 0)
      log("participant " + prefix + " has left: " + std::to_string(n) +
          " of its requests dropped or cancelled");
  }

  // A volatile reply reaches only readers the writer has already matched: wait (bounded) until
  // the requesting participant's reply reader is known to our writer.
  void wait_reader_of(DataWriter* w, const std::string& prefix, const flexinv_msgs::Request& m) {
    if (prefix.empty()) return;
    std::unique_lock<std::mutex> lk(match_mu);
    if (!match_cv.wait_for(lk, std::chrono::seconds(5), [&] {
          return reply_readers[w].count(prefix) > 0 || departed.count(prefix) > 0;
        }))
      log("the reply reader of " + m.client_id() + " did not match within 5 s: the reply to " +
          m.request_id() + " may not reach it");
    else if (reply_readers[w].count(prefix) == 0)
      log("client " + m.client_id() + " has left: the reply to " + m.request_id() +
          " reaches nobody");
  }

  // Per-client replies (#22): a client that asks for them (per_client_reply) gets its replies
  // and progress through writers in its own partition (service/bus.hpp client_partition), made
  // when its first request arrives (so they match during the solve) and kept for the most
  // recent kMaxClientWriters clients; the others read the shared partition.
  static constexpr size_t kMaxClientWriters = 256;
  struct ClientWriters {
    DataWriter* reply = nullptr;
    DataWriter* progress = nullptr;
    DataWriter* shared = nullptr;  ///< flexinv/reply_shm (bus.hpp), or null
    bool greeted = false;          ///< its hello written (under shared_mu)
    bool shared_asked = false;     ///< `shared` asked of the replier thread (under cw_mu)
    std::shared_ptr<std::mutex> shared_mu = std::make_shared<std::mutex>();  ///< one writer at once
    int in_use = 0;
    unsigned long long last_used = 0;
  };
  std::mutex cw_mu;
  std::map<std::string, ClientWriters> client_writers;  // by partition
  unsigned long long cw_clock = 0;

  // Before the participant goes: the replies written last (the shutdown's answers among them)
  // acknowledged by their readers, within 2 s in all — deleting a writer drops what its readers
  // have not acknowledged (a client then waited for its "shutdown" reply for good: 1 in 20 runs of
  // Service.ShutdownAnswersTheRequestInFlight next to two CPU hogs).
  void flush_replies() {
    std::vector<DataWriter*> writers{reply_w};
    std::vector<ClientWriters*> held;  // in use meanwhile: not deleted for a newer client's
    {
      std::lock_guard<std::mutex> lk(cw_mu);
      for (auto& [part, w] : client_writers) {
        ++w.in_use;
        held.push_back(&w);
        for (DataWriter* d : {w.reply, w.shared})
          if (d) writers.push_back(d);
      }
    }
    const auto until = Clock::now() + std::chrono::seconds(2);
    for (DataWriter* w : writers) {
      const long double left = std::chrono::duration<long double>(until - Clock::now()).count();
      if (left <= 0) break;
      w->wait_for_acknowledgments(eprosima::fastrtps::Duration_t(left));
    }
    for (ClientWriters* w : held) release_writers(w);
  }

  /// The writers of m's client (made on first use), marked in use; null if it reads the shared
  /// partition. Release with release_writers.
  ClientWriters* acquire_writers(const flexinv_msgs::Request& m) {
    if (!m.per_client_reply()) return nullptr;
    const std::string part = client_partition(m.client_id());
    if (part.empty()) return nullptr;
    std::lock_guard<std::mutex> lk(cw_mu);
    auto it = client_writers.find(part);
    if (it == client_writers.end()) {
      // the least recently used idle client's writers go when the table is full
      if (client_writers.size() >= kMaxClientWriters) {
        auto old = client_writers.end();
        for (auto c = client_writers.begin(); c != client_writers.end(); ++c)
          if (c->second.in_use == 0 &&
              (old == client_writers.end() || c->second.last_used < old->second.last_used))
            old = c;
        if (old != client_writers.end()) {
          // (deleting a writer clears its listener: its matches go with it here)
          const DataWriter* gone = old->second.reply;
          const DataWriter* gone_shared = old->second.shared;
          bus->delete_writer_in(old->second.reply);
          bus->delete_writer_in(old->second.progress);
          if (old->second.shared) {
            bus->delete_writer_in(old->second.shared);
            --shared_writers;
          }
          {
            std::lock_guard<std::mutex> mk(match_mu);
            reply_readers.erase(gone);
            reply_readers.erase(gone_shared);
          }
          client_writers.erase(old);
        }
      }
      ClientWriters w;
      try {
        w.reply = bus->writer_in(part, bus->reply_topic(),
                                 writer_qos(true, 1, Durability::volatile_), this);
        w.progress = bus->writer_in(part, bus->progress_topic(),
                                    writer_qos(false, 64, Durability::volatile_));
      } catch (const std::exception& e) {
        bus->delete_writer_in(w.reply);
        log(std::string("per-client writers for ") + m.client_id() + ": " + e.what() +
            "; its replies go to the shared partition, which that client does not read");
        return nullptr;
      }
      it = client_writers.emplace(part, w).first;
    }
    ++it->second.in_use;
    it->second.last_used = ++cw_clock;
    return &it->second;
  }
  /// Whether a client's writers are there; false also while another thread holds cw_mu (for the
  /// listener threads, which must not wait for it: cw_mu is held while writers are made, and
  /// making one needs what a listener thread holds — waiting here stalled discovery).
  bool has_writers(const std::string& client_id) {
    std::unique_lock<std::mutex> lk(cw_mu, std::try_to_lock);
    return lk.owns_lock() && client_writers.count(client_partition(client_id)) > 0;
  }
  void release_writers(ClientWriters* w) {
    if (!w) return;
    std::lock_guard<std::mutex> lk(cw_mu);
    --w->in_use;
  }

  // A client's shared-memory reply writer (bus.hpp kSharedReplyTopic), for at most
  // kMaxSharedWriters clients at once and while /dev/shm keeps room for four more pools after it
  // (the shared-memory transport's segments of every participant of this host are there too,
  // and a full tmpfs ends a process with SIGBUS at a page's first write); null otherwise, and
  // the client's replies go on flexinv/reply. Requires cw_mu.
  static constexpr int kMaxSharedWriters = 16;
  int shared_writers = 0;  // under cw_mu
  DataWriter* make_shared_writer(const std::string& part) {
    if (!bus->shared_reply_topic() || shared_writers >= kMaxSharedWriters) return nullptr;
    struct statvfs fs {};
    if (::statvfs("/dev/shm", &fs) != 0 ||
        double(fs.f_bavail) * double(fs.f_frsize) <
            4.0 * kSharedReplySamples * double(kSharedReplyBytes))
      return nullptr;
    try {
      DataWriter* w =
          bus->writer_in(part, bus->shared_reply_topic(), shared_reply_writer_qos(), this);
      std::string why;
      if (!prepare_data_sharing_pool(w, &why)) {
        log("no shared-memory replies for " + part + ": " + why);
        bus->delete_writer_in(w);
        return nullptr;
      }
      ++shared_writers;
      return w;
    } catch (const std::exception& e) {
      log(std::string("no shared-memory reply writer in ") + part + ": " + e.what());
      return nullptr;
    }
  }

  // The shared-memory writer of m's client, if its writers are still there (the replier thread).
  void add_shared_writer(const flexinv_msgs::Request& m) {
    std::lock_guard<std::mutex> lk(cw_mu);
    const std::string part = client_partition(m.client_id());
    auto it = client_writers.find(part);
    if (it != client_writers.end() && !it->second.shared)
      it->second.shared = make_shared_writer(part);
  }

  // By data sharing where the client has a shared-memory writer whose reader (the requesting
  // participant's) has matched and acknowledged everything written before, and the reply fits
  // the bound; else on flexinv/reply.
  // `rows`: the trajectory's numbers where they are (a worker's memfd, WorkerOutcome::rows;
  // r's matrix has their shape and no data), serialised from there where the reply goes by data
  // sharing, else copied into r first.
  void send_reply(const flexinv_msgs::Request& m, flexinv_msgs::Reply& r, const std::string& prefix,
                  const double* rows = nullptr) {
    ClientWriters* w = acquire_writers(m);
    bool sent = false;
    DataWriter* shared = nullptr;
    const size_t n = rows ? size_t(r.trajectory().rows()) * r.trajectory().cols() : 0;
    const bool fits = w && bus->shared_reply_topic() && fits_shared_reply(r, n);
    if (fits) {
      std::lock_guard<std::mutex> lk(cw_mu);
      shared = w->shared;
      // A client's pool (12 MiB) only once its replies are large: made by the replier thread,
      // used from a later reply on.
      if (!shared && !w->shared_asked &&
          (r.trajectory().data().size() + n) * sizeof(double) >= kSharedReplyMinBytes) {
        w->shared_asked = true;
        flexinv_msgs::Request ids;
        ids.client_id(m.client_id());
        ids.per_client_reply(true);
        defer([this, ids] { add_shared_writer(ids); });
      }
    }
    if (shared && !prefix.empty()) {
      bool matched = false;
      {
        std::lock_guard<std::mutex> lk(match_mu);
        matched = reply_readers[shared].count(prefix) > 0;
      }
      if (matched) {
        // Fast DDS 2.9 lost data-sharing samples (1-5 of 200 under 4 clients x 50 requests) that
        // were written while the reader still held unacknowledged ones, or right after the
        // writer had matched a reader not yet ready for it: a reply goes by data sharing only
        // when everything written before has been acknowledged, starting with an empty hello
        // (no request id: clients ignore it). A hello that is lost keeps the client on
        // flexinv/reply, which is reliable.
        std::lock_guard<std::mutex> lk(*w->shared_mu);
        if (!w->greeted) {
          flexinv_msgs::Reply hello;
          hello.server_id(id);
          w->greeted = shared->write(&hello);
        } else if (shared->wait_for_acknowledgments(eprosima::fastrtps::Duration_t(0, 0)) ==
                   ReturnCode_t::RETCODE_OK) {
          sent = rows ? write_shared_reply(shared, r, rows, n) : shared->write(&r);
        }
      }
    }
    if (!sent) {
      if (rows) r.trajectory().data().assign(rows, rows + n);
      DataWriter* writer = w ? w->reply : reply_w;
      wait_reader_of(writer, prefix, m);
      writer->write(&r);
    }
    release_writers(w);
  }

  void reply_error(const flexinv_msgs::Request& m, const std::string& status,
                   const std::string& message, const std::string& prefix) {
    flexinv_msgs::Reply r;
    fill_ids(m, r);
    r.status(status);
    r.message(message);
    send_reply(m, r, prefix);
    log("request " + m.request_id() + " from " + m.client_id() + ": " + status + ": " + message);
  }

  // --- the trajectory topic ---------------------------------------------------------------
  // Written by the solver thread after the reply has gone to its requester (so it is not in the
  // reply path; the next request waits for it: ≈ 3 % of the throughput at 1 MB, service bench
  // section 2b — a thread of its own for it was measured and gained nothing).
  // The reply's trajectory is moved out of `r`, which has been sent.
  void publish_trajectory(flexinv_msgs::Reply& r, const std::string& method,
                          const std::string& model_name, const std::string& model_yaml) {
    flexinv_msgs::Trajectory t;
    t.trajectory_id(r.trajectory_id());
    t.request_hash(r.request_hash());
    t.method(method);
    t.model_name(model_name);
    t.model_hash(model_hash(model_yaml));
    t.data(std::move(r.trajectory()));
    write_trajectory(t);
  }
  void write_trajectory(flexinv_msgs::Trajectory& t) {
    std::lock_guard<std::mutex> lk(traj_mu);
    if (!traj_w->write(&t))
      log("could not publish trajectory " + t.trajectory_id() + " (the writer's history is full)",
          true);
    flexinv_msgs::Trajectory key;
    key.trajectory_id(t.trajectory_id());
    for (auto it = published_keys.begin(); it != published_keys.end(); ++it)
      if (it->trajectory_id() == key.trajectory_id()) {
        published_keys.erase(it);
        break;
      }
    published_keys.push_back(key);
    // Beyond the newest max_published_trajectories, an id's trajectory is replaced by an empty
    // one (no rows: a controller ignores it), which frees its data in every history. Not
    // unregister_instance: after the first unregister Fast DDS 2.9 delivered no further sample
    // of the topic, neither to waiting readers nor to late joiners.
    while (static_cast<int>(published_keys.size()) > o.max_published_trajectories) {
      flexinv_msgs::Trajectory empty;
      empty.trajectory_id(published_keys.front().trajectory_id());
      traj_w->write(&empty);
      published_keys.pop_front();
    }
  }

  // A samples file named by a request is read only under a --data-dir, into the request
  // (`data:`) before it is hashed, so that the cache is keyed by the content.
  void admit_files(RequestParts& parts, const std::string& rid) {
    if (!yaml_may_name(parts.path_yaml, "file")) return;  // (the common case: not parsed)
    YAML::Node path;
    try {
      path = YAML::Load(parts.path_yaml);
    } catch (const YAML::Exception&) {
      return;  // the request's parser reports it
    }
    if (!path.IsMap() || !path["file"] || path["data"]) return;
    const std::string name = path["file"].IsScalar() ? path["file"].Scalar() : "";
    const std::string what = "request " + rid + ": path.file = " + name + ": ";
    const std::string send =
        "; send the samples inside the request (path.data: the CSV text, "
        "as flexinv request and batch do)";
    if (o.data_dirs.empty())
      throw InputError(what + "server " + id +
                       " reads no files (it was started without --data-dir)" + send);
    namespace fs = std::filesystem;
    std::error_code ec;
    fs::path p(name);
    if (p.is_relative()) p = fs::path(o.data_dirs.front()) / p;
    const fs::path canon = fs::weakly_canonical(p, ec);
    bool allowed = false;
    for (const std::string& d : o.data_dirs) {
      const fs::path dc = fs::weakly_canonical(d, ec);
      const auto rel = canon.lexically_relative(dc);
      allowed |= !ec && !rel.empty() && *rel.begin() != "..";
    }
    if (ec || !allowed)
      throw InputError(what + "not under a --data-dir of server " + id + " (" + join(o.data_dirs) +
                       ")" + send);
    path["file"] = canon.string();
    path["data"] = read_bounded_file(canon.string(), resource_limits().max_csv_bytes, "CSV");
    YAML::Emitter e;
    e << path;
    parts.path_yaml = e.c_str();
  }

  // --- work -------------------------------------------------------------------------------
  std::vector<std::vector<double>> spare_tables;  // per server thread (slot)
  void work(size_t slot) {
    std::string why;
    if (pool && !pool->ensure(slot, &why)) log("worker " + std::to_string(slot) + ": " + why);
    for (;;) {
      JobPtr j;
      {
        std::unique_lock<std::mutex> lk(mu);
        idle_slots.push_back(slot);
        // (a job the listener gave this slot, once sent — it is running: answered even when
        // stopping, which cancels it — else the queue's next)
        cv.wait(lk, [&] {
          return assigned[slot] ? !assigned[slot]->dispatching : stopping || !queue.empty();
        });
        if (auto it = std::find(idle_slots.begin(), idle_slots.end(), slot); it != idle_slots.end())
          idle_slots.erase(it);  // (the listener took it out when it gave the slot a job)
        if (assigned[slot]) {
          j = std::move(assigned[slot]);
          assigned[slot] = nullptr;
        } else {
          if (stopping) return;  // queued jobs are answered by stop()
          j = queue.front();
          queue.pop_front();
          running.push_back(j);
        }
      }
      if (!j->sent) trace_point("s.job", j->req.request_id());  // (a dispatched one: s.to_worker)
      // its worker process waits awake while this thread prepares the request (WorkerPool::wake)
      if (pool && !j->worker_woken && !j->sent) pool->wake(slot);
      process(*j, slot);
      // The heap keeps freed memory for the next reply (bus.cpp); after a reply far above the
      // usual sizes, it goes back to the system so that one request does not set the server's
      // size for good.
      if (j->large) malloc_trim(0);
      std::lock_guard<std::mutex> lk(mu);
      running.erase(std::find(running.begin(), running.end(), j));
      active.erase({j->req.client_id(), j->req.request_id()});
    }
  }

  // The request's parts (a registered model's text filled in, with `files` a samples file under
  // a --data-dir read into them: admit_files) and their hash. Throws InputError.
  Job::Prepared prepare(const flexinv_msgs::Request& m, bool files) {
    Job::Prepared p;
    p.t0 = Clock::now();
    p.parts = from_msg(m);
    RequestParts& parts = p.parts;
    if (parts.model_yaml.empty()) {
      if (m.model_name().empty())
        throw InputError("request " + m.request_id() + ": neither model_yaml nor model_name given");
      auto it = o.models.find(m.model_name());
      if (it == o.models.end()) {
        std::string known;
        for (const auto& [n, t] : o.models) known += (known.empty() ? "" : ", ") + n;
        throw InputError("request " + m.request_id() + ": model_name = " + m.model_name() +
                         ": not registered on server " + id +
                         (known.empty() ? " (it has none)" : " (registered: " + known + ")"));
      }
      parts.model_yaml = it->second;
      parts.model_origin = "model " + m.model_name();
      p.model_name = m.model_name();
    }
    if (files) admit_files(parts, m.request_id());
    p.hash = request_hash(parts);
    return p;
  }

  // The solve's deadline (the request's time limit, else its options', else the server's, from
  // t0) and memory: what a worker is sent the request with.
  void limit(WorkerControl& ctl, const flexinv_msgs::Request& m, double asked,
             Clock::time_point t0) const {
    // (at most 10^7 s, about 116 days: a larger or infinite limit from any participant would
    // overflow the deadline's clock)
    const double limit = std::min(1e7, m.time_limit_s() > 0 ? m.time_limit_s()
                                       : asked > 0          ? asked
                                                            : o.default_time_limit_s);
    ctl.deadline =
        t0 + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(limit));
    ctl.memory_bytes = resource_limits().memory_bytes;
  }

  void process(Job& j, size_t slot) {
    const flexinv_msgs::Request& m = j.req;
    flexinv_msgs::Reply r;
    fill_ids(m, r);
    std::string method = m.method(), model_name;
    try {
      // (a job the listener has sent to this slot's worker was prepared there: dispatch)
      Job::Prepared p = j.sent ? std::move(*j.sent) : prepare(m, true);
      RequestParts& parts = p.parts;
      model_name = p.model_name;
      const std::string& hash = p.hash;
      r.request_hash(hash);
      if (store) {
        if (auto st = store->find_by_hash(hash)) {
          r.cache_hit(true);
          Summary s = summary_from_json(nlohmann::json::parse(st->summary_json));
          r.status("ok");
          to_msg(s, r.summary());
          to_msg(st->table, "trajectory", r.trajectory());
          send_reply(m, r, j.client_prefix);
          if (!m.trajectory_id().empty())
            publish_trajectory(r, st->method, st->model_name, parts.model_yaml);
          ++served;
          log("request " + m.request_id() + " from " + m.client_id() + ": ok (from the store)");
          return;
        }
      }
      if (!j.sent) {
        std::lock_guard<std::mutex> lk(mu);
        const auto e = poison.find(hash);
        if (e != poison.end())
          throw InputError("request " + m.request_id() + ": an identical request (hash " +
                           hash.substr(0, 12) + ") ended a worker of server " + id +
                           " abnormally before (" + e->second + "); it is refused");
      }
      // A worker process parses and checks the request itself (and reports what is wrong with
      // it): here only the time limit is read. A solve in this thread needs it parsed here.
      const std::string origin = "request " + m.request_id();
      std::optional<Request> req;
      if (!pool) req = load_request_parts(parts, origin, &models);
      WorkerControl ctl;
      limit(ctl, m, req ? req->time_limit : time_limit_of(parts, origin), p.t0);
      ctl.cancel = &j.cancel;
      ctl.progress = [&j](const std::string& stage, double f) {
        std::lock_guard<std::mutex> lk(j.mu);
        j.stage = stage;
        j.fraction = f;
      };
      {
        std::lock_guard<std::mutex> lk(j.mu);
        j.stage = "start";
      }
      // Every solve reports its start, however short; then every 0.25 s. With a worker process
      // this thread writes it once the request is there, while the worker parses it (handing it
      // to the replier thread cost 0.19 ms in the path: its wake-up preempted this thread); a
      // solve in this thread leaves it to the replier thread.
      ctl.started = [this, &j] { publish_progress(j, pool == nullptr); };
      // (the store keeps the table: then it comes as a table, to the reply by to_msg)
      r.trajectory().name("trajectory");
      if (!store) {
        ctl.table_to = &r.trajectory();
        r.trajectory().data().swap(spare_tables[slot]);  // (its pages are warm: see below)
        // a worker's large result serialised into the reply from its memfd, where only the
        // requester needs it (send_reply)
        ctl.rows_in_place = m.trajectory_id().empty();
      }
      // The solve runs in a worker process: nothing it does can end this server.
      WorkerOutcome res = !pool    ? solve_in_thread(*req, ctl)
                          : j.sent ? pool->await(slot, origin, ctl)
                                   : pool->solve(slot, parts, origin, ctl);
      trace_point("s.answer", m.request_id());
      if (res.status == "crashed") {
        {
          std::lock_guard<std::mutex> lk(mu);
          poison[hash] = res.message;
        }
        res.status = "failed";
        res.message +=
            "; server " + id + " goes on, and refuses this request from now on (it is not re-sent)";
      }
      if (res.status != "solved") return reply_outcome(m, res, j.client_prefix);
      // (the model a worker process has just parsed and solved with: from the cache after the
      // first time; only for the store and the trajectory topic)
      const bool keep = res.summary.usable() && (store || !m.trajectory_id().empty());
      if (keep && model_name.empty())
        model_name =
            req ? req->model->name() : models.load(parts.model_yaml, parts.model_origin)->name();
      r.status(res.summary.status());
      r.message(res.summary.message);
      to_msg(res.summary, r.summary());
      if (!ctl.table_to) to_msg(res.table, "trajectory", r.trajectory());
      if (res.summary.usable() && store) {
        StoredTrajectory st = make_stored(parts, hash, m.trajectory_id(), model_name, res.summary,
                                          std::move(res.table));
        // A store that cannot take it (locked beyond its busy timeout, full, read-only) costs
        // the archive this trajectory, not the client its answer: the reply says so.
        try {
          if (!store->insert(st) && !store->contains_hash(hash)) {
            // the id was taken by another request: keep both, disambiguated by the hash
            st.id += "-" + hash.substr(0, 8);
            store->insert(st);
          }
        } catch (const std::exception& e) {
          const std::string why = std::string("not stored in ") + store->path() + ": " + e.what();
          r.message(r.message().empty() ? why : r.message() + "; " + why);
          log("request " + m.request_id() + ": " + why);
        }
      }
      trace_point("s.reply", m.request_id());
      send_reply(m, r, j.client_prefix, res.rows);
      trace_point("s.sent", m.request_id());
      // On the trajectory topic only under an id the client chose (a controller subscribes by
      // it): each id stays an instance of the topic for good, and request ids are unique.
      j.large = r.trajectory().data().size() * sizeof(double) > (64u << 20);
      if (res.summary.usable() && !m.trajectory_id().empty())
        publish_trajectory(r, parts.method, model_name, parts.model_yaml);
      // The next reply's numbers go where this one's were, up to the size a worker's memfd
      // keeps too: memory already in the caches, and not cleared again where the next is no
      // larger.
      if (ctl.table_to && r.trajectory().data().capacity() * sizeof(double) <= kKeptResultBytes)
        spare_tables[slot].swap(r.trajectory().data());
      ++served;
      log("request " + m.request_id() + " from " + m.client_id() + ": " + r.status() + " (" +
          std::to_string(std::chrono::duration<double, std::milli>(Clock::now() - p.t0).count()) +
          " ms)");
    } catch (...) {  // the request's own errors (parsing, checks, the store)
      reply_outcome(m, outcome_of(std::current_exception(), resource_limits().memory_bytes),
                    j.client_prefix);
    }
  }

  // An error reply from an outcome; a cancellation during shutdown is answered "shutdown".
  void reply_outcome(const flexinv_msgs::Request& m, const WorkerOutcome& o,
                     const std::string& prefix) {
    bool shutting;
    {
      std::lock_guard<std::mutex> lk(mu);
      shutting = stopping;
    }
    if (o.status == "cancelled" && shutting)
      reply_error(m, "shutdown", "server " + id + " shut down during the solve", prefix);
    else
      reply_error(m, o.status, o.message, prefix);
  }

  void publish_status(bool shutting_down) {
    flexinv_msgs::ServerStatus s;
    s.server_id(id);
    s.version("0.1.0");
    s.participant_guid(bus->guid_prefix());
    std::vector<std::string> names;
    for (const auto& [n, t] : o.models) names.push_back(n);
    s.models(names);
    {
      std::lock_guard<std::mutex> lk(mu);
      s.queue_length(static_cast<uint32_t>(queue.size()));
      s.busy_workers(static_cast<uint32_t>(running.size()));
    }
    s.queue_capacity(static_cast<uint32_t>(o.queue_capacity));
    s.workers(static_cast<uint32_t>(o.workers));
    s.served(served.load());
    s.shutting_down(shutting_down);
    status_w->write(&s);
  }

  /// `later`: written by the replier thread, not in the caller's path (a solve's start).
  void publish_progress(Job& j, bool later = false) {
    flexinv_msgs::Progress p;
    p.request_id(j.req.request_id());
    p.client_id(j.req.client_id());
    p.server_id(id);
    {
      std::lock_guard<std::mutex> lk(j.mu);
      p.stage(j.stage);
      p.fraction(j.fraction);
    }
    if (later) {
      flexinv_msgs::Request ids;  // what acquire_writers needs
      ids.client_id(j.req.client_id());
      ids.per_client_reply(j.req.per_client_reply());
      return defer([this, p, ids]() mutable {
        ClientWriters* w = acquire_writers(ids);
        (w ? w->progress : progress_w)->write(&p);
        release_writers(w);
      });
    }
    ClientWriters* w = acquire_writers(j.req);
    (w ? w->progress : progress_w)->write(&p);
    release_writers(w);
  }

  void tick() {
    int n = 0;
    for (;;) {
      {
        std::unique_lock<std::mutex> lk(stop_mu);
        if (stop_cv.wait_for(lk, std::chrono::milliseconds(250), [&] { return stop_requested; }))
          return;
      }
      std::vector<JobPtr> now;
      {
        std::lock_guard<std::mutex> lk(mu);
        now = running;
      }
      for (auto& j : now) publish_progress(*j);
      bool shutting;
      {
        std::lock_guard<std::mutex> lk(mu);
        shutting = stopping;
      }
      if (n++ % 2 == 0) publish_status(shutting);
    }
  }
};

Server::Server(ServerOptions opt) : impl_(std::make_unique<Impl>(std::move(opt))) {}
Server::~Server() = default;
const std::string& Server::id() const { return impl_->id; }

void Server::run() {
  Impl& s = *impl_;
  s.publish_status(false);
  for (int i = 0; i < s.o.workers; ++i)
    s.workers.emplace_back([&s, i] { s.work(static_cast<size_t>(i)); });
  s.ticker = std::thread([&s] { s.tick(); });
  s.replier = std::thread([&s] { s.reply_loop(); });
  s.log("serving on domain " + std::to_string(s.o.domain) + " with " + std::to_string(s.o.workers) +
            " worker(s)" + (s.store ? ", store " + s.store->path() : std::string(", no store")),
        true);
  {
    std::unique_lock<std::mutex> lk(s.stop_mu);
    s.stop_cv.wait(lk, [&] { return s.stop_requested; });
  }
  // Shut down: refuse new work, answer the queue, cancel and answer running solves.
  std::deque<JobPtr> left;
  {
    std::lock_guard<std::mutex> lk(s.mu);
    s.stopping = true;  // (clients see it at once: they stop sending here)
    left.swap(s.queue);
    for (auto& j : s.running) j->cancel = true;
  }
  s.cv.notify_all();
  s.publish_status(true);
  for (auto& j : left)
    s.reply_error(j->req, "shutdown", "server " + s.id + " shut down before the solve started",
                  j->client_prefix);
  for (auto& w : s.workers) w.join();
  s.ticker.join();
  s.stop_replier();
  s.publish_status(true);
  s.flush_replies();
  s.log("stopped after serving " + std::to_string(s.served.load()) + " request(s)", true);
}

void Server::stop() {
  std::lock_guard<std::mutex> lk(impl_->stop_mu);
  impl_->stop_requested = true;
  impl_->stop_cv.notify_all();
}

}  // namespace flexinv::service

#include "service/client.hpp"

#include "service/dds_profile.hpp"
#include "service/trace.hpp"

#include <algorithm>
#include <atomic>
#include <condition_variable>
#include <cstdio>
#include <deque>
#include <mutex>
#include <set>
#include <stdexcept>
#include <thread>

#include "problems/errors.hpp"
#include "service/bus.hpp"

namespace flexinv::service {

using namespace eprosima::fastdds::dds;
using Clock = std::chrono::steady_clock;

namespace {
// How long a caller waits awake for a reply's take announced on a DDS thread (Impl::taking): a
// megabyte by data sharing takes 0.2 ms, eight by transport a few.
constexpr std::chrono::microseconds kAwaitTake{2000};
// (on one core a waiting caller would only hold up the take it waits for)
const bool kSpinCores = std::thread::hardware_concurrency() > 1;
std::atomic<int> g_client_counter{0};
std::string seconds(double s) {
  char b[32];
  std::snprintf(b, sizeof b, "%g s", s);
  return b;
}
std::string default_client_id() {
  return host_process_id() + "-" + std::to_string(g_client_counter++);
}
}  // namespace

struct Client::Impl : public DataReaderListener, public DataWriterListener {
  ClientOptions o;
  std::string partition;  ///< of this client's replies and progress; "" = the shared one
  std::unique_ptr<Bus> bus;
  DataWriter* req_w = nullptr;
  DataWriter* cancel_w = nullptr;

  mutable std::mutex mu;
  mutable std::condition_variable cv;
  struct Known {
    flexinv_msgs::ServerStatus status;
    Clock::time_point seen;
  };
  std::map<std::string, Known> known;        // by server id
  std::multiset<std::string> req_matched;    // participant prefixes of matched readers
  std::multiset<std::string> reply_matched;  // ... of matched reply writers
  std::deque<flexinv_msgs::Reply> replies;
  std::deque<flexinv_msgs::Progress> progress;
  std::set<std::string> answered;  // request ids already returned
  ClientTraffic traffic;           // under mu
  std::atomic<long> counter{0};
  // Takes of replies under way on a DDS thread, announced before each take (own partition only):
  // a caller waiting in next_reply then wakes while the reply is deserialised and waits for it
  // awake, instead of being woken after it (a sleeping thread's wake-up costs 50-150 us on a
  // VM, the take of a megabyte 180-240 us: the two now overlap).
  std::atomic<int> taking{0};
  std::atomic<long> pushed{0};  // replies pushed so far: the end of a waited-for take

  // The participant goes first: until it is deleted its listener threads call into the members
  // below (a server's lease expiring, a late reply or status), which would otherwise already be
  // destroyed (seen as a heap corruption abort when a client finished right after its server
  // died).
  ~Impl() override { bus.reset(); }

  explicit Impl(ClientOptions opt) : o(std::move(opt)) {
    if (o.client_id.empty()) o.client_id = default_client_id();
    // With DDS Security the client's id starts with its certificate's name: its reply partition
    // flexinv.client.<name>.… is then the only one the lab's permissions let it read
    // (scripts/make-lab-pki), so no authenticated client can read another's replies.
    if (!o.secure_dir.empty()) {
      const std::string cn = certificate_common_name(o.secure_dir);
      if (o.client_id.rfind(cn + ".", 0) != 0) o.client_id = cn + "." + o.client_id;
      o.per_client_replies = true;
    }
    partition = o.per_client_replies ? client_partition(o.client_id) : "";
    bus = std::make_unique<Bus>(o.domain, o.network, "flexinv-client-" + o.client_id, o.secure_dir);
    try {
      req_w = bus->writer(bus->request_topic(), writer_qos(true, 1, Durability::volatile_), this);
      cancel_w = bus->writer(bus->cancel_topic(), writer_qos(true, 1, Durability::volatile_));
      // Replies and progress for other clients are dropped here rather than by DDS content
      // filters: Fast DDS 2.9's SQL filters corrupt the heap when several filtered readers in
      // one process evaluate concurrently (seen with 4 clients in one test process).
      if (partition.empty()) {
        bus->reader(bus->reply_topic(), reader_qos(true, 1, Durability::volatile_), this);
        bus->reader(bus->progress_topic(), reader_qos(false, 64, Durability::volatile_), this);
      } else {
        try {
          bus->reader_in(partition, bus->reply_topic(), reader_qos(true, 1, Durability::volatile_),
                         this);
          bus->reader_in(partition, bus->progress_topic(),
                         reader_qos(false, 64, Durability::volatile_), this);
          // and by data sharing from servers of this host (bus.hpp kSharedReplyTopic)
          if (bus->shared_reply_topic())
            bus->reader_in(partition, bus->shared_reply_topic(), shared_reply_reader_qos(), this);
        } catch (const std::runtime_error& e) {
          if (o.secure_dir.empty()) throw;
          throw std::runtime_error(
              std::string(e.what()) + ": the permissions of " + o.secure_dir +
              " do not allow reading replies in partition " + partition +
              " (permissions made before #22 lack it: make them again with scripts/make-lab-pki)");
        }
      }
      bus->reader(bus->status_topic(), keyed_reader_qos(Durability::transient_local), this);
    } catch (...) {
      bus.reset();  // as in the destructor, which a throwing constructor does not reach
      throw;
    }
  }

  // Listeners fire during entity creation (a server may already be there), before the entity
  // pointers are assigned: endpoints are told apart by their type, not by pointer.
  static bool is(const DataWriter* w, const char* type) {
    return w->get_type().get_type_name() == type;
  }
  static bool is(DataReader* r, const char* type) { return r->type().get_type_name() == type; }

  void on_publication_matched(DataWriter* w, const PublicationMatchedStatus& s) override {
    if (!is(w, "flexinv_msgs::Request")) return;
    std::lock_guard<std::mutex> lk(mu);
    track_match(req_matched, s.last_subscription_handle, s.current_count_change);
    cv.notify_all();
  }

  void on_subscription_matched(DataReader* r, const SubscriptionMatchedStatus& s) override {
    if (is(r, kSharedReplyType) && s.current_count_change > 0)
      prepare_data_sharing_reader(s.last_publication_handle);
    if (!is(r, "flexinv_msgs::Reply")) return;
    std::lock_guard<std::mutex> lk(mu);
    track_match(reply_matched, s.last_publication_handle, s.current_count_change);
    cv.notify_all();
  }

  void on_data_available(DataReader* r) override {
    SampleInfo info;
    if (is(r, "flexinv_msgs::ServerStatus")) {
      flexinv_msgs::ServerStatus s;
      while (r->take_next_sample(&s, &info) == ReturnCode_t::RETCODE_OK) {
        if (!info.valid_data) continue;
        std::lock_guard<std::mutex> lk(mu);
        known[s.server_id()] = {s, Clock::now()};
        cv.notify_all();
      }
    } else if (is(r, "flexinv_msgs::Reply") || is(r, kSharedReplyType)) {
      const bool shared = is(r, kSharedReplyType);
      // (in the shared partition most replies are others': no caller is woken for those)
      const bool announce = !partition.empty();
      if (announce) {
        taking.fetch_add(1);
        { std::lock_guard<std::mutex> lk(mu); }  // (a caller between its check and its wait)
        cv.notify_all();
      }
      struct Done {
        Impl* self;
        bool on;
        ~Done() {
          if (on) self->taking.fetch_sub(1);
        }
      } done{this, announce};
      flexinv_msgs::Reply m;
      // (c.available: before the take, which deserialises the reply — the megabyte's copy out
      // of the data-sharing pool)
      for (long long at = trace_now(); r->take_next_sample(&m, &info) == ReturnCode_t::RETCODE_OK;
           at = trace_now()) {
        if (!info.valid_data || (shared && m.request_id().empty())) continue;  // (a hello)
        std::lock_guard<std::mutex> lk(mu);
        ++traffic.replies;
        if (shared) ++traffic.shared_memory_replies;
        traffic.reply_bytes += 8.0 * double(m.trajectory().data().size()) +
                               double(m.message().size() + m.request_id().size() +
                                      m.client_id().size() + m.request_hash().size());
        if (m.client_id() != o.client_id) {
          ++traffic.foreign_replies;
          continue;
        }
        trace_point("c.available", m.request_id(), at);
        trace_point("c.reply", m.request_id());
        replies.push_back(std::move(m));
        pushed.fetch_add(1);
        cv.notify_all();
      }
    } else if (is(r, "flexinv_msgs::Progress")) {
      flexinv_msgs::Progress m;
      while (r->take_next_sample(&m, &info) == ReturnCode_t::RETCODE_OK) {
        if (!info.valid_data) continue;
        std::lock_guard<std::mutex> lk(mu);
        ++traffic.progress;
        if (m.client_id() != o.client_id) {
          ++traffic.foreign_progress;
          continue;
        }
        progress.push_back(m);
        if (progress.size() > 256) progress.pop_front();
        cv.notify_all();
      }
    }
  }

  // Requires mu.
  std::vector<ServerView> usable() const {
    std::vector<ServerView> out;
    const auto now = Clock::now();
    for (const auto& [id, k] : known) {
      ServerView v;
      v.id = id;
      v.guid = k.status.participant_guid();
      v.queue_length = k.status.queue_length();
      v.queue_capacity = k.status.queue_capacity();
      v.busy_workers = k.status.busy_workers();
      v.workers = k.status.workers();
      v.served = k.status.served();
      v.age_s = std::chrono::duration<double>(now - k.seen).count();
      v.reachable =
          req_matched.count(v.guid) > 0 && (!partition.empty() || reply_matched.count(v.guid) > 0);
      if (v.reachable && v.age_s < o.server_timeout_s && !k.status.shutting_down())
        out.push_back(v);
    }
    std::sort(out.begin(), out.end(), [](const ServerView& a, const ServerView& b) {
      const double la = double(a.queue_length + a.busy_workers) / std::max(1u, a.workers);
      const double lb = double(b.queue_length + b.busy_workers) / std::max(1u, b.workers);
      return la < lb;
    });
    return out;
  }
};

Client::Client(ClientOptions opt) : impl_(std::make_unique<Impl>(std::move(opt))) {}
Client::~Client() = default;
const std::string& Client::id() const { return impl_->o.client_id; }
bool Client::per_client_replies() const { return !impl_->partition.empty(); }
ClientTraffic Client::traffic() const {
  std::lock_guard<std::mutex> lk(impl_->mu);
  return impl_->traffic;
}

std::string Client::new_request_id() {
  return impl_->o.client_id + "-" + std::to_string(++impl_->counter);
}

std::vector<ServerView> Client::servers() const {
  std::lock_guard<std::mutex> lk(impl_->mu);
  return impl_->usable();
}

bool Client::wait_for_servers(size_t n, double timeout_s) const {
  std::unique_lock<std::mutex> lk(impl_->mu);
  const auto until = Clock::now() + std::chrono::duration_cast<Clock::duration>(
                                        std::chrono::duration<double>(timeout_s));
  while (impl_->usable().size() < n) {
    if (impl_->cv.wait_until(lk, std::min(until, Clock::now() + std::chrono::milliseconds(100))) ==
            std::cv_status::timeout &&
        Clock::now() >= until)
      return impl_->usable().size() >= n;
  }
  return true;
}

void Client::send(flexinv_msgs::Request& req, const std::string& server_id) {
  trace_point("c.send", req.request_id());
  req.client_id(impl_->o.client_id);
  req.target_server(server_id);
  req.per_client_reply(!impl_->partition.empty());
  if (req.request_id().empty()) req.request_id(new_request_id());
  if (!impl_->req_w->write(&req))
    throw std::runtime_error("could not send request " + req.request_id());
}

void Client::cancel(const std::string& request_id) {
  flexinv_msgs::Cancel c;
  c.request_id(request_id);
  c.client_id(impl_->o.client_id);
  impl_->cancel_w->write(&c);
  // (a client often cancels on its way out: the cancel must have arrived before its participant
  // goes, or the server would solve on for nobody)
  impl_->cancel_w->wait_for_acknowledgments(eprosima::fastrtps::Duration_t(1, 0));
}

std::optional<flexinv_msgs::Reply> Client::next_reply(double timeout_s,
                                                      const ProgressFn& on_progress) {
  Impl& s = *impl_;
  const auto until = Clock::now() + std::chrono::duration_cast<Clock::duration>(
                                        std::chrono::duration<double>(timeout_s));
  std::unique_lock<std::mutex> lk(s.mu);
  bool may_spin = true;  // once per wake-up: a take longer than kAwaitTake is waited for asleep
  for (;;) {
    while (!s.progress.empty()) {
      flexinv_msgs::Progress p = std::move(s.progress.front());
      s.progress.pop_front();
      if (on_progress && !s.answered.count(p.request_id())) {
        lk.unlock();
        on_progress(p);
        lk.lock();
      }
    }
    while (!s.replies.empty()) {
      flexinv_msgs::Reply r = std::move(s.replies.front());
      s.replies.pop_front();
      if (s.answered.count(r.request_id())) continue;  // a duplicate after a failover
      // busy/shutdown are not final answers: the caller retries elsewhere
      if (r.status() != "busy" && r.status() != "shutdown") s.answered.insert(r.request_id());
      return r;
    }
    if (Clock::now() >= until) return std::nullopt;
    if (may_spin && s.taking.load() > 0 && kSpinCores) {  // a reply being taken: waited for awake
                                                          // (Impl::taking)
      lk.unlock();
      const auto spin_until = std::min(until, Clock::now() + kAwaitTake);
      const long before = s.pushed.load();
      // (yielding: on busy cores the thread that takes the reply may need this one's)
      while (s.taking.load() > 0 && s.pushed.load() == before && Clock::now() < spin_until)
        std::this_thread::yield();
      lk.lock();
      may_spin = false;
      continue;
    }
    s.cv.wait_until(lk, std::min(until, Clock::now() + std::chrono::milliseconds(100)));
    may_spin = true;
  }
}

flexinv_msgs::Reply Client::solve(flexinv_msgs::Request req, double timeout_s,
                                  const ProgressFn& on_progress,
                                  const std::function<bool()>& interrupted) {
  if (req.request_id().empty()) req.request_id(new_request_id());
  const auto until = Clock::now() + std::chrono::duration_cast<Clock::duration>(
                                        std::chrono::duration<double>(timeout_s));
  auto left = [&] { return std::chrono::duration<double>(until - Clock::now()).count(); };
  std::string server;
  std::string shut_down;  // the last server that answered "shutdown"
  bool sent = false;
  for (;;) {
    if (interrupted && interrupted()) {
      if (sent) cancel(req.request_id());
      throw CancelledError("request " + req.request_id() + " interrupted" +
                               (sent ? ": cancelled at the server" : ""),
                           false);
    }
    if (server.empty()) {
      if (!wait_for_servers(1, std::max(0.0, std::min(left(), interrupted ? 0.25 : left())))) {
        if (left() > 0) continue;
        throw UnavailableError(
            shut_down.empty()
                ? "no flexinv server answered on domain " + std::to_string(impl_->o.domain) +
                      " within " + seconds(timeout_s) +
                      " (is `flexinv serve` running, with the same --domain?)"
                : "server " + shut_down + " answered that it is shutting down, and no other " +
                      "server on domain " + std::to_string(impl_->o.domain) + " answered within " +
                      seconds(timeout_s));
      }
      const auto usable = servers();  // may have emptied since the wait (a heartbeat aged out)
      if (usable.empty()) continue;
      server = usable.front().id;
      send(req, server);
      sent = true;
    }
    auto r = next_reply(std::min(0.25, std::max(0.0, left())), on_progress);
    if (r && r->request_id() == req.request_id()) {
      if (r->status() != "busy" && r->status() != "shutdown") {
        trace_point("c.return", r->request_id());
        return std::move(*r);
      }
      if (r->status() == "shutdown") shut_down = r->server_id();
      server.clear();  // try another server (or the same one later)
      sent = false;    // (not in progress there)
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
      continue;
    }
    // Failover: our server is gone (no heartbeat, unmatched, or shutting down).
    auto live = servers();
    if (std::none_of(live.begin(), live.end(), [&](const ServerView& v) { return v.id == server; }))
      server.clear();
    if (left() <= 0) {
      if (sent) cancel(req.request_id());  // (its server stops solving it)
      throw UnavailableError("request " + req.request_id() + ": no reply within " +
                             seconds(timeout_s) + (sent ? "; cancelled at the server" : ""));
    }
  }
}

}  // namespace flexinv::service

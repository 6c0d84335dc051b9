// Client side of the flexinv DDS service: server discovery, requests, replies, progress,
// cancellation, and failover.
//
// Work-sharing policy (docs/service.md): a client addresses each request to one server, the
// least loaded of those it can reach (heartbeat younger than `server_timeout_s`, both the request
// and the reply path matched, not shutting down). If that server disappears before answering, or
// answers busy/shutdown, the same request (same id) goes to another server. A computation is
// therefore done once, or — after a failover — again idempotently: results are keyed by the
// request hash, so the store keeps one row, and the client takes the first reply per request id.
#pragma once

#include <chrono>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "flexinv.h"
#include "service/network.hpp"

namespace flexinv::service {

struct ClientOptions {
  int domain = 0;
  Network network;                ///< this host (default), a lab network, or an XML profile
  std::string secure_dir;         ///< DDS Security identity (docs/service.md), "" = none
  std::string client_id;          ///< "" = "<hostname>-<pid>-<n>"
  double server_timeout_s = 2.0;  ///< a server whose heartbeat is older is taken as gone
  /// Replies and progress in this client's own partition (bus.hpp client_partition): it receives
  /// only its own (#22), not every reply on the domain. When false: the shared partition,
  /// filtered here. Always on with DDS Security: the client id is prefixed with the
  /// certificate's name, and the lab's permissions let a client read only its own partitions.
  bool per_client_replies = true;
};

struct ServerView {
  std::string id, guid;
  unsigned queue_length = 0, queue_capacity = 0, busy_workers = 0, workers = 0;
  unsigned long long served = 0;
  /// Its request path matched (and, for replies in the shared partition, its reply writer: a
  /// server makes a client's own reply writer when the client's first request arrives).
  bool reachable = false;
  double age_s = 0;  ///< since its last heartbeat
};

/// What reached this client's readers, its own and other clients' (before it keeps its own).
struct ClientTraffic {
  long replies = 0, foreign_replies = 0;
  long shared_memory_replies = 0;  ///< of `replies`, those by data sharing (flexinv/reply_shm)
  long progress = 0, foreign_progress = 0;
  double reply_bytes = 0;  ///< payload of every reply received: trajectory doubles and strings
};

using ProgressFn = std::function<void(const flexinv_msgs::Progress&)>;

class Client {
 public:
  explicit Client(ClientOptions opt);
  ~Client();
  Client(const Client&) = delete;
  Client& operator=(const Client&) = delete;

  const std::string& id() const;
  /// True if its replies come in its own partition (ClientOptions::per_client_replies).
  bool per_client_replies() const;
  ClientTraffic traffic() const;
  /// Live, reachable, not shutting down; least loaded first.
  std::vector<ServerView> servers() const;
  /// Waits until at least n servers are usable; false on timeout.
  bool wait_for_servers(size_t n, double timeout_s) const;
  /// Sends `req` to `server_id` (fills client_id and target_server).
  void send(flexinv_msgs::Request& req, const std::string& server_id);
  /// Asks the server to stop solving `request_id` (waits at most 1 s for the server to have it).
  void cancel(const std::string& request_id);
  /// Next reply for this client (duplicates of an already returned request id are skipped).
  std::optional<flexinv_msgs::Reply> next_reply(double timeout_s,
                                                const ProgressFn& on_progress = {});
  /// Solves one request with failover; throws UnavailableError when no server answers within
  /// `timeout_s`, CancelledError when `interrupted` (polled every 0.25 s) says so — in both cases
  /// after cancelling the request at the server it went to, which then stops solving it.
  flexinv_msgs::Reply solve(flexinv_msgs::Request req, double timeout_s,
                            const ProgressFn& on_progress = {},
                            const std::function<bool()>& interrupted = {});
  /// A fresh request id ("<client id>-<n>").
  std::string new_request_id();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace flexinv::service

// The flexinv DDS server (`flexinv serve`).
//
// Requests arrive on flexinv/request; a server takes those addressed to it (or to nobody), puts
// them in a bounded queue (a full queue answers "busy" at once, nothing is dropped silently) and
// K workers solve them with the same `invert()` the CLI calls. Each worker reports progress; a
// publisher thread sends the progress of every running request at least every 0.25 s. Requests can
// be cancelled and have a time limit. Results go back on flexinv/reply (to the requesting client)
// and flexinv/trajectory (to every controller, TRANSIENT_LOCAL), and into the store when one is
// configured; an identical request is then answered from the store (cache hit). A heartbeat on
// flexinv/status tells clients which servers are alive and how loaded they are.
//
// Files: a request names files on the server only under its --data-dir directories (their content
// is read into the request before it is hashed: the cache is content-addressed).
//
// Failure policy: a bad request, an unknown model, an infeasible path and a solver failure each
// produce an error reply and the server goes on; a crashed client changes nothing. stop() (on
// SIGINT/SIGTERM) stops accepting, cancels running solves and answers every queued and running
// request explicitly ("shutdown") before returning.
#pragma once

#include <map>
#include <memory>
#include <string>
#include <vector>

#include "service/network.hpp"

namespace flexinv::service {

struct ServerOptions {
  int domain = 0;
  int workers = 1;
  int queue_capacity = 64;
  std::string store_path;  ///< "" = no store
  Network network;         ///< this host (default), a lab network, or an XML profile
  std::string secure_dir;  ///< DDS Security identity (docs/service.md), "" = none
  std::string server_id;   ///< "" = "<hostname>-<pid>"
  double default_time_limit_s = 600;
  std::map<std::string, std::string> models;  ///< registered name → model YAML text
  int max_published_trajectories = 32;        ///< kept on the trajectory topic for late joiners
  /// The only directories a request may name files under (a samples path's `file:`); empty:
  /// a request's files must travel in it (`data:`). Errors never echo a file's content.
  std::vector<std::string> data_dirs;
  /// Each solve in a worker process (service/worker.hpp); false: in the server's thread.
  bool isolate = true;
  /// The worker processes' program (`EXE __worker FD`: `flexinv`); "" = this process's own.
  std::string worker_executable;
  bool quiet = false;
};

class Server {
 public:
  explicit Server(ServerOptions opt);
  ~Server();
  Server(const Server&) = delete;
  Server& operator=(const Server&) = delete;
  const std::string& id() const;
  /// Serves until stop() is called; then answers what is left and returns.
  void run();
  /// Thread-safe; may be called from a signal-handling thread.
  void stop();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace flexinv::service

// Each solve in a worker process: whatever a request does to the process that solves it — a
// crash, an abort, memory beyond the budget, a hang past its time limit — ends the worker, not the
// server. The server hands the request's parts (RequestParts: texts, read only for the hash, the
// time limit and files under --data-dir) to one of its worker processes, which parses and checks
// it under the server's limits (problems/limits.hpp) and solves it: long-lived
// `flexinv __worker FD [FD+1]` processes (the server's own program, started with posix_spawn —
// the multithreaded server is never forked), one per server thread, each solving one request at
// a time sent through a socket pair and answering progress and the result the same way (a large
// result through the slot's memfd, mapped by both: ResultMap). A worker that ends (a crash, a kill
// for cancel or timeout) is replaced by a new one for the next request; one whose memory grew past
// kWorkerRecycleBytes after a large solve exits after answering and is replaced too (the
// memory goes back to the system with it). Each solve's address space is limited to the
// worker's size at its start plus the memory budget: an allocation beyond fails in the worker.
#pragma once

#include <sys/types.h>
#include <atomic>
#include <chrono>
#include <exception>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "problems/request.hpp"
#include "service/codec.hpp"
#include "solvers/inversion/result.hpp"

namespace flexinv::service {

class ResultMap;

struct WorkerOutcome {
  /// "solved" (summary and table are set: the Summary says whether it is usable); a reply
  /// status: "invalid", "infeasible", "timeout", "cancelled", "failed" (message complete); or
  /// "crashed" (the worker ended without an answer: `message` says how, e.g. "the solve ended its
  /// worker process by signal 11 (Segmentation fault)").
  std::string status;
  std::string message;
  Summary summary;
  Table2D table;
  /// With WorkerControl::table_to and rows_in_place, a result that came through the slot's
  /// memfd: its numbers still there (row-major, table_to's rows × cols), table_to's data left
  /// empty. `rows_keep` keeps the memfd mapped (even if the worker is replaced after answering);
  /// the numbers stay valid only until the slot's next solve, whose worker writes the memfd
  /// again. Null: the numbers are in table_to (or table).
  const double* rows = nullptr;
  std::shared_ptr<const ResultMap> rows_keep;
};

/// A worker process whose resident memory after a solve (and malloc_trim) is above this exits
/// after answering; the next request starts a fresh one.
constexpr double kWorkerRecycleBytes = 256.0 * 1024 * 1024;
/// Above this resident size after a solve, a worker returns its freed heap (malloc_trim); below,
/// it keeps it for the next solve (fresh pages cost a fault per 4 KiB).
constexpr double kWorkerTrimBytes = 64.0 * 1024 * 1024;

struct WorkerControl {
  const std::atomic<bool>* cancel = nullptr;  ///< the worker is killed when it turns true
  std::chrono::steady_clock::time_point deadline;
  std::function<void(const std::string& stage, double fraction)> progress;
  /// Called once the solve has started: in WorkerPool::await, which follows the request's going
  /// to the worker process (what the caller does here overlaps the worker's parse; for a request
  /// the server's listener sent, it may come later), in solve_in_thread before the solve.
  std::function<void()> started;
  /// If set, a solved table goes straight into this message matrix (its name kept), row by row
  /// as to_msg writes it, and the outcome's table stays empty: one copy of the numbers less.
  flexinv_msgs::Matrix* table_to = nullptr;
  /// With table_to: a result from a worker process's memfd may stay there (WorkerOutcome::rows)
  /// for the caller to serialise from (write_shared_reply): one copy less.
  bool rows_in_place = false;
  double memory_bytes = 0;  ///< address space granted beyond the fork's, 0 = unlimited
  /// A worker process whose resident memory after the solve is above this exits after
  /// answering (the next request starts a fresh one); kWorkerRecycleBytes by default.
  double recycle_bytes = kWorkerRecycleBytes;
};

/// The outcome of a thrown exception (InputError → "invalid", InfeasibleError → "infeasible",
/// CancelledError → "timeout"/"cancelled", bad_alloc and the rest → "failed"): the one mapping
/// of errors to reply statuses, for the worker and for the server's own parsing.
WorkerOutcome outcome_of(std::exception_ptr error, double memory_bytes);

/// The server's worker processes, one slot per server thread (a slot is used by one thread at a
/// time). Thread-safe across slots.
class WorkerPool {
 public:
  /// `executable`: a program whose `main` runs worker_main for `EXECUTABLE __worker FD`
  /// (`flexinv`); "" = this process's own (/proc/self/exe: the file it started from, even if
  /// replaced since). A worker that cannot be started answers "failed", naming why.
  WorkerPool(size_t slots, std::string executable = "");
  ~WorkerPool();  ///< closes the sockets (idle workers exit at once) and reaps every worker
  WorkerPool(const WorkerPool&) = delete;
  WorkerPool& operator=(const WorkerPool&) = delete;

  /// Starts slot `slot`'s process if it has none (a server thread does at start-up, so that the
  /// first request does not wait for it). False, with the reason in *why, if it cannot.
  bool ensure(size_t slot, std::string* why = nullptr);
  /// Inverts the request in slot `slot`'s process; never throws for anything the worker does.
  /// submit, then await.
  WorkerOutcome solve(size_t slot, const RequestParts& parts, const std::string& origin,
                      const WorkerControl& control);
  /// Sends the request to slot `slot`'s worker (its deadline, memory and recycle_bytes from
  /// `control`); with `may_start`, a worker that has ended is replaced (a process start: not for a
  /// DDS listener thread), else false for it. False: not sent, the reason in *why.
  bool submit(size_t slot, const RequestParts& parts, const std::string& origin,
              const WorkerControl& control, bool may_start, std::string* why);
  /// The answer to what submit sent, under `control` (cancel, deadline, progress, table_to:
  /// the deadline and memory must be those it was sent with).
  WorkerOutcome await(size_t slot, const std::string& origin, const WorkerControl& control);
  /// Worker processes started so far (one per slot unless some ended).
  long started() const;
  /// Tells slot `slot`'s worker that a request is coming: it waits for it awake (polling, at
  /// most kAwakeAfterWake) instead of asleep, and is not woken from sleep when it arrives — on
  /// this kind of VM a sleeping process's wake-up costs 50-150 us. For the thread that is about
  /// to prepare a request for the slot.
  void wake(size_t slot);

 private:
  struct Slot {
    pid_t pid = -1;
    int fd = -1;
    int memfd = -1;                  ///< the worker's large results (worker_main), or -1
    std::shared_ptr<ResultMap> map;  ///< memfd mapped, or null
    bool released = false;           ///< its pages released since the worker's last request
    /// A request sent (submit) whose answer has not been read (await): were it left so — an
    /// exception between the two — the worker's answer would be taken for the next request's,
    /// so the next submit ends that worker first.
    bool owed = false;
  };
  void end(Slot& s, int* status);
  std::string executable_;
  std::vector<Slot> slots_;
  mutable std::mutex mu_;  // started_
  long started_ = 0;
};

/// The worker process (`flexinv __worker FD [FD+1]`): solves the requests that arrive on FD until
/// it closes; returns the process's exit code. FD+1, if given, is the slot's memfd: a result of
/// kResultByMemfdBytes or more is written there and only its size goes through FD.
int worker_main(int fd, int result_fd = -1);

/// Results from this size on go through the slot's memfd: one copy in and one out, where the
/// socket (its buffer ~208 KiB, not raisable without CAP_NET_ADMIN) took 0.35 ms for a megabyte
/// in five hand-overs between the two processes.
constexpr size_t kResultByMemfdBytes = 64 * 1024;
/// How long a worker told that a request is coming (WorkerPool::wake) waits for it awake.
constexpr std::chrono::microseconds kAwakeAfterWake{2000};
/// A slot's memfd keeps its pages (mapped by the worker and the server) for the next result
/// unless the last was larger than this: then they go back to the system.
constexpr size_t kKeptResultBytes = 16u << 20;

/// The same in the calling thread (`serve --isolation thread`): faster, but a crash in the solve
/// ends the process.
WorkerOutcome solve_in_thread(const Request& req, const WorkerControl& control);

}  // namespace flexinv::service

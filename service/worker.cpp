#include "service/worker.hpp"

#include <malloc.h>
#include <poll.h>
#include <signal.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <new>
#include <nlohmann/json.hpp>

#include "problems/errors.hpp"
#include "problems/limits.hpp"
#include "solvers/inversion/invert.hpp"
#include "solvers/inversion/summary_json.hpp"

namespace flexinv::service {

namespace {

using Clock = std::chrono::steady_clock;

// Frames on the pipe: one type byte, a 64-bit length, the payload.
// 'P' progress: fraction (8 bytes) + stage; 'R' result; 'E' error: status + message.
class Frame {
 public:
  void str(const std::string& s) {
    u64(s.size());
    buf_.append(s);
  }
  void u64(uint64_t x) { buf_.append(reinterpret_cast<const char*>(&x), sizeof x); }
  void f64(double x) { buf_.append(reinterpret_cast<const char*>(&x), sizeof x); }
  void doubles(const double* p, size_t n) {
    buf_.append(reinterpret_cast<const char*>(p), n * sizeof(double));
  }
  bool send(int fd, char type) const {
    std::string out(1, type);
    const uint64_t n = buf_.size();
    out.append(reinterpret_cast<const char*>(&n), sizeof n);
    out.append(buf_);
    for (size_t done = 0; done < out.size();) {
      const ssize_t w = ::write(fd, out.data() + done, out.size() - done);
      if (w < 0 && errno == EINTR) continue;
      if (w <= 0) return false;
      done += static_cast<size_t>(w);
    }
    return true;
  }

 private:
  std::string buf_;
};

class Reader {
 public:
  explicit Reader(const std::string& s) : s_(s) {}
  uint64_t u64() {
    uint64_t x = 0;
    take(&x, sizeof x);
    return x;
  }
  double f64() {
    double x = 0;
    take(&x, sizeof x);
    return x;
  }
  std::string str() {
    const uint64_t n = u64();
    if (n > s_.size() - pos_) throw std::runtime_error("worker frame: string beyond the frame");
    std::string out = s_.substr(pos_, n);
    pos_ += n;
    return out;
  }
  void take(void* p, size_t n) {
    if (n > s_.size() - pos_) throw std::runtime_error("worker frame: truncated");
    std::memcpy(p, s_.data() + pos_, n);
    pos_ += n;
  }

 private:
  const std::string& s_;
  size_t pos_ = 0;
};

void set_address_space_limit(double extra_bytes) {
  if (!(extra_bytes > 0)) return;
  std::ifstream statm("/proc/self/statm");
  double pages = 0;
  statm >> pages;
  const double limit = pages * static_cast<double>(sysconf(_SC_PAGESIZE)) + extra_bytes;
  rlimit rl{};
  rl.rlim_cur = rl.rlim_max = static_cast<rlim_t>(limit);
  setrlimit(RLIMIT_AS, &rl);
}

}  // namespace

WorkerOutcome outcome_of(std::exception_ptr error, double memory_bytes) {
  WorkerOutcome o;
  o.status = "failed";
  try {
    std::rethrow_exception(error);
  } catch (const InputError& e) {
    o.status = "invalid", o.message = e.what();
  } catch (const InfeasibleError& e) {
    o.status = "infeasible", o.message = e.what();
  } catch (const CancelledError& e) {
    o.status = e.timed_out() ? "timeout" : "cancelled", o.message = e.what();
  } catch (const std::bad_alloc&) {
    o.message = "the solve needed more memory than its budget of " + format_bytes(memory_bytes) +
                " (raise it with --memory-budget)";
  } catch (const std::exception& e) {
    o.message = std::string("internal error: ") + e.what();
  } catch (...) {
    o.message = "internal error: an unknown exception";
  }
  return o;
}

namespace {

// A solve run in this process.
WorkerOutcome solve_here(const Request& req, const SolveControl& ctl, double memory_bytes) {
  try {
    InversionResult res = invert(req, ctl);
    WorkerOutcome o;
    o.status = "solved";
    o.summary = res.summary;
    o.message = res.summary.message;
    o.table = table_of(res.trajectory);
    return o;
  } catch (...) {
    return outcome_of(std::current_exception(), memory_bytes);
  }
}

// The child: solve, answer, exit without running any destructor of the parent's objects.
[[noreturn]] void child(int fd, const Request& req, const WorkerControl& control) {
  set_address_space_limit(control.memory_bytes);
  // The heap's free pages are shared with the server after the fork: reusing them costs a copy
  // per page. Large blocks come from fresh mappings instead (first touch only).
  mallopt(M_MMAP_THRESHOLD, 64 << 10);
  SolveControl ctl;
  ctl.deadline = control.deadline;
  Clock::time_point last{};
  std::string last_stage;
  ctl.progress = [&](const char* stage, double f) {
    const auto now = Clock::now();
    if (stage == last_stage && now - last < std::chrono::milliseconds(100)) return;
    last = now;
    last_stage = stage;
    Frame p;
    p.f64(f);
    p.str(stage);
    p.send(fd, 'P');
  };
  const WorkerOutcome o = solve_here(req, ctl, control.memory_bytes);
  Frame r;
  if (o.status == "solved") {
    const Table2D& t = o.table;
    r.str(summary_to_json(o.summary).dump());
    r.u64(t.columns.size());
    for (size_t c = 0; c < t.columns.size(); ++c) r.str(t.columns[c]), r.str(t.units[c]);
    r.u64(static_cast<uint64_t>(t.data.rows()));
    r.doubles(t.data.data(), static_cast<size_t>(t.data.size()));  // column-major
    r.send(fd, 'R');
  } else {
    r.str(o.status);
    r.str(o.message);
    r.send(fd, 'E');
  }
  ::close(fd);
  _exit(0);
}

WorkerOutcome ended(const std::string& status, const std::string& message) {
  WorkerOutcome o;
  o.status = status;
  o.message = message;
  return o;
}

WorkerOutcome decode_result(const std::string& payload) {
  WorkerOutcome o;
  Reader r(payload);
  o.status = "solved";
  o.summary = summary_from_json(nlohmann::json::parse(r.str()));
  o.message = o.summary.message;
  const uint64_t cols = r.u64();
  for (uint64_t c = 0; c < cols; ++c) {
    o.table.columns.push_back(r.str());
    o.table.units.push_back(r.str());
  }
  const uint64_t rows = r.u64();
  o.table.data.resize(static_cast<Eigen::Index>(rows), static_cast<Eigen::Index>(cols));
  r.take(o.table.data.data(), static_cast<size_t>(rows * cols) * sizeof(double));
  return o;
}

}  // namespace

WorkerOutcome solve_in_worker(const Request& req, const WorkerControl& control) {
  int fds[2];
  if (::pipe(fds) != 0)
    return ended("crashed", std::string("cannot create a pipe: ") + strerror(errno));
  const pid_t pid = ::fork();
  if (pid < 0) {
    ::close(fds[0]);
    ::close(fds[1]);
    return ended("crashed", std::string("cannot fork a worker: ") + strerror(errno));
  }
  if (pid == 0) {
    ::close(fds[0]);
    child(fds[1], req, control);
  }
  ::close(fds[1]);
  const int fd = fds[0];
  WorkerOutcome out;
  std::string buf;
  bool answered = false, killed = false;
  std::string kill_status, kill_message;
  const auto grace = std::chrono::seconds(5);  // past the deadline, for the child to say so
  char chunk[1 << 16];
  auto drain = [&] {  // the whole frames in buf
    while (buf.size() >= 9) {
      uint64_t n = 0;
      std::memcpy(&n, buf.data() + 1, sizeof n);
      if (buf.size() < 9 + n) break;
      const char type = buf[0];
      const std::string payload = buf.substr(9, n);
      buf.erase(0, 9 + n);
      try {
        if (type == 'P' && control.progress) {
          Reader r(payload);
          const double f = r.f64();
          control.progress(r.str(), f);
        } else if (type == 'R') {
          out = decode_result(payload);
          answered = true;
        } else if (type == 'E') {
          Reader r(payload);
          out.status = r.str();
          out.message = r.str();
          answered = true;
        }
      } catch (const std::exception& e) {
        out = ended("crashed", std::string("the worker's answer could not be read: ") + e.what());
        answered = true;
      }
    }
  };
  for (;;) {
    drain();
    if (!killed && control.cancel && control.cancel->load()) {
      ::kill(pid, SIGKILL);
      killed = true;
      kill_status = "cancelled", kill_message = "cancelled during the solve";
    }
    if (!killed && Clock::now() > control.deadline + grace) {
      ::kill(pid, SIGKILL);
      killed = true;
      kill_status = "timeout", kill_message = "the solve passed its time limit and was stopped";
    }
    pollfd p{fd, POLLIN, 0};
    const int ready = ::poll(&p, 1, 100);
    if (ready < 0 && errno == EINTR) continue;
    if (ready <= 0) continue;
    const ssize_t got = ::read(fd, chunk, sizeof chunk);
    if (got < 0 && errno == EINTR) continue;
    if (got <= 0) break;  // the child closed the pipe (answered and exited, or died)
    buf.append(chunk, static_cast<size_t>(got));
  }
  drain();
  ::close(fd);
  int st = 0;
  while (::waitpid(pid, &st, 0) < 0 && errno == EINTR) {
  }
  if (killed && !answered) return ended(kill_status, kill_message);
  if (answered) return out;
  if (WIFSIGNALED(st))
    return ended("crashed", "the solve ended its worker process by signal " +
                                std::to_string(WTERMSIG(st)) + " (" + strsignal(WTERMSIG(st)) +
                                ")");
  return ended("crashed", "the solve's worker process exited with code " +
                              std::to_string(WEXITSTATUS(st)) + " without an answer");
}

WorkerOutcome solve_in_thread(const Request& req, const WorkerControl& control) {
  SolveControl ctl;
  ctl.cancel = control.cancel;
  ctl.deadline = control.deadline;
  if (control.progress)
    ctl.progress = [&](const char* stage, double f) { control.progress(stage, f); };
  return solve_here(req, ctl, control.memory_bytes);
}

}  // namespace flexinv::service

#include "service/worker.hpp"

#include <fcntl.h>
#include <malloc.h>
#include <poll.h>
#include <sched.h>
#include <signal.h>
#include <spawn.h>
#include <sys/mman.h>
#include <sys/resource.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <map>
#include <new>
#include <optional>
#include <string_view>
#include <thread>

#include "problems/errors.hpp"
#include "problems/limits.hpp"
#include "service/trace.hpp"
#include "solvers/inversion/invert.hpp"

namespace flexinv::service {

namespace {

using Clock = std::chrono::steady_clock;

// Moves n bytes by op(done, left) (read, write, send, pread, pwrite from `done` on), retried
// after signals: false at end of file or an error.
template <class Op>
bool all_bytes(size_t n, Op op) {
  for (size_t done = 0; done < n;) {
    const ssize_t got = op(done, n - done);
    if (got < 0 && errno == EINTR) continue;
    if (got <= 0) return false;
    done += static_cast<size_t>(got);
  }
  return true;
}

// Frames on the socket: one type byte, a 64-bit length, the payload. From the server: 'Q' a
// request, 'W' one is coming. From the worker: 'P' progress: fraction (8 bytes) + stage; 'F' a
// large result is coming; 'X' exiting after this answer; the answer: 'R' result, 'M' result in
// the memfd (its size), 'E' error: status + message.
class Frame {
 public:
  Frame() : buf_(9, '\0') {}  // the header, filled in by send
  void reserve(size_t n) { buf_.reserve(9 + n); }
  void str(const std::string& s) {
    u64(s.size());
    buf_.append(s);
  }
  void u64(uint64_t x) { buf_.append(reinterpret_cast<const char*>(&x), sizeof x); }
  void f64(double x) { buf_.append(reinterpret_cast<const char*>(&x), sizeof x); }
  /// Zeros up to a payload size that is a multiple of `to`.
  void pad(size_t to) { buf_.append((to - payload_size() % to) % to, '\0'); }
  /// n more bytes at the end, to be written.
  char* grow(size_t n) {
    buf_.resize(buf_.size() + n);
    return buf_.data() + buf_.size() - n;
  }
  size_t payload_size() const { return buf_.size() - 9; }
  const char* payload() const { return buf_.data() + 9; }
  bool send(int fd, char type) {
    buf_[0] = type;
    const uint64_t n = buf_.size() - 9;
    std::memcpy(buf_.data() + 1, &n, sizeof n);
    // (a socket: MSG_NOSIGNAL, so that a peer gone is an error here, not SIGPIPE)
    return all_bytes(buf_.size(), [&](size_t done, size_t left) {
      return ::send(fd, buf_.data() + done, left, MSG_NOSIGNAL);
    });
  }

 private:
  std::string buf_;
};

class Reader {
 public:
  explicit Reader(std::string_view s) : s_(s) {}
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
    std::string out(s_.substr(pos_, n));
    pos_ += n;
    return out;
  }
  size_t position() const { return pos_; }
  size_t left() const { return s_.size() - pos_; }
  /// The next n bytes in place.
  const char* view(size_t n) {
    if (n > s_.size() - pos_) throw std::runtime_error("worker frame: truncated");
    pos_ += n;
    return s_.data() + pos_ - n;
  }
  void take(void* p, size_t n) {
    if (n > s_.size() - pos_) throw std::runtime_error("worker frame: truncated");
    std::memcpy(p, s_.data() + pos_, n);
    pos_ += n;
  }

 private:
  std::string_view s_;
  size_t pos_ = 0;
};

}  // namespace

// A slot's memfd, mapped (MAP_SHARED) by the worker and by the server: a large result is written
// into it once by the worker and read from it once by the server, and its pages stay in place
// for the next one (a fresh page costs a fault). The file is sealed against shrinking when made
// (WorkerPool::ensure): neither side's mapping can reach past its end (no SIGBUS), and the pages
// of a result far above the usual sizes are given back by punching them out (release).
class ResultMap {
 public:
  explicit ResultMap(int fd) : fd_(fd) {}
  ~ResultMap() { unmap(); }
  ResultMap(const ResultMap&) = delete;
  ResultMap& operator=(const ResultMap&) = delete;
  /// The first n bytes to write, the file grown to hold them (the worker); null if it cannot be.
  char* writable(size_t n) {
    const off_t size = file_size();
    if (size < 0) return nullptr;
    if (static_cast<size_t>(size) < n) {
      const size_t grown = (n + (size_t{1} << 20) - 1) & ~((size_t{1} << 20) - 1);  // MiB steps
      if (::ftruncate(fd_, off_t(grown)) != 0) return nullptr;
    }
    // its pages allocated now: a write to a page that memory cannot back would end the worker
    // with SIGBUS; then the result goes by the socket instead. (Only beyond those allocated
    // before and not released since: 47 us for a megabyte already there.)
    if (n > allocated_) {
      if (::fallocate(fd_, 0, 0, off_t(n)) != 0) return nullptr;
      allocated_ = n;
    }
    return map(n, PROT_READ | PROT_WRITE) ? p_ : nullptr;
  }
  /// The worker's note that the server has released the pages (they are allocated again first).
  void released() { allocated_ = 0; }
  /// The first n bytes to read (the server); null if the file is shorter.
  const char* readable(size_t n) {
    const off_t size = file_size();
    if (size < 0 || static_cast<size_t>(size) < n) return nullptr;
    return map(n, PROT_READ) ? p_ : nullptr;
  }
  /// The file's pages back to the system (its size stays; what is read next is written first).
  void release() {
    const off_t size = file_size();
    if (size > 0) (void)::fallocate(fd_, FALLOC_FL_PUNCH_HOLE | FALLOC_FL_KEEP_SIZE, 0, size);
  }

 private:
  off_t file_size() const {
    struct stat st {};
    return ::fstat(fd_, &st) == 0 ? st.st_size : -1;
  }
  // At least n bytes mapped: the whole file, mapped again if it has grown past the mapping.
  bool map(size_t n, int prot) {
    if (p_ && len_ >= n) return true;
    unmap();
    const off_t size = file_size();
    if (size < 0 || static_cast<size_t>(size) < n) return false;
    void* p = ::mmap(nullptr, static_cast<size_t>(size), prot, MAP_SHARED, fd_, 0);
    if (p == MAP_FAILED) return false;
    p_ = static_cast<char*>(p);
    len_ = static_cast<size_t>(size);
    return true;
  }
  void unmap() {
    if (p_) ::munmap(p_, len_);
    p_ = nullptr;
    len_ = 0;
  }
  int fd_;
  char* p_ = nullptr;
  size_t len_ = 0;
  size_t allocated_ = 0;  // the worker's: bytes from the start surely backed by pages
};

namespace {

// This process's size and resident size [bytes], from /proc/self/statm (kept open: read in a
// solve's path, twice per request).
std::pair<double, double> memory_size() {
  static const int fd = ::open("/proc/self/statm", O_RDONLY | O_CLOEXEC);
  char b[160];
  const ssize_t n = fd >= 0 ? ::pread(fd, b, sizeof b - 1, 0) : -1;
  if (n <= 0) return {0, 0};
  b[n] = '\0';
  double size = 0, resident = 0;
  std::sscanf(b, "%lf %lf", &size, &resident);
  const double page = static_cast<double>(sysconf(_SC_PAGESIZE));
  return {size * page, resident * page};
}
double resident_bytes() { return memory_size().second; }

// The soft RLIMIT_AS: this process's size now plus extra_bytes; extra_bytes <= 0: the soft
// limit the process started with.
void set_address_space_limit(double extra_bytes) {
  static const rlim_t initial = [] {
    rlimit r{};
    getrlimit(RLIMIT_AS, &r);
    return r.rlim_cur;
  }();
  rlimit rl{};
  getrlimit(RLIMIT_AS, &rl);
  if (!(extra_bytes > 0)) {
    rl.rlim_cur = initial;
    setrlimit(RLIMIT_AS, &rl);
    return;
  }
  const double limit = memory_size().first + extra_bytes;
  rl.rlim_cur = std::min<rlim_t>(static_cast<rlim_t>(limit), rl.rlim_max);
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

WorkerOutcome ended(const std::string& status, const std::string& message) {
  WorkerOutcome o;
  o.status = status;
  o.message = message;
  return o;
}

// Every field of the request's parts, in the order of the 'Q' frame: the one list that writing
// (Put) and reading (Take) go through.
template <class V, class Parts>
void request_fields(V& v, Parts& p) {
  v.text(p.model_yaml);
  v.text(p.model_origin);
  v.text(p.method);
  v.texts(p.outputs);
  v.text(p.path_yaml);
  v.number(p.pre_actuation);
  v.number(p.post_actuation);
  v.number(p.sample_rate);
  v.text(p.options_yaml);
  v.text(p.method_options_yaml);
}
// Every field of a solve's summary, in the order of the 'R' frame (result_head, decode_result):
// exact numbers (NaN and infinities too); as JSON it took 50-80 us a request on this VM (the
// worker's dump 17-38, the server's parse 35-45). The JSON (summary_json.hpp) stays the store's
// and the CLI's.
template <class V, class S>
void summary_fields(V& v, S& s) {
  v.text(s.method);
  v.termination(s.termination);
  v.text(s.message);
  v.texts(s.outputs);
  v.number(s.t_start);
  v.number(s.t_end);
  v.number(s.sample_rate_hz);
  v.count(s.samples);
  v.number(s.solve_time_s);
  v.number(s.replay_time_s);
  v.number(s.residual_max);
  v.number(s.path_error_max);
  v.number(s.replay_error_max);
  v.numbers(s.peak_inputs);
  v.numbers(s.rms_inputs);
  v.named(s.extra);
}
struct Put {
  Frame& f;
  void text(const std::string& s) { f.str(s); }
  void texts(const std::vector<std::string>& v) {
    f.u64(v.size());
    for (const std::string& s : v) f.str(s);
  }
  void number(double x) { f.f64(x); }
  void count(Eigen::Index n) { f.u64(static_cast<uint64_t>(n)); }
  void termination(Termination t) { f.str(termination_name(t)); }
  void numbers(const std::vector<double>& v) {
    f.u64(v.size());
    for (double x : v) f.f64(x);
  }
  void named(const std::map<std::string, double>& m) {
    f.u64(m.size());
    for (const auto& [k, x] : m) f.str(k), f.f64(x);
  }
};
struct Take {
  Reader& r;
  // (a count beyond what the frame could hold is not allocated for)
  uint64_t length(size_t min_bytes_each) {
    const uint64_t n = r.u64();
    if (n > r.left() / min_bytes_each) throw std::runtime_error("worker frame: a count beyond it");
    return n;
  }
  void text(std::string& s) { s = r.str(); }
  void texts(std::vector<std::string>& v) {
    v.resize(length(8));
    for (std::string& s : v) s = r.str();
  }
  void number(double& x) { x = r.f64(); }
  void count(Eigen::Index& n) { n = static_cast<Eigen::Index>(r.u64()); }
  void termination(Termination& t) { t = termination_from_name(r.str()); }
  void numbers(std::vector<double>& v) {
    v.resize(length(8));
    for (double& x : v) x = r.f64();
  }
  void named(std::map<std::string, double>& m) {
    m.clear();
    for (uint64_t i = 0, n = length(16); i < n; ++i) {
      std::string k = r.str();
      m[std::move(k)] = r.f64();
    }
  }
};

// The numbers of a trajectory's table row by row (the reply's layout, to_msg), in
// Trajectory::table()'s column order (t, u, q, v, y), from `to` on: a transpose of the
// column-major blocks, in blocks of rows whose destination stays in the L1 cache (2x faster than
// row by row: 33 vs 58 us for 7352 rows x 17 columns).
void write_rows(const Trajectory& tr, char* to) {
  std::vector<const double*> from{tr.t.data()};
  for (const Mat* b : {&tr.u, &tr.q, &tr.v, &tr.y})
    for (Eigen::Index c = 0; c < b->cols(); ++c) from.push_back(b->data() + c * b->rows());
  const size_t n = static_cast<size_t>(tr.samples()), cols = from.size();
  constexpr size_t kRowsPerBlock = 64;
  for (size_t k0 = 0; k0 < n; k0 += kRowsPerBlock) {
    const size_t k1 = std::min(n, k0 + kRowsPerBlock);
    for (size_t c = 0; c < cols; ++c)
      for (size_t k = k0; k < k1; ++k)  // (memcpy: `to` need not be aligned for doubles)
        std::memcpy(to + (k * cols + c) * sizeof(double), from[c] + k, sizeof(double));
  }
}

// Whether the trajectory's blocks have its samples as rows and its names as columns (what
// write_rows relies on).
bool rows_match_names(const Trajectory& tr) {
  bool match =
      tr.units().size() == tr.columns().size() && tr.v.cols() == tr.q.cols() &&
      tr.columns().size() == static_cast<size_t>(1 + tr.u.cols() + 2 * tr.q.cols() + tr.y.cols());
  for (const Mat* b : {&tr.u, &tr.q, &tr.v, &tr.y}) match &= b->rows() == tr.samples();
  return match;
}

// An 'R' payload's head (decode_result): the summary (summary_fields), the table's columns and
// units and its rows, padded to 8 bytes; *table_bytes, the size of its numbers, which follow row by
// row (write_rows). False if the trajectory's blocks do not match its names.
bool result_head(Frame& f, const Summary& summary, const Trajectory& tr, size_t* table_bytes) {
  if (!rows_match_names(tr)) return false;
  const std::vector<std::string> columns = tr.columns(), units = tr.units();
  const Eigen::Index rows = tr.samples();
  Put put{f};
  summary_fields(put, summary);
  f.u64(columns.size());
  for (size_t c = 0; c < columns.size(); ++c) f.str(columns[c]), f.str(units[c]);
  f.u64(static_cast<uint64_t>(rows));
  f.pad(sizeof(double));
  *table_bytes = static_cast<size_t>(rows) * columns.size() * sizeof(double);
  return true;
}

// `in_place`: the numbers stay in `payload` (WorkerOutcome::rows), table_to's data emptied.
WorkerOutcome decode_result(std::string_view payload, flexinv_msgs::Matrix* table_to,
                            bool in_place = false) {
  WorkerOutcome o;
  Reader r(payload);
  o.status = "solved";
  Take take{r};
  summary_fields(take, o.summary);
  o.message = o.summary.message;
  const uint64_t cols = r.u64();
  for (uint64_t c = 0; c < cols; ++c) {
    o.table.columns.push_back(r.str());
    o.table.units.push_back(r.str());
  }
  const uint64_t rows = r.u64();
  r.view((sizeof(double) - r.position() % sizeof(double)) % sizeof(double));  // (the padding)
  if (cols > 0 && rows > payload.size() / sizeof(double) / cols)
    throw std::runtime_error("worker frame: a table larger than the frame");
  const size_t bytes = static_cast<size_t>(rows * cols) * sizeof(double);
  const char* from = r.view(bytes);
  if (!table_to) {
    using RowMajor = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
    o.table.data = Eigen::Map<const RowMajor>(reinterpret_cast<const double*>(from),
                                              static_cast<Eigen::Index>(rows),
                                              static_cast<Eigen::Index>(cols));
    return o;
  }
  // Straight into the reply's matrix (to_msg's layout), or left where it is
  std::vector<double>& d = table_to->data();
  if (in_place) {
    d.clear();  // (its capacity kept)
    o.rows = reinterpret_cast<const double*>(from);
  } else {
    d.resize(static_cast<size_t>(rows * cols));
    std::memcpy(d.data(), from, bytes);
  }
  table_to->rows(static_cast<uint32_t>(rows));
  table_to->cols(static_cast<uint32_t>(cols));
  table_to->columns(std::move(o.table.columns));
  table_to->units(std::move(o.table.units));
  o.table = Table2D{};
  return o;
}

// Reads one whole frame from a blocking fd: false at end of file (or an error).
bool read_frame(int fd, char* type, std::string* payload) {
  auto read_all = [fd](char* p, size_t n) {
    return all_bytes(n, [&](size_t done, size_t left) { return ::read(fd, p + done, left); });
  };
  char head[9];
  if (!read_all(head, sizeof head)) return false;
  *type = head[0];
  uint64_t n = 0;
  std::memcpy(&n, head + 1, sizeof n);
  if (n > (uint64_t{1} << 34)) return false;  // not a frame of ours
  payload->resize(n);
  return read_all(payload->data(), n);
}

// 'Q' request: origin, the parts, the deadline (steady clock: CLOCK_MONOTONIC, the same in every
// process of the machine), the solve's memory grant, the recycling size, the server's resource
// limits (problems/limits.hpp: the worker parses and checks the request under them) and whether
// the server has released the memfd's pages since the last request (ResultMap::release).
void encode_request(Frame& f, const RequestParts& p, const std::string& origin,
                    const WorkerControl& c, bool released) {
  f.str(origin);
  Put put{f};
  request_fields(put, p);
  f.u64(static_cast<uint64_t>(c.deadline.time_since_epoch().count()));
  f.f64(c.memory_bytes);
  f.f64(c.recycle_bytes);
  const ResourceLimits& l = resource_limits();
  f.f64(l.memory_bytes);
  f.f64(l.max_samples);
  f.f64(l.max_yaml_bytes);
  f.f64(l.max_csv_bytes);
  f.f64(l.max_batch_jobs);
  f.u64(released ? 1 : 0);  // the slot's memfd pages released since the last request
}

}  // namespace

// ------------------------------------------------------------------------------------------------
// The worker process.
int worker_main(int fd, int result_fd) {
  // Only FD (and FD+1) are ours: whatever else the server had open without close-on-exec stays
  // with it.
  if (fd > 3) ::close_range(3, static_cast<unsigned>(fd) - 1, 0);
  ::close_range(static_cast<unsigned>(std::max(fd, result_fd)) + 1, ~0U, 0);
  ::signal(SIGPIPE, SIG_IGN);  // a server gone: the write fails, the loop ends
  ::signal(SIGINT, SIG_IGN);   // Ctrl-C reaches the server, which shuts down and closes FD
  ModelCache models;
  std::optional<ResultMap> map;
  if (result_fd >= 0) map.emplace(result_fd);
  // Freed memory stays in the heap for the next solve; after a large solve it is returned below.
  reuse_freed_memory();
  char type = 0;
  std::string payload;
  while (read_frame(fd, &type, &payload)) {
    if (type == 'W') {  // a request is on its way (WorkerPool::wake): wait for it awake
      const auto until = Clock::now() + kAwakeAfterWake;
      pollfd p{fd, POLLIN, 0};
      while (::poll(&p, 1, 0) == 0 && Clock::now() < until)
        sched_yield();  // (to a thread waiting for this core: the server's, that sends it)
      continue;
    }
    if (type != 'Q') return 3;
    Reader q(payload);
    const std::string origin = q.str();
    RequestParts parts;
    Take take{q};
    request_fields(take, parts);
    const Clock::time_point deadline{Clock::duration(static_cast<Clock::rep>(q.u64()))};
    const double memory_bytes = q.f64();
    const double recycle_bytes = q.f64();
    ResourceLimits limits;  // the server's (this process has no other thread to read them)
    limits.memory_bytes = q.f64();
    limits.max_samples = q.f64();
    limits.max_yaml_bytes = q.f64();
    limits.max_csv_bytes = q.f64();
    limits.max_batch_jobs = q.f64();
    set_resource_limits(limits);
    if (q.u64() != 0 && map) map->released();
    trace_point("w.request", origin);
    payload.clear();
    payload.shrink_to_fit();

    SolveControl ctl;
    ctl.deadline = deadline;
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
    set_address_space_limit(memory_bytes);
    std::optional<Request> req;  // (destroyed after the answer: not in its path)
    std::optional<InversionResult> res;
    WorkerOutcome o;  // an error's status and message
    try {
      req.emplace(load_request_parts(parts, origin, &models));
      trace_point("w.parsed", origin);
      res = invert(*req, ctl);
      trace_point("w.solved", origin);
      // A large result takes a while to write: the server is told now, so that it waits for
      // it awake (a sleeping thread's wake-up costs 50-150 us on this kind of VM).
      const Trajectory& tr = res->trajectory;
      if (map && double(tr.samples()) * double(tr.columns().size()) * sizeof(double) >=
                     double(kResultByMemfdBytes))
        Frame{}.send(fd, 'F');
    } catch (...) {
      o = outcome_of(std::current_exception(), memory_bytes);
    }
    set_address_space_limit(0);
    Frame r;
    size_t table_bytes = 0;  // the numbers after r's payload ('R')
    if (res && !result_head(r, res->summary, res->trajectory, &table_bytes)) {
      o = ended("failed", "internal error: the trajectory's columns do not match its names");
      res.reset();
    }
    const bool solved = res.has_value();
    if (!solved) {
      r.str(o.status);
      r.str(o.message);
    }
    // A large result straight into the slot's mapped memfd; else after the head, by socket.
    const size_t n = r.payload_size() + table_bytes;
    char* to = solved && map && n >= kResultByMemfdBytes ? map->writable(n) : nullptr;
    if (to) {
      std::memcpy(to, r.payload(), r.payload_size());
      write_rows(res->trajectory, to + r.payload_size());
    } else if (solved) {
      write_rows(res->trajectory, r.grow(table_bytes));
    }
    res.reset();
    bool recycle = false;
    if (resident_bytes() > std::min(kWorkerTrimBytes, recycle_bytes)) {
      req.reset();  // (its path may be a large CSV's samples: returned and not counted)
      malloc_trim(0);
      recycle = resident_bytes() > recycle_bytes;
    }
    trace_point("w.written", origin);
    if (recycle) Frame{}.send(fd, 'X');  // before the answer: the server then waits for the exit
    if (to) {
      Frame m;  // 'M': the result is in the memfd, this many bytes from its start
      m.u64(n);
      if (!m.send(fd, 'M')) return 0;
    } else if (!r.send(fd, solved ? 'R' : 'E')) {
      return 0;
    }
    if (recycle) return 0;
    req.reset();
  }
  return 0;
}

// ------------------------------------------------------------------------------------------------
// The server's side.
WorkerPool::WorkerPool(size_t slots, std::string executable)
    : executable_(std::move(executable)), slots_(slots) {
  // This process's own program — the file it was started from, even if a rebuild has replaced or
  // deleted it since (the workers must speak the server's protocol).
  if (executable_.empty()) executable_ = "/proc/self/exe";
}

WorkerPool::~WorkerPool() {
  for (Slot& s : slots_) {
    if (s.fd >= 0) ::close(s.fd);  // an idle worker reads end of file and exits
    s.fd = -1;
  }
  // Workers still solving (the server cancels before it stops) get 2 s in all, then SIGKILL.
  const auto until = Clock::now() + std::chrono::seconds(2);
  for (Slot& s : slots_) {
    if (s.pid <= 0) continue;
    int st = 0;
    pid_t r = 0;
    while ((r = ::waitpid(s.pid, &st, WNOHANG)) == 0 && Clock::now() < until)
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    if (r == 0) {
      ::kill(s.pid, SIGKILL);
      while (::waitpid(s.pid, &st, 0) < 0 && errno == EINTR) {
      }
    }
    s.pid = -1;
  }
}

void WorkerPool::wake(size_t slot) {
  const Slot& s = slots_.at(slot);
  if (s.pid <= 0 || s.fd < 0) return;
  char frame[9] = {'W'};  // (no payload; a worker gone is solve()'s to find)
  (void)::send(s.fd, frame, sizeof frame, MSG_DONTWAIT | MSG_NOSIGNAL);
}

long WorkerPool::started() const {
  std::lock_guard<std::mutex> lk(mu_);
  return started_;
}

void WorkerPool::end(Slot& s, int* status) {
  if (s.fd >= 0) ::close(s.fd);
  s.fd = -1;
  s.map.reset();
  if (s.memfd >= 0) ::close(s.memfd);
  s.memfd = -1;
  s.released = false;
  s.owed = false;
  int st = 0;
  if (s.pid > 0)
    while (::waitpid(s.pid, &st, 0) < 0 && errno == EINTR) {
    }
  s.pid = -1;
  if (status) *status = st;
}

bool WorkerPool::ensure(size_t slot, std::string* why) {
  Slot& s = slots_.at(slot);
  if (s.pid > 0) return true;
  int sv[2];
  if (::socketpair(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0, sv) != 0) {
    if (why) *why = std::string("cannot create a socket pair: ") + strerror(errno);
    return false;
  }
  // the worker's end as fd 3 and the slot's memfd for large results as fd 4 (dup2 clears
  // close-on-exec; the server's end stays closed there); without a memfd, results go by socket
  // (sealed against shrinking: see ResultMap)
  int memfd = ::memfd_create("flexinv-result", MFD_CLOEXEC | MFD_ALLOW_SEALING);
  if (memfd >= 0 && ::fcntl(memfd, F_ADD_SEALS, F_SEAL_SHRINK | F_SEAL_SEAL) != 0) {
    ::close(memfd);
    memfd = -1;
  }
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_adddup2(&fa, sv[1], 3);
  if (memfd >= 0) posix_spawn_file_actions_adddup2(&fa, memfd, 4);
  std::string exe = executable_, verb = "__worker", fdarg = "3", memfdarg = "4";
  char* argv[] = {exe.data(), verb.data(), fdarg.data(), memfd >= 0 ? memfdarg.data() : nullptr,
                  nullptr};
  // an empty signal mask and default dispositions (the server blocks SIGINT/SIGTERM in its
  // threads: a worker must still end on SIGTERM)
  posix_spawnattr_t at;
  posix_spawnattr_init(&at);
  sigset_t none, all;
  sigemptyset(&none);
  sigfillset(&all);
  posix_spawnattr_setsigmask(&at, &none);
  posix_spawnattr_setsigdefault(&at, &all);
  posix_spawnattr_setflags(&at, POSIX_SPAWN_SETSIGMASK | POSIX_SPAWN_SETSIGDEF);
  pid_t pid = -1;
  const int rc = ::posix_spawn(&pid, exe.c_str(), &fa, &at, argv, environ);
  posix_spawnattr_destroy(&at);
  posix_spawn_file_actions_destroy(&fa);
  ::close(sv[1]);
  if (rc != 0) {
    ::close(sv[0]);
    if (memfd >= 0) ::close(memfd);
    if (why) *why = "cannot start a worker process (" + exe + "): " + strerror(rc);
    return false;
  }
  s.pid = pid;
  s.fd = sv[0];
  s.memfd = memfd;
  if (memfd >= 0) s.map = std::make_shared<ResultMap>(memfd);
  std::lock_guard<std::mutex> lk(mu_);
  ++started_;
  return true;
}

WorkerOutcome WorkerPool::solve(size_t slot, const RequestParts& parts, const std::string& origin,
                                const WorkerControl& control) {
  // (a worker that cannot be started is the server's trouble, not the request's: "failed", and
  // the request is not refused later as one that crashed its worker)
  std::string why;
  if (!submit(slot, parts, origin, control, true, &why)) return ended("failed", why);
  return await(slot, origin, control);
}

bool WorkerPool::submit(size_t slot, const RequestParts& parts, const std::string& origin,
                        const WorkerControl& control, bool may_start, std::string* why) {
  {
    Slot& idle = slots_.at(slot);
    int st = 0;
    if (idle.pid > 0 && ::waitpid(idle.pid, &st, WNOHANG) == idle.pid) {  // ended while idle
      idle.pid = -1;
      end(idle, nullptr);
    }
  }
  if (Slot& o = slots_[slot]; o.owed) {  // out of step with this slot (Slot::owed)
    if (o.pid > 0) ::kill(o.pid, SIGKILL);
    end(o, nullptr);
  }
  if (!may_start && slots_[slot].pid <= 0) {
    if (why) *why = "no worker process running in slot " + std::to_string(slot);
    return false;
  }
  if (!ensure(slot, why)) return false;
  Slot& s = slots_[slot];
  Frame q;
  encode_request(q, parts, origin, control, s.released);
  s.released = false;
  // (before the send: the worker may parse and solve a small request before this thread runs
  // again)
  trace_point("s.to_worker", origin);
  if (!q.send(s.fd, 'Q')) {
    // it ended while idle (killed from outside): once more with a fresh one
    end(s, nullptr);
    if (!may_start) {
      if (why) *why = "the worker process of slot " + std::to_string(slot) + " has ended";
      return false;
    }
    if (!ensure(slot, why)) return false;
    if (!q.send(s.fd, 'Q')) {
      int st = 0;
      end(s, &st);
      if (why) *why = "a fresh worker process did not take the request";
      return false;
    }
  }
  s.owed = true;
  return true;
}

WorkerOutcome WorkerPool::await(size_t slot, const std::string& origin,
                                const WorkerControl& control) {
  Slot& s = slots_.at(slot);
  if (control.started) control.started();
  const int fd = s.fd;
  WorkerOutcome out;
  bool answered = false, killed = false, recycle = false;
  // Since when the worker has said its answer is coming ('F'): then this thread waits for it
  // awake, for at most kAwakeAfterWake.
  std::optional<Clock::time_point> finishing;
  std::string kill_status, kill_message;
  const auto grace = std::chrono::seconds(5);  // past the deadline, for the worker to say so
  // No answer is larger than the solve's memory allows (a header beyond is not ours).
  const double cap = std::max(double(1u << 30), 2 * control.memory_bytes + double(64u << 20));
  // Frames are read straight into their payload (a megabyte result: one copy out of the kernel).
  char head[9];
  size_t head_got = 0, payload_got = 0;
  std::string payload;
  // An answer that cannot be read is the worker's fault or ours, not surely the request's:
  // "failed" (the request is not refused later), and the worker, out of step, is replaced.
  auto unreadable = [&](const std::string& why) {
    out = ended("failed", "the worker's answer could not be read: " + why);
    answered = recycle = true;
  };
  auto take = [&](char type) {
    std::string stage;
    double fraction = 0;
    try {
      Reader r(payload);
      if (type == 'P') {
        fraction = r.f64();
        stage = r.str();
      } else if (type == 'X') {
        recycle = true;
      } else if (type == 'F') {
        finishing = Clock::now();
        trace_point("s.finishing", origin);
      } else if (type == 'R') {
        out = decode_result(payload, control.table_to);
        answered = true;
      } else if (type == 'M') {  // the result in the slot's memfd
        const uint64_t n = r.u64();
        const char* p = s.map && double(n) <= cap ? s.map->readable(n) : nullptr;
        if (!p)
          throw std::runtime_error("a result of " + std::to_string(n) +
                                   " bytes, which the slot's memfd does not hold");
        // (its numbers may stay there while its pages do: up to kKeptResultBytes)
        const bool in_place = control.rows_in_place && control.table_to && n <= kKeptResultBytes;
        out = decode_result(std::string_view(p, n), control.table_to, in_place);
        if (in_place) out.rows_keep = s.map;  // (mapped even if the worker is replaced now)
        // (its pages stay for the next result of this slot, unless this one was large)
        if (n > kKeptResultBytes) {
          s.map->release();
          s.released = true;
        }
        answered = true;
      } else if (type == 'E') {
        out.status = r.str();
        out.message = r.str();
        answered = true;
      } else {
        unreadable(std::string("a frame of type ") + std::to_string(int(type)));
      }
    } catch (const std::exception& e) {
      unreadable(e.what());
    }
    if (type == 'P' && !answered && control.progress) control.progress(stage, fraction);
  };
  bool eof = false;
  try {
    while (!answered) {
      if (!killed && control.cancel && control.cancel->load()) {
        ::kill(s.pid, SIGKILL);
        killed = true;
        kill_status = "cancelled", kill_message = "cancelled during the solve";
      }
      if (!killed && Clock::now() > control.deadline + grace) {
        ::kill(s.pid, SIGKILL);
        killed = true;
        kill_status = "timeout", kill_message = "the solve passed its time limit and was stopped";
      }
      pollfd p{fd, POLLIN, 0};
      const bool awake = finishing && Clock::now() < *finishing + kAwakeAfterWake;
      const int ready = ::poll(&p, 1, awake ? 0 : 100);
      if (ready < 0 && errno == EINTR) continue;
      if (ready == 0 && awake) sched_yield();  // (to a thread waiting for this core)
      if (ready <= 0) continue;
      // drain what is there without blocking (at most 64 frames: cancel and the deadline are
      // checked in between), then poll again
      for (int frames = 0; frames < 64;) {
        ssize_t got;
        if (head_got < sizeof head) {
          got = ::recv(fd, head + head_got, sizeof head - head_got, MSG_DONTWAIT);
        } else {
          got =
              ::recv(fd, payload.data() + payload_got, payload.size() - payload_got, MSG_DONTWAIT);
        }
        if (got < 0 && errno == EINTR) continue;
        if (got < 0 && (errno == EAGAIN || errno == EWOULDBLOCK)) break;
        if (got <= 0) {  // the worker closed its end: it died
          eof = true;
          break;
        }
        if (head_got < sizeof head) {
          head_got += static_cast<size_t>(got);
          if (head_got < sizeof head) continue;
          uint64_t n = 0;
          std::memcpy(&n, head + 1, sizeof n);
          if (double(n) > cap) {
            unreadable("a frame of " + std::to_string(n) + " bytes");
            break;
          }
          payload.assign(static_cast<size_t>(n), '\0');
          payload_got = 0;
        } else {
          payload_got += static_cast<size_t>(got);
        }
        if (head_got == sizeof head && payload_got == payload.size()) {
          take(head[0]);
          head_got = 0;
          ++frames;
          if (answered) break;
        }
      }
      if (eof) break;
    }
  } catch (const std::exception& e) {  // (bad_alloc of a payload, the progress callback)
    ::kill(s.pid, SIGKILL);
    end(s, nullptr);
    return ended("failed", std::string("reading the worker's answer: ") + e.what());
  }
  if (answered && !recycle && !killed) {  // the worker waits for the next request
    s.owed = false;
    return out;
  }
  int st = 0;
  // (a recycling worker is exiting anyway; one out of step may still be solving)
  if (!eof) ::kill(s.pid, SIGKILL);
  end(s, &st);
  if (answered) return out;
  if (killed) return ended(kill_status, kill_message);
  if (WIFSIGNALED(st)) {
    const int sig = WTERMSIG(st);
    const std::string how = "by signal " + std::to_string(sig) + " (" + strsignal(sig) + ")";
    // What a solve does to its process: a fault or an abort. Other signals (SIGKILL from the
    // kernel's OOM killer or an operator, SIGTERM, SIGHUP) came from outside: not the request's
    // fault, so it is not refused later.
    if (sig == SIGSEGV || sig == SIGBUS || sig == SIGILL || sig == SIGFPE || sig == SIGABRT ||
        sig == SIGSYS || sig == SIGXCPU || sig == SIGXFSZ)
      return ended("crashed", "the solve ended its worker process " + how);
    return ended("failed", "the worker process was ended from outside " + how);
  }
  return ended("crashed", "the solve's worker process exited with code " +
                              std::to_string(WEXITSTATUS(st)) + " without an answer");
}

WorkerOutcome solve_in_thread(const Request& req, const WorkerControl& control) {
  SolveControl ctl;
  ctl.cancel = control.cancel;
  ctl.deadline = control.deadline;
  if (control.progress)
    ctl.progress = [&](const char* stage, double f) { control.progress(stage, f); };
  if (control.started) control.started();
  WorkerOutcome o;
  try {
    const InversionResult res = invert(req, ctl);
    o.status = "solved";
    o.summary = res.summary;
    o.message = res.summary.message;
    const Trajectory& tr = res.trajectory;
    if (!control.table_to) {
      o.table = table_of(tr);
      return o;
    }
    // straight into the reply's matrix, row by row as from a worker process (write_rows)
    if (!rows_match_names(tr))
      return ended("failed", "internal error: the trajectory's columns do not match its names");
    flexinv_msgs::Matrix& m = *control.table_to;
    m.columns(tr.columns());
    m.units(tr.units());
    m.rows(static_cast<uint32_t>(tr.samples()));
    m.cols(static_cast<uint32_t>(m.columns().size()));
    m.data().resize(static_cast<size_t>(tr.samples()) * m.columns().size());
    write_rows(tr, reinterpret_cast<char*>(m.data().data()));
    return o;
  } catch (...) {
    return outcome_of(std::current_exception(), control.memory_bytes);
  }
}

}  // namespace flexinv::service

#include "service/trace.hpp"

#include <time.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <mutex>

namespace flexinv::service {

namespace {
struct TraceFile {
  std::FILE* f = nullptr;
  std::mutex mu;
  TraceFile() {
    const char* dir = std::getenv("FLEXINV_TRACE");
    if (!dir || !*dir) return;
    const std::string path = std::string(dir) + "/" + std::to_string(::getpid()) + ".trace";
    f = std::fopen(path.c_str(), "a");
    if (!f) std::fprintf(stderr, "flexinv: FLEXINV_TRACE: cannot write %s\n", path.c_str());
  }
};
TraceFile& trace_file() {
  static TraceFile t;
  return t;
}
}  // namespace

bool tracing() { return trace_file().f != nullptr; }

long long trace_now() {
  if (!trace_file().f) return 0;
  timespec ts{};
  ::clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<long long>(ts.tv_sec) * 1000000000LL + ts.tv_nsec;
}

void trace_point(const char* point, const std::string& request_id, long long at_ns) {
  TraceFile& t = trace_file();
  if (!t.f) return;
  std::lock_guard<std::mutex> lk(t.mu);
  // (flushed at once: a process killed mid-request keeps what it traced)
  std::fprintf(t.f, "%lld %s %s\n", at_ns, point, request_id.c_str());
  std::fflush(t.f);
}

void trace_point(const char* point, const std::string& request_id) {
  if (tracing()) trace_point(point, request_id, trace_now());
}

}  // namespace flexinv::service

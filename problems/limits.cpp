#include "problems/limits.hpp"

#include <malloc.h>
#include <sys/stat.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <sstream>

#include "problems/errors.hpp"
#include "problems/text.hpp"

namespace flexinv {

namespace {
ResourceLimits g_limits;
}  // namespace

const ResourceLimits& resource_limits() { return g_limits; }
void set_resource_limits(const ResourceLimits& limits) { g_limits = limits; }

void reuse_freed_memory() {
  mallopt(M_MMAP_THRESHOLD, 256 << 20);
  mallopt(M_TRIM_THRESHOLD, 512 << 20);
}

std::string format_bytes(double bytes) {
  const char* unit[] = {"B", "KiB", "MiB", "GiB", "TiB", "PiB"};
  int u = 0;
  while (std::isfinite(bytes) && bytes >= 1024 && u < 5) bytes /= 1024, ++u;
  char b[48];
  std::snprintf(b, sizeof b, u == 0 ? "%.0f %s" : "%.3g %s", bytes, unit[u]);
  return b;
}

long long checked_count(double count, double minimum, double limit, const std::string& what,
                        const std::string& where, const std::string& raise) {
  if (!std::isfinite(count))
    throw InputError(where + ": gives a number of " + what + " that is not finite (" +
                     num_text(count) + "); at most " + num_text(limit) + " are allowed (" + raise +
                     ")");
  if (count > limit)
    throw InputError(where + ": gives " + num_text(count) + " " + what + "; at most " +
                     num_text(limit) + " are allowed (" + raise + ")");
  if (count < minimum)
    throw InputError(where + ": gives " + num_text(count) + " " + what + "; at least " +
                     num_text(minimum) + " are needed (" + raise + ")");
  return static_cast<long long>(count);
}

void check_memory(double bytes, const std::string& what, const std::string& where,
                  const std::string& reduce) {
  const double budget = g_limits.memory_bytes;
  if (std::isfinite(bytes) && bytes <= budget) return;
  throw InputError(where + ": " + what + " needs about " + format_bytes(bytes) +
                   ", above the memory budget of " + format_bytes(budget) + " (" + reduce +
                   ", or raise the budget with --memory-budget GIB)");
}

bool bounded_regular_file(const std::string& path, double max_bytes, std::string& why) {
  struct stat st {};
  if (::stat(path.c_str(), &st) != 0) {
    why = "cannot open file (does it exist and is it readable?)";
    return false;
  }
  if (!S_ISREG(st.st_mode)) {
    why = "not a regular file (a device, directory or pipe is never read)";
    return false;
  }
  if (static_cast<double>(st.st_size) > max_bytes) {
    why = "is " + format_bytes(static_cast<double>(st.st_size)) + ", above the limit of " +
          format_bytes(max_bytes);
    return false;
  }
  return true;
}

std::string read_bounded_file(const std::string& path, double max_bytes, const std::string& kind) {
  std::string why;
  if (!bounded_regular_file(path, max_bytes, why)) {
    if (why.rfind("is ", 0) == 0) why += " for a " + kind + " file";
    throw InputError(path + ": " + why);
  }
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(path + ": cannot open file (does it exist and is it readable?)");
  std::string s;
  char buf[1 << 16];
  while (in.read(buf, sizeof buf) || in.gcount() > 0) {
    s.append(buf, static_cast<size_t>(in.gcount()));
    if (static_cast<double>(s.size()) > max_bytes)  // it grew while we read it
      throw InputError(path + ": grew above the limit of " + format_bytes(max_bytes) + " for a " +
                       kind + " file while it was read");
  }
  return s;
}

}  // namespace flexinv

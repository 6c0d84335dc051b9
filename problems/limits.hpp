// Resource limits: nothing a request, a model or a file asks for is allocated before it is known
// to fit. Every count derived from user input (samples, grid cells, beam elements, simulation
// steps, diagnosis blocks, batch jobs) is computed in floating point, checked finite and against
// a limit; each solve's memory is estimated and checked against a budget; files are read only if
// they are regular files of bounded size. Every refusal names the field, the value, the limit and
// how to raise it.
//
// The limits are one per process, set once at start-up from the command line (`--memory-budget`
// on every command and on `flexinv serve`); the defaults suit a 2-core, 24 GiB machine with two
// solves at a time.
#pragma once

#include <string>

namespace flexinv {

struct ResourceLimits {
  double memory_bytes = 4.0 * 1024 * 1024 * 1024;  ///< per solve or command
  double max_samples = 2e7;                        ///< samples of one grid
  double max_yaml_bytes = 16.0 * 1024 * 1024;      ///< a model or request file
  double max_csv_bytes = 1024.0 * 1024 * 1024;     ///< a samples or measurement file
  double max_batch_jobs = 10000;                   ///< jobs of one batch file
};

/// The process's limits (the defaults until set_resource_limits()).
const ResourceLimits& resource_limits();
/// Call once at start-up, before any thread reads the limits.
void set_resource_limits(const ResourceLimits& limits);

/// Keeps freed memory in the heap for the next allocation of its size, up to 512 MiB (glibc
/// otherwise maps each buffer above its threshold afresh and returns it when freed, and every
/// 4 KiB page then costs a fault on first touch: a fifth of `bvp`'s time at 8 modes and 4 kHz,
/// milliseconds per megabyte of a reply). For processes that solve or send again and again: the
/// CLI, the server and its worker processes, every DDS participant, the benchmarks.
void reuse_freed_memory();

/// "1.5 GiB", "512 MiB", "12 KiB", "100 B".
std::string format_bytes(double bytes);

/// `count` (computed in floating point from user input) as an integer, after checking that it is
/// finite, >= `minimum` and <= `limit`; else InputError "<where>: <value> gives <count> <what>:
/// at most <limit> are allowed (<raise>)".
long long checked_count(double count, double minimum, double limit, const std::string& what,
                        const std::string& where, const std::string& raise);

/// InputError unless `bytes` (an estimate of what `what` needs) is within the memory budget:
/// "<where>: <what> needs about 5.3 GiB, above the memory budget of 4 GiB (<reduce>, or raise the
/// budget with --memory-budget GIB)".
void check_memory(double bytes, const std::string& what, const std::string& where,
                  const std::string& reduce);

/// The content of a regular file of at most `max_bytes`; InputError naming the file otherwise
/// ("not a regular file", "is 200 MiB, above the limit of 16 MiB for a YAML file").
/// `kind` names the limit ("YAML", "CSV").
std::string read_bounded_file(const std::string& path, double max_bytes, const std::string& kind);

/// True if `path` is a regular file (following links) of at most `max_bytes`; otherwise false and
/// `why` says which ("not a regular file", "is 200 MiB, above the limit of 16 MiB").
bool bounded_regular_file(const std::string& path, double max_bytes, std::string& why);

}  // namespace flexinv

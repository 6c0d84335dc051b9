// Shared set-up of the fuzz targets (docs/fuzzing.md): small resource limits, so that
// every input the loaders accept fits the fuzzer's memory, and the expected exceptions.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>

#include "problems/errors.hpp"
#include "problems/limits.hpp"

namespace flexinv::fuzz {

inline void small_limits() {
  static const bool once = [] {
    ResourceLimits l;
    l.memory_bytes = 256.0 * 1024 * 1024;
    l.max_samples = 2e6;
    l.max_yaml_bytes = 1 << 20;
    l.max_csv_bytes = 8 << 20;
    set_resource_limits(l);
    return true;
  }();
  (void)once;
}

/// Runs `f`; the errors a loader may throw for bad input are expected, anything else aborts (a
/// finding).
template <class F>
void expect_input_errors(F&& f) {
  try {
    f();
  } catch (const InputError&) {
  } catch (const InfeasibleError&) {
  }
}

inline std::string text_of(const uint8_t* data, size_t size) {
  return std::string(reinterpret_cast<const char*>(data), size);
}

}  // namespace flexinv::fuzz

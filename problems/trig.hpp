// sin and cos of a plain number together, remembered per thread.
//
// The kinematics evaluate the same joint angles many times for one state: every mass-matrix
// column, every Taylor order of the servo constraints and the sensors call sin and cos of the
// same value (each jet and dual level on its value coefficient). The last eight arguments (first
// in, first out: an arm of up to eight links hits on every repeat) and their results are kept
// per thread and returned for a bit-identical argument — the very values libm gave, so results
// do not depend on the memo.
#pragma once

#include <array>
#include <bit>
#include <cmath>
#include <cstdint>

namespace flexinv {

inline void sincos(double a, double& s, double& c) {
  struct Entry {
    std::uint64_t x;
    double s, c;
  };
  constexpr std::uint64_t kNone = 0x7ff8dead0000beefULL;  // a NaN no arithmetic produces
  thread_local std::array<Entry, 8> memo = [] {
    std::array<Entry, 8> m;
    m.fill({kNone, NAN, NAN});
    return m;
  }();
  thread_local unsigned next = 0;
  const std::uint64_t key = std::bit_cast<std::uint64_t>(a);
  for (const Entry& e : memo)
    if (e.x == key) {
      s = e.s;
      c = e.c;
      return;
    }
  s = std::sin(a);
  c = std::cos(a);
  memo[next++ & 7u] = {key, s, c};
}

}  // namespace flexinv

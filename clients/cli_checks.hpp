// Checks of the command line's numbers (CLI11 validators). CLI11's own PositiveNumber, Range, …
// let NaN through (every comparison with it is false) and print their bounds as %f ("0.000000 to
// 1797693…"); these refuse NaN and infinities and name the bounds as written: "--rtol: 1e-15:
// expected a finite number from 1e-14 to 0.01".
#pragma once

#include <CLI/CLI.hpp>
#include <cmath>
#include <cstdlib>
#include <limits>
#include <string>

#include "problems/text.hpp"

namespace flexinv::cli {

/// A finite number from `lo` to `hi` (±infinity: no bound on that side; `above_lo`: > lo, not
/// ≥). A text that is no number at all is left to CLI11's conversion, which says so.
inline CLI::Validator number_in(double lo, double hi, bool above_lo = false) {
  constexpr double inf = std::numeric_limits<double>::infinity();
  std::string range = "a finite number";
  if (lo > -inf && hi < inf)
    range +=
        (above_lo ? " above " + num_text(lo) + " and up to " : " from " + num_text(lo) + " to ") +
        num_text(hi);
  else if (lo > -inf)
    range += (above_lo ? " > " : " >= ") + num_text(lo);
  else if (hi < inf)
    range += " <= " + num_text(hi);
  return CLI::Validator(
      [=](std::string& text) -> std::string {
        char* end = nullptr;
        const double x = std::strtod(text.c_str(), &end);
        if (end == text.c_str() || *end != '\0') return "";  // (CLI11: "could not convert")
        const bool ok = std::isfinite(x) && (above_lo ? x > lo : x >= lo) && x <= hi;
        return ok ? "" : text + ": expected " + range;
      },
      range);
}
inline CLI::Validator finite_number() {
  return number_in(-std::numeric_limits<double>::infinity(),
                   std::numeric_limits<double>::infinity());
}
inline CLI::Validator positive_number() {
  return number_in(0, std::numeric_limits<double>::infinity(), true);
}
inline CLI::Validator non_negative_number() {
  return number_in(0, std::numeric_limits<double>::infinity());
}

}  // namespace flexinv::cli

// Numbers in user-facing messages ("at t = 0.515 s", "(1.5, 0.2)").
#pragma once

#include <sstream>
#include <string>
#include <vector>

#include "problems/model.hpp"

namespace flexinv {

/// x with `precision` significant digits.
inline std::string num_text(double x, int precision = 6) {
  std::ostringstream os;
  os.precision(precision);
  os << x;
  return os.str();
}

/// "(a, b, c)" with 6 significant digits.
inline std::string vec_text(const Vec& x) {
  std::string s = "(";
  for (Eigen::Index i = 0; i < x.size(); ++i) s += (i ? ", " : "") + num_text(x[i]);
  return s + ")";
}

/// "a, b, c".
inline std::string join(const std::vector<std::string>& v, const std::string& sep = ", ") {
  std::string s;
  for (size_t i = 0; i < v.size(); ++i) s += (i ? sep : "") + v[i];
  return s;
}

/// "t = 0.515 s".
inline std::string time_text(double t) { return "t = " + num_text(t) + " s"; }

}  // namespace flexinv

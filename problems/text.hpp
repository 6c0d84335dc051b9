// Numbers in user-facing messages ("at t = 0.515 s", "(1.5, 0.2)").
#pragma once

#include <cmath>
#include <cstdlib>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

#include "problems/errors.hpp"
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

/// A command-line "name=value" (`--sigma theta_hub=1e-5`) → (name, value), the value a finite
/// number; InputError naming the option and the item otherwise.
inline std::pair<std::string, double> name_value(const std::string& item,
                                                 const std::string& option) {
  const size_t eq = item.find('=');
  if (eq == std::string::npos || eq == 0)
    throw InputError(option + " " + item + ": expected name=value");
  const std::string text = item.substr(eq + 1);
  char* end = nullptr;
  const double v = std::strtod(text.c_str(), &end);
  if (text.empty() || end != text.c_str() + text.size())
    throw InputError(option + " " + item + ": '" + text + "' is not a number");
  if (!std::isfinite(v)) throw InputError(option + " " + item + ": the value must be finite");
  return {item.substr(0, eq), v};
}

/// "t = 0.515 s".
inline std::string time_text(double t) { return "t = " + num_text(t) + " s"; }

}  // namespace flexinv

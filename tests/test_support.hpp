// Helpers shared by the unit tests: requests from inline YAML, and the messages of the errors
// the code must raise.
#pragma once

#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <string>
#include <vector>

#include "model_fixtures.hpp"
#include "problems/errors.hpp"
#include "problems/request.hpp"
#include "solvers/inversion/invert.hpp"

namespace flexinv::test {

/// Max |J_ad − J_fd| of a Jacobian against central differences of f at x, relative to the
/// Jacobian's size.
inline double fd_error(const Mat& Jad, const std::function<Vec(const Vec&)>& f, const Vec& x) {
  Mat Jfd(Jad.rows(), x.size());
  for (Eigen::Index j = 0; j < x.size(); ++j) {
    const double h = 1e-6 * std::max(1.0, std::abs(x[j]));
    Vec xp = x, xm = x;
    xp[j] += h, xm[j] -= h;
    Jfd.col(j) = (f(xp) - f(xm)) / (2 * h);
  }
  return (Jad - Jfd).cwiseAbs().maxCoeff() / std::max(1.0, Jad.cwiseAbs().maxCoeff());
}

/// A request from YAML text, with relative paths resolved as for a file in examples/requests/.
inline Request request_text(const std::string& yaml) {
  return load_request_text(yaml, example("requests/x.yaml"));
}

/// The message of the E that f must throw (fails the test if none is thrown).
template <class E = InputError>
std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const E& e) {
    return e.what();
  }
  ADD_FAILURE() << "the expected error was not thrown";
  return "";
}

/// The message of the E the inversion of req must raise.
template <class E>
std::string inversion_error(const Request& req) {
  return error_of<E>([&] { invert(req); });
}

inline void expect_contains(const std::string& msg, const std::vector<std::string>& parts) {
  for (const auto& p : parts) EXPECT_NE(msg.find(p), std::string::npos) << msg << "\nlacks: " << p;
}

}  // namespace flexinv::test

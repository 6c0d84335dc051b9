// Errors that teach: every rejection of user input names the file, the field, the value and what
// was expected, e.g. "arm.yaml: parameters.E = -3e9: must be > 0 [Pa]".
#pragma once

#include <stdexcept>
#include <string>

namespace flexinv {

/// Bad user input (model, request, path, data file). The message is complete and user-facing.
class InputError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// A well-formed request that has no solution (path outside the workspace, singular
/// configuration, non-minimum-phase output for a causal method, ...). The message gives the time
/// and the reason.
class InfeasibleError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// A service the command needs did not answer (no server on the domain, no reply in time).
class UnavailableError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// The caller cancelled the computation, or its time limit passed (`timed_out()`).
class CancelledError : public std::runtime_error {
 public:
  CancelledError(const std::string& what, bool timed_out)
      : std::runtime_error(what), timed_out_(timed_out) {}
  bool timed_out() const { return timed_out_; }

 private:
  bool timed_out_;
};

}  // namespace flexinv

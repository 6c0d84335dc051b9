// Inversion methods and their registry.
//
// A method is one class (method_<name>.hpp/.cpp) registered by one line in registry.cpp:
//   * its name and a one-line description;
//   * its limits: the effect properties it cannot invert (problems/effects.hpp), each with why and
//     what to use instead — the refusal messages are generated from these, for every effect
//     that has the property;
//   * its options: the request's block named after the method (`dae: {rtol: 1e-10}`), checked
//     IsValid-style (an unknown option or a value out of range is an error naming the option);
//   * its solve, which fills a GridDriver (grid.hpp): the driver does the sample loop, progress,
//     cancellation, the residual and path-error bookkeeping, the summary and the replay.
// Numerical failures are a Summary's termination, never thrown; bad input throws InputError,
// a request without a solution InfeasibleError.
#pragma once

#include <limits>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "problems/effects.hpp"
#include "problems/request.hpp"
#include "solvers/inversion/result.hpp"
#include "solvers/simulation/control.hpp"

namespace flexinv {

/// One option of a method.
struct MethodOption {
  std::string name, unit, doc;
  double fallback = 0;  ///< the value when the request does not give it
  double min = -std::numeric_limits<double>::infinity();
  double max = std::numeric_limits<double>::infinity();
  /// sensor_bounds: a map from sensor names to a bound b (|y| <= b) or [lo, hi]; empty by
  /// default (fallback, min and max unused). choice: one of `choices`, the first by default.
  enum class Kind { number, integer, boolean, sensor_bounds, choice } kind = Kind::number;
  std::vector<std::string> choices = {};  ///< choice: the allowed words
};

/// One entry of a sensor_bounds option: lo <= y <= hi on the model's sensor `index`.
struct NamedBound {
  std::string name;
  int index = -1;
  double lo = 0, hi = 0;
};

/// The options of one request for its method, every declared one present (given or fallback).
class MethodOptions {
 public:
  double number(const std::string& name) const;
  long integer(const std::string& name) const { return static_cast<long>(number(name)); }
  bool flag(const std::string& name) const { return number(name) != 0; }
  void set(const std::string& name, double value) { values_[name] = value; }
  const std::vector<NamedBound>& bounds(const std::string& name) const;
  /// A choice option's word.
  const std::string& word(const std::string& name) const;
  void set_word(const std::string& name, std::string w) { words_[name] = std::move(w); }
  void set_bounds(const std::string& name, std::vector<NamedBound> b) {
    bounds_[name] = std::move(b);
  }

 private:
  std::map<std::string, double> values_;
  std::map<std::string, std::vector<NamedBound>> bounds_;
  std::map<std::string, std::string> words_;
};

/// An effect property a method cannot invert.
struct MethodLimit {
  EffectProperty property;
  /// InfeasibleError (the method's problem has no solution for such a model) rather than
  /// InputError (the method does not model the effect: choose another).
  bool infeasible = false;
  std::string why;      ///< what the method needs, e.g. "stable inversion needs smooth ..."
  std::string instead;  ///< what to do, e.g. "use method rigid, which closes the gap"
};

class Method {
 public:
  virtual ~Method() = default;
  virtual std::string name() const = 0;
  virtual std::string description() const = 0;
  virtual std::vector<MethodLimit> limits() const { return {}; }
  virtual std::vector<MethodOption> options() const { return {}; }
  /// Bytes a solve holds per grid sample, at its peak: check_method() checks samples × this
  /// against the memory budget (problems/limits.hpp) before anything is allocated. The default
  /// counts the trajectory's row and its copies on the way to a CSV file or a DDS reply.
  virtual double bytes_per_sample(const Request& req) const;
  /// Inverts a request whose effects are within the limits and whose options are valid.
  virtual InversionResult solve(const Request& req, const MethodOptions& options,
                                const SolveControl& control) const = 0;
};

/// Every registered method, in registration order (registry.cpp).
const std::vector<const Method*>& methods();
/// The method of that name, or null.
const Method* find_method(const std::string& name);
/// A method's options with every fallback (what a request without the method's block gets).
MethodOptions default_options(const Method& m);
/// "rigid, dae or bvp".
std::string method_names_text();

/// The request's method with its options, checked: an unknown method, an unknown or
/// out-of-range option, a model effect beyond the method's limits and a grid whose memory
/// estimate exceeds the budget are errors naming the request, the field and what to do instead.
struct CheckedMethod {
  const Method* method = nullptr;
  MethodOptions options;
};
CheckedMethod check_method(const Request& req);

}  // namespace flexinv

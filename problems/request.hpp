// A solve request: which model, which method, which sensors the path prescribes, the path, the
// pre/post-actuation intervals and the output sample rate. Schema in docs/requests.md.
//
//   model: examples/models/temsrad_arm.yaml   # a path (relative to this file) or an inline map
//   method: rigid                             # a method of the registry (solvers/inversion)
//   output: theta_tip                         # sensor name(s), as many as the model has inputs
//   path: {type: rest_to_rest, start: [0], end: [0.5], duration: 1.0}
//   pre_actuation: 0.5                        # [s] before the path starts (t < 0)
//   post_actuation: 0.5                       # [s] after it ends
//   sample_rate: 1000                         # [Hz]
//   dae: {rtol: 1e-10}                        # options of the method, in a block named after it
//
// This layer knows no method: the method's name and its block are carried as they are written,
// and solvers/inversion/invert.hpp checks them against the method registry (load_request_*).
#pragma once

#include <list>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "problems/model.hpp"
#include "problems/path.hpp"
#include "problems/yaml_field.hpp"

namespace flexinv {

/// Fewer samples than this on the path itself make no trajectory (a one-sample "ok").
constexpr int kMinPathSamples = 5;

struct Request {
  std::string origin;      ///< file name (or "<request>")
  std::string model_text;  ///< the model as YAML text (what the store hashes)
  std::string model_origin;
  std::shared_ptr<const Model> model;
  std::string method;
  /// The request's block named after the method (`dae: {...}`), undefined if absent.
  YAML::Node method_options;
  std::vector<std::string> outputs;
  std::vector<int> output_index;  ///< sensor indices of `outputs`
  std::shared_ptr<const Path> path;
  double pre_actuation = 0, post_actuation = 0;  ///< [s]
  double sample_rate = 1000;                     ///< [Hz]
  // options:
  bool replay = true;              ///< simulate the result forward and report the path deviation
  double time_limit = 0;           ///< [s], 0 = none (the service applies its default)
  double replay_rtol = 1e-12;      ///< integrator tolerance of the replay
  long replay_max_steps = 500000;  ///< integrator step budget per output interval of the replay
  /// Number of samples of the uniform grid from −pre to duration + post (checked on loading:
  /// finite and within the sample limit).
  Eigen::Index samples() const;
  /// The same in floating point, for checking it before it is used.
  double sample_count() const;
  double t_start() const { return pre_actuation > 0 ? -pre_actuation : 0.0; }
  double t_end() const { return path->duration() + post_actuation; }
};

/// A request as text and numbers: what travels over DDS, what the store hashes, and what both
/// `flexinv solve` and the service turn into a Request through the same function (so both give
/// bit-identical trajectories).
/// (A field added here goes into service/codec.cpp to_msg/from_msg, the DDS message, and into
/// service/worker.cpp request_fields, the worker processes' frame.)
struct RequestParts {
  std::string model_yaml;    ///< the model as YAML text
  std::string model_origin;  ///< where it came from, for messages
  std::string method;
  std::vector<std::string> outputs;
  std::string path_yaml;  ///< the `path:` map as YAML text (samples files made absolute)
  double pre_actuation = 0, post_actuation = 0, sample_rate = 1000;
  std::string options_yaml;         ///< the `options:` map as YAML text, or ""
  std::string method_options_yaml;  ///< the block named after the method as YAML text, or ""
};

/// Splits a request document into its parts (reads the model file a `model:` path names).
RequestParts request_parts(const Field& root);
/// Parsed models by their text, for a process that loads the same models again and
/// again (the server): a model is immutable, so one object serves every request that names it.
/// Thread-safe; holds at most `capacity` models (the oldest is dropped first).
class ModelCache {
 public:
  explicit ModelCache(size_t capacity = 32) : capacity_(capacity) {}
  std::shared_ptr<const Model> load(const std::string& text, const std::string& origin);

 private:
  size_t capacity_;
  std::mutex mu_;
  std::list<std::pair<std::string, std::shared_ptr<const Model>>> models_;  // newest first
};

/// Validates the parts (all but the method, which the inversion layer checks) and builds the
/// request; `origin` names the request in messages. With a cache, the model comes from it.
Request parse_request_parts(const RequestParts& parts, const std::string& origin,
                            ModelCache* cache = nullptr);
/// Whether YAML text can name `key` at all: it is spelt out in every YAML spelling of it but
/// an escape (which needs a backslash). False: a parse looking for it can be skipped.
bool yaml_may_name(const std::string& text, const std::string& key);
/// The parts' options.time_limit [s], 0 if none, checked as parse_request_parts checks it: what
/// a server that leaves the parse to a worker process needs before the solve.
double time_limit_of(const RequestParts& parts, const std::string& origin);
/// Canonical text of the parts (the store's hash input).
std::string canonical_text(const RequestParts& parts);

}  // namespace flexinv

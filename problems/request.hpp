// A solve request: which model, which method, which sensors the path prescribes, the path, the
// pre/post-actuation intervals and the output sample rate. Schema in docs/requests.md.
//
//   model: examples/models/temsrad_arm.yaml   # a path (relative to this file) or an inline map
//   method: rigid                             # rigid | dae | bvp | optimal
//   output: theta_tip                         # sensor name(s), as many as the model has inputs
//   path: {type: rest_to_rest, start: [0], end: [0.5], duration: 1.0}
//   pre_actuation: 0.5                        # [s] before the path starts (t < 0)
//   post_actuation: 0.5                       # [s] after it ends
//   sample_rate: 1000                         # [Hz]
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "problems/model.hpp"
#include "problems/path.hpp"
#include "problems/yaml_field.hpp"

namespace flexinv {

struct Request {
  std::string origin;      ///< file name (or "<request>")
  std::string model_text;  ///< the model as YAML text (what the store hashes)
  std::string model_origin;
  std::shared_ptr<const Model> model;
  std::string method;
  std::vector<std::string> outputs;
  std::vector<int> output_index;  ///< sensor indices of `outputs`
  std::shared_ptr<const Path> path;
  double pre_actuation = 0, post_actuation = 0;  ///< [s]
  double sample_rate = 1000;                     ///< [Hz]
  // options:
  bool replay = true;          ///< simulate the result forward and report the path deviation
  double replay_rtol = 1e-12;  ///< integrator tolerance of the replay
  /// Number of samples of the uniform grid from −pre to duration + post.
  Eigen::Index samples() const;
  double t_start() const { return pre_actuation > 0 ? -pre_actuation : 0.0; }
  double t_end() const { return path->duration() + post_actuation; }
};

/// Methods this build can run.
const std::vector<std::string>& known_methods();

Request load_request(const Field& root);
Request load_request_file(const std::string& path);
Request load_request_text(const std::string& text, const std::string& origin);

}  // namespace flexinv

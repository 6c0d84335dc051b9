// Conversions between the library's types and the DDS messages (idl/flexinv.idl), and the request
// hash the store and the cache use.
#pragma once

#include <string>
#include <vector>

#include "flexinv.h"
#include "problems/request.hpp"
#include "solvers/inversion/result.hpp"

namespace flexinv::service {

/// SHA-256 of the text, lowercase hex.
std::string sha256_hex(const std::string& text);
/// The hash that identifies a computation: SHA-256 of canonical_text(parts).
std::string request_hash(const RequestParts& parts);
/// The hash of a model: SHA-256 of its YAML re-emitted (comments and layout do not count), so
/// that a controller can check that a trajectory was computed for its model file.
std::string model_hash(const std::string& model_yaml);

void to_msg(const RequestParts& parts, flexinv_msgs::Request& msg);
RequestParts from_msg(const flexinv_msgs::Request& msg);

/// A table of named columns (t, inputs, coordinates, velocities, sensors) as a flat matrix.
struct Table2D {
  std::vector<std::string> columns, units;
  Mat data;  ///< rows × columns
};
Table2D table_of(const Trajectory& tr);
void to_msg(const Table2D& t, const std::string& name, flexinv_msgs::Matrix& msg);
/// Throws InputError when the shape and the data disagree.
Table2D from_msg(const flexinv_msgs::Matrix& msg);

void to_msg(const Summary& s, flexinv_msgs::SummaryNumbers& msg);
/// The summary of a reply (numbers plus the reply's status and message; `outputs` as given).
Summary summary_of(const flexinv_msgs::Reply& r, const std::vector<std::string>& outputs);

}  // namespace flexinv::service

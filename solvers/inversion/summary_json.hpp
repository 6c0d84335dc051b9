// The summary as JSON: what `flexinv solve --json` prints and what the store keeps.
#pragma once

#include <nlohmann/json.hpp>

#include "solvers/inversion/result.hpp"

namespace flexinv {

nlohmann::json summary_to_json(const Summary& s);

}  // namespace flexinv

namespace flexinv {
/// Inverse of summary_to_json (for summaries read back from the store).
Summary summary_from_json(const nlohmann::json& j);
}  // namespace flexinv

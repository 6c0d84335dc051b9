// Export of a stored trajectory for the lab's tools:
//   csv   the layout of `flexinv solve -o` (t, inputs, coordinates, velocities, sensors);
//   hdf5  /trajectory (rows × cols, row-major) with attributes columns, units, summary_json,
//         request_hash, plus /columns/<name> one 1-D dataset per column;
//   mat   MATLAB v5 file with a struct `trajectory` holding one column vector per column (names
//         made valid MATLAB identifiers), `data` (rows × cols), `columns` and `summary_json`.
#pragma once

#include <string>

#include "service/store.hpp"

namespace flexinv::service {

/// Writes `t` to `out` in `format` ("csv", "hdf5", "mat"); throws InputError for a bad format
/// or an unwritable file.
void export_trajectory(const StoredTrajectory& t, const std::string& format,
                       const std::string& out);

/// A valid MATLAB identifier for a column name (letters, digits, underscores; starts with a
/// letter).
std::string matlab_name(const std::string& column);

}  // namespace flexinv::service

// A measured run of the lab's arm: the recorded commands and sensors on a uniform time grid.
//
// File format (DESIGN.md, docs/diagnose.md): CSV with a header row, `t` [s], one column per model
// input named as in `inputs`, one per measured sensor named as in `sensors`; columns the model
// does not know are ignored, sensors the file lacks are not compared.
#pragma once

#include <string>
#include <vector>

#include "problems/model.hpp"

namespace flexinv {

/// A measured run: the model's inputs and the sensors the file has, on a uniform time grid.
struct Measurement {
  std::string origin;
  Vec t;
  Mat u;                          ///< samples × nu, in the model's input order
  std::vector<int> sensor_index;  ///< model sensor indices of the measured columns
  Mat y;                          ///< samples × measured sensors
  double rate_hz() const { return t.size() > 1 ? (t.size() - 1) / (t(t.size() - 1) - t(0)) : 0; }
};

/// Reads a data CSV (DESIGN.md): `t`, one column per model input, one per measured sensor; other
/// columns are ignored. Errors name the file, column, row and value.
Measurement load_measurement(const std::string& csv_path, const Model& model);

/// The samples with from <= t <= to (`validate`/`diagnose` --from/--to: a dead sensor at the
/// start, a part recorded for something else). InputError if fewer than 64 samples remain.
Measurement time_window(const Measurement& m, double from, double to);

}  // namespace flexinv

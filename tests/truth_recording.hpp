// Recordings of the independent truth simulator (tests/truth/flexlink_truth.py) for the tests
// that judge flexinv on lab-like data: generated once per build tree under FLEXINV_TRUTH_DIR.
#pragma once

#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <string>

#include "problems/text.hpp"

namespace flexinv::truth {

/// Generates (once per test run) the recording of a scenario; returns its directory (data.csv,
/// model.yaml, truth.json, hidden.csv).
inline std::string recording(const std::string& scenario, int seed = 1, double noise_scale = 1.0,
                             double duration = 20.0) {
  namespace fs = std::filesystem;
  std::string name = scenario;
  if (seed != 1 || noise_scale != 1.0 || duration != 20.0)
    name += "_s" + std::to_string(seed) + "_n" + num_text(noise_scale) + "_d" + num_text(duration);
  const fs::path dir = fs::path(FLEXINV_TRUTH_DIR) / name;
  fs::create_directories(dir);
  const std::string cmd = "/usr/bin/python3 " + std::string(FLEXINV_SOURCE_DIR) +
                          "/tests/truth/flexlink_truth.py --no-replay --scenario " + scenario +
                          " --seed " + std::to_string(seed) + " --noise-scale " +
                          num_text(noise_scale) + " --duration " + num_text(duration) + " --out " +
                          dir.string() + " > " + (dir / "generator.log").string() + " 2>&1";
  EXPECT_EQ(std::system(cmd.c_str()), 0) << cmd;
  return dir.string();
}

}  // namespace flexinv::truth

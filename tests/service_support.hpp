// Helpers of the service's integration tests (test_service.cpp, test_hostile.cpp): the
// executables, per-test temporary directories, servers and CLI runs as real processes.
#pragma once

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "process.hpp"
#include "service/store.hpp"

namespace flexinv::test {

inline const std::string kBin = FLEXINV_BINARY;
inline const std::string kController = FLEXINV_CONTROLLER;

inline std::string ex(const std::string& rel) {
  return std::string(FLEXINV_SOURCE_DIR) + "/examples/" + rel;
}

inline std::string tmp(const std::string& test, const std::string& name) {
  auto d = std::filesystem::temp_directory_path() / ("flexinv_service_" + test);
  std::filesystem::create_directories(d);
  return (d / name).string();
}

inline std::string slurp(const std::string& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

inline Process server(int domain, const std::string& log, std::vector<std::string> extra = {}) {
  std::vector<std::string> a = {kBin, "serve", "--domain", std::to_string(domain)};
  a.insert(a.end(), extra.begin(), extra.end());
  Process p(a, log);
  EXPECT_TRUE(p.wait_for_output("serving on domain", 20)) << p.output();
  return p;
}

inline Process run(const std::vector<std::string>& args, const std::string& log) {
  std::vector<std::string> a = {kBin};
  a.insert(a.end(), args.begin(), args.end());
  return Process(a, log);
}

// A batch file in `dir`: n rest-to-rest moves of the Spong arm (rigid, x_tip/y_tip) at `rate`,
// durations 1 s, 1 s + step, …
inline std::string grid_jobs(const std::string& dir, int n, int rate = 1000, double step = 0.05) {
  const std::string p = dir + "/jobs.yaml";
  std::ofstream f(p);
  f << "request:\n  model: " << ex("models/spong_2link.yaml") << "\n  method: rigid\n"
    << "  output: [x_tip, y_tip]\n"
    << "  path: {type: rest_to_rest, start: [1.5, 0.2], end: [1.0, 0.8], duration: 2.0}\n"
    << "  sample_rate: " << rate << "\ngrid:\n  path.duration: [";
  for (int i = 0; i < n; ++i) f << (i ? ", " : "") << 1.0 + step * i;
  f << "]\n";
  return p;
}

// The store `db` holds n trajectories, each request once, and passes its own check.
inline void expect_stored_once(const std::string& db, long n) {
  flexinv::service::TrajectoryStore store(db);
  EXPECT_EQ(store.count(), n);
  std::set<std::string> hashes;
  for (const auto& r : store.list()) hashes.insert(r.request_hash);
  EXPECT_EQ(static_cast<long>(hashes.size()), n);
  std::string why;
  EXPECT_TRUE(store.verify(&why)) << why;
}

}  // namespace flexinv::test

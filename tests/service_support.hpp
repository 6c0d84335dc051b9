// Helpers of the service's integration tests (test_service.cpp, test_hostile.cpp): the
// executables, per-test temporary directories, servers and CLI runs as real processes.
#pragma once

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "process.hpp"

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

}  // namespace flexinv::test

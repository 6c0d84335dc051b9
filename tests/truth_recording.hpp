// Recordings of the independent truth simulator (tests/truth/flexlink_truth.py) for the tests
// that judge flexinv on lab-like data: generated once per build tree under FLEXINV_TRUTH_DIR and
// regenerated when the simulator's source or the arguments change.
#pragma once

#include <fcntl.h>
#include <gtest/gtest.h>
#include <sys/file.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <string>

#include "problems/text.hpp"
#include "problems/yaml_field.hpp"

namespace flexinv::truth {

/// The recording of a scenario; returns its directory (data.csv, model.yaml, truth.json,
/// hidden.csv). ctest runs tests in parallel and several share a recording: the first to ask
/// generates it into a directory of its own and renames it into place under an exclusive lock
/// on `<name>.lock`, the others wait on the lock and read the finished one. A directory is
/// complete when its `stamp` holds the generator's command and the simulator's source hash.
inline std::string recording(const std::string& scenario, int seed = 1, double noise_scale = 1.0,
                             double duration = 20.0) {
  namespace fs = std::filesystem;
  std::string name = scenario;
  if (seed != 1 || noise_scale != 1.0 || duration != 20.0)
    name += "_s" + std::to_string(seed) + "_n" + num_text(noise_scale) + "_d" + num_text(duration);
  const fs::path root(FLEXINV_TRUTH_DIR), dir = root / name;
  const std::string simulator = std::string(FLEXINV_SOURCE_DIR) + "/tests/truth/flexlink_truth.py";
  const std::string args = "--no-replay --scenario " + scenario + " --seed " +
                           std::to_string(seed) + " --noise-scale " + num_text(noise_scale) +
                           " --duration " + num_text(duration);
  auto text_of = [](const fs::path& p) {  // "" for a file not (yet) there
    return fs::exists(p) ? read_text_file(p.string()) : std::string();
  };
  const std::string stamp =
      args + "\nsource " + std::to_string(std::hash<std::string>{}(text_of(simulator))) + "\n";
  fs::create_directories(root);
  const std::string lock = (root / (name + ".lock")).string();
  const int fd = ::open(lock.c_str(), O_CREAT | O_RDWR | O_CLOEXEC, 0644);
  EXPECT_GE(fd, 0) << "cannot open " << lock;
  if (fd >= 0) EXPECT_EQ(::flock(fd, LOCK_EX), 0) << lock;
  if (text_of(dir / "stamp") != stamp) {
    const fs::path fresh = root / (name + ".tmp" + std::to_string(::getpid()));
    fs::remove_all(fresh);
    fs::create_directories(fresh);
    const std::string cmd = "/usr/bin/python3 " + simulator + " " + args + " --out " +
                            fresh.string() + " > " + (fresh / "generator.log").string() + " 2>&1";
    const int status = std::system(cmd.c_str());
    EXPECT_EQ(status, 0) << cmd << "\n" << text_of(fresh / "generator.log");
    if (status == 0) std::ofstream(fresh / "stamp") << stamp;  // a failed one is made again
    fs::remove_all(dir);
    fs::rename(fresh, dir);
  }
  if (fd >= 0) ::close(fd);  // releases the lock
  return dir.string();
}

}  // namespace flexinv::truth

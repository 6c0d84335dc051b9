// Fuzz target: the measurement CSV reader (solvers/identification/measurement) for a fixed
// model, through a file as the CLI reads it.
#include <unistd.h>

#include <cstdio>
#include <string>

#include "problems/model_io.hpp"
#include "solvers/identification/measurement.hpp"
#include "tests/fuzz/fuzz_common.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace flexinv;
  fuzz::small_limits();
  static const std::string file =
      "/tmp/flexinv-fuzz-measurement-" + std::to_string(getpid()) + ".csv";
  static const auto model = load_model_file(FLEXINV_SOURCE_DIR "/examples/models/temsrad_arm.yaml");
  FILE* f = std::fopen(file.c_str(), "wb");
  if (!f) return 0;
  std::fwrite(data, 1, size, f);
  std::fclose(f);
  fuzz::expect_input_errors([&] { (void)load_measurement(file, *model); });
  return 0;
}

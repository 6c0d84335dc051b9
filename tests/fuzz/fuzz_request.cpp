// Fuzz target: the request loader (problems/request, the method registry's checks) on a request
// document with an inline model; files it names are read within the limits.
#include "solvers/inversion/invert.hpp"
#include "tests/fuzz/fuzz_common.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace flexinv;
  fuzz::small_limits();
  fuzz::expect_input_errors([&] {
    Request r = load_request_text(fuzz::text_of(data, size), "<fuzz request>");
    (void)r.samples();
  });
  return 0;
}

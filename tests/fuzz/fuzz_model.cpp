// Fuzz target: the model loader (problems/model_io), every model type and effect.
#include "problems/model_io.hpp"
#include "tests/fuzz/fuzz_common.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace flexinv;
  fuzz::small_limits();
  fuzz::expect_input_errors([&] {
    auto m = load_model_text(fuzz::text_of(data, size), "<fuzz model>");
    (void)m->initial_q();
  });
  return 0;
}

// Fuzz target: a request as it arrives over DDS: CDR bytes decoded into flexinv_msgs::Request
// (the generated type support), then turned into parts and loaded as the server does.
#include <fastcdr/Cdr.h>
#include <fastcdr/FastBuffer.h>

#include "flexinvPubSubTypes.h"
#include "service/codec.hpp"
#include "solvers/inversion/invert.hpp"
#include "tests/fuzz/fuzz_common.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace flexinv;
  fuzz::small_limits();
  flexinv_msgs::Request m;
  std::string bytes = fuzz::text_of(data, size);
  eprosima::fastcdr::FastBuffer buf(bytes.data(), bytes.size());
  eprosima::fastcdr::Cdr cdr(buf, eprosima::fastcdr::Cdr::DEFAULT_ENDIAN,
                             eprosima::fastcdr::Cdr::DDS_CDR);
  try {
    cdr.read_encapsulation();
    m.deserialize(cdr);
  } catch (const eprosima::fastcdr::exception::Exception&) {
    return 0;  // not a request: the DDS layer drops such samples
  } catch (const std::bad_alloc&) {
    return 0;  // a length field beyond the buffer: fastcdr refuses before allocating (or not)
  }
  fuzz::expect_input_errors([&] {
    RequestParts parts = service::from_msg(m);
    if (parts.model_yaml.empty()) return;
    (void)service::request_hash(parts);
    Request r = load_request_parts(parts, "<fuzz message>");
    (void)r.samples();
  });
  return 0;
}

// Writes the seed corpus of fuzz_request_msg: each request document of corpus/fuzz_request/ as
// the CDR bytes of the flexinv_msgs::Request a client would send (scripts/fuzz.sh runs it).
//   fuzz_seed_msgs IN_DIR OUT_DIR
#include <fastcdr/Cdr.h>
#include <fastcdr/FastBuffer.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <vector>

#include "flexinvPubSubTypes.h"
#include "problems/errors.hpp"
#include "service/codec.hpp"

int main(int argc, char** argv) {
  if (argc != 3) {
    std::fprintf(stderr, "usage: fuzz_seed_msgs IN_DIR OUT_DIR\n");
    return 2;
  }
  std::filesystem::create_directories(argv[2]);
  int n = 0;
  for (const auto& e : std::filesystem::directory_iterator(argv[1])) {
    flexinv::RequestParts parts;
    try {
      parts = flexinv::request_parts(flexinv::Field::load_file(e.path().string()));
    } catch (const std::exception&) {
      continue;  // a hostile seed that does not even split into parts
    }
    flexinv_msgs::Request m;
    flexinv::service::to_msg(parts, m);
    m.request_id("seed-" + e.path().filename().string());
    m.client_id("fuzz");
    std::vector<char> bytes(flexinv_msgs::Request::getCdrSerializedSize(m) + 4);
    eprosima::fastcdr::FastBuffer buf(bytes.data(), bytes.size());
    eprosima::fastcdr::Cdr cdr(buf, eprosima::fastcdr::Cdr::DEFAULT_ENDIAN,
                               eprosima::fastcdr::Cdr::DDS_CDR);
    cdr.serialize_encapsulation();
    m.serialize(cdr);
    std::ofstream(std::filesystem::path(argv[2]) / e.path().filename(), std::ios::binary)
        .write(bytes.data(), static_cast<std::streamsize>(cdr.getSerializedDataLength()));
    ++n;
  }
  std::printf("fuzz_seed_msgs: %d seeds in %s\n", n, argv[2]);
  return 0;
}

// Where a participant finds the others (docs/service.md "One host, several hosts, a discovery
// server"). The default keeps every byte on this host (dds_profile.hpp); the lab network is an
// explicit choice: this host's address plus the other hosts' addresses, or a Fast DDS discovery
// server. Without multicast in either case.
#pragma once

#include <string>
#include <vector>

namespace flexinv::service {

struct Network {
  std::string profile_xml;         ///< a Fast DDS XML profile file: excludes the fields below
  std::string address;             ///< this host's IPv4 address on the lab network; "" = loopback
  std::vector<std::string> peers;  ///< the other hosts' IPv4 addresses (unicast discovery)
  std::string discovery_server;    ///< "ADDR[:PORT]" of `fast-discovery-server` (port 11811)
  bool loopback() const { return profile_xml.empty() && address.empty(); }
};

/// Throws std::invalid_argument naming the option (--profile, --address, --peers,
/// --discovery-server), the value and what was expected.
void check_network(const Network& n);

}  // namespace flexinv::service

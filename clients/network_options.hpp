// The DDS network options every flexinv participant takes (serve, request, batch, the
// controller): docs/service.md "One host, several hosts, a discovery server".
#pragma once

#include <CLI/CLI.hpp>

#include "service/network.hpp"

namespace flexinv::cli {

inline void add_network_options(CLI::App* cmd, service::Network& n) {
  cmd->add_option("--profile", n.profile_xml,
                  "Fast DDS XML profile file (default: this host only, shared memory + loopback)")
      ->check(CLI::ExistingFile);
  cmd->add_option("--address", n.address,
                  "this host's IPv4 address on the lab network: UDP on that interface only, no "
                  "shared memory, no multicast (with --peers or --discovery-server)");
  cmd->add_option("--peers", n.peers,
                  "the other hosts' IPv4 addresses, comma-separated (unicast discovery)")
      ->delimiter(',');
  cmd->add_option("--discovery-server", n.discovery_server,
                  "ADDR[:PORT] of a Fast DDS discovery server (fast-discovery-server -i 0; "
                  "port 11811)");
}

}  // namespace flexinv::cli

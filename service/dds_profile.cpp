#include "service/dds_profile.hpp"

#include <arpa/inet.h>
#include <fastdds/rtps/attributes/ServerAttributes.h>
#include <fastdds/rtps/transport/UDPv4TransportDescriptor.h>
#include <fastdds/rtps/transport/shared_mem/SharedMemTransportDescriptor.h>
#include <fastrtps/utils/IPLocator.h>
#include <openssl/pem.h>
#include <openssl/x509.h>

#include <filesystem>
#include <memory>
#include <sstream>
#include <stdexcept>

namespace flexinv::service {

using eprosima::fastdds::dds::DomainParticipantQos;
using eprosima::fastdds::rtps::SharedMemTransportDescriptor;
using eprosima::fastdds::rtps::UDPv4TransportDescriptor;
using eprosima::fastrtps::rtps::IPLocator;
using eprosima::fastrtps::rtps::Locator_t;

namespace {
// A unicast IPv4 address in dotted form: not multicast (224/4), broadcast or 0.0.0.0, which
// would send discovery to a group, to everyone, or to every interface.
bool dotted_ipv4(const std::string& a) {
  in_addr x{};
  if (inet_pton(AF_INET, a.c_str(), &x) != 1) return false;
  const uint32_t h = ntohl(x.s_addr);
  return !IN_MULTICAST(h) && h != INADDR_BROADCAST && h != INADDR_ANY;
}

Locator_t udp_at(const std::string& address, uint32_t port = 0) {
  Locator_t l;
  l.kind = LOCATOR_KIND_UDPv4;
  IPLocator::setIPv4(l, address);
  l.port = port;
  return l;
}

// "ADDR[:PORT]" → (address, port); the port defaults to Fast DDS's 11811.
std::pair<std::string, uint32_t> server_address(const std::string& s) {
  const auto colon = s.rfind(':');
  if (colon == std::string::npos) return {s, eprosima::fastdds::rtps::DEFAULT_ROS2_SERVER_PORT};
  const std::string port = s.substr(colon + 1);
  char* end = nullptr;
  const long p = std::strtol(port.c_str(), &end, 10);
  if (port.empty() || *end != '\0' || p < 1 || p > 65535)
    throw std::invalid_argument("--discovery-server " + s + ": port '" + port +
                                "' is not a number in 1..65535");
  return {s.substr(0, colon), static_cast<uint32_t>(p)};
}

void common_discovery(DomainParticipantQos& qos) {
  auto& builtin = qos.wire_protocol().builtin;
  // A crashed peer is forgotten after 3 s (default 20 s): failover and cleanup depend on it.
  builtin.discovery_config.leaseDuration = eprosima::fastrtps::Duration_t(3, 0);
  builtin.discovery_config.leaseDuration_announcementperiod = eprosima::fastrtps::Duration_t(1, 0);
  // Unicast only: no multicast locator is announced or listened on.
  builtin.metatrafficMulticastLocatorList.clear();
  qos.wire_protocol().default_multicast_locator_list.clear();
  qos.transport().send_socket_buffer_size = 0;  // system default
}

std::shared_ptr<UDPv4TransportDescriptor> udp_on(const std::string& address) {
  auto udp = std::make_shared<UDPv4TransportDescriptor>();
  udp->interfaceWhiteList.emplace_back(address);
  udp->receiveBufferSize = kUdpReceiveBufferBytes;  // raise receive buffers only
  // Announcements go to the ports of participant ids 0 … kMaxLocalParticipants−1 of each peer.
  // Fast DDS's default is 4: two participants that both got an id ≥ 4 (a server restarted while
  // sixteen clients run) never announce to each other's port and never meet.
  udp->maxInitialPeersRange = kMaxLocalParticipants;
  return udp;
}
}  // namespace

void check_network(const Network& n) {
  if (!n.profile_xml.empty() &&
      (!n.address.empty() || !n.peers.empty() || !n.discovery_server.empty()))
    throw std::invalid_argument(
        "--profile " + n.profile_xml +
        ": an XML profile configures the transports itself; give either it or "
        "--address/--peers/--discovery-server");
  if (n.address.empty()) {
    if (!n.peers.empty() || !n.discovery_server.empty())
      throw std::invalid_argument(
          std::string(n.peers.empty() ? "--discovery-server" : "--peers") +
          " needs --address: this host's IPv4 address on the lab network (the only interface "
          "flexinv then uses)");
    return;
  }
  if (!dotted_ipv4(n.address))
    throw std::invalid_argument(
        "--address '" + n.address +
        "': expected this host's unicast IPv4 address in dotted form (a.b.c.d; not multicast, "
        "broadcast or 0.0.0.0)");
  if (!n.peers.empty() && !n.discovery_server.empty())
    throw std::invalid_argument(
        "--peers and --discovery-server: give one (peers: every host announces to every other; "
        "a discovery server: every host to it)");
  for (const std::string& p : n.peers)
    if (!dotted_ipv4(p))
      throw std::invalid_argument(
          "--peers: '" + p +
          "' is not a unicast IPv4 address (a.b.c.d; not multicast, broadcast or 0.0.0.0)");
  if (!n.discovery_server.empty()) {
    const auto [a, port] = server_address(n.discovery_server);
    if (!dotted_ipv4(a))
      throw std::invalid_argument("--discovery-server " + n.discovery_server + ": '" + a +
                                  "' is not an IPv4 address (expected ADDR[:PORT])");
  }
}

DomainParticipantQos participant_qos(const Network& n, const std::string& name) {
  check_network(n);
  if (n.address.empty()) return loopback_participant_qos(name);
  DomainParticipantQos qos;
  qos.name(name);
  // UDP on the lab interface only. No shared memory: hosts share none, and on one machine (the
  // network-namespace tests) it would connect "hosts" that the network separates.
  qos.transport().use_builtin_transports = false;
  auto udp = udp_on(n.address);
  // and loopback: Fast DDS sends to a participant of this host at 127.0.0.1 whatever address it
  // announced (a discovery server on this host answered there, and was never heard).
  udp->interfaceWhiteList.emplace_back("127.0.0.1");
  qos.transport().user_transports.push_back(udp);
  common_discovery(qos);
  auto& builtin = qos.wire_protocol().builtin;
  builtin.metatrafficUnicastLocatorList.clear();
  builtin.metatrafficUnicastLocatorList.push_back(udp_at(n.address));
  qos.wire_protocol().default_unicast_locator_list.clear();
  qos.wire_protocol().default_unicast_locator_list.push_back(udp_at(n.address));
  builtin.initialPeersList.clear();
  if (n.discovery_server.empty()) {
    // This host (its other participants) and every peer.
    builtin.initialPeersList.push_back(udp_at(n.address));
    for (const std::string& p : n.peers) builtin.initialPeersList.push_back(udp_at(p));
  } else {
    // A client of `fast-discovery-server -i 0 -l ADDR -p PORT` (its well-known GUID prefix).
    const auto [a, port] = server_address(n.discovery_server);
    eprosima::fastdds::rtps::RemoteServerAttributes server;
    server.ReadguidPrefix(eprosima::fastdds::rtps::DEFAULT_ROS2_SERVER_GUIDPREFIX);
    server.metatrafficUnicastLocatorList.push_back(udp_at(a, port));
    builtin.discovery_config.discoveryProtocol =
        eprosima::fastrtps::rtps::DiscoveryProtocol_t::CLIENT;
    builtin.discovery_config.m_DiscoveryServers.push_back(server);
  }
  return qos;
}

DomainParticipantQos loopback_participant_qos(const std::string& name) {
  DomainParticipantQos qos;
  qos.name(name);
  qos.transport().use_builtin_transports = false;
  auto shm = std::make_shared<SharedMemTransportDescriptor>();
  shm->segment_size(kShmSegmentBytes);
  // The default message size (one UDP datagram) is kept on purpose: a reader whose shared-memory
  // port vanished (a killed process) is then served over UDP, and fragments sized for shared
  // memory would not fit there (Fast DDS 2.9 loops on "Buffer too small" and stalls the writer).
  qos.transport().user_transports.push_back(shm);
  qos.transport().user_transports.push_back(udp_on("127.0.0.1"));
  common_discovery(qos);
  auto& builtin = qos.wire_protocol().builtin;
  builtin.initialPeersList.clear();
  builtin.initialPeersList.push_back(udp_at("127.0.0.1"));
  builtin.metatrafficUnicastLocatorList.clear();
  builtin.metatrafficUnicastLocatorList.push_back(udp_at("127.0.0.1"));
  qos.wire_protocol().default_unicast_locator_list.clear();
  qos.wire_protocol().default_unicast_locator_list.push_back(udp_at("127.0.0.1"));
  return qos;
}

void add_security(DomainParticipantQos& q, const std::string& dir) {
  namespace fs = std::filesystem;
  std::string all;
  for (const char* f : kSecurityFiles) all += std::string(all.empty() ? "" : ", ") + f;
  for (const char* f : kSecurityFiles)
    if (!fs::is_regular_file(fs::path(dir) / f))
      throw std::runtime_error("--secure " + dir + ": no " + f +
                               " there (a participant's directory from scripts/make-lab-pki "
                               "holds " +
                               all + ")");
  auto file = [&](const char* f) {
    return "file://" + fs::absolute(fs::path(dir) / f).lexically_normal().string();
  };
  auto& p = q.properties().properties();
  p.emplace_back("dds.sec.auth.plugin", "builtin.PKI-DH");
  p.emplace_back("dds.sec.auth.builtin.PKI-DH.identity_ca", file("ca.pem"));
  p.emplace_back("dds.sec.auth.builtin.PKI-DH.identity_certificate", file("cert.pem"));
  p.emplace_back("dds.sec.auth.builtin.PKI-DH.private_key", file("key.pem"));
  p.emplace_back("dds.sec.access.plugin", "builtin.Access-Permissions");
  p.emplace_back("dds.sec.access.builtin.Access-Permissions.permissions_ca", file("ca.pem"));
  p.emplace_back("dds.sec.access.builtin.Access-Permissions.governance", file("governance.p7s"));
  p.emplace_back("dds.sec.access.builtin.Access-Permissions.permissions", file("permissions.p7s"));
  p.emplace_back("dds.sec.crypto.plugin", "builtin.AES-GCM-GMAC");
}

std::string certificate_common_name(const std::string& dir) {
  const std::string path = (std::filesystem::path(dir) / "cert.pem").string();
  FILE* f = std::fopen(path.c_str(), "r");
  if (!f) throw std::runtime_error("--secure " + dir + ": cannot read cert.pem");
  X509* cert = PEM_read_X509(f, nullptr, nullptr, nullptr);
  std::fclose(f);
  if (!cert) throw std::runtime_error(path + ": not a PEM certificate");
  char cn[256] = "";
  const int n = X509_NAME_get_text_by_NID(X509_get_subject_name(cert), NID_commonName, cn,
                                          static_cast<int>(sizeof cn));
  X509_free(cert);
  if (n <= 0) throw std::runtime_error(path + ": the certificate's subject has no CN");
  return std::string(cn, static_cast<size_t>(n));
}

}  // namespace flexinv::service

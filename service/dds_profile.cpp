#include "service/dds_profile.hpp"

#include <fastdds/rtps/transport/UDPv4TransportDescriptor.h>
#include <fastdds/rtps/transport/shared_mem/SharedMemTransportDescriptor.h>
#include <fastrtps/utils/IPLocator.h>

#include <filesystem>
#include <memory>
#include <stdexcept>

namespace flexinv::service {

using eprosima::fastdds::dds::DomainParticipantQos;
using eprosima::fastdds::rtps::SharedMemTransportDescriptor;
using eprosima::fastdds::rtps::UDPv4TransportDescriptor;
using eprosima::fastrtps::rtps::IPLocator;
using eprosima::fastrtps::rtps::Locator_t;

namespace {
Locator_t loopback_udp() {
  Locator_t l;
  l.kind = LOCATOR_KIND_UDPv4;
  IPLocator::setIPv4(l, 127, 0, 0, 1);
  return l;
}
}  // namespace

DomainParticipantQos loopback_participant_qos(const std::string& name) {
  DomainParticipantQos qos;
  qos.name(name);
  qos.transport().use_builtin_transports = false;
  auto shm = std::make_shared<SharedMemTransportDescriptor>();
  shm->segment_size(kShmSegmentBytes);
  // The default message size (one UDP datagram) is kept on purpose: a reader whose shared-memory
  // port vanished (a killed process) is then served over UDP, and fragments sized for shared
  // memory would not fit there (Fast DDS 2.9 loops on "Buffer too small" and stalls the writer).
  auto udp = std::make_shared<UDPv4TransportDescriptor>();
  udp->interfaceWhiteList.emplace_back("127.0.0.1");
  udp->receiveBufferSize = kUdpReceiveBufferBytes;  // raise receive buffers only
  // Announcements go to the ports of participant ids 0 … kMaxLocalParticipants−1 on loopback.
  // Fast DDS's default is 4: two participants that both got an id ≥ 4 (a server restarted while
  // sixteen clients run) never announce to each other's port and never meet.
  udp->maxInitialPeersRange = kMaxLocalParticipants;
  qos.transport().user_transports.push_back(shm);
  qos.transport().user_transports.push_back(udp);
  qos.transport().send_socket_buffer_size = 0;  // system default

  auto& builtin = qos.wire_protocol().builtin;
  // A crashed peer is forgotten after 3 s (default 20 s): failover and cleanup depend on it.
  builtin.discovery_config.leaseDuration = eprosima::fastrtps::Duration_t(3, 0);
  builtin.discovery_config.leaseDuration_announcementperiod = eprosima::fastrtps::Duration_t(1, 0);
  builtin.initialPeersList.clear();
  builtin.initialPeersList.push_back(loopback_udp());
  // Unicast-only discovery on loopback: no multicast locator is announced or listened on.
  builtin.metatrafficMulticastLocatorList.clear();
  builtin.metatrafficUnicastLocatorList.clear();
  builtin.metatrafficUnicastLocatorList.push_back(loopback_udp());
  qos.wire_protocol().default_multicast_locator_list.clear();
  qos.wire_protocol().default_unicast_locator_list.clear();
  qos.wire_protocol().default_unicast_locator_list.push_back(loopback_udp());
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

}  // namespace flexinv::service

// Participant QoS that keeps DDS traffic on this host (the project's default).
//
// Fast DDS's built-in transports send discovery multicast out of every interface. The loopback
// profile replaces them with shared memory (16 MiB segments) plus UDPv4 restricted to 127.0.0.1,
// with 127.0.0.1 as the only initial peer, no multicast locators, and a 3 s participant lease so
// that crashed peers are forgotten quickly (failover). Messages keep the default size of one UDP
// datagram (see dds_profile.cpp). Shared memory alone was tried and dropped: after a kill -9,
// stale shared-memory ports stopped new participants from discovering the others. Reaching other
// hosts is an explicit choice (network.hpp): this host's address with the other hosts' (--peers)
// or a discovery server, or an XML profile file (`--profile`).
#pragma once

#include <fastdds/dds/domain/qos/DomainParticipantQos.hpp>
#include <string>

#include "service/network.hpp"

namespace flexinv::service {

constexpr uint32_t kShmSegmentBytes = 16u * 1024u * 1024u;
/// Participants on one domain of this host that find each other by unicast discovery on loopback
/// (each announces to this many participant-id ports; docs/service.md *Staying on this host*).
constexpr uint32_t kMaxLocalParticipants = 48;
constexpr uint32_t kUdpReceiveBufferBytes = 8u * 1024u * 1024u;

eprosima::fastdds::dds::DomainParticipantQos loopback_participant_qos(const std::string& name);

/// The QoS for `n` (not for an XML profile, which Bus loads): the loopback profile when no
/// address is given; else UDPv4 on that address only (no shared memory, no multicast), with
/// initial peers (this address and every peer's) or as a client of the discovery server, and the
/// same 3 s lease. check_network's errors.
eprosima::fastdds::dds::DomainParticipantQos participant_qos(const Network& n,
                                                             const std::string& name);

/// The files of one participant's DDS Security identity (scripts/make-lab-pki, docs/service.md
/// "DDS Security"), all in one directory.
inline constexpr const char* kSecurityFiles[] = {"ca.pem", "cert.pem", "key.pem", "governance.p7s",
                                                 "permissions.p7s"};

/// DDS Security on `q` from the identity in `dir`: authentication PKI-DH (the lab CA, this
/// participant's certificate and key), access control (the CA-signed governance and this
/// participant's permissions) and AES-GCM-GMAC. std::runtime_error naming the first missing file.
void add_security(eprosima::fastdds::dds::DomainParticipantQos& q, const std::string& dir);

/// The common name (CN) of the certificate `dir`/cert.pem: a secure client's replies come in a
/// partition named after it (bus.hpp client_partition), the only one its permissions let it read
/// (scripts/make-lab-pki). std::runtime_error if the file is missing or has no CN.
std::string certificate_common_name(const std::string& dir);

}  // namespace flexinv::service

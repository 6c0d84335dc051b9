// Participant QoS that keeps DDS traffic on this host (the project's default).
//
// Fast DDS's built-in transports send discovery multicast out of every interface. The default
// profile uses the shared-memory transport alone (16 MiB segments and messages: multi-megabyte
// trajectories go in one piece) for discovery and data, so nothing is ever sent to a network
// address, and a 3 s participant lease so that crashed peers are forgotten quickly (failover).
// A UDPv4 transport restricted to 127.0.0.1 was tried and dropped: when a reader's process dies,
// Fast DDS 2.9 falls back to its UDP locator and loops on "Buffer too small" for messages larger
// than a datagram, stalling the writer. Reaching other hosts is an explicit choice: an XML profile
// file (`--profile`).
#pragma once

#include <fastdds/dds/domain/qos/DomainParticipantQos.hpp>
#include <string>

namespace flexinv::service {

constexpr uint32_t kShmSegmentBytes = 16u * 1024u * 1024u;
constexpr uint32_t kUdpReceiveBufferBytes = 8u * 1024u * 1024u;

eprosima::fastdds::dds::DomainParticipantQos loopback_participant_qos(const std::string& name);

}  // namespace flexinv::service

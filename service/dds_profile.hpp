// Participant QoS that keeps DDS traffic on this host (the project's default).
//
// Fast DDS's built-in transports send discovery multicast out of every interface. The loopback
// profile replaces them with shared memory (16 MiB segments, so multi-megabyte trajectories go in
// one piece) plus UDPv4 restricted to 127.0.0.1, with 127.0.0.1 as the only initial peer and no
// multicast locators. Reaching other hosts is an explicit choice: an XML profile file.
#pragma once

#include <fastdds/dds/domain/qos/DomainParticipantQos.hpp>
#include <string>

namespace flexinv::service {

constexpr uint32_t kShmSegmentBytes = 16u * 1024u * 1024u;
constexpr uint32_t kUdpReceiveBufferBytes = 8u * 1024u * 1024u;

eprosima::fastdds::dds::DomainParticipantQos loopback_participant_qos(const std::string& name);

}  // namespace flexinv::service

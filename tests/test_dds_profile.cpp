// The default DDS participant profile keeps traffic on this host: two real Fast DDS participants
// on their own domain discover each other, and every locator they announce is shared memory or
// 127.0.0.1, with no multicast. The lab network's QoS uses only the address it is given.
#include <gtest/gtest.h>

#include <fastdds/rtps/transport/UDPv4TransportDescriptor.h>
#include <fastrtps/utils/IPLocator.h>
#include <fastdds/dds/domain/DomainParticipant.hpp>
#include <fastdds/dds/domain/DomainParticipantFactory.hpp>
#include <fastdds/dds/domain/DomainParticipantListener.hpp>

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <mutex>
#include <thread>

#include "service/dds_profile.hpp"

using namespace eprosima::fastdds::dds;
using eprosima::fastrtps::rtps::IPLocator;
using eprosima::fastrtps::rtps::Locator_t;
using eprosima::fastrtps::rtps::ParticipantDiscoveryInfo;

namespace {

constexpr int kDomain = 91;  // this test's own domain id

struct Watch : DomainParticipantListener {
  std::mutex mu;
  std::condition_variable cv;
  int discovered = 0;
  std::vector<Locator_t> locators;
  void on_participant_discovery(DomainParticipant*, ParticipantDiscoveryInfo&& info) override {
    if (info.status != ParticipantDiscoveryInfo::DISCOVERED_PARTICIPANT) return;
    std::lock_guard<std::mutex> lk(mu);
    ++discovered;
    for (const auto& l : info.info.metatraffic_locators.unicast) locators.push_back(l);
    for (const auto& l : info.info.metatraffic_locators.multicast) locators.push_back(l);
    for (const auto& l : info.info.default_locators.unicast) locators.push_back(l);
    for (const auto& l : info.info.default_locators.multicast) locators.push_back(l);
    cv.notify_all();
  }
};

}  // namespace

TEST(DdsProfile, LoopbackParticipantsDiscoverEachOtherAndAnnounceOnlyLocalLocators) {
  auto* f = DomainParticipantFactory::get_instance();
  Watch wa, wb;
  DomainParticipant* a = f->create_participant(
      kDomain, flexinv::service::loopback_participant_qos("test-a"), &wa, StatusMask::none());
  DomainParticipant* b = f->create_participant(
      kDomain, flexinv::service::loopback_participant_qos("test-b"), &wb, StatusMask::none());
  ASSERT_NE(a, nullptr);
  ASSERT_NE(b, nullptr);
  {
    std::unique_lock<std::mutex> lk(wa.mu);
    ASSERT_TRUE(wa.cv.wait_for(lk, std::chrono::seconds(15), [&] { return wa.discovered > 0; }))
        << "participants on loopback did not discover each other";
    ASSERT_FALSE(wa.locators.empty());
    for (const Locator_t& l : wa.locators) {
      if (l.kind == LOCATOR_KIND_SHM) continue;
      EXPECT_EQ(l.kind, LOCATOR_KIND_UDPv4);
      EXPECT_FALSE(IPLocator::isMulticast(l));
      EXPECT_EQ(IPLocator::toIPv4string(l), "127.0.0.1");
    }
  }
  EXPECT_EQ(f->delete_participant(a), ReturnCode_t::RETCODE_OK);
  EXPECT_EQ(f->delete_participant(b), ReturnCode_t::RETCODE_OK);
}

// The lab network (#22): with --address the participant uses UDPv4 on that address and loopback
// only (no shared memory, no multicast), announces to its own address and to every peer, or is
// a client of the discovery server; bad options are refused naming the option.
TEST(DdsProfile, LabNetworkQosUsesOnlyTheGivenAddressAndPeersOrTheDiscoveryServer) {
  using eprosima::fastdds::rtps::UDPv4TransportDescriptor;
  using flexinv::service::Network;
  using flexinv::service::participant_qos;
  const auto peers =
      participant_qos(Network{"", "10.250.0.5", {"10.250.0.6", "10.250.0.7"}, ""}, "p");
  EXPECT_FALSE(peers.transport().use_builtin_transports);
  ASSERT_EQ(peers.transport().user_transports.size(), 1u);  // no shared memory
  auto udp =
      std::dynamic_pointer_cast<UDPv4TransportDescriptor>(peers.transport().user_transports[0]);
  ASSERT_TRUE(udp);
  EXPECT_EQ(udp->interfaceWhiteList, (std::vector<std::string>{"10.250.0.5", "127.0.0.1"}));
  const auto& b = peers.wire_protocol().builtin;
  std::vector<std::string> initial;
  for (const Locator_t& l : b.initialPeersList) initial.push_back(IPLocator::toIPv4string(l));
  EXPECT_EQ(initial, (std::vector<std::string>{"10.250.0.5", "10.250.0.6", "10.250.0.7"}));
  EXPECT_TRUE(b.metatrafficMulticastLocatorList.empty());
  EXPECT_TRUE(peers.wire_protocol().default_multicast_locator_list.empty());
  for (const Locator_t& l : b.metatrafficUnicastLocatorList)
    EXPECT_EQ(IPLocator::toIPv4string(l), "10.250.0.5");
  for (const Locator_t& l : peers.wire_protocol().default_unicast_locator_list)
    EXPECT_EQ(IPLocator::toIPv4string(l), "10.250.0.5");
  EXPECT_EQ(b.discovery_config.leaseDuration, eprosima::fastrtps::Duration_t(3, 0));

  const auto ds = participant_qos(Network{"", "10.250.0.5", {}, "10.250.0.1:12000"}, "c");
  const auto& d = ds.wire_protocol().builtin.discovery_config;
  EXPECT_EQ(d.discoveryProtocol, eprosima::fastrtps::rtps::DiscoveryProtocol_t::CLIENT);
  ASSERT_EQ(d.m_DiscoveryServers.size(), 1u);
  const auto& server = d.m_DiscoveryServers.front();
  ASSERT_EQ(server.metatrafficUnicastLocatorList.size(), 1u);
  const Locator_t& sl = *server.metatrafficUnicastLocatorList.begin();
  EXPECT_EQ(IPLocator::toIPv4string(sl), "10.250.0.1");
  EXPECT_EQ(sl.port, 12000u);
  EXPECT_TRUE(ds.wire_protocol().builtin.initialPeersList.empty());
  // the default port
  const auto ds2 = participant_qos(Network{"", "10.250.0.5", {}, "10.250.0.1"}, "c");
  EXPECT_EQ(ds2.wire_protocol()
                .builtin.discovery_config.m_DiscoveryServers.front()
                .metatrafficUnicastLocatorList.begin()
                ->port,
            11811u);
  // no address: the loopback profile, unchanged
  const auto local = participant_qos(Network{}, "l");
  EXPECT_EQ(local.transport().user_transports.size(), 2u);  // shared memory + UDP on loopback

  const auto refused = [](const Network& n) {
    try {
      participant_qos(n, "x");
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("(accepted)");
  };
  EXPECT_NE(refused(Network{"", "", {"10.0.0.2"}, ""}).find("--peers needs --address"),
            std::string::npos);
  EXPECT_NE(refused(Network{"", "10.0.0.1.", {}, ""}).find("--address '10.0.0.1.'"),
            std::string::npos);
  EXPECT_NE(refused(Network{"p.xml", "10.0.0.1", {}, ""}).find("--profile p.xml"),
            std::string::npos);
  EXPECT_NE(refused(Network{"", "10.0.0.1", {}, "10.0.0.2:0"}).find("port '0'"), std::string::npos);
  EXPECT_NE(refused(Network{"", "10.0.0.1", {}, "name:11811"}).find("'name' is not an IPv4"),
            std::string::npos);
  // no multicast, broadcast or "any" address: discovery would go to a group or to everyone
  for (const char* a : {"239.255.0.1", "224.0.0.1", "255.255.255.255", "0.0.0.0"}) {
    EXPECT_NE(refused(Network{"", a, {}, ""}).find("unicast"), std::string::npos) << a;
    EXPECT_NE(refused(Network{"", "10.0.0.1", {a}, ""}).find("unicast"), std::string::npos) << a;
  }
}

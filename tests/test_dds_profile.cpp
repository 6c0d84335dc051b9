// The default DDS participant profile keeps traffic on this host: two real Fast DDS participants
// on their own domain discover each other, and every locator they announce is shared memory or
// 127.0.0.1, with no multicast.
#include <gtest/gtest.h>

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

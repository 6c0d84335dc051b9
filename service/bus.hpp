// One DDS participant with every flexinv topic (docs/service.md):
//
//   flexinv/request     Request       client → servers   RELIABLE, KEEP_ALL, volatile
//   flexinv/reply       Reply         server → client    RELIABLE, KEEP_ALL, volatile; clients
//                                                         keep those with their client_id
//   flexinv/reply_shm   SharedReply   server → client    the same Reply by Fast DDS data sharing
//                                                         (this host's flexinv clients, replies of
//                                                         ≤ kSharedReplyBytes; see below)
//   flexinv/progress    Progress      server → client    RELIABLE, KEEP_LAST 64
//   flexinv/cancel      Cancel        client → servers   RELIABLE, KEEP_ALL
//   flexinv/status      ServerStatus  server → all       RELIABLE, TRANSIENT_LOCAL, KEEP_LAST 1 per
//                                                         server (keyed): a new client sees every
//                                                         server at once
//   flexinv/trajectory  Trajectory    server → all       RELIABLE, TRANSIENT_LOCAL, KEEP_LAST 1
//                                                         per trajectory id (keyed)
//   flexinv/estimate    Estimate      controller → all   RELIABLE, volatile, KEEP_LAST 64 per
//                                                         trajectory id (keyed): an observer's
//                                                         state estimate
//
// The participant uses the loopback-only profile (service/dds_profile.hpp) unless an XML profile
// file is given; large samples use dynamically sized history payloads.
#pragma once

#include <fastdds/dds/domain/DomainParticipant.hpp>
#include <fastdds/dds/publisher/DataWriter.hpp>
#include <fastdds/dds/publisher/DataWriterListener.hpp>
#include <fastdds/dds/publisher/Publisher.hpp>
#include <fastdds/dds/subscriber/DataReader.hpp>
#include <fastdds/dds/subscriber/DataReaderListener.hpp>
#include <fastdds/dds/subscriber/SampleInfo.hpp>
#include <fastdds/dds/subscriber/Subscriber.hpp>
#include <fastdds/dds/topic/ContentFilteredTopic.hpp>
#include <fastdds/dds/topic/Topic.hpp>
#include <map>
#include <mutex>
#include <set>
#include <string>

#include "flexinv.h"
#include "service/network.hpp"

namespace flexinv::service {

namespace dds = eprosima::fastdds::dds;

inline constexpr const char* kRequestTopic = "flexinv/request";
inline constexpr const char* kReplyTopic = "flexinv/reply";
inline constexpr const char* kProgressTopic = "flexinv/progress";
inline constexpr const char* kCancelTopic = "flexinv/cancel";
inline constexpr const char* kStatusTopic = "flexinv/status";
inline constexpr const char* kTrajectoryTopic = "flexinv/trajectory";
inline constexpr const char* kEstimateTopic = "flexinv/estimate";

// Replies through Fast DDS data sharing (issue #22: a megabyte's round trip in fragments through
// the shared-memory transport took 2.7 ms): the writer serialises the reply once into a pool in
// /dev/shm that the reader of the same host maps, and sends only a notice. Data sharing needs a
// bounded, unkeyed type and a preallocated pool, so `flexinv_msgs::SharedReply` is the Reply's
// own CDR under a type whose bound is kSharedReplyBytes; a reply above it, a client of another
// vendor or host, and DDS Security (the pool is a plain file) use flexinv/reply as before.
inline constexpr const char* kSharedReplyTopic = "flexinv/reply_shm";
inline constexpr const char* kSharedReplyType = "flexinv_msgs::SharedReply";
/// The largest reply (its CDR) that goes by data sharing: 30 s of a 17-column trajectory at
/// 1 kHz. A server's pool per client is kSharedReplySamples of them (pages used only as written).
constexpr uint32_t kSharedReplyBytes = 4u * 1024u * 1024u;
constexpr int kSharedReplySamples = 3;
/// A client gets a shared-memory writer (and its pool) once a reply to it is this large; smaller
/// replies gain little (10 KB: 0.19 → 0.13 ms).
constexpr size_t kSharedReplyMinBytes = 256 * 1024;
/// True if `r` fits kSharedReplyBytes, with `extra_doubles` more numbers in its trajectory.
bool fits_shared_reply(const flexinv_msgs::Reply& r, size_t extra_doubles = 0);
/// Writes `r` on a data-sharing reply writer (shared_reply_writer_qos) with its trajectory's
/// numbers read from `rows` (n doubles, row-major, where r.trajectory().data() is empty): the
/// same CDR as the Reply with those numbers in its matrix (tested), serialised straight from
/// where they are into the reader's pool — a copy of the megabyte into the message less. The
/// result of DataWriter::write.
bool write_shared_reply(dds::DataWriter* w, flexinv_msgs::Reply& r, const double* rows, size_t n);
/// QoS of a server's shared-memory reply writer and of a client's reader.
dds::DataWriterQos shared_reply_writer_qos();
dds::DataReaderQos shared_reply_reader_qos();
/// Makes writer `w`'s data-sharing pool ready before the first reply: every page allocated
/// (fallocate on its /dev/shm file: a page that could not be allocated at first write, /dev/shm
/// being full, would end the process with SIGBUS) and mapped (MADV_POPULATE_WRITE: each page
/// first touched in the reply path cost a fault of ≈ 10 µs here, 2.5 ms for a megabyte into a
/// fresh sample). False, with the reason, if it cannot (no such file: data sharing not in use;
/// ENOSPC).
bool prepare_data_sharing_pool(dds::DataWriter* w, std::string* why);
/// The same for a reader's mapping of the pool of the matched writer `writer` (readable).
void prepare_data_sharing_reader(const dds::InstanceHandle_t& writer);
/// Removes the data-sharing pools (/dev/shm/fast_datasharing_*) that a killed writer left: files
/// of this user, mapped by no process, older than `min_age_s` (a live writer maps its pool from
/// its creation on). Fast DDS removes a pool when its writer is deleted, never after a kill -9,
/// and `fastdds shm clean` does not know them. Returns how many were removed.
int remove_stale_data_sharing_pools(double min_age_s = 10.0, const std::string& dir = "/dev/shm");

enum class Durability { volatile_, transient_local };

dds::DataWriterQos writer_qos(bool keep_all, int depth, Durability d);
dds::DataReaderQos reader_qos(bool keep_all, int depth, Durability d);
/// A KEEP_LAST 1 reader of a keyed topic (trajectories, server status): one sample per key, any
/// number of keys.
dds::DataReaderQos keyed_reader_qos(Durability d);

class Bus {
 public:
  /// Creates the participant on `domain` (profile_xml empty: the loopback profile; else the
  /// file's default participant profile) and every topic. Throws std::runtime_error on failure.
  /// `secure_dir`: a participant's DDS Security identity (dds_profile.hpp add_security), or "".
  Bus(int domain, const std::string& profile_xml, const std::string& name,
      const std::string& secure_dir = "");
  /// The same on the network `net` (service/network.hpp: this host, a lab network by peers or a
  /// discovery server, or an XML profile). std::invalid_argument for a bad `net`.
  Bus(int domain, const Network& net, const std::string& name, const std::string& secure_dir = "");
  ~Bus();
  Bus(const Bus&) = delete;
  Bus& operator=(const Bus&) = delete;

  dds::DomainParticipant* participant() const { return participant_; }
  dds::Topic* request_topic() const { return request_; }
  dds::Topic* reply_topic() const { return reply_; }
  dds::Topic* progress_topic() const { return progress_; }
  dds::Topic* cancel_topic() const { return cancel_; }
  dds::Topic* status_topic() const { return status_; }
  dds::Topic* trajectory_topic() const { return trajectory_; }
  dds::Topic* estimate_topic() const { return estimate_; }
  /// flexinv/reply_shm, or null where data sharing is not used (another network than this
  /// host's loopback profile, an XML profile, DDS Security).
  dds::Topic* shared_reply_topic() const { return shared_reply_; }
  /// Text form of this participant's GUID prefix (the key of matching checks).
  std::string guid_prefix() const;

  dds::DataWriter* writer(dds::Topic* t, const dds::DataWriterQos& q,
                          dds::DataWriterListener* l = nullptr);
  dds::DataReader* reader(dds::TopicDescription* t, const dds::DataReaderQos& q,
                          dds::DataReaderListener* l = nullptr);
  /// The same in one DDS partition (a publisher / subscriber per partition, made on first use):
  /// a writer there reaches only readers in that partition. Thread-safe.
  dds::DataWriter* writer_in(const std::string& partition, dds::Topic* t,
                             const dds::DataWriterQos& q, dds::DataWriterListener* l = nullptr);
  dds::DataReader* reader_in(const std::string& partition, dds::TopicDescription* t,
                             const dds::DataReaderQos& q, dds::DataReaderListener* l = nullptr);
  /// Deletes a writer made by writer_in (and its partition's publisher once that has none).
  void delete_writer_in(dds::DataWriter* w);

 private:
  dds::DomainParticipant* participant_ = nullptr;
  dds::Publisher* pub_ = nullptr;
  dds::Subscriber* sub_ = nullptr;
  std::mutex partitions_mu_;
  std::map<std::string, dds::Publisher*> partition_pubs_;
  std::map<std::string, dds::Subscriber*> partition_subs_;
  dds::Topic *request_ = nullptr, *reply_ = nullptr, *progress_ = nullptr, *cancel_ = nullptr,
             *status_ = nullptr, *trajectory_ = nullptr, *estimate_ = nullptr,
             *shared_reply_ = nullptr;
};

/// The partition of a client's replies and progress (issue #22: a client receives only its
/// own): "flexinv.client.<client_id>", or "" (the shared default partition) if the id is empty,
/// longer than 200 characters or holds a partition wildcard (* ? [ ] \), which would match other
/// clients' partitions.
std::string client_partition(const std::string& client_id);

/// "<hostname>-<pid>": the default id of servers and (with a counter) of clients.
std::string host_process_id();

/// GUID prefix text of a remote endpoint given its instance handle (from matched statuses).
std::string guid_prefix_of(const dds::InstanceHandle_t& h);

/// Keeps `matched` (participant prefixes of matched remote endpoints, one entry per endpoint)
/// up to date from a matched-status callback.
void track_match(std::multiset<std::string>& matched, const dds::InstanceHandle_t& remote,
                 int32_t count_change);

}  // namespace flexinv::service

#include "service/bus.hpp"

#include <fastcdr/Cdr.h>
#include <fastcdr/FastBuffer.h>
#include <fastcdr/exceptions/NotEnoughMemoryException.h>
#include <fastdds/rtps/common/InstanceHandle.h>
#include <unistd.h>
#include <fastdds/dds/domain/DomainParticipantFactory.hpp>
#include <fastdds/dds/topic/TypeSupport.hpp>

#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>
#include <stdexcept>

#include "flexinvPubSubTypes.h"
#include "flexinvTypeObject.h"
#include "problems/limits.hpp"
#include "service/dds_profile.hpp"

namespace flexinv::service {

using namespace eprosima::fastdds::dds;
using eprosima::fastrtps::rtps::DYNAMIC_RESERVE_MEMORY_MODE;
using eprosima::fastrtps::rtps::PREALLOCATED_MEMORY_MODE;

namespace {

// A write of this thread whose trajectory numbers are elsewhere (write_shared_reply): the
// serialisation runs in the writing thread, inside DataWriter::write.
struct RowsElsewhere {
  const double* data = nullptr;
  size_t n = 0;
};
thread_local RowsElsewhere t_rows;

// The Reply's generated serialisation under a bounded type (bus.hpp kSharedReplyType): a reply
// beyond the bound fails to serialise (the writer then refuses it; fits_shared_reply says so
// before). The writer's pool gives every sample the bound's size, so the size provider is not
// asked; a write whose numbers are elsewhere (t_rows) is serialised from there.
class SharedReplyPubSubType : public flexinv_msgs::ReplyPubSubType {
 public:
  SharedReplyPubSubType() {
    setName(kSharedReplyType);
    m_typeSize = kSharedReplyBytes;
  }
  bool is_bounded() const override { return true; }
  bool serialize(void* data, eprosima::fastrtps::rtps::SerializedPayload_t* payload) override {
    if (!t_rows.data) return ReplyPubSubType::serialize(data, payload);
    // The generated Reply::serialize and Matrix::serialize field by field (the IDL's order), the
    // matrix's numbers from t_rows (tests/test_service.cpp: it is read back as the same Reply).
    const flexinv_msgs::Reply& r = *static_cast<const flexinv_msgs::Reply*>(data);
    namespace cdr = eprosima::fastcdr;
    cdr::FastBuffer buffer(reinterpret_cast<char*>(payload->data), payload->max_size);
    cdr::Cdr ser(buffer, cdr::Cdr::DEFAULT_ENDIAN, cdr::Cdr::DDS_CDR);
    payload->encapsulation = ser.endianness() == cdr::Cdr::BIG_ENDIANNESS ? CDR_BE : CDR_LE;
    ser.serialize_encapsulation();
    try {
      ser << r.request_id().c_str() << r.client_id().c_str() << r.server_id().c_str()
          << r.trajectory_id().c_str() << r.status().c_str() << r.message().c_str() << r.cache_hit()
          << r.request_hash().c_str() << r.summary();
      const flexinv_msgs::Matrix& m = r.trajectory();
      ser << m.name().c_str() << m.rows() << m.cols() << m.columns() << m.units();
      ser << static_cast<int32_t>(t_rows.n);
      ser.serializeArray(t_rows.data, t_rows.n);
    } catch (const cdr::exception::NotEnoughMemoryException&) {
      return false;
    }
    payload->length = static_cast<uint32_t>(ser.getSerializedDataLength());
    return true;
  }
};

}  // namespace

bool fits_shared_reply(const flexinv_msgs::Reply& r, size_t extra_doubles) {
  return double(flexinv_msgs::Reply::getCdrSerializedSize(r)) + 8.0 * double(extra_doubles) + 8 <=
         kSharedReplyBytes;
}

bool write_shared_reply(DataWriter* w, flexinv_msgs::Reply& r, const double* rows, size_t n) {
  if (!r.trajectory().data().empty()) return false;  // (numbers in two places: not ours)
  struct Scope {  // (cleared however write ends: a stale pointer must not reach a later write)
    Scope(const double* p, size_t k) { t_rows = {p, k}; }
    ~Scope() { t_rows = {}; }
  } scope(rows, n);
  return w->write(&r);
}

DataWriterQos shared_reply_writer_qos() {
  // Keep all: a keep-last writer lost replies under load (4 clients x 50 requests: 42 never
  // arrived). One thread at a time may write it (server.cpp send_reply): Fast DDS 2.9 aborts
  // (DataWriterHistory::prepare_change: assertion `!m_isHistoryFull`) when two threads write a
  // keep-all data-sharing writer whose history is full.
  DataWriterQos q = writer_qos(true, 1, Durability::volatile_);
  q.data_sharing().automatic();
  q.endpoint().history_memory_policy = PREALLOCATED_MEMORY_MODE;
  q.resource_limits().max_samples = kSharedReplySamples - 1;
  q.resource_limits().allocated_samples = kSharedReplySamples - 1;
  q.resource_limits().extra_samples = 1;
  // (server.cpp writes only when everything before is acknowledged, so a write finds a free
  // pool sample; were none free, it would give up after this, and the reply go on flexinv/reply)
  q.reliability().max_blocking_time = eprosima::fastrtps::Duration_t(0, 500'000'000);
  return q;
}

DataReaderQos shared_reply_reader_qos() {
  DataReaderQos q = reader_qos(true, 1, Durability::volatile_);
  q.data_sharing().automatic();
  return q;
}

namespace {

// Page tables for every mapping of `path` in this process, writable or readable (Linux 5.14's
// MADV_POPULATE_*; without it the pages fault in at first use, as before).
void populate_mappings_of(const std::string& path, bool writable) {
  std::ifstream maps("/proc/self/maps");
  for (std::string line; std::getline(maps, line);) {
    if (line.size() < path.size() ||
        line.compare(line.size() - path.size(), path.size(), path) != 0)
      continue;
    unsigned long from = 0, to = 0;
    if (std::sscanf(line.c_str(), "%lx-%lx", &from, &to) != 2) continue;
    ::madvise(reinterpret_cast<void*>(from), to - from,
              writable ? MADV_POPULATE_WRITE : MADV_POPULATE_READ);
  }
}

std::string pool_path(const eprosima::fastrtps::rtps::GUID_t& writer) {
  std::ostringstream name;
  name << "/dev/shm/fast_datasharing_" << writer.guidPrefix << "_" << writer.entityId;
  return name.str();
}

}  // namespace

bool prepare_data_sharing_pool(DataWriter* w, std::string* why) {
  const std::string path = pool_path(w->guid());
  const int fd = ::open(path.c_str(), O_RDWR | O_CLOEXEC);
  if (fd < 0) {
    *why = path + ": " + std::strerror(errno);
    return false;
  }
  struct stat st {};
  int rc = ::fstat(fd, &st);
  if (rc == 0) rc = ::fallocate(fd, 0, 0, st.st_size);
  const int err = errno;
  ::close(fd);
  if (rc != 0) {
    *why = path + ": fallocate: " + std::strerror(err);
    return false;
  }
  populate_mappings_of(path, true);
  return true;
}

void prepare_data_sharing_reader(const InstanceHandle_t& writer) {
  eprosima::fastrtps::rtps::GUID_t g;
  eprosima::fastrtps::rtps::iHandle2GUID(g, writer);
  populate_mappings_of(pool_path(g), false);
}

int remove_stale_data_sharing_pools(double min_age_s, const std::string& dir) {
  namespace fs = std::filesystem;
  const std::string stem = "fast_datasharing_";
  std::vector<fs::path> candidates;
  const auto now = fs::file_time_type::clock::now();
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(dir, ec)) {
    const std::string name = e.path().filename().string();
    struct stat st {};
    if (name.rfind(stem, 0) != 0 || ::stat(e.path().c_str(), &st) != 0 || st.st_uid != getuid())
      continue;
    const auto age = now - fs::last_write_time(e.path(), ec);
    if (!ec && std::chrono::duration<double>(age).count() >= min_age_s)
      candidates.push_back(e.path());
  }
  if (candidates.empty()) return 0;
  // Every pool some process maps (its writer, or a reader still matched to it).
  std::set<std::string> mapped;
  for (const auto& p : fs::directory_iterator("/proc", ec)) {
    const std::string pid = p.path().filename().string();
    if (pid.find_first_not_of("0123456789") != std::string::npos) continue;
    std::ifstream maps(p.path() / "maps");
    for (std::string line; std::getline(maps, line);) {
      const auto at = line.find(stem);
      if (at == std::string::npos) continue;
      std::string name = line.substr(at);
      if (const auto sp = name.find(' '); sp != std::string::npos) name.resize(sp);
      mapped.insert(name);
    }
  }
  int removed = 0;
  for (const auto& c : candidates)
    if (!mapped.count(c.filename().string()) && fs::remove(c, ec)) ++removed;
  return removed;
}

DataWriterQos writer_qos(bool keep_all, int depth, Durability d) {
  DataWriterQos q = DATAWRITER_QOS_DEFAULT;
  q.reliability().kind = RELIABLE_RELIABILITY_QOS;
  q.reliability().max_blocking_time = eprosima::fastrtps::Duration_t(10, 0);
  q.durability().kind =
      d == Durability::transient_local ? TRANSIENT_LOCAL_DURABILITY_QOS : VOLATILE_DURABILITY_QOS;
  q.history().kind = keep_all ? KEEP_ALL_HISTORY_QOS : KEEP_LAST_HISTORY_QOS;
  q.history().depth = depth;
  // Payloads are allocated at their size and freed with their sample (the heap keeps the pages,
  // Bus::Bus). DYNAMIC_REUSABLE kept a pool of every payload size seen: a server answering
  // requests of varying sizes grew by ~1.7 KiB per request for good (tests/test_hostile.cpp).
  q.endpoint().history_memory_policy = DYNAMIC_RESERVE_MEMORY_MODE;
  q.publish_mode().kind = SYNCHRONOUS_PUBLISH_MODE;
  // Content filters are evaluated by the readers. Writer-side filtering in Fast DDS 2.9 crashes
  // when several threads write to a topic with many filtered readers (seen in
  // ContentFilterInfo::cdr_serialize and DynamicData::clean_members under 4 clients x 50
  // requests); 0 filter slots turns it off.
  q.writer_resource_limits().reader_filters_allocation =
      eprosima::fastrtps::ResourceLimitedContainerConfig::fixed_size_configuration(0);
  return q;
}

DataReaderQos reader_qos(bool keep_all, int depth, Durability d) {
  DataReaderQos q = DATAREADER_QOS_DEFAULT;
  q.reliability().kind = RELIABLE_RELIABILITY_QOS;
  q.durability().kind =
      d == Durability::transient_local ? TRANSIENT_LOCAL_DURABILITY_QOS : VOLATILE_DURABILITY_QOS;
  q.history().kind = keep_all ? KEEP_ALL_HISTORY_QOS : KEEP_LAST_HISTORY_QOS;
  q.history().depth = depth;
  q.endpoint().history_memory_policy = DYNAMIC_RESERVE_MEMORY_MODE;
  return q;
}

DataReaderQos keyed_reader_qos(Durability d) {
  DataReaderQos q = reader_qos(false, 1, d);
  // One sample per key, and no bound on the keys: Fast DDS's default of 10 instances made a
  // reader silently drop every trajectory (or server status) beyond the tenth key it had seen.
  q.resource_limits().max_instances = 0;
  q.resource_limits().max_samples = 0;
  q.resource_limits().max_samples_per_instance = 1;
  return q;
}

Bus::Bus(int domain, const std::string& profile_xml, const std::string& name,
         const std::string& secure_dir)
    : Bus(domain, Network{profile_xml, {}, {}, {}}, name, secure_dir) {}

Bus::Bus(int domain, const Network& net, const std::string& name, const std::string& secure_dir) {
  check_network(net);
  if (!secure_dir.empty() && !net.discovery_server.empty())
    throw std::invalid_argument(
        "--secure with --discovery-server: Fast DDS 2.9 aborts a secure client of a discovery "
        "server (an assertion in its SecurityManager::encode_rtps_message); with DDS Security "
        "give the other hosts with --peers");
  const std::string& profile_xml = net.profile_xml;
  // Trajectories are megabytes: by default glibc maps every such buffer freshly and returns it to
  // the kernel when freed, so each reply (its message, its serialisation, the trajectory sample)
  // pays a page fault per 4 KiB on first touch — milliseconds per megabyte here. Keeping freed
  // memory in the heap lets the next reply reuse it (RSS stays bounded: the same sizes recur).
  reuse_freed_memory();
  auto* f = DomainParticipantFactory::get_instance();
  DomainParticipantQos q;
  if (profile_xml.empty()) {
    q = participant_qos(net, name);
  } else {
    // The file's default participant profile: Fast DDS 2.9 applies it to the factory's default
    // QoS only when that default is reset after the built-in profiles were loaded (without the
    // reset, get_default_participant_qos() kept the built-in default and --profile was ignored:
    // shared memory and every interface).
    f->load_profiles();
    if (f->load_XML_profiles_file(profile_xml) != ReturnCode_t::RETCODE_OK)
      throw std::runtime_error(profile_xml + ": cannot load the DDS XML profile file");
    f->set_default_participant_qos(PARTICIPANT_QOS_DEFAULT);
    q = f->get_default_participant_qos();
    q.name(name);
  }
  if (!secure_dir.empty()) add_security(q, secure_dir);
  participant_ = f->create_participant(domain, q);
  if (!participant_)
    throw std::runtime_error("cannot create a DDS participant on domain " + std::to_string(domain) +
                             (secure_dir.empty() ? std::string()
                                                 : " with the security files of " + secure_dir +
                                                       " (a certificate or permissions that do "
                                                       "not verify against its ca.pem?)"));
  // Type objects make content filters possible (and are why every flexinv process must use code
  // generated with -typeobject).
  static const bool type_objects = [] {
    registerflexinvTypes();
    return true;
  }();
  (void)type_objects;
  // Complete type objects stay local (content filters use them) and are not sent with the
  // endpoints: a participant receiving one builds a dynamic type in Fast DDS 2.9's
  // TypeObjectFactory singleton, which is not thread-safe — several participants in one process
  // (four clients in four threads) crashed in TypeObjectFactory::build_dynamic_type under
  // AddressSanitizer. Nor is the XTypes TypeInformation (PID 0x75): Fast DDS 2.9 writes it in a
  // form Cyclone DDS 0.10 rejects ("pid 75 (TYPE_INFORMATION) invalid": it then ignores every
  // flexinv endpoint). Matching checks the type names, as DDS 1.4 peers without XTypes do.
  auto reg = [&](eprosima::fastdds::dds::TopicDataType* t) {
    t->auto_fill_type_object(false);
    t->auto_fill_type_information(false);
    TypeSupport(t).register_type(participant_);
  };
  reg(new flexinv_msgs::RequestPubSubType());
  reg(new flexinv_msgs::ReplyPubSubType());
  reg(new flexinv_msgs::ProgressPubSubType());
  reg(new flexinv_msgs::CancelPubSubType());
  reg(new flexinv_msgs::ServerStatusPubSubType());
  reg(new flexinv_msgs::TrajectoryPubSubType());
  reg(new flexinv_msgs::EstimatePubSubType());
  // Data sharing on this host's loopback profile only: with an address (the lab network) the
  // participants are other hosts (or network namespaces of this one, which must not meet through
  // /dev/shm), and with DDS Security a pool is a plain file.
  const bool data_sharing = net.loopback() && secure_dir.empty();
  if (data_sharing) reg(new SharedReplyPubSubType());
  auto topic = [&](const char* n, const char* type) {
    Topic* t = participant_->create_topic(n, type, TOPIC_QOS_DEFAULT);
    if (!t) throw std::runtime_error(std::string("cannot create topic ") + n);
    return t;
  };
  request_ = topic(kRequestTopic, "flexinv_msgs::Request");
  reply_ = topic(kReplyTopic, "flexinv_msgs::Reply");
  progress_ = topic(kProgressTopic, "flexinv_msgs::Progress");
  cancel_ = topic(kCancelTopic, "flexinv_msgs::Cancel");
  status_ = topic(kStatusTopic, "flexinv_msgs::ServerStatus");
  trajectory_ = topic(kTrajectoryTopic, "flexinv_msgs::Trajectory");
  estimate_ = topic(kEstimateTopic, "flexinv_msgs::Estimate");
  if (data_sharing) shared_reply_ = topic(kSharedReplyTopic, kSharedReplyType);
  pub_ = participant_->create_publisher(PUBLISHER_QOS_DEFAULT);
  sub_ = participant_->create_subscriber(SUBSCRIBER_QOS_DEFAULT);
  if (!pub_ || !sub_) throw std::runtime_error("cannot create the DDS publisher/subscriber");
}

Bus::~Bus() {
  if (!participant_) return;
  participant_->delete_contained_entities();
  DomainParticipantFactory::get_instance()->delete_participant(participant_);
}

std::string Bus::guid_prefix() const {
  std::ostringstream os;
  os << participant_->guid().guidPrefix;
  return os.str();
}

DataWriter* Bus::writer(Topic* t, const DataWriterQos& q, DataWriterListener* l) {
  DataWriter* w = pub_->create_datawriter(t, q, l);
  if (!w) throw std::runtime_error("cannot create a writer on " + t->get_name());
  return w;
}

DataReader* Bus::reader(TopicDescription* t, const DataReaderQos& q, DataReaderListener* l) {
  DataReader* r = sub_->create_datareader(t, q, l);
  if (!r) throw std::runtime_error("cannot create a reader on " + t->get_name());
  return r;
}

namespace {

/// The publisher or subscriber of `partition` in `table`, made by `make(qos)` on first use
/// (the caller holds the table's lock).
template <class Entity, class Qos, class Make>
Entity* in_partition(std::map<std::string, Entity*>& table, const std::string& partition, Qos qos,
                     Make make) {
  Entity*& slot = table[partition];
  if (!slot) {
    qos.partition().push_back(partition.c_str());
    slot = make(qos);
    if (!slot) {
      table.erase(partition);
      throw std::runtime_error("cannot create a publisher/subscriber in partition " + partition);
    }
  }
  return slot;
}

}  // namespace

DataWriter* Bus::writer_in(const std::string& partition, Topic* t, const DataWriterQos& q,
                           DataWriterListener* l) {
  // (under the lock throughout: delete_writer_in may delete a publisher left without writers)
  std::lock_guard<std::mutex> lk(partitions_mu_);
  Publisher* p =
      in_partition(partition_pubs_, partition, PUBLISHER_QOS_DEFAULT,
                   [&](const PublisherQos& pq) { return participant_->create_publisher(pq); });
  DataWriter* w = p->create_datawriter(t, q, l);
  if (!w) {
    if (!p->has_datawriters()) {
      participant_->delete_publisher(p);
      partition_pubs_.erase(partition);
    }
    throw std::runtime_error("cannot create a writer on " + t->get_name() + " in " + partition);
  }
  return w;
}

DataReader* Bus::reader_in(const std::string& partition, TopicDescription* t,
                           const DataReaderQos& q, DataReaderListener* l) {
  std::lock_guard<std::mutex> lk(partitions_mu_);
  Subscriber* s =
      in_partition(partition_subs_, partition, SUBSCRIBER_QOS_DEFAULT,
                   [&](const SubscriberQos& sq) { return participant_->create_subscriber(sq); });
  DataReader* r = s->create_datareader(t, q, l);
  if (!r)
    throw std::runtime_error("cannot create a reader on " + t->get_name() + " in " + partition);
  return r;
}

void Bus::delete_writer_in(DataWriter* w) {
  if (!w) return;
  std::lock_guard<std::mutex> lk(partitions_mu_);
  Publisher* p = const_cast<Publisher*>(w->get_publisher());
  p->delete_datawriter(w);
  if (p->has_datawriters()) return;
  for (auto it = partition_pubs_.begin(); it != partition_pubs_.end(); ++it)
    if (it->second == p) {
      participant_->delete_publisher(p);
      partition_pubs_.erase(it);
      break;
    }
}

std::string client_partition(const std::string& client_id) {
  if (client_id.empty() || client_id.size() > 200 ||
      client_id.find_first_of("*?[]\\") != std::string::npos)
    return "";
  return "flexinv.client." + client_id;
}

std::string host_process_id() {
  char host[256] = "host";
  gethostname(host, sizeof host - 1);
  return std::string(host) + "-" + std::to_string(getpid());
}

std::string guid_prefix_of(const InstanceHandle_t& h) {
  eprosima::fastrtps::rtps::GUID_t g;
  eprosima::fastrtps::rtps::iHandle2GUID(g, h);
  std::ostringstream os;
  os << g.guidPrefix;
  return os.str();
}

void track_match(std::multiset<std::string>& matched, const InstanceHandle_t& remote,
                 int32_t count_change) {
  const std::string p = guid_prefix_of(remote);
  if (count_change > 0) {
    matched.insert(p);
  } else if (count_change < 0) {
    auto it = matched.find(p);
    if (it != matched.end()) matched.erase(it);
  }
}

}  // namespace flexinv::service

// The trajectory store: one SQLite file (WAL journal, synchronous=FULL) holding every computed
// trajectory with its request, model text and hash, method, summary and data. Each trajectory is
// written in one transaction, so a killed process leaves either the whole row or none; the
// request hash is UNIQUE, so a trajectory is stored once however often it is computed.
//
// Schema (docs/service.md):
//   trajectories(id TEXT PRIMARY KEY, request_hash TEXT UNIQUE, created_utc TEXT, method TEXT,
//                model_name TEXT, model_hash TEXT, model_yaml TEXT, request_text TEXT,
//                summary_json TEXT, columns_json TEXT, units_json TEXT, rows INTEGER,
//                cols INTEGER, data BLOB)       -- data: rows × cols little-endian doubles,
//                row-major
#pragma once

#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "service/codec.hpp"

struct sqlite3;

namespace flexinv::service {

struct StoredTrajectory {
  std::string id;
  std::string request_hash;
  std::string created_utc;
  std::string method;
  std::string model_name;
  std::string model_hash;
  std::string model_yaml;
  std::string request_text;  ///< canonical request text
  std::string summary_json;
  Table2D table;
};

/// The row for a computed request: id ("" = first 16 hex digits of the hash), hashes, canonical
/// request text, summary as JSON, and the table.
StoredTrajectory make_stored(const RequestParts& parts, const std::string& hash,
                             const std::string& id, const std::string& model_name,
                             const Summary& summary, Table2D table);

struct StoredInfo {  ///< a row without its data
  std::string id, request_hash, created_utc, method, model_name;
  long rows = 0, cols = 0;
};

class TrajectoryStore {
 public:
  enum class Open {
    or_create,            ///< a server's or a batch's store: created if missing
    existing_for_reading  ///< `export`: nothing written; a file that is no store is refused
  };
  /// Opens (or creates) the file; throws InputError naming it when it is not a usable store.
  explicit TrajectoryStore(const std::string& path, Open mode = Open::or_create);
  ~TrajectoryStore();
  TrajectoryStore(const TrajectoryStore&) = delete;
  TrajectoryStore& operator=(const TrajectoryStore&) = delete;

  const std::string& path() const { return path_; }
  std::optional<StoredTrajectory> find_by_hash(const std::string& hash);
  std::optional<StoredTrajectory> find_by_id(const std::string& id);
  bool contains_hash(const std::string& hash);
  /// Inserts in one transaction; false if a trajectory with that request hash is already there.
  bool insert(const StoredTrajectory& t);
  std::vector<StoredInfo> list();
  long count();
  /// PRAGMA integrity_check == "ok" and every row's blob has rows × cols doubles.
  bool verify(std::string* problem = nullptr);

 private:
  std::optional<StoredTrajectory> find(const char* column, const std::string& key);
  std::string path_;
  sqlite3* db_ = nullptr;
  std::mutex mu_;
};

}  // namespace flexinv::service

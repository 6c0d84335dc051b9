#include "service/store.hpp"

#include <sqlite3.h>

#include <chrono>
#include <cstring>
#include <ctime>
#include <nlohmann/json.hpp>

#include "problems/errors.hpp"
#include "solvers/inversion/summary_json.hpp"

namespace flexinv::service {

namespace {

struct Stmt {
  sqlite3_stmt* s = nullptr;
  Stmt(sqlite3* db, const char* sql) {
    if (sqlite3_prepare_v2(db, sql, -1, &s, nullptr) != SQLITE_OK)
      throw std::runtime_error(std::string("sqlite: ") + sqlite3_errmsg(db));
  }
  ~Stmt() { sqlite3_finalize(s); }
  void text(int i, const std::string& v) {
    sqlite3_bind_text(s, i, v.data(), static_cast<int>(v.size()), SQLITE_TRANSIENT);
  }
  std::string col_text(int i) {
    const unsigned char* p = sqlite3_column_text(s, i);
    return p ? std::string(reinterpret_cast<const char*>(p), sqlite3_column_bytes(s, i)) : "";
  }
};

void exec(sqlite3* db, const char* sql) {
  char* err = nullptr;
  if (sqlite3_exec(db, sql, nullptr, nullptr, &err) != SQLITE_OK) {
    std::string m = err ? err : "unknown";
    sqlite3_free(err);
    throw std::runtime_error("sqlite: " + m + " in: " + sql);
  }
}

std::string now_utc() {
  std::time_t t = std::chrono::system_clock::to_time_t(std::chrono::system_clock::now());
  char buf[32];
  std::tm tm{};
  gmtime_r(&t, &tm);
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

}  // namespace

StoredTrajectory make_stored(const RequestParts& parts, const std::string& hash,
                             const std::string& id, const std::string& model_name,
                             const Summary& summary, Table2D table) {
  StoredTrajectory st;
  st.id = id.empty() ? hash.substr(0, 16) : id;
  st.request_hash = hash;
  st.method = parts.method;
  st.model_name = model_name;
  st.model_hash = sha256_hex(parts.model_yaml);
  st.model_yaml = parts.model_yaml;
  st.request_text = canonical_text(parts);
  st.summary_json = summary_to_json(summary).dump();
  st.table = std::move(table);
  return st;
}

TrajectoryStore::TrajectoryStore(const std::string& path, Open mode) : path_(path) {
  const int flags = mode == Open::existing_for_reading ? SQLITE_OPEN_READONLY
                                                       : SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE;
  if (sqlite3_open_v2(path.c_str(), &db_, flags | SQLITE_OPEN_FULLMUTEX, nullptr) != SQLITE_OK) {
    std::string m = db_ ? sqlite3_errmsg(db_) : "out of memory";
    sqlite3_close(db_);
    db_ = nullptr;
    throw InputError(path + ": cannot open the trajectory store (" + m + ")");
  }
  sqlite3_busy_timeout(db_, 10000);          // several processes may share one store
  if (mode == Open::existing_for_reading) {  // (nothing written, a file of no store refused)
    bool ok = false;
    try {
      Stmt st(db_, "SELECT count(*) FROM sqlite_master WHERE type='table' AND name='trajectories'");
      ok = sqlite3_step(st.s) == SQLITE_ROW && sqlite3_column_int(st.s, 0) == 1;
    } catch (const std::exception&) {
    }
    if (!ok) {
      sqlite3_close(db_);
      db_ = nullptr;
      throw InputError(path + ": not a flexinv trajectory store (no table of trajectories)");
    }
    return;
  }
  try {
    exec(db_, "PRAGMA journal_mode=WAL");
    exec(db_, "PRAGMA synchronous=FULL");
    exec(db_,
         "CREATE TABLE IF NOT EXISTS trajectories("
         " id TEXT PRIMARY KEY, request_hash TEXT UNIQUE NOT NULL, created_utc TEXT NOT NULL,"
         " method TEXT NOT NULL, model_name TEXT, model_hash TEXT, model_yaml TEXT,"
         " request_text TEXT, summary_json TEXT, columns_json TEXT NOT NULL,"
         " units_json TEXT NOT NULL, rows INTEGER NOT NULL, cols INTEGER NOT NULL,"
         " data BLOB NOT NULL)");
  } catch (const std::exception& e) {
    sqlite3_close(db_);
    db_ = nullptr;
    throw InputError(path + ": not a usable trajectory store (" + e.what() + ")");
  }
}

TrajectoryStore::~TrajectoryStore() {
  if (db_) sqlite3_close(db_);
}

bool TrajectoryStore::insert(const StoredTrajectory& t) {
  std::lock_guard<std::mutex> lk(mu_);
  exec(db_, "BEGIN IMMEDIATE");
  try {
    Stmt st(db_,
            "INSERT OR IGNORE INTO trajectories(id, request_hash, created_utc, method, model_name,"
            " model_hash, model_yaml, request_text, summary_json, columns_json, units_json, rows,"
            " cols, data) VALUES(?,?,?,?,?,?,?,?,?,?,?,?,?,?)");
    st.text(1, t.id);
    st.text(2, t.request_hash);
    st.text(3, t.created_utc.empty() ? now_utc() : t.created_utc);
    st.text(4, t.method);
    st.text(5, t.model_name);
    st.text(6, t.model_hash);
    st.text(7, t.model_yaml);
    st.text(8, t.request_text);
    st.text(9, t.summary_json);
    st.text(10, nlohmann::json(t.table.columns).dump());
    st.text(11, nlohmann::json(t.table.units).dump());
    const Eigen::Index rows = t.table.data.rows(), cols = t.table.data.cols();
    sqlite3_bind_int64(st.s, 12, rows);
    sqlite3_bind_int64(st.s, 13, cols);
    Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> rm = t.table.data;
    sqlite3_bind_blob64(st.s, 14, rm.data(),
                        static_cast<sqlite3_uint64>(rm.size()) * sizeof(double), SQLITE_TRANSIENT);
    if (sqlite3_step(st.s) != SQLITE_DONE)
      throw std::runtime_error(std::string("sqlite insert: ") + sqlite3_errmsg(db_));
    const bool inserted = sqlite3_changes(db_) > 0;
    exec(db_, "COMMIT");
    return inserted;
  } catch (...) {
    sqlite3_exec(db_, "ROLLBACK", nullptr, nullptr, nullptr);
    throw;
  }
}

std::optional<StoredTrajectory> TrajectoryStore::find(const char* column, const std::string& key) {
  std::lock_guard<std::mutex> lk(mu_);
  std::string sql =
      std::string(
          "SELECT id, request_hash, created_utc, method, model_name, model_hash, model_yaml,"
          " request_text, summary_json, columns_json, units_json, rows, cols, data FROM "
          "trajectories WHERE ") +
      column + " = ?";
  Stmt st(db_, sql.c_str());
  st.text(1, key);
  if (sqlite3_step(st.s) != SQLITE_ROW) return std::nullopt;
  StoredTrajectory t;
  t.id = st.col_text(0);
  t.request_hash = st.col_text(1);
  t.created_utc = st.col_text(2);
  t.method = st.col_text(3);
  t.model_name = st.col_text(4);
  t.model_hash = st.col_text(5);
  t.model_yaml = st.col_text(6);
  t.request_text = st.col_text(7);
  t.summary_json = st.col_text(8);
  t.table.columns = nlohmann::json::parse(st.col_text(9)).get<std::vector<std::string>>();
  t.table.units = nlohmann::json::parse(st.col_text(10)).get<std::vector<std::string>>();
  const auto rows = sqlite3_column_int64(st.s, 11), cols = sqlite3_column_int64(st.s, 12);
  const auto bytes = sqlite3_column_bytes(st.s, 13);
  if (bytes != rows * cols * static_cast<long>(sizeof(double)))
    throw std::runtime_error(path_ + ": trajectory " + t.id + " has a damaged data blob");
  Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> rm(rows, cols);
  if (bytes) std::memcpy(rm.data(), sqlite3_column_blob(st.s, 13), static_cast<size_t>(bytes));
  t.table.data = rm;
  return t;
}

std::optional<StoredTrajectory> TrajectoryStore::find_by_hash(const std::string& h) {
  return find("request_hash", h);
}
std::optional<StoredTrajectory> TrajectoryStore::find_by_id(const std::string& id) {
  return find("id", id);
}

bool TrajectoryStore::contains_hash(const std::string& h) {
  std::lock_guard<std::mutex> lk(mu_);
  Stmt st(db_, "SELECT 1 FROM trajectories WHERE request_hash = ?");
  st.text(1, h);
  return sqlite3_step(st.s) == SQLITE_ROW;
}

std::vector<StoredInfo> TrajectoryStore::list() {
  std::lock_guard<std::mutex> lk(mu_);
  Stmt st(db_,
          "SELECT id, request_hash, created_utc, method, model_name, rows, cols FROM trajectories "
          "ORDER BY created_utc, id");
  std::vector<StoredInfo> out;
  while (sqlite3_step(st.s) == SQLITE_ROW)
    out.push_back({st.col_text(0), st.col_text(1), st.col_text(2), st.col_text(3), st.col_text(4),
                   static_cast<long>(sqlite3_column_int64(st.s, 5)),
                   static_cast<long>(sqlite3_column_int64(st.s, 6))});
  return out;
}

long TrajectoryStore::count() {
  std::lock_guard<std::mutex> lk(mu_);
  Stmt st(db_, "SELECT COUNT(*) FROM trajectories");
  sqlite3_step(st.s);
  return static_cast<long>(sqlite3_column_int64(st.s, 0));
}

bool TrajectoryStore::verify(std::string* problem) {
  std::lock_guard<std::mutex> lk(mu_);
  {
    Stmt st(db_, "PRAGMA integrity_check");
    if (sqlite3_step(st.s) != SQLITE_ROW || st.col_text(0) != "ok") {
      if (problem) *problem = "integrity_check: " + st.col_text(0);
      return false;
    }
  }
  Stmt st(db_, "SELECT id FROM trajectories WHERE length(data) != rows * cols * 8 OR rows < 1");
  if (sqlite3_step(st.s) == SQLITE_ROW) {
    if (problem) *problem = "row " + st.col_text(0) + " has a partial data blob";
    return false;
  }
  return true;
}

}  // namespace flexinv::service

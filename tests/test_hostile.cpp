// Issue #17: what a hostile or careless user sends, with real processes. Every oversized input is
// refused with its named limit in bounded memory (the child's peak RSS is measured); the service
// survives the request that used to crash it, a crash inside a solve, files it must not read and
// stale files; the controller plays only what is sane.
#include <gtest/gtest.h>
#include <signal.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <random>
#include <regex>
#include <sstream>
#include <thread>

#include "problems/errors.hpp"
#include "problems/limits.hpp"
#include "problems/model_io.hpp"
#include "problems/request.hpp"
#include "problems/signal.hpp"
#include "process.hpp"
#include "service/bus.hpp"
#include "service/client.hpp"
#include "service/codec.hpp"
#include "service/worker.hpp"
#include "service_support.hpp"
#include "solvers/inversion/invert.hpp"
#include "solvers/inversion/result.hpp"
#include "solvers/inversion/summary_json.hpp"

using namespace flexinv;
using namespace flexinv::service;
using namespace flexinv::test;

namespace {

// Every refusal below must come in this much memory (the executable and its libraries alone
// take about 40 MiB).
constexpr double kBoundMb = 300;

std::string write(const std::string& path, const std::string& text) {
  std::ofstream(path) << text;
  return path;
}

const std::string kRigid =  // the temsrad rigid request with an absolute model path
    "method: rigid\noutput: theta_tip\n";

std::string rigid_request(const std::string& dir, const std::string& name, const std::string& path,
                          const std::string& extra) {
  return write(dir + "/" + name + ".yaml", "model: " + ex("models/temsrad_arm.yaml") + "\n" +
                                               kRigid + "path: " + path + "\n" + extra);
}

struct Case {
  std::string name;
  std::vector<std::string> args;
  std::vector<std::string> expect;  // every one of these in the output
};

void expect_refused(const Case& c, const std::string& dir) {
  Process p = run(c.args, dir + "/" + c.name + ".log");
  const int code = p.wait(60);
  EXPECT_EQ(code, 2) << c.name << ": " << p.output();
  for (const std::string& e : c.expect)
    EXPECT_NE(p.output().find(e), std::string::npos) << c.name << ": expected '" << e << "' in\n"
                                                     << p.output();
  EXPECT_LT(p.peak_rss_mb(), kBoundMb) << c.name;
  ::testing::Test::RecordProperty(c.name + "_peak_rss_mb", std::to_string(p.peak_rss_mb()));
}

std::string model_with(const std::string& dir, const std::string& name, const std::string& from,
                       const std::string& to) {
  std::string text = slurp(ex("models/temsrad_arm.yaml"));
  const auto at = text.find(from);
  EXPECT_NE(at, std::string::npos) << from;
  text.replace(at, from.size(), to);
  return write(dir + "/" + name + ".yaml", text);
}

}  // namespace

TEST(Hostile, EveryOversizedInputIsRefusedWithItsLimitInBoundedMemory) {
  const std::string dir = std::filesystem::path(tmp("hostile_sizes", "x")).parent_path();
  const std::string rr = "{type: rest_to_rest, start: [0], end: [0.5], duration: ";
  const std::string sample_limit = "at most 2e+07 are allowed";
  std::vector<Case> cases = {
      {"duration_1e16",
       {"solve", rigid_request(dir, "d16", rr + "1e16}", "")},
       {"sample_rate = 1000 Hz: gives 1e+19 samples", sample_limit,
        "lower sample_rate, the path's duration or pre/post_actuation"}},
      {"duration_1e308",
       {"solve", rigid_request(dir, "d308", rr + "1e308}", "")},
       {"samples that is not finite (inf)"}},
      {"sample_rate_1e300",
       {"solve", rigid_request(dir, "r300", rr + "1}", "sample_rate: 1e300\n")},
       {"gives 1e+300 samples", sample_limit}},
      {"pre_actuation_1e300",
       {"solve", rigid_request(dir, "p300", rr + "1}", "pre_actuation: 1e300\n")},
       {"the grid from t = -1e+300", sample_limit}},
      {"sample_rate_1e7",
       {"solve", rigid_request(dir, "r7", rr + "1}", "sample_rate: 1e7\n")},
       {"method rigid on 1e+07 samples needs about", "above the memory budget of 4 GiB",
        "--memory-budget"}},
      {"elements_20000",
       {"modes", model_with(dir, "e20000", "modes: 3", "modes: 3\nelements: 20000")},
       {"elements = 20000: at most 500 beam elements are supported"}},
      {"elements_1e6",
       {"modes", model_with(dir, "e1e6", "modes: 3", "modes: 3\nelements: 1e6")},
       {"elements = 1e6: at most 500 beam elements"}},
      {"model_dev_zero",
       {"solve",
        write(dir + "/devzero.yaml", "model: /dev/zero\n" + kRigid + "path: " + rr + "1}\n")},
       {"/dev/zero", "not a regular file"}},
      {"samples_dev_zero",
       {"solve", rigid_request(dir, "sdz", "{type: samples, file: /dev/zero}", "")},
       {"path.file = /dev/zero", "not a regular file"}},
      {"simulate_rate_1e9",
       {"simulate", ex("models/temsrad_arm.yaml"), "--input",
        write(dir + "/u.csv", "t,tau\n0,0\n1,0\n2,0\n"), "-o", dir + "/sim.csv", "--rate", "1e9"},
       {"--rate 1e+09 Hz over the 2 s", "output samples", "lower --rate"}},
  };
  // a 200 MB model file (sparse: no disk is used)
  {
    const std::string big = dir + "/big_model.yaml";
    std::ofstream(big) << "name: x\n";
    std::filesystem::resize_file(big, 200u << 20);
    cases.push_back({"model_200MB",
                     {"modes", big},
                     {"big_model.yaml: is 200 MiB, above the limit of 16 MiB for a YAML file"}});
  }
  // a batch grid of 7 keys x 10 values (1e7 jobs from a few hundred bytes)
  {
    std::string jobs = "request: " + rigid_request(dir, "base", rr + "1}", "") + "\ngrid:\n";
    for (const char* k : {"path.end", "path.duration", "sample_rate", "pre_actuation",
                          "post_actuation", "path.order", "path.start"}) {
      jobs += std::string("  ") + k + ": [";
      for (int i = 0; i < 10; ++i) jobs += (i ? ", " : "") + std::to_string(1 + i);
      jobs += "]\n";
    }
    cases.push_back({"batch_1e7_jobs",
                     {"batch", write(dir + "/jobs.yaml", jobs), "--store", dir + "/b.db"},
                     {"grid: the product of the grid's value counts: gives 1e+07 jobs",
                      "at most 10000 are allowed", "split the batch"}});
  }
  for (const Case& c : cases) expect_refused(c, dir);
  // the budget is configurable per command: a tiny one refuses a normal request
  Process small = run({"--memory-budget", "0.001", "solve", ex("requests/temsrad_rigid.yaml")},
                      dir + "/small_budget.log");
  EXPECT_EQ(small.wait(60), 2);
  EXPECT_NE(small.output().find("above the memory budget of 1.02 MiB"), std::string::npos)
      << small.output();
}

// The check that keeps a non-finite number out of every result (invert): the first NaN or
// infinity by column name and time, and nothing for finite numbers too large to be summed.
TEST(Hostile, FirstNonFiniteNamesTheColumnAndTimeAndPassesHugeFiniteValues) {
  const auto model = load_model_file(ex("models/temsrad_arm.yaml"));
  Trajectory tr = Trajectory::for_model(*model, 50);
  tr.t = Vec::LinSpaced(50, 0.0, 0.049);
  tr.q.setConstant(1e308);  // finite, but their sum is not
  tr.v.setConstant(-1e308);
  tr.u.setZero();  // (for_model leaves the numbers as the heap had them)
  tr.y.setZero();
  EXPECT_EQ(first_non_finite(tr), "");
  const std::vector<std::string> names = tr.columns();
  tr.v(30, 0) = std::nan("");
  tr.y(40, tr.y.cols() - 1) = INFINITY;
  const std::string v_at_30 = first_non_finite(tr);
  EXPECT_NE(v_at_30.find(tr.coordinate_names[0] + "_dot = nan at t = 0.03 s (sample 30)"),
            std::string::npos)
      << v_at_30;
  tr.v(30, 0) = 0;
  const std::string y_at_40 = first_non_finite(tr);
  EXPECT_NE(y_at_40.find(names.back() + " = inf"), std::string::npos) << y_at_40;
  EXPECT_NE(y_at_40.find("(sample 40)"), std::string::npos) << y_at_40;
}

TEST(Hostile, DiagnoseBlocksAndDegenerateGridsAndNonFiniteResultsAreErrors) {
  const std::string dir = std::filesystem::path(tmp("hostile_degenerate", "x")).parent_path();
  const std::string rr = "{type: rest_to_rest, start: [0], end: [0.5], duration: ";
  // a recording for validate/diagnose: the model's own response
  std::string csv = "t,tau,theta_hub\n";
  for (int k = 0; k < 2000; ++k)
    csv += std::to_string(k * 1e-3) + "," + std::to_string(0.01 * std::sin(k * 1e-2)) + "," +
           std::to_string(1e-3 * std::sin(k * 1.3e-2)) + "\n";
  const std::string data = write(dir + "/rec.csv", csv);
  std::string huge = csv;
  const size_t row2 = huge.find('\n', huge.find('\n') + 1) + 1;  // the second data row
  huge.replace(row2, huge.find('\n', row2) - row2, "0.001000,1e308,0.000000");
  const std::vector<Case> cases = {
      {"sample_rate_1e-9",
       {"solve", rigid_request(dir, "r9", rr + "1}", "sample_rate: 1e-9\n")},
       {"the path (1 s) gets 1 sample(s); at least 5 are needed"}},
      {"duration_1e-300",
       {"solve", rigid_request(dir, "d300", rr + "1e-300}", "")},
       {"at least 5 are needed for a trajectory (raise sample_rate or the duration)"}},
      {"L_1e200",
       {"modes", model_with(dir, "L200", "L: 0.387", "L: 1e200")},
       {"mode 1 has frequency", "non-finite values"}},
      {"diagnose_block_1e-9",
       {"diagnose", "-q", "--model", ex("models/temsrad_arm.yaml"), "--data", data, "--block",
        "1e-9"},
       {"--block 1e-09 s on a record of 1.999 s with 5 folds: gives 1.999e+09 blocks",
        "at most 249.875", "choose a --block between 0.008 s (8 samples) and 0.1999 s"}},
      {"measurement_1e308",
       {"validate", "--model", ex("models/temsrad_arm.yaml"), "--data",
        write(dir + "/huge.csv", huge)},
       {"huge.csv: row 3: a value of 1e+308", "a measurement can have"}},
  };
  for (const Case& c : cases) expect_refused(c, dir);
}

// The worker process (service/worker.hpp) against the solve in this thread: the same result bit
// for bit, and an address space limited to the budget.
namespace {

flexinv_msgs::Request message_of(const std::string& yaml) {
  RequestParts parts = request_parts(Field::load_string(yaml, "<test>"));
  flexinv_msgs::Request m;
  to_msg(parts, m);
  return m;
}

std::string temsrad_yaml(const std::string& path, const std::string& extra = "") {
  return "model: " + ex("models/temsrad_arm.yaml") + "\n" + kRigid + "path: " + path +
         "\nsample_rate: 100\noptions: {replay: false}\n" + extra;
}

// The fields of /proc/PID/stat after the command name, from field 3 (the state) on (proc(5)).
std::vector<std::string> stat_fields(pid_t pid) {
  std::ifstream in("/proc/" + std::to_string(pid) + "/stat");
  std::string all((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const auto close = all.rfind(')');
  std::vector<std::string> out;
  if (close == std::string::npos) return out;
  std::istringstream fields(all.substr(close + 1));
  for (std::string f; fields >> f;) out.push_back(f);
  return out;
}

// A process's scheduler state: 'R' running, 'S' sleeping (an idle worker waits in read), …
char state_of(pid_t pid) {
  const std::vector<std::string> f = stat_fields(pid);
  return f.empty() ? '?' : f[0][0];
}

// A process's CPU time (user + system: fields 14 and 15) in clock ticks.
long cpu_ticks(pid_t pid) {
  const std::vector<std::string> f = stat_fields(pid);
  return f.size() < 13 ? 0 : std::stol(f[11]) + std::stol(f[12]);
}

// The worker processes of a server: its children.
std::vector<pid_t> children_of(pid_t pid) {
  std::vector<pid_t> out;
  for (const auto& task :
       std::filesystem::directory_iterator("/proc/" + std::to_string(pid) + "/task")) {
    std::ifstream in(task.path() / "children");
    pid_t c;
    while (in >> c) out.push_back(c);
  }
  return out;
}

}  // namespace

// The worker processes of `serve --isolation process`: a pool of `flexinv __worker` processes,
// reused from one request to the next, each solve bounded by the memory budget (beyond the
// worker's size at the solve's start), the same results as a solve in the thread, and a worker
// that dies replaced for the next request.
TEST(Worker, SolvesAsTheThreadDoesReusesItsProcessAndFailsBeyondItsMemoryBudgetNamingIt) {
  const std::string kRigidTemsrad =
      "model: " + ex("models/temsrad_arm.yaml") +
      "\nmethod: rigid\noutput: theta_tip\npath: {type: rest_to_rest, start: [0], end: [0.5], "
      "duration: 10}\noptions: {replay: false}\n";
  // 200 001 samples: 27 MB a copy of the trajectory, far beyond a budget of 4 MiB
  const RequestParts big =
      request_parts(Field::load_string(kRigidTemsrad + "sample_rate: 20000\n", "<big>"));
  WorkerPool pool(1, kBin);
  WorkerControl c;
  c.deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
  c.memory_bytes = 4.0 * 1024 * 1024;
  const WorkerOutcome tight = pool.solve(0, big, "<big>", c);
  EXPECT_EQ(tight.status, "failed") << tight.message;
  EXPECT_NE(tight.message.find("the solve needed more memory than its budget of 4 MiB"),
            std::string::npos)
      << tight.message;
  // the same worker then solves as the thread does, again and again
  const RequestParts parts = request_parts(Field::load_file(ex("requests/temsrad_rigid.yaml")));
  const Request req = load_request_parts(parts, "<temsrad>");
  c.memory_bytes = 1024.0 * 1024 * 1024;
  const WorkerOutcome here = solve_in_thread(req, c);
  ASSERT_EQ(here.status, "solved") << here.message;
  Summary in_worker_last;
  for (int i = 0; i < 5; ++i) {
    const WorkerOutcome in_worker = pool.solve(0, parts, "<temsrad>", c);
    in_worker_last = in_worker.summary;
    ASSERT_EQ(in_worker.status, "solved") << in_worker.message;
    EXPECT_EQ(in_worker.table.columns, here.table.columns);
    EXPECT_EQ(in_worker.table.data, here.table.data);
    EXPECT_EQ(in_worker.summary.path_error_max, here.summary.path_error_max);
  }
  EXPECT_EQ(pool.started(), 1) << "one worker process for all six requests";
  // the table straight into a reply's matrix (WorkerControl::table_to), in the thread and from
  // the worker, as to_msg writes the table
  flexinv_msgs::Matrix expected, from_thread, from_worker;
  to_msg(here.table, "trajectory", expected);
  WorkerControl into = c;
  into.table_to = &from_thread;
  from_thread.name("trajectory");
  EXPECT_TRUE(solve_in_thread(req, into).table.columns.empty());
  into.table_to = &from_worker;
  from_worker.name("trajectory");
  EXPECT_TRUE(pool.solve(0, parts, "<temsrad>", into).table.columns.empty());
  for (const flexinv_msgs::Matrix* got : {&from_thread, &from_worker}) {
    EXPECT_EQ(got->data(), expected.data());
    EXPECT_EQ(got->columns(), expected.columns());
    EXPECT_EQ(got->units(), expected.units());
    EXPECT_EQ(got->rows(), expected.rows());
    EXPECT_EQ(got->cols(), expected.cols());
  }
  // told of a request that comes (twice), or of one that never comes: the worker goes on
  pool.wake(0);
  pool.wake(0);
  EXPECT_EQ(pool.solve(0, parts, "<temsrad>", c).table.data, here.table.data);
  pool.wake(0);
  std::this_thread::sleep_for(2 * kAwakeAfterWake + std::chrono::milliseconds(5));
  EXPECT_EQ(pool.solve(0, parts, "<temsrad>", c).table.data, here.table.data);
  EXPECT_EQ(pool.started(), 1);
  // every field of a request reaches the worker (pre/post-actuation shape the grid here)
  const RequestParts bvp = request_parts(Field::load_file(ex("requests/temsrad_tip_bvp.yaml")));
  ASSERT_GT(bvp.pre_actuation, 0);
  const WorkerOutcome bvp_here = solve_in_thread(load_request_parts(bvp, "<bvp>"), c);
  const WorkerOutcome bvp_worker = pool.solve(0, bvp, "<bvp>", c);
  ASSERT_EQ(bvp_worker.status, "solved") << bvp_worker.message;
  EXPECT_EQ(bvp_worker.table.data, bvp_here.table.data);
  EXPECT_EQ(bvp_worker.summary.t_start, bvp_here.summary.t_start);
  // every field of the summary comes through as it was (its timings aside), the method's extra
  // numbers (bvp: nodes, iterations, eigenvalues, ...) and exact doubles included
  auto timeless = [](Summary s) {
    s.solve_time_s = s.replay_time_s = 0;
    return summary_to_json(s).dump();
  };
  EXPECT_FALSE(bvp_here.summary.extra.empty());
  EXPECT_EQ(timeless(bvp_worker.summary), timeless(bvp_here.summary));
  EXPECT_EQ(bvp_worker.summary.extra, bvp_here.summary.extra);
  EXPECT_EQ(bvp_worker.summary.rms_inputs, bvp_here.summary.rms_inputs);
  EXPECT_EQ(bvp_worker.summary.replay_error_max, bvp_here.summary.replay_error_max);
  EXPECT_EQ(timeless(in_worker_last), timeless(here.summary));
  EXPECT_EQ(pool.started(), 1);
  // results through the slot's memfd (from kResultByMemfdBytes on; rows in blocks of 64, the
  // last one partial), as the thread writes them: a megabyte, one whose pages the server gives
  // back after reading it (above kKeptResultBytes), and a megabyte again in the same worker
  auto rigid_at = [&](const char* rate) {
    return request_parts(Field::load_string(kRigidTemsrad + "sample_rate: " + rate + "\n", "<mb>"));
  };
  for (const char* rate : {"735.1", "15000", "735.1"}) {
    const RequestParts mb = rigid_at(rate);
    const WorkerOutcome thread = solve_in_thread(load_request_parts(mb, "<mb>"), c);
    const WorkerOutcome worker = pool.solve(0, mb, "<mb>", c);
    ASSERT_EQ(worker.status, "solved") << worker.message;
    EXPECT_GE(worker.table.data.size() * sizeof(double), kResultByMemfdBytes);
    EXPECT_EQ(worker.table.data, thread.table.data) << rate;
    EXPECT_EQ(worker.table.columns, thread.table.columns);
    if (std::string(rate) == "15000")  // (the one the server gives back the pages of)
      EXPECT_GT(worker.table.data.size() * sizeof(double), kKeptResultBytes);
  }
  EXPECT_EQ(pool.started(), 1);
  // the big request with room: solved, and the worker (now large) is replaced after answering
  c.memory_bytes = 0;
  const WorkerOutcome roomy = pool.solve(0, big, "<big>", c);
  EXPECT_EQ(roomy.status, "solved") << roomy.message;
  EXPECT_EQ(pool.solve(0, parts, "<temsrad>", c).table.data, here.table.data);
  // a worker killed while idle: the next request starts a fresh one and is solved
  std::vector<pid_t> kids = children_of(getpid());
  ASSERT_EQ(kids.size(), 1u);
  ::kill(kids[0], SIGKILL);
  std::this_thread::sleep_for(std::chrono::milliseconds(100));
  EXPECT_EQ(pool.solve(0, parts, "<temsrad>", c).status, "solved");
  // a cancelled solve ends its worker: "cancelled", and the next one is solved
  std::atomic<bool> cancel{true};
  WorkerControl cc = c;
  cc.cancel = &cancel;
  EXPECT_EQ(pool.solve(0, big, "<big>", cc).status, "cancelled");
  EXPECT_EQ(pool.solve(0, parts, "<temsrad>", c).status, "solved");
  std::printf("worker processes started: %ld\n", pool.started());
  EXPECT_EQ(pool.started(), 3);  // the first, after the kill, after the cancel
  // a worker above its recycle size after a solve answers, then exits: the next is a new one
  WorkerControl small = c;
  small.recycle_bytes = 1.0;  // (every worker is above a byte)
  const std::vector<pid_t> before = children_of(getpid());
  EXPECT_EQ(pool.solve(0, parts, "<temsrad>", small).table.data, here.table.data);
  EXPECT_EQ(pool.started(), 3);  // answered by the same worker, which then left
  for (int i = 0; i < 200 && !children_of(getpid()).empty(); ++i)
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  EXPECT_TRUE(children_of(getpid()).empty()) << "the recycled worker was reaped";
  EXPECT_EQ(pool.solve(0, parts, "<temsrad>", c).status, "solved");
  EXPECT_EQ(pool.started(), 4);
  EXPECT_NE(children_of(getpid()), before);
  // the worker parses and checks under the server's limits (--memory-budget), not its own
  const ResourceLimits was = resource_limits();
  ResourceLimits tiny = was;
  tiny.memory_bytes = 1024.0 * 1024;
  set_resource_limits(tiny);
  const WorkerOutcome refused = pool.solve(0, big, "<big>", c);
  set_resource_limits(was);
  EXPECT_EQ(refused.status, "invalid") << refused.message;
  EXPECT_NE(refused.message.find("above the memory budget of 1 MiB"), std::string::npos)
      << refused.message;
  EXPECT_EQ(pool.solve(0, big, "<big>", c).status, "solved");  // and under the default again
  // a megabyte left in the memfd for the caller (rows_in_place) stays readable though its
  // worker exits right after answering (recycled): rows_keep keeps the mapping
  const RequestParts mb = rigid_at("735.1");
  const WorkerOutcome table = solve_in_thread(load_request_parts(mb, "<mb>"), c);
  WorkerControl keep = c;
  keep.recycle_bytes = 1.0;
  keep.rows_in_place = true;
  flexinv_msgs::Matrix matrix;
  matrix.name("trajectory");
  keep.table_to = &matrix;
  const long started = pool.started();
  const WorkerOutcome left = pool.solve(0, mb, "<mb>", keep);
  ASSERT_EQ(left.status, "solved") << left.message;
  ASSERT_NE(left.rows, nullptr);
  EXPECT_TRUE(matrix.data().empty());
  ASSERT_EQ(matrix.rows(), table.table.data.rows());
  ASSERT_EQ(matrix.cols(), table.table.data.cols());
  for (int i = 0; i < 200 && !children_of(getpid()).empty(); ++i)
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  EXPECT_TRUE(children_of(getpid()).empty()) << "the recycled worker was reaped";
  double worst = 0;
  for (Eigen::Index k = 0; k < table.table.data.rows(); ++k)
    for (Eigen::Index j = 0; j < table.table.data.cols(); ++j)
      worst = std::max(
          worst, std::abs(left.rows[k * table.table.data.cols() + j] - table.table.data(k, j)));
  EXPECT_EQ(worst, 0.0);
  EXPECT_EQ(pool.solve(0, parts, "<temsrad>", c).table.data, here.table.data);
  EXPECT_EQ(pool.started(), started + 1);
}

// A request sent to a worker whose answer was never read (an error in the server between
// WorkerPool::submit and await) does not answer the slot's next request: that worker is ended
// and the next request solved by a fresh one — its own answer, not the one left in the socket.
TEST(Worker, AnAnswerNeverReadIsNotTakenForTheNextRequests) {
  const std::string rigid = "model: " + ex("models/temsrad_arm.yaml") +
                            "\nmethod: rigid\noutput: theta_tip\npath: {type: rest_to_rest, "
                            "start: [0], end: [";
  const RequestParts a = request_parts(Field::load_string(
      rigid + "0.2], duration: 1}\nsample_rate: 100\noptions: {replay: false}\n", "<a>"));
  const RequestParts b = request_parts(Field::load_string(
      rigid + "0.7], duration: 1}\nsample_rate: 200\noptions: {replay: false}\n", "<b>"));
  WorkerPool pool(1, kBin);
  WorkerControl c;
  c.deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
  c.memory_bytes = 1024.0 * 1024 * 1024;
  std::string why;
  ASSERT_TRUE(pool.submit(0, a, "<a>", c, true, &why)) << why;
  std::this_thread::sleep_for(std::chrono::milliseconds(300));  // (a's answer is in the socket)
  const WorkerOutcome got = pool.solve(0, b, "<b>", c);
  ASSERT_EQ(got.status, "solved") << got.message;
  const WorkerOutcome own = solve_in_thread(load_request_parts(b, "<b>"), c);
  EXPECT_EQ(got.table.data, own.table.data) << "b's trajectory, not a's";
  EXPECT_EQ(got.summary.samples, 201);
  EXPECT_EQ(pool.started(), 2) << "the worker out of step replaced";
  // and a slot in step keeps its worker
  EXPECT_EQ(pool.solve(0, a, "<a>", c).summary.samples, 101);
  EXPECT_EQ(pool.started(), 2);
}

TEST(Hostile, TheOverflowRequestAndACrashingSolveLeaveTwoServersUp) {
  const int dom = 121;
  const std::string dir = std::filesystem::path(tmp("hostile_poison", "x")).parent_path();
  Process a = server(dom, dir + "/a.log", {"--id", "srv-a"});
  Process b = server(dom, dir + "/b.log", {"--id", "srv-b"});
  ClientOptions co;
  co.domain = dom;
  Client cl(co);
  ASSERT_TRUE(cl.wait_for_servers(2, 20));
  // 1. The request that crashed every server: it reaches a server over DDS unchecked by the
  // client (as from any DDS program) and is refused there, with the limit.
  flexinv_msgs::Request m =
      message_of(temsrad_yaml("{type: rest_to_rest, start: [0], end: [0.5], duration: 1}"));
  m.path_yaml("{type: rest_to_rest, start: [0], end: [0.5], duration: 1e16}");
  auto r = cl.solve(m, 30);
  EXPECT_EQ(r.status(), "invalid");
  EXPECT_NE(r.message().find("samples; at most 2e+07 are allowed"), std::string::npos)
      << r.message();
  EXPECT_TRUE(a.alive());
  EXPECT_TRUE(b.alive());
  // 2. A solve that crashes (here: its worker is sent SIGSEGV while it solves) is answered by
  // the server it ran on, which goes on; it is not re-sent to the other server. (Each server
  // has one worker process waiting: only the one that is running is the solving one.)
  for (Process* p : {&a, &b}) {
    for (int i = 0; i < 500 && children_of(p->pid()).empty(); ++i)
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    ASSERT_EQ(children_of(p->pid()).size(), 1u) << "one worker process per server thread";
  }
  const std::vector<pid_t> idle_a = children_of(a.pid()), idle_b = children_of(b.pid());
  flexinv_msgs::Request slow = message_of(
      "model: " + ex("models/spong_2link.yaml") +
      "\nmethod: rigid\noutput: [x_tip, y_tip]\npath: {type: rest_to_rest, start: [1.5, 0.2], "
      "end: [1.0, 0.8], duration: 30}\nsample_rate: 4000\n");
  slow.request_id(cl.new_request_id());
  std::string on;
  // The solving worker: running, and 0.1 s of CPU into this solve. (Running alone does not tell:
  // a server that queues a request wakes its idle worker, which waits for it awake for up to
  // kAwakeAfterWake — also the server that then leaves the request to the other.)
  std::map<pid_t, long> ticks_before;
  for (Process* p : {&a, &b})
    for (pid_t c : children_of(p->pid())) ticks_before[c] = cpu_ticks(c);
  const long tick_hz = ::sysconf(_SC_CLK_TCK);
  std::thread killer([&] {
    for (int i = 0; i < 600 && on.empty(); ++i) {
      for (Process* p : {&a, &b})
        for (pid_t c : children_of(p->pid())) {
          if (state_of(c) != 'R' || !on.empty()) continue;
          if (cpu_ticks(c) - ticks_before[c] < std::max(1L, tick_hz / 10)) continue;
          ::kill(c, SIGSEGV);
          on = p == &a ? "srv-a" : "srv-b";
        }
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
  });
  r = cl.solve(slow, 120);
  killer.join();
  ASSERT_FALSE(on.empty()) << "no worker process was seen";
  EXPECT_EQ(r.status(), "failed");
  EXPECT_EQ(r.server_id(), on);
  EXPECT_NE(r.message().find("ended its worker process by signal 11"), std::string::npos)
      << r.message();
  EXPECT_NE(r.message().find("it is not re-sent"), std::string::npos) << r.message();
  EXPECT_TRUE(a.alive());
  EXPECT_TRUE(b.alive());
  // nothing else arrives for it (the other server never got it)
  EXPECT_FALSE(cl.next_reply(2.0).has_value());
  EXPECT_EQ((on == "srv-a" ? b : a).output().find(slow.request_id()), std::string::npos);
  // the same request again, to the same server: refused at once, naming what happened
  flexinv_msgs::Request again = slow;
  again.request_id(cl.new_request_id());
  cl.send(again, on);
  auto r2 = cl.next_reply(30);
  ASSERT_TRUE(r2.has_value());
  EXPECT_EQ(r2->status(), "invalid");
  EXPECT_NE(r2->message().find("ended a worker of server " + on + " abnormally before"),
            std::string::npos)
      << r2->message();
  // and both serve
  for (const char* id : {"srv-a", "srv-b"}) {
    flexinv_msgs::Request ok =
        message_of(temsrad_yaml("{type: rest_to_rest, start: [0], end: [0.3], duration: 0.5}"));
    ok.request_id(cl.new_request_id());
    cl.send(ok, id);
    auto ro = cl.next_reply(60);
    ASSERT_TRUE(ro.has_value());
    EXPECT_EQ(ro->status(), "ok") << ro->message();
  }
  // the crashed server solved that in a new worker process; the other in the one it had
  const std::vector<pid_t> now_crashed = children_of((on == "srv-a" ? a : b).pid()),
                           now_other = children_of((on == "srv-a" ? b : a).pid());
  ASSERT_EQ(now_crashed.size(), 1u);
  EXPECT_NE(now_crashed, on == "srv-a" ? idle_a : idle_b);
  EXPECT_EQ(now_other, on == "srv-a" ? idle_b : idle_a);
}

TEST(Hostile, AServerReadsFilesOnlyUnderItsDataDirsAndNeverEchoesThem) {
  const int dom = 122;
  const std::string dir = std::filesystem::path(tmp("hostile_files", "x")).parent_path();
  std::filesystem::create_directories(dir + "/data");
  std::string csv = "t,theta_tip\n";
  for (int k = 0; k <= 50; ++k)
    csv += std::to_string(0.02 * k) + "," + std::to_string(0.5 * k / 50.0 * k / 50.0) + "\n";
  write(dir + "/data/path.csv", csv);
  write(dir + "/secret.csv", "root:$6$saltsalt$hashhashhash:19000:0:99999:7:::\n");
  Process plain = server(dom, dir + "/plain.log", {"--id", "plain"});
  ClientOptions co;
  co.domain = dom;
  Client cl(co);
  ASSERT_TRUE(cl.wait_for_servers(1, 20));
  auto naming = [&](const std::string& file) {
    flexinv_msgs::Request m =
        message_of(temsrad_yaml("{type: rest_to_rest, start: [0], end: [0.5], duration: 1}"));
    m.path_yaml("{type: samples, file: " + file + "}");
    m.request_id(cl.new_request_id());
    return m;
  };
  for (const std::string& f : {std::string("/etc/shadow"), dir + "/secret.csv"}) {
    auto r = cl.solve(naming(f), 30);
    EXPECT_EQ(r.status(), "invalid");
    EXPECT_NE(r.message().find("reads no files (it was started without --data-dir)"),
              std::string::npos)
        << r.message();
    EXPECT_EQ(r.message().find("root"), std::string::npos) << r.message();
  }
  // the same samples sent inside the request (as flexinv request does) are solved
  auto inl =
      cl.solve(message_of(temsrad_yaml("{type: samples, file: " + dir + "/data/path.csv}")), 60);
  EXPECT_EQ(inl.status(), "ok") << inl.message();
  plain.kill(SIGTERM);
  plain.wait(20);
  // a server with --data-dir reads under it, and nothing else (.. and links resolved)
  Process dd = server(dom, dir + "/dd.log", {"--id", "dd", "--data-dir", dir + "/data"});
  ASSERT_TRUE(cl.wait_for_servers(1, 20));
  auto in_dir = cl.solve(naming(dir + "/data/path.csv"), 60);
  EXPECT_EQ(in_dir.status(), "ok") << in_dir.message();
  EXPECT_EQ(from_msg(in_dir.trajectory()).data, from_msg(inl.trajectory()).data);
  std::filesystem::remove(dir + "/data/link.csv");
  std::filesystem::create_symlink(dir + "/secret.csv", dir + "/data/link.csv");
  for (const std::string& f : {dir + "/data/../secret.csv", dir + "/data/link.csv"}) {
    auto r = cl.solve(naming(f), 30);
    EXPECT_EQ(r.status(), "invalid");
    EXPECT_NE(r.message().find("not under a --data-dir of server dd"), std::string::npos)
        << r.message();
    EXPECT_EQ(r.message().find("root"), std::string::npos) << r.message();
  }
}

TEST(Hostile, AChangedSamplesFileGivesANewTrajectoryNotTheStoredOne) {
  const int dom = 123;
  const std::string dir = std::filesystem::path(tmp("hostile_stale", "x")).parent_path();
  std::filesystem::remove(dir + "/store.db");
  Process srv = server(dom, dir + "/srv.log", {"--store", dir + "/store.db"});
  auto samples = [&](double end) {
    std::string csv = "t,theta_tip\n";
    for (int k = 0; k <= 50; ++k)
      csv += std::to_string(0.02 * k) + "," + std::to_string(end * k / 50.0 * k / 50.0) + "\n";
    write(dir + "/path.csv", csv);
  };
  const std::string req = write(dir + "/req.yaml", temsrad_yaml("{type: samples, file: path.csv}"));
  auto ask = [&](const std::string& log) {
    Process p = run({"request", req, "--domain", std::to_string(dom), "--json", "--quiet", "-o",
                     dir + "/out.csv"},
                    dir + "/" + log);
    EXPECT_EQ(p.wait(60), 0) << p.output();
    return std::make_pair(nlohmann::json::parse(p.output().substr(p.output().find('{'))),
                          read_csv(dir + "/out.csv"));
  };
  samples(0.5);
  auto [j1, t1] = ask("1.log");
  auto [j2, t2] = ask("2.log");  // identical: from the store
  EXPECT_TRUE(j2["cache_hit"].get<bool>()) << j2.dump();
  samples(0.3);  // same file name, other content
  auto [j3, t3] = ask("3.log");
  EXPECT_FALSE(j3["cache_hit"].get<bool>()) << j3.dump();
  EXPECT_NE(j3["request_hash"], j1["request_hash"]);
  const int c = t3.require("theta_tip");
  EXPECT_NEAR(t1.data(t1.data.rows() - 1, c), 0.5, 1e-3);
  EXPECT_NEAR(t3.data(t3.data.rows() - 1, c), 0.3, 1e-3);
}

namespace {

// A valid dae trajectory of the temsrad hub, computed here, as the server would publish it.
flexinv_msgs::Trajectory hub_trajectory(const std::string& id) {
  Request req = load_request_file(ex("requests/temsrad_hub_dae.yaml"));
  InversionResult res = invert(req);
  EXPECT_TRUE(res.summary.usable()) << res.summary.message;
  flexinv_msgs::Trajectory t;
  t.trajectory_id(id);
  t.method("dae");
  t.model_name(req.model->name());
  t.model_hash(model_hash(req.model_text));
  to_msg(table_of(res.trajectory), "trajectory", t.data());
  return t;
}

// The controller's JSON report in its log (stderr lines may follow it).
nlohmann::json report(const std::string& log) {
  const auto a = log.find('{'), b = log.rfind('}');
  return nlohmann::json::parse(log.substr(a, b - a + 1));
}

int column(const flexinv_msgs::Trajectory& t, const std::string& name) {
  for (size_t c = 0; c < t.data().columns().size(); ++c)
    if (t.data().columns()[c] == name) return static_cast<int>(c);
  return -1;
}

double& at(flexinv_msgs::Trajectory& t, size_t row, int col) {
  return t.data().data()[row * t.data().cols() + static_cast<size_t>(col)];
}

// Publishes trajectories as a server does (RELIABLE, TRANSIENT_LOCAL, one sample per key).
struct Publisher {
  Bus bus;
  eprosima::fastdds::dds::DataWriter* w;
  explicit Publisher(int dom) : bus(dom, "", "test-publisher") {
    auto q = writer_qos(false, 1, Durability::transient_local);
    q.resource_limits().max_instances = 64;
    q.resource_limits().max_samples_per_instance = 1;
    q.resource_limits().max_samples = 64;
    w = bus.writer(bus.trajectory_topic(), q);
  }
  void publish(flexinv_msgs::Trajectory t) { ASSERT_TRUE(w->write(&t)); }
};

Process controller(int dom, const std::string& id, const std::string& log,
                   std::vector<std::string> extra = {}, const std::string& wait = "30") {
  std::vector<std::string> a = {
      kController, "--domain", std::to_string(dom),           "--trajectory",
      id,          "--model",  ex("models/temsrad_arm.yaml"), "--wait",
      wait,        "--json"};
  a.insert(a.end(), extra.begin(), extra.end());
  return Process(a, log);
}

}  // namespace

TEST(Controller, ReceivesTheNewestOfFiftyTrajectoriesJoiningLateAndWaitingEarly) {
  const int dom = 124;
  const std::string dir = std::filesystem::path(tmp("ctl_fifty", "x")).parent_path();
  Process srv = server(dom, dir + "/srv.log", {"--quiet"});
  // one controller waits before anything is published
  Process early = controller(dom, "traj-49", dir + "/early.log", {}, "120");
  ClientOptions co;
  co.domain = dom;
  Client cl(co);
  ASSERT_TRUE(cl.wait_for_servers(1, 20));
  for (int i = 0; i < 50; ++i) {
    flexinv_msgs::Request m =
        message_of(temsrad_yaml("{type: rest_to_rest, start: [0], end: [" +
                                std::to_string(0.01 * (i + 1)) + "], duration: 0.5}"));
    m.trajectory_id("traj-" + std::to_string(i));
    ASSERT_EQ(cl.solve(m, 60).status(), "ok");
  }
  Process late = controller(dom, "traj-49", dir + "/late.log");
  // the server keeps the newest 32 on the bus: the first one's data is gone, and it says so
  Process oldest = controller(dom, "traj-0", dir + "/oldest.log", {}, "3");
  for (Process* p : {&early, &late}) {
    ASSERT_EQ(p->wait(120), 0) << p->output();
    auto j = report(p->output());
    EXPECT_EQ(j["trajectory_id"], "traj-49");
    EXPECT_EQ(j["ticks"].get<long>(), 501);  // 0.5 s at 1 kHz
  }
  EXPECT_EQ(oldest.wait(60), 1) << oldest.output();
  EXPECT_NE(oldest.output().find("it was published, but its data is no longer on the bus"),
            std::string::npos)
      << oldest.output();
}

TEST(Controller, RefusesEachKindOfBadTrajectoryAndTheGuardStopsADivergingOne) {
  const int dom = 125;
  const std::string dir = std::filesystem::path(tmp("ctl_refuse", "x")).parent_path();
  Publisher pub(dom);
  const flexinv_msgs::Trajectory good = hub_trajectory("good");
  const int cu = column(good, "tau");
  ASSERT_GE(cu, 0);
  const size_t rows = good.data().rows();
  pub.publish(good);
  std::map<std::string, flexinv_msgs::Trajectory> bad;
  bad["nan"] = good;
  at(bad["nan"], rows / 2, cu) = std::nan("");
  bad["scaled"] = good;
  for (size_t k = 0; k < rows; ++k) at(bad["scaled"], k, cu) *= 1e6;
  bad["other_model"] = good;
  bad["other_model"].model_hash(model_hash(slurp(ex("models/osu_arm.yaml"))));
  bad["uneven"] = good;
  at(bad["uneven"], rows / 3, 0) += 0.3 * (at(bad["uneven"], 1, 0) - at(bad["uneven"], 0, 0));
  bad["long"] = good;
  for (size_t k = 0; k < rows; ++k) at(bad["long"], k, 0) *= 1e5;
  for (auto& [name, t] : bad) {
    t.trajectory_id(name);
    pub.publish(t);
  }
  const std::map<std::string, std::string> reason = {
      {"nan", "tau = nan at row " + std::to_string(rows / 2) + ": every value must be finite"},
      {"scaled", "does not satisfy the equations of motion of --model"},
      {"other_model", "was computed for model 'temsrad-arm' (hash "},
      {"uneven", "the samples must be uniform at"},
      {"long", "above --max-duration 600 s"},
  };
  for (const auto& [name, why] : reason) {
    Process p = controller(dom, name, dir + "/" + name + ".log");
    EXPECT_EQ(p.wait(60), 3) << name << ": " << p.output();
    EXPECT_NE(p.output().find("refused: "), std::string::npos) << p.output();
    EXPECT_NE(p.output().find(why), std::string::npos) << name << ": " << p.output();
  }
  // limits given on the command line: the rate, the input, the input rate
  struct Limit {
    std::vector<std::string> args;
    std::string why;
  };
  for (const Limit& l :
       std::vector<Limit>{{{"--expect-rate", "500"}, "Hz, not at --expect-rate 500 Hz"},
                          {{"--max-input", "1e-6"}, "above --max-input 1e-06"},
                          {{"--max-input-rate", "1e-6"}, "above --max-input-rate 1e-06"}}) {
    Process p = controller(dom, "good", dir + "/limit.log", l.args);
    EXPECT_EQ(p.wait(60), 3) << p.output();
    EXPECT_NE(p.output().find(l.why), std::string::npos) << p.output();
  }
  // a model with an actuator_saturation limit bounds the inputs by default
  {
    std::string text = slurp(ex("models/temsrad_arm.yaml"));
    text.replace(text.find("effects: []"), 11,
                 "effects: [{type: actuator_saturation, input: tau, limit: 1e-6}]");
    const std::string sat = dir + "/saturated.yaml";
    std::ofstream(sat) << text;
    flexinv_msgs::Trajectory t = good;
    t.trajectory_id("saturated");
    t.model_hash(model_hash(text));
    pub.publish(t);
    Process p({kController, "--domain", std::to_string(dom), "--trajectory", "saturated", "--model",
               sat, "--wait", "30"},
              dir + "/saturated.log");
    EXPECT_EQ(p.wait(60), 3) << p.output();
    EXPECT_NE(p.output().find("above the model's actuator_saturation limit 1e-06"),
              std::string::npos)
        << p.output();
  }
  // the good one plays; with gains far beyond what the loop can hold it diverges and the guard
  // stops it, inputs zeroed, exit code 3
  Process ok = controller(dom, "good", dir + "/good.log");
  ASSERT_EQ(ok.wait(60), 0) << ok.output();
  Process div = controller(dom, "good", dir + "/div.log", {"--kp", "1e9", "--kd", "0"});
  EXPECT_EQ(div.wait(60), 3) << div.output();
  EXPECT_NE(div.output().find("divergence guard at t = "), std::string::npos) << div.output();
  EXPECT_NE(div.output().find("inputs set to zero and the playback stopped"), std::string::npos);
  auto j = report(div.output());
  EXPECT_LT(j["ticks"].get<long>(), static_cast<long>(rows));
  Process inf = controller(dom, "good", dir + "/inf.log", {"--kp", "inf"});
  EXPECT_EQ(inf.wait(60), 2) << inf.output();
  EXPECT_NE(inf.output().find("--kp: inf: expected a finite number >= 0"), std::string::npos)
      << inf.output();
}

namespace {

// A seeded stream of requests made from the example requests: valid ones, numbers scaled by
// random powers of ten, fields dropped, duplicated or replaced by garbage, text mutated.
class Mutator {
 public:
  explicit Mutator(unsigned seed) : rng_(seed) {
    for (const auto& e : std::filesystem::directory_iterator(ex("requests"))) {
      // The lambda robot's stable inversions take seconds per solve (bench/lambda_bench.sh):
      // hundreds of them would be the test's whole time; its rigid request stays in the mix.
      const std::string file = e.path().filename().string();
      if (file.rfind("lambda_", 0) == 0 && file.find("_bvp") != std::string::npos) continue;
      YAML::Node n = YAML::LoadFile(e.path().string());
      if (n["model"].IsScalar()) {
        const auto model_file = e.path().parent_path() / n["model"].Scalar();
        n["model"] = YAML::LoadFile(model_file.string());
        // An inline model cannot name a URDF file: carry it, as a request file's model does.
        if (n["model"]["urdf"] && !n["model"]["urdf_xml"])
          n["model"]["urdf_xml"] =
              read_text_file((model_file.parent_path() / n["model"]["urdf"].Scalar()).string());
      }
      n["sample_rate"] = 50;  // fast solves: the point is the mix, not the work
      n["options"]["replay"] = false;
      // A mutated optimal request can take Ipopt's whole default budget of 500 iterations, 2-5 s
      // each (two thirds of this test's time): a smaller budget still ends some in step_limit.
      if (n["method"].Scalar() == "optimal") n["options"]["max_iterations"] = 60;
      base_.push_back(n);
    }
  }
  std::string next() {
    YAML::Node n = YAML::Clone(base_[pick(base_.size())]);
    const int kind = static_cast<int>(pick(6));
    if (kind == 1) scale_numbers(n, 0);
    if (kind == 2) n.remove(keys_[pick(keys_.size())]);
    if (kind == 3) n[keys_[pick(keys_.size())]] = garbage();
    YAML::Emitter e;
    e << n;
    std::string s = e.c_str();
    if (kind == 4)  // text mutation: a byte changed, cut, or a chunk repeated
      for (int i = 0; i < 3 && !s.empty(); ++i) s[pick(s.size())] = "x:{}[]-,1e9\n\"'"[pick(14)];
    if (kind == 5) s = s.substr(0, pick(s.size() + 1));
    return s;
  }

 private:
  size_t pick(size_t n) { return std::uniform_int_distribution<size_t>(0, n - 1)(rng_); }
  std::string garbage() {
    const char* g[] = {"1e308", "-1", "nan", "[1, [2]]", "{a: b}", "/dev/zero", "", "1e-300"};
    return g[pick(8)];
  }
  void scale_numbers(YAML::Node n, int depth) {
    if (depth > 6) return;
    if (n.IsMap())
      for (auto it = n.begin(); it != n.end(); ++it) scale_numbers(it->second, depth + 1);
    else if (n.IsSequence())
      for (auto c : n) scale_numbers(c, depth + 1);
    else if (n.IsScalar() && pick(4) == 0) {
      try {
        const double x = n.as<double>();
        n = x * std::pow(10.0, static_cast<double>(pick(61)) - 30);
      } catch (const YAML::Exception&) {
      }
    }
  }
  std::mt19937 rng_;
  std::vector<YAML::Node> base_;
  std::vector<std::string> keys_ = {"model",       "method",         "output",        "path",
                                    "sample_rate", "post_actuation", "pre_actuation", "options"};
};

}  // namespace

TEST(Hostile, TenThousandRandomAndMutatedRequestsLeaveTheServerAnsweringInFlatMemory) {
  const int dom = 126;
  const std::string dir = std::filesystem::path(tmp("hostile_random", "x")).parent_path();
  // A small budget keeps every accepted solve, and so every trajectory the server keeps on the bus
  // for late joiners, small; the oversized ones are refused (as the tests above check).
  Process srv =
      server(dom, dir + "/srv.log",
             {"--quiet", "--queue", "1000", "--time-limit", "5", "--memory-budget", "0.01"});
  ClientOptions co;
  co.domain = dom;
  Client cl(co);
  ASSERT_TRUE(cl.wait_for_servers(1, 20));
  const std::string sid = cl.servers().front().id;
  Mutator mut(17);
  std::map<std::string, int> statuses;
  double start_mb = 0;
  const int total = 10000, warmup = 1000;
  for (int i = 0; i < total; ++i) {
    flexinv_msgs::Request m;
    m.request_id(cl.new_request_id());
    const std::string text = mut.next();
    // the parts as a client would make them; what does not even split is sent as raw text
    try {
      to_msg(request_parts(Field::load_string(text, "<random>")), m);
    } catch (const std::exception&) {
      m.model_yaml(text);
      m.method("rigid");
      m.path_yaml(text);
    }
    m.trajectory_id("random-" + std::to_string(i % 8));  // a lab's few ids, published anew
    cl.send(m, sid);
    auto r = cl.next_reply(60);
    ASSERT_TRUE(r.has_value()) << "no reply to request " << i << ":\n" << text;
    ++statuses[r->status()];
    if (i + 1 == warmup) start_mb = srv.rss_mb();
    if ((i + 1) % 1000 == 0) {
      RecordProperty("rss_mb_after_" + std::to_string(i + 1), std::to_string(srv.rss_mb()));
      std::fprintf(stderr, "after %d requests: server RSS %.1f MiB\n", i + 1, srv.rss_mb());
    }
  }
  ASSERT_TRUE(srv.alive());
  const double end_mb = srv.rss_mb();
  for (const auto& [s, n] : statuses) {
    RecordProperty("status_" + s, std::to_string(n));
    std::fprintf(stderr, "%s: %d\n", s.c_str(), n);
  }
  RecordProperty("rss_start_mb", std::to_string(start_mb));
  RecordProperty("rss_end_mb", std::to_string(end_mb));
  EXPECT_GT(statuses["ok"], 500);  // the mix solves as well as refuses
  EXPECT_GT(statuses["invalid"], 500);
  EXPECT_LT(end_mb, 1.2 * start_mb) << "RSS after " << warmup << " warm-up requests " << start_mb
                                    << " MiB, after " << total << " " << end_mb << " MiB";
}

// The `flexinv` executable as a user runs it: commands, files, exit codes and messages.
#include <gtest/gtest.h>

#include <array>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "problems/signal.hpp"

namespace {

struct CliRun {
  int code;
  std::string out;  // stdout and stderr together
};

CliRun run(const std::string& args) {
  std::string cmd = std::string(FLEXINV_BINARY) + " " + args + " 2>&1";
  FILE* p = popen(cmd.c_str(), "r");
  std::string out;
  std::array<char, 4096> buf;
  size_t n;
  while ((n = fread(buf.data(), 1, buf.size(), p)) > 0) out.append(buf.data(), n);
  int st = pclose(p);
  return {WEXITSTATUS(st), out};
}

std::string ex(const std::string& rel) {
  return std::string(FLEXINV_SOURCE_DIR) + "/examples/" + rel;
}
std::string tmp(const std::string& name) {
  // One directory per test: ctest runs the tests of this file in parallel processes.
  auto d = std::filesystem::temp_directory_path() /
           (std::string("flexinv_cli_test_") +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
  std::filesystem::create_directories(d);
  return (d / name).string();
}

}  // namespace

TEST(Cli, HelpForEveryCommand) {
  for (const char* c : {"", "modes ", "simulate ", "solve "}) {
    CliRun r = run(std::string(c) + "--help");
    EXPECT_EQ(r.code, 0) << c;
    EXPECT_NE(r.out.find("Usage"), std::string::npos) << r.out;
  }
}

TEST(Cli, UnknownOptionAndMissingFileAreErrorsWithAHint) {
  CliRun r = run("solve " + ex("requests/temsrad_rigid.yaml") + " --jsn");
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find("--jsn"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("hint: run 'flexinv --help'"), std::string::npos) << r.out;
  r = run("modes /nonexistent/arm.yaml");
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find("/nonexistent/arm.yaml"), std::string::npos) << r.out;
  r = run("frobnicate");
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find("error: unknown command 'frobnicate' (commands: modes, simulate, solve,"),
            std::string::npos)
      << r.out;
  // a model registered with a server is checked when it starts, not when a request names it
  r = run("serve --domain 198 --model arm=" + ex("requests/temsrad_rigid.yaml"));
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_NE(r.out.find("temsrad_rigid.yaml: missing required field 'type'"), std::string::npos)
      << r.out;
}

TEST(Cli, ModesJsonGivesTheFrequencies) {
  CliRun r = run("modes " + ex("models/temsrad_arm.yaml") + " --json");
  ASSERT_EQ(r.code, 0) << r.out;
  auto j = nlohmann::json::parse(r.out);
  ASSERT_EQ(j["modes"].size(), 4u);
  EXPECT_TRUE(j["modes"][0]["rigid"].get<bool>());
  // DESIGN.md: about 4.9 / 24.7 / 77 Hz for seed 004's parameters on a pinned hub
  EXPECT_NEAR(j["modes"][1]["frequency_hz"].get<double>(), 4.9, 0.05);
  EXPECT_NEAR(j["modes"][2]["frequency_hz"].get<double>(), 24.7, 0.1);
  EXPECT_NEAR(j["modes"][3]["frequency_hz"].get<double>(), 77.5, 0.5);
  EXPECT_TRUE(j["modes"][1]["sensors"].contains("eps_base"));
}

TEST(Cli, ModesReportsTooFewModesForTheRequestedAccuracy) {
  CliRun r = run("modes " + ex("models/temsrad_arm.yaml") + " --accuracy 1e-4");
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("WARNING: modes: 3 is too few for accuracy 0.0001"), std::string::npos)
      << r.out;
  CliRun j = run("modes " + ex("models/temsrad_arm.yaml") + " --accuracy 1e-4 --json");
  auto js = nlohmann::json::parse(j.out);
  EXPECT_FALSE(js["truncation"]["ok"].get<bool>());
  EXPECT_GT(js["truncation"]["modes_needed"].get<int>(), 3);
}

TEST(Cli, ModesMarksGravityUnstableDirections) {
  // The Spong arm's initial pose is not an equilibrium under gravity: one direction falls.
  CliRun r = run("modes " + ex("models/spong_2link.yaml") + " --json");
  ASSERT_EQ(r.code, 0) << r.out;
  auto j = nlohmann::json::parse(r.out);
  EXPECT_TRUE(j["modes"][0]["unstable"].get<bool>());
  EXPECT_FALSE(j["modes"][0]["rigid"].get<bool>());
  EXPECT_GT(j["modes"][0]["growth_rate"].get<double>(), 0.1);
  EXPECT_GT(j["modes"][3]["frequency_hz"].get<double>(), 200.0);  // motor-spring modes
}

TEST(Cli, SolveWritesTheDocumentedCsvAndJson) {
  const std::string out = tmp("spong.csv");
  CliRun r = run("solve " + ex("requests/spong_rigid.yaml") + " -o " + out + " --json");
  ASSERT_EQ(r.code, 0) << r.out;
  auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["method"], "rigid");
  EXPECT_EQ(j["status"], "ok");
  EXPECT_LT(j["replay_error_max"].get<double>(), 1e-8);
  flexinv::Table t = flexinv::read_csv(out);
  std::vector<std::string> expect = {
      "t",          "tau1",         "tau2",       "theta1",       "theta_m1", "theta2", "theta_m2",
      "theta1_dot", "theta_m1_dot", "theta2_dot", "theta_m2_dot", "x_tip",    "y_tip"};
  for (size_t i = 0; i < expect.size(); ++i) EXPECT_EQ(t.columns[i], expect[i]);
  EXPECT_EQ(t.data.rows(), 2501);
  EXPECT_DOUBLE_EQ(t.data(0, 0), 0.0);
  EXPECT_NEAR(t.data(t.data.rows() - 1, 0), 2.5, 1e-12);
  EXPECT_NEAR(t.data(t.data.rows() - 1, t.find("x_tip")), 1.0, 1e-12);
}

TEST(Cli, SolveInfeasibleAndBadRequestExitCodes) {
  const std::string req = tmp("far.yaml");
  std::ofstream(req) << "model: " << ex("models/spong_2link.yaml") << "\n"
                     << "method: rigid\noutput: [x_tip, y_tip]\n"
                     << "path: {type: rest_to_rest, start: [1.5, 0.2], end: [3, 0], duration: 1}\n";
  CliRun r = run("solve " + req);
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.out.find("infeasible: path leaves the workspace at t = "), std::string::npos)
      << r.out;
  std::ofstream(req) << "model: " << ex("models/spong_2link.yaml") << "\n"
                     << "method: newton\noutput: [x_tip, y_tip]\n"
                     << "path: {type: rest_to_rest, start: [1.5, 0.2], end: [1, 0], duration: 1}\n";
  r = run("solve " + req);
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find("method = newton: unknown method"), std::string::npos) << r.out;
}

TEST(Cli, SimulateRoundTripsTheRigidInverse) {
  // Drive the model with the torques of `solve` and read the same motion back.
  const std::string traj = tmp("temsrad.csv"), u = tmp("u.csv"), y = tmp("y.csv");
  ASSERT_EQ(run("solve " + ex("requests/temsrad_rigid.yaml") + " -o " + traj).code, 0);
  flexinv::Table t = flexinv::read_csv(traj);
  Eigen::MatrixXd U(t.data.rows(), 2);
  U << t.data.col(0), t.data.col(t.find("tau"));
  flexinv::write_csv(u, {"t", "tau"}, U);
  CliRun r = run("simulate " + ex("models/temsrad_arm.yaml") + " --input " + u + " -o " + y +
                 " --interp cubic --rtol 1e-10");
  ASSERT_EQ(r.code, 0) << r.out;
  flexinv::Table s = flexinv::read_csv(y);
  ASSERT_EQ(s.data.rows(), t.data.rows());
  // The hub follows the rigid motion closely (the flexible link deflects, so not exactly).
  const int h = s.find("theta_hub");
  EXPECT_NEAR(s.data(s.data.rows() / 2, h), t.data(t.data.rows() / 2, t.find("theta_hub")), 0.02);
  // missing input column
  flexinv::write_csv(u, {"t", "torque"}, U);
  r = run("simulate " + ex("models/temsrad_arm.yaml") + " --input " + u + " -o " + y);
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find("no column 'tau' (columns present: t, torque)"), std::string::npos) << r.out;
}

TEST(Cli, RequestWithoutAServerSaysSo) {
  // domain 198 has no server in any test
  CliRun r = run("request " + ex("requests/temsrad_rigid.yaml") + " --domain 198 --timeout 1");
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.out.find("unavailable: no flexinv server answered on domain 198 within 1 s"),
            std::string::npos)
      << r.out;
}

TEST(Cli, CompareReportsEveryMethodAndWritesTheSignals) {
  const std::string csv = tmp("compare.csv");
  CliRun r = run("compare " + ex("requests/temsrad_rigid.yaml") +
                 " --methods rigid,dae --settle 0.2 --json --csv " + csv);
  EXPECT_EQ(r.code, 1) << r.out;  // dae refuses the non-minimum-phase tip
  nlohmann::json j = nlohmann::json::parse(r.out.substr(0, r.out.rfind('}') + 1));
  ASSERT_EQ(j["methods"].size(), 2u);
  EXPECT_EQ(j["methods"][0]["status"], "ok");
  EXPECT_GT(j["methods"][0]["residual_vibration"].get<double>(), 1e-4);
  EXPECT_EQ(j["methods"][1]["status"], "failed");
  EXPECT_NE(j["methods"][1]["message"].get<std::string>().find("method: bvp"), std::string::npos);
  flexinv::Table t = flexinv::read_csv(csv);
  EXPECT_GE(t.find("rigid_tau"), 0);
  EXPECT_GE(t.find("rigid_theta_tip"), 0);
  EXPECT_GE(t.find("rigid_elastic_energy"), 0);
  EXPECT_LT(t.find("dae_tau"), 0);
  EXPECT_EQ(t.data.rows(), 2001 + 200);  // the request grid plus the settling window
  r = run("compare " + ex("requests/temsrad_rigid.yaml") + " --methods rigid,newton");
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find("method newton is not available"), std::string::npos) << r.out;
}

TEST(Cli, MethodsListsTheRegistryWithOptionsAndRefusals) {
  CliRun r = run("methods --json");
  ASSERT_EQ(r.code, 0) << r.out;
  const auto j = nlohmann::json::parse(r.out.substr(r.out.find('[')));
  ASSERT_EQ(j.size(), 4u);
  EXPECT_EQ(j[0]["name"], "rigid");
  EXPECT_EQ(j[1]["name"], "dae");
  EXPECT_EQ(j[2]["name"], "bvp");
  EXPECT_EQ(j[3]["name"], "optimal");
  EXPECT_EQ(j[1]["options"][0]["name"], "rtol");
  bool bvp_refuses_friction = false;
  for (const auto& l : j[2]["limits"])
    for (const auto& e : l["effects"]) bvp_refuses_friction |= e == "coulomb_friction";
  EXPECT_TRUE(bvp_refuses_friction);
}

// Numbers on the command line: NaN and infinities refused everywhere (CLI11's own range checks
// let NaN through), bounds printed as written; counts derived from them checked before the work.
TEST(Cli, CommandLineNumbersAreFiniteAndInRangeBeforeAnyWork) {
  const std::string model = ex("models/temsrad_arm.yaml"), req = ex("requests/temsrad_rigid.yaml");
  struct Case {
    std::string args, says;
  };
  const std::string in = tmp("tau.csv");
  std::ofstream(in) << "t,tau\n0,0\n1,0\n";
  const std::vector<Case> cases = {
      {"modes " + model + " --accuracy nan", "--accuracy: nan: expected a finite number > 0"},
      {"--memory-budget nan methods",
       "--memory-budget: nan: expected a finite number from 0.0001 to 1e+06"},
      {"simulate " + model + " -i " + in + " -o " + tmp("o.csv") + " --rtol 1e-15",
       "--rtol: 1e-15: expected a finite number from 1e-14 to 0.01"},
      {"simulate " + model + " -i " + in + " -o " + tmp("o.csv") + " --rate 1e-9",
       "gives 1 output sample; at least 2 are needed (raise --rate)"},
      {"compare " + req + " --settle inf", "--settle: inf: expected a finite number >= 0"},
      {"compare " + req + " --methods rigid --settle 1e9",
       "compare: --settle = 1e+09 s at 1000 Hz: gives 1e+12 samples on the comparison grid"},
      {"--memory-budget 0.01 compare " + req + " --methods rigid --settle 1000",
       "the comparison's plant simulation needs about"},
      {"modes " + model + " --hold theta,eta1,eta2,eta3",
       "that is every coordinate of temsrad-arm: nothing is left to move"},
      {"modes " + model + " --hold theta,theta", "--hold theta, theta: theta is listed twice"},
      {"diagnose --model " + model + " --data " + in + " --min-explained nan",
       "--min-explained: nan: expected a finite number above 0 and up to 1"},
      {"estimate --model " + model + " --data " + in + " --use theta_tip --process-noise -1",
       "--process-noise: -1: expected a finite number > 0"},
  };
  for (const Case& c : cases) {
    CliRun r = run(c.args);
    EXPECT_EQ(r.code, 2) << c.args << "\n" << r.out;
    EXPECT_NE(r.out.find(c.says), std::string::npos) << c.args << "\n" << r.out;
  }
}

// An output never goes over an input or another output, and `export` writes nothing into a file
// that is not a store.
TEST(Cli, OutputsNeverOverwriteInputsAndExportOnlyReadsAStore) {
  const std::string req = tmp("r.yaml");
  // (the example names its model relative to examples/requests)
  std::string text;
  {
    std::ifstream f(ex("requests/temsrad_rigid.yaml"));
    text.assign(std::istreambuf_iterator<char>(f), {});
  }
  const auto at = text.find("../models/");
  ASSERT_NE(at, std::string::npos);
  text.replace(at, 10, ex("models/"));
  std::ofstream(req) << text;
  CliRun r = run("solve " + req + " -o " + req);
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_NE(r.out.find("the same file as REQUEST"), std::string::npos) << r.out;
  {
    std::ifstream f(req);
    EXPECT_EQ(std::string(std::istreambuf_iterator<char>(f), {}), text) << "the request is kept";
  }
  const std::string data = tmp("d.csv");
  std::ofstream(data) << "t,tau\n0,0\n1,0\n";
  r = run("estimate --model " + ex("models/temsrad_arm.yaml") + " --data " + data +
          " --use theta_tip -o " + tmp("e.csv") + " --report " + tmp("./e.csv"));
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_NE(r.out.find("the same file as --output"), std::string::npos) << r.out;
  // an empty file is no store, and stays empty
  const std::string db = tmp("empty.db");
  std::ofstream(db).close();
  r = run("export " + db + " --list");
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_NE(r.out.find("not a flexinv trajectory store"), std::string::npos) << r.out;
  EXPECT_EQ(std::filesystem::file_size(db), 0u);
}

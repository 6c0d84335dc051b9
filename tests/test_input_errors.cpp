// Bad model and request files are rejected with messages that name the file, the field, the value
// and what was expected (the documented messages of docs/models.md and docs/requests.md).
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "problems/errors.hpp"
#include "problems/model_io.hpp"
#include "problems/modes.hpp"
#include "problems/request.hpp"
#include "problems/signal.hpp"
#include "problems/yaml_field.hpp"
#include "solvers/inversion/invert.hpp"

using namespace flexinv;

namespace {

const char* kLink = R"(name: t
type: flexible_link
parameters: {E: 6.4e9, I: 2.95e-11, rho: 0.09, L: 0.387, J_hub: 0.0016, m_tip: 0.155, h: 0.0015}
modes: 3
sensors:
  - {name: theta_tip, kind: tip_angle}
  - {name: eps, kind: strain, x: 0.02}
)";

std::string replace(std::string s, const std::string& from, const std::string& to) {
  size_t p = s.find(from);
  EXPECT_NE(p, std::string::npos) << from;
  return s.replace(p, from.size(), to);
}

std::string model_error(const std::string& yaml) {
  try {
    load_model_text(yaml, "arm.yaml");
  } catch (const InputError& e) {
    return e.what();
  }
  ADD_FAILURE() << "no error for:\n" << yaml;
  return "";
}

std::string request_error(const std::string& yaml) {
  // One directory per test: ctest runs the tests of this file in parallel processes.
  auto dir = std::filesystem::temp_directory_path() /
             (std::string("flexinv_req_test_") +
              ::testing::UnitTest::GetInstance()->current_test_info()->name());
  std::filesystem::create_directories(dir);
  std::ofstream(dir / "link.yaml") << kLink;
  std::ofstream(dir / "req.yaml") << yaml;
  try {
    load_request_file((dir / "req.yaml").string());
  } catch (const InputError& e) {
    std::string m = e.what();
    const std::string d = (dir / "").string();
    for (auto p = m.find(d); p != std::string::npos; p = m.find(d)) m.erase(p, d.size());
    return m;
  }
  ADD_FAILURE() << "no error for:\n" << yaml;
  return "";
}

const char* kReq = R"(model: link.yaml
method: rigid
output: theta_tip
path: {type: rest_to_rest, start: [0], end: [0.5], duration: 1.0}
sample_rate: 1000
)";

}  // namespace

TEST(ModelErrors, ValidFileLoads) { EXPECT_NO_THROW(load_model_text(kLink, "arm.yaml")); }

// Found by fuzzing (tests/fuzz/, 2026-12-18): a key that is a map or a list escaped as yaml-cpp's
// bad-conversion exception (an "internal error"); it is a named input error.
TEST(ModelErrors, AKeyThatIsNotANameIsAnInputError) {
  for (const std::string& key : {std::string("? {a: b}\n: 1"), std::string("[1, 2]: 3")}) {
    const std::string m = model_error(replace(kLink, "modes: 3", "modes: 3\n" + key));
    EXPECT_NE(m.find("every key must be a name (found a list or map as a key)"), std::string::npos)
        << m;
  }
}

TEST(ModelErrors, NegativeLength) {
  EXPECT_EQ(model_error(replace(kLink, "L: 0.387", "L: -0.387")),
            "arm.yaml: parameters.L = -0.387: must be > 0 [m]");
}

TEST(ModelErrors, UnknownSensorKind) {
  std::string m = model_error(replace(kLink, "kind: tip_angle", "kind: tip_angel"));
  EXPECT_EQ(m.rfind("arm.yaml: sensors[0].kind = tip_angel: expected one of: hub_angle, ", 0), 0u)
      << m;
}

TEST(ModelErrors, ZeroModes) {
  EXPECT_EQ(model_error(replace(kLink, "modes: 3", "modes: 0")),
            "arm.yaml: modes = 0: must be a whole number >= 1");
}

TEST(ModelErrors, MissingParameter) {
  EXPECT_EQ(model_error(replace(kLink, "E: 6.4e9, ", "")),
            "arm.yaml: parameters: missing required field 'E'");
}

TEST(ModelErrors, WrongUnitsType) {
  std::string m = model_error(replace(kLink, "L: 0.387", "L: 387 mm"));
  EXPECT_EQ(m.rfind("arm.yaml: parameters.L = 387 mm: expected a number [m]", 0), 0u) << m;
}

TEST(ModelErrors, MisspeltField) {
  std::string m = model_error(replace(kLink, "J_hub:", "Jhub:"));
  EXPECT_EQ(m.rfind("arm.yaml: parameters: unknown field 'Jhub' (known: ", 0), 0u) << m;
}

TEST(ModelErrors, StrainOutsideTheBeamAndWithoutThickness) {
  EXPECT_EQ(model_error(replace(kLink, "x: 0.02", "x: 0.5")),
            "arm.yaml: sensors[1].x = 0.5: must be between 0 and 0.387 [m]");
  std::string m = model_error(replace(kLink, ", h: 0.0015", ""));
  EXPECT_NE(m.find("sensors[1].kind = strain: a strain sensor needs parameters.h"),
            std::string::npos)
      << m;
}

TEST(ModelErrors, UnknownTypeSyntaxAndDuplicates) {
  EXPECT_EQ(model_error("type: flexible_lnk\n")
                .rfind("arm.yaml: type = flexible_lnk: expected one of: flexible_link, serial_arm, "
                       "spring_chain",
                       0),
            0u);
  std::string m = model_error("type: [flexible_link\n");
  EXPECT_EQ(m.rfind("arm.yaml: YAML syntax error at line ", 0), 0u) << m;
  m = model_error(replace(kLink, "name: eps", "name: theta_tip"));
  EXPECT_EQ(m, "arm.yaml: sensors[1].name = theta_tip: duplicate sensor name");
}

TEST(ModelErrors, SerialArmStructure) {
  const char* arm = R"(type: serial_arm
links: [{length: 1, mass: 1}, {length: 1, mass: 1}]
joints: [{type: elastic, stiffness: 500, motor_inertia: 2e-4}, {type: rigid}]
sensors: [{name: s, kind: spring_torque, joint: 2}]
)";
  EXPECT_EQ(
      model_error(arm),
      "arm.yaml: sensors[0].joint = 2: this joint is rigid; spring_torque needs an elastic joint");
  EXPECT_EQ(model_error(replace(arm, ", {type: rigid}]", "]")),
            "arm.yaml: joints = (a list of 1): expected one joint per link (2)");
  EXPECT_EQ(model_error(replace(arm, "stiffness: 500", "stiffness: 0")),
            "arm.yaml: joints[0].stiffness = 0: must be > 0 [N m/rad]");
}

TEST(ModelErrors, SensorNamesMustNotClashWithTrajectoryColumns) {
  EXPECT_EQ(
      model_error(replace(kLink, "name: eps", "name: theta_dot")),
      "arm.yaml: sensors[1].name = theta_dot: clashes with an input or coordinate name of the "
      "model (trajectory columns must be unique); choose another sensor name");
}

TEST(RequestErrors, ValidRequestLoads) {
  auto dir = std::filesystem::temp_directory_path() / "flexinv_req_ok";
  std::filesystem::create_directories(dir);
  std::ofstream(dir / "link.yaml") << kLink;
  std::ofstream(dir / "req.yaml") << kReq;
  Request r = load_request_file((dir / "req.yaml").string());
  EXPECT_EQ(r.samples(), 1001);
  EXPECT_EQ(r.output_index, std::vector<int>{0});
}

TEST(RequestErrors, UnknownMethodAndLaterMethods) {
  EXPECT_EQ(request_error(replace(kReq, "method: rigid", "method: magic")),
            "req.yaml: method = magic: unknown method (expected rigid, dae, bvp or optimal)");
}

TEST(RequestErrors, OutputMustBeAPositionSensorOfTheModel) {
  std::string m = request_error(replace(kReq, "output: theta_tip", "output: theta_top"));
  EXPECT_EQ(m,
            "req.yaml: output = theta_top: 'theta_top' is not a sensor of the model "
            "(position sensors: theta_tip, eps)");
  m = request_error(replace(kReq, "output: theta_tip", "output: [theta_tip, eps]"));
  EXPECT_EQ(m,
            "req.yaml: output = (a list of 2): the path must prescribe as many outputs as the "
            "model has inputs (1)");
}

TEST(RequestErrors, MissingModelFileAndBadGrid) {
  EXPECT_EQ(request_error(replace(kReq, "model: link.yaml", "model: nolink.yaml")),
            "req.yaml: model = nolink.yaml: cannot read the model file nolink.yaml: cannot open "
            "file (does it exist and is it readable?) (relative names are resolved against the "
            "request file's directory)");
  EXPECT_EQ(request_error(replace(kReq, "sample_rate: 1000", "sample_rate: -5")),
            "req.yaml: sample_rate = -5: must be > 0 [Hz]");
  EXPECT_EQ(request_error(replace(kReq, "duration: 1.0", "duration: -1")),
            "req.yaml: path.duration = -1: must be > 0 [s]");
  std::string m = request_error(replace(kReq, "end: [0.5]", "end: [0.5, 1]"));
  EXPECT_NE(m.find("req.yaml: path.end"), std::string::npos) << m;
}

TEST(CsvFiles, QuotedHeadersAndRowErrors) {
  auto p = std::filesystem::temp_directory_path() / "flexinv_quoted.csv";
  std::ofstream(p) << "# comment\n\"t\", \"tau\"\n0, 1\n0.1, 2\n";
  Table t = read_csv(p.string());
  EXPECT_EQ(t.columns, (std::vector<std::string>{"t", "tau"}));
  EXPECT_EQ(t.data(1, 1), 2.0);
  std::ofstream(p) << "t,tau\n0,1\n0.1,x\n";
  try {
    read_csv(p.string());
    FAIL();
  } catch (const InputError& e) {
    EXPECT_EQ(std::string(e.what()),
              p.string() + ": line 3, column 'tau' = 'x': expected a finite number");
  }
}

TEST(ModelErrors, InputNamesMustNotClashWithCoordinates) {
  EXPECT_EQ(
      model_error(std::string(kLink) + "inputs: [theta]\n"),
      "arm.yaml: inputs = (a list of 1): input name 'theta' clashes with a coordinate name of "
      "the model (trajectory columns must be unique)");
}

TEST(ModelCache, OneObjectPerTextAndErrorsAreNotKept) {
  ModelCache cache(2);
  auto a = cache.load(kLink, "request 1: model");
  EXPECT_EQ(cache.load(kLink, "request 2: model"), a);  // the origin only names the first parse
  const std::string bad = replace(kLink, "L: 0.387", "L: -0.387");
  for (int i = 0; i < 2; ++i) {  // a bad model fails every time, naming its own request
    try {
      cache.load(bad, "request " + std::to_string(i) + ": model");
      ADD_FAILURE() << "no error";
    } catch (const InputError& e) {
      EXPECT_NE(std::string(e.what()).find("request " + std::to_string(i) + ": model"),
                std::string::npos)
          << e.what();
    }
  }
  cache.load(replace(kLink, "modes: 3", "modes: 2"), "b");
  cache.load(replace(kLink, "modes: 3", "modes: 1"), "c");  // capacity 2: the first is dropped
  EXPECT_NE(cache.load(kLink, "d"), a);
}

TEST(RequestErrors, MethodOptionsAreCheckedByTheMethod) {
  const std::string dae = replace(kReq, "method: rigid", "method: dae");
  EXPECT_EQ(request_error(dae + "dae: {rtol: 5}\n"),
            "req.yaml: dae.rtol = 5: must be between 1e-14 and 0.001");
  EXPECT_EQ(request_error(dae + "dae: {rtoll: 1e-9}\n"),
            "req.yaml: dae: unknown field 'rtoll' (known: atol, max_steps, rtol)");
  EXPECT_EQ(request_error(kReq + std::string("rigid: {tol: 1}\n")),
            "req.yaml: rigid = (a map): method rigid has no options");
  // A block for another method is not part of this request.
  EXPECT_NE(request_error(dae + "bvp: {tol: 1e-8}\n").find("unknown field 'bvp'"),
            std::string::npos);
}

// A key given twice: yaml-cpp keeps both and a lookup finds the first, so the second value was
// ignored without a word (a request with `method: rigid` then `method: dae` solved rigid).
TEST(RequestErrors, AKeyGivenTwiceIsRefusedWithItsLines) {
  EXPECT_EQ(request_error(std::string(kReq) + "method: dae\n"),
            "req.yaml: method is given twice (lines 2 and 6): only one may be given");
  EXPECT_EQ(model_error(replace(kLink, "modes: 3", "modes: 3\nmodes: 4")),
            "arm.yaml: modes is given twice (lines 4 and 5): only one may be given");
  EXPECT_EQ(request_error(replace(kReq, "duration: 1.0}", "duration: 1.0, duration: 2}")),
            "req.yaml: path.duration is given twice (lines 4 and 4): only one may be given");
  // the same key in two maps is two keys
  EXPECT_NO_THROW(Field::load_string("a: {x: 1}\nb: {x: 2}\n", "<t>"));
}

// An alias bomb (each level ten uses of the one before: 10^8 nodes from 300 bytes) is refused
// by the node count, not walked.
TEST(RequestErrors, ADocumentThatExpandsThroughItsAliasesIsRefused) {
  std::string y = "a0: &a0 [x, x, x, x, x, x, x, x, x, x]\n";
  for (int i = 1; i <= 8; ++i) {
    y += "a" + std::to_string(i) + ": &a" + std::to_string(i) + " [";
    for (int k = 0; k < 10; ++k) y += std::string(k ? ", " : "") + "*a" + std::to_string(i - 1);
    y += "]\n";
  }
  try {
    Field::load_string(y, "bomb.yaml");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("bomb.yaml: the document expands to more than"),
              std::string::npos)
        << e.what();
  }
  // a few aliases are fine
  EXPECT_NO_THROW(Field::load_string("a: &a [1, 2]\nb: *a\nc: *a\n", "<t>"));
}

TEST(RequestErrors, AnOutputListedTwiceIsNamed) {
  auto dir = std::filesystem::temp_directory_path() / "flexinv_req_twice";
  std::filesystem::create_directories(dir);
  std::ofstream(dir / "spong.yaml")
      << std::ifstream(std::string(FLEXINV_SOURCE_DIR) + "/examples/models/spong_2link.yaml")
             .rdbuf();
  std::ofstream(dir / "req.yaml")
      << "model: spong.yaml\nmethod: rigid\noutput: [x_tip, x_tip]\npath: {type: rest_to_rest, "
         "start: [1.5, 1.5], end: [1.0, 1.0], duration: 1}\nsample_rate: 100\n";
  try {
    load_request_file((dir / "req.yaml").string());
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("output = (a list of 2): 'x_tip' is listed twice"),
              std::string::npos)
        << e.what();
  }
}

// A long text in a message is described, not repeated (a samples CSV inline in a request was
// echoed whole: 1.9 MB of stderr for one bad cell).
TEST(RequestErrors, ALongTextIsDescribedNotEchoedInAMessage) {
  std::string csv = "t,y\n";
  for (int k = 0; k < 2000; ++k) csv += std::to_string(k) + ",0\n";
  std::string yaml = "data: |\n";
  for (size_t a = 0, b; (b = csv.find('\n', a)) != std::string::npos; a = b + 1)
    yaml += "  " + csv.substr(a, b - a + 1);
  Field f = Field::load_string(yaml, "<t>");
  try {
    f["data"].fail("bad");
    FAIL();
  } catch (const InputError& e) {
    const std::string m = e.what();
    EXPECT_LT(m.size(), 200u) << m;
    EXPECT_NE(m.find("<t>: data = (a text of"), std::string::npos) << m;
    EXPECT_NE(m.find("beginning 't,y')"), std::string::npos) << m;
  }
}

// Spreadsheet exports: a UTF-8 byte-order mark is not part of the first name; a header
// separated by semicolons is named as such; a name twice in the header is refused.
TEST(CsvFiles, ByteOrderMarkSemicolonsAndANameTwice) {
  auto p = std::filesystem::temp_directory_path() / "flexinv_bom.csv";
  std::ofstream(p) << "\xEF\xBB\xBFt,tau\n0,1\n0.1,2\n";
  EXPECT_EQ(read_csv(p.string()).columns, (std::vector<std::string>{"t", "tau"}));
  std::ofstream(p) << "t;tau\n0;1\n";
  try {
    read_csv(p.string());
    FAIL();
  } catch (const InputError& e) {
    EXPECT_EQ(std::string(e.what()),
              p.string() +
                  ": line 1: the header — a header without commas but with semicolons: "
                  "flexinv reads comma-separated values with decimal points");
  }
  std::ofstream(p) << "t,tau,tau\n0,1,1\n";
  try {
    read_csv(p.string()).require("tau");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_EQ(std::string(e.what()),
              p.string() + ": line 1: the column 'tau' appears twice in the header");
  }
}

// Holding every coordinate leaves nothing to linearise (modes --hold of them all ended in a
// segmentation fault).
TEST(ModelErrors, ModesWithEveryCoordinateHeldAreRefused) {
  auto m = load_model_text(kLink, "arm.yaml");
  EXPECT_THROW(modal_analysis(*m, m->initial_q(), {0, 1, 2, 3}), InputError);
  EXPECT_THROW(modal_analysis(*m, m->initial_q(), {7}), std::invalid_argument);
  EXPECT_EQ(modal_analysis(*m, m->initial_q(), {0}).size(), 3u);
}

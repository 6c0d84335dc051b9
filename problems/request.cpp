#include "problems/request.hpp"

#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "problems/model_io.hpp"

namespace flexinv {

const std::vector<std::string>& known_methods() {
  static const std::vector<std::string> m = {"rigid"};
  return m;
}

Eigen::Index Request::samples() const {
  return static_cast<Eigen::Index>(std::llround((t_end() - t_start()) * sample_rate)) + 1;
}

namespace {
std::string read_text(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw InputError(path + ": cannot open file (does it exist and is it readable?)");
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}
}  // namespace

Request load_request(const Field& root) {
  if (!root.is_map()) root.fail("a request must be a YAML map");
  root.only_keys({"model", "method", "output", "path", "pre_actuation", "post_actuation",
                  "sample_rate", "options", "notes"});
  Request r;
  r.origin = root.file();
  Field mf = root.required("model");
  if (mf.is_scalar()) {
    std::filesystem::path p(mf.text());
    if (p.is_relative() && root.file() != "<request>")
      p = std::filesystem::path(root.file()).parent_path() / p;
    r.model_origin = p.string();
    try {
      r.model_text = read_text(r.model_origin);
    } catch (const InputError&) {
      mf.fail(std::string("cannot read the model file ") + r.model_origin +
              " (relative names are resolved against the request file's directory)");
    }
    r.model = load_model_text(r.model_text, r.model_origin);
  } else if (mf.is_map()) {
    YAML::Emitter em;
    em << mf.node();
    r.model_text = em.c_str();
    r.model_origin = root.file() + ": model";
    r.model = load_model(mf);
  } else {
    mf.fail("expected a model file name or an inline model map");
  }
  Field meth = root.required("method");
  std::string m = meth.text();
  bool known = false;
  for (const auto& k : known_methods()) known |= (k == m);
  if (!known) {
    if (m == "dae" || m == "bvp" || m == "optimal")
      meth.fail("this method is not available in this build yet (available: rigid)");
    meth.fail("unknown method (expected rigid, dae, bvp or optimal)");
  }
  r.method = m;
  Field of = root.required("output");
  r.outputs = of.texts();
  if (static_cast<int>(r.outputs.size()) != r.model->nu())
    of.fail("the path must prescribe as many outputs as the model has inputs (" +
            std::to_string(r.model->nu()) + ")");
  for (const auto& name : r.outputs) {
    int i = r.model->sensor_index(name);
    if (i < 0) {
      std::string list;
      for (const Sensor& s : r.model->sensors())
        if (s.level == Level::position) list += (list.empty() ? "" : ", ") + s.name;
      of.fail("'" + name + "' is not a sensor of the model (position sensors: " + list + ")");
    }
    if (r.model->sensors()[i].level != Level::position)
      of.fail("'" + name + "' is a " +
              (r.model->sensors()[i].level == Level::velocity ? "velocity" : "acceleration") +
              " sensor; a path prescribes positions");
    r.output_index.push_back(i);
  }
  r.path = parse_path(root.required("path"), static_cast<int>(r.outputs.size()));
  r.pre_actuation = root.non_negative_or("pre_actuation", 0.0, "s");
  r.post_actuation = root.non_negative_or("post_actuation", 0.0, "s");
  r.sample_rate = root.positive_or("sample_rate", 1000.0, "Hz");
  if (r.samples() > 20'000'000)
    root["sample_rate"].fail("the grid would have " + std::to_string(r.samples()) +
                             " samples; at most 20 million are allowed");
  if (root.has("options")) {
    Field o = root["options"];
    o.only_keys({"replay", "replay_rtol"});
    if (o.has("replay")) r.replay = o["replay"].boolean();
    if (o.has("replay_rtol")) r.replay_rtol = o["replay_rtol"].in_range(1e-14, 1e-3);
  }
  return r;
}

Request load_request_file(const std::string& path) { return load_request(Field::load_file(path)); }

Request load_request_text(const std::string& text, const std::string& origin) {
  return load_request(Field::load_string(text, origin));
}

}  // namespace flexinv

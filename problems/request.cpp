#include "problems/request.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>

#include "problems/limits.hpp"
#include "problems/model_io.hpp"
#include "problems/text.hpp"
#include "problems/urdf_io.hpp"

namespace flexinv {

double Request::sample_count() const { return std::round((t_end() - t_start()) * sample_rate) + 1; }

Eigen::Index Request::samples() const { return static_cast<Eigen::Index>(sample_count()); }

std::shared_ptr<const Model> ModelCache::load(const std::string& text, const std::string& origin) {
  // By text alone: the origin only names the model in the errors of its first parse.
  const std::string& key = text;
  {
    std::lock_guard<std::mutex> lk(mu_);
    for (auto it = models_.begin(); it != models_.end(); ++it)
      if (it->first == key) {
        models_.splice(models_.begin(), models_, it);
        return models_.front().second;
      }
  }
  std::shared_ptr<const Model> m = load_model_text(text, origin);  // may throw: nothing cached
  std::lock_guard<std::mutex> lk(mu_);
  models_.emplace_front(key, m);
  while (models_.size() > capacity_) models_.pop_back();
  return m;
}

namespace {
YAML::Node parse_part(const std::string& text, const std::string& origin, const std::string& what) {
  try {
    YAML::Node n = YAML::Load(text);
    reject_repeated_keys(n, origin + ": " + what);
    return n;
  } catch (const YAML::ParserException& e) {
    throw InputError(origin + ": " + what + ": YAML syntax error at line " +
                     std::to_string(e.mark.line + 1) + ": " + e.msg);
  }
}

// The grid's size, in floating point before anything is allocated: finite, within the sample
// limit, and more than a handful of samples on the path itself.
void check_grid(const Request& r, const Field& root) {
  const std::string where = root.where() + ": the grid from t = " + num_text(r.t_start()) + " to " +
                            num_text(r.t_end()) + " s at sample_rate = " + num_text(r.sample_rate) +
                            " Hz";
  checked_count(r.sample_count(), 1, resource_limits().max_samples, "samples", where,
                "lower sample_rate, the path's duration or pre/post_actuation");
  const double on_path = std::floor(r.path->duration() * r.sample_rate) + 1;
  if (!(on_path >= kMinPathSamples))
    throw InputError(where + ": the path (" + num_text(r.path->duration()) + " s) gets " +
                     num_text(on_path) + " sample(s); at least " + std::to_string(kMinPathSamples) +
                     " are needed for a trajectory (raise sample_rate or the duration)");
}

// Everything but the model: method, outputs, path, grid, options.
Request load_request_core(const Field& root, const std::string& model_text,
                          const std::string& model_origin, ModelCache* cache = nullptr) {
  Request r;
  r.origin = root.file();
  r.model_text = model_text;
  r.model_origin = model_origin;
  r.model =
      cache ? cache->load(model_text, model_origin) : load_model_text(model_text, model_origin);
  r.method = root.required("method").text();
  if (root.has(r.method)) r.method_options = YAML::Clone(root[r.method].node());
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
    if (std::count(r.output_index.begin(), r.output_index.end(), i) > 0)
      of.fail("'" + name + "' is listed twice: each output is prescribed once, one per input");
    r.output_index.push_back(i);
  }
  r.path = parse_path(root.required("path"), static_cast<int>(r.outputs.size()));
  r.pre_actuation = root.non_negative_or("pre_actuation", 0.0, "s");
  r.post_actuation = root.non_negative_or("post_actuation", 0.0, "s");
  r.sample_rate = root.positive_or("sample_rate", 1000.0, "Hz");
  check_grid(r, root);
  if (root.has("options")) {
    Field o = root["options"];
    o.only_keys({"replay", "replay_rtol", "replay_max_steps", "time_limit"});
    if (o.has("replay_max_steps")) r.replay_max_steps = o["replay_max_steps"].integer_at_least(1);
    if (o.has("time_limit")) r.time_limit = o["time_limit"].non_negative("s");
    if (o.has("replay")) r.replay = o["replay"].boolean();
    if (o.has("replay_rtol")) r.replay_rtol = o["replay_rtol"].in_range(1e-14, 1e-3);
  }
  return r;
}

}  // namespace

RequestParts request_parts(const Field& root) {
  if (!root.is_map()) root.fail("a request must be a YAML map");
  RequestParts p;
  p.method = root.required("method").text();
  // Besides the common keys, one block of options named after the method (`dae: {...}`).
  std::set<std::string> keys = {"model",          "method",      "output",  "path", "pre_actuation",
                                "post_actuation", "sample_rate", "options", "notes"};
  keys.insert(p.method);
  root.only_keys(keys);
  const std::filesystem::path dir = root.file().empty() || root.file()[0] == '<'
                                        ? std::filesystem::path()
                                        : std::filesystem::path(root.file()).parent_path();
  Field mf = root.required("model");
  if (mf.is_scalar()) {
    std::filesystem::path mp(mf.text());
    if (mp.is_relative() && !dir.empty()) mp = dir / mp;
    p.model_origin = mp.string();
    try {
      p.model_yaml = read_text_file(p.model_origin);
    } catch (const InputError& e) {
      mf.fail(std::string("cannot read the model file ") + e.what() +
              " (relative names are resolved against the request file's directory)");
    }
    p.model_yaml = embed_urdf(p.model_yaml, p.model_origin, mp.parent_path());
  } else if (mf.is_map()) {
    YAML::Emitter em;
    em << mf.node();
    p.model_yaml = em.c_str();
    p.model_origin = root.file() + ": model";
    if (!dir.empty()) p.model_yaml = embed_urdf(p.model_yaml, p.model_origin, dir);
  } else {
    mf.fail("expected a model file name or an inline model map");
  }
  p.outputs = root.required("output").texts();
  Field pf = root.required("path");
  if (!pf.is_map()) pf.fail("expected a map with a 'type' field");
  YAML::Node path = YAML::Clone(pf.node());
  // A samples file is read into the request (`data:`, its name kept in `file:` for messages) so
  // that the request means the same wherever it is parsed (a server, the store) and its hash
  // covers the file's content. A file that cannot be read is left to the path's parser to report.
  if (path["file"] && path["file"].IsScalar() && !path["data"]) {
    std::filesystem::path f(path["file"].Scalar());
    if (f.is_relative() && !root.file().empty() && root.file()[0] != '<')
      path["file"] = std::filesystem::absolute(dir / f).lexically_normal().string();
    try {
      path["data"] =
          read_bounded_file(path["file"].Scalar(), resource_limits().max_csv_bytes, "CSV");
    } catch (const InputError&) {  // (the parser says why, naming the field)
    }
  }
  YAML::Emitter pe;
  pe << path;
  p.path_yaml = pe.c_str();
  p.pre_actuation = root.number_or("pre_actuation", 0.0, "s");
  p.post_actuation = root.number_or("post_actuation", 0.0, "s");
  p.sample_rate = root.number_or("sample_rate", 1000.0, "Hz");
  if (root.has("options")) {
    YAML::Emitter oe;
    oe << root["options"].node();
    p.options_yaml = oe.c_str();
  }
  if (root.has(p.method)) {
    YAML::Emitter me;
    me << root[p.method].node();
    p.method_options_yaml = me.c_str();
  }
  return p;
}

Request parse_request_parts(const RequestParts& p, const std::string& origin, ModelCache* cache) {
  YAML::Node root(YAML::NodeType::Map);
  root["method"] = p.method;
  if (p.outputs.size() == 1) {
    root["output"] = p.outputs[0];
  } else {
    for (const auto& o : p.outputs) root["output"].push_back(o);
  }
  root["path"] = parse_part(p.path_yaml, origin, "path");
  root["pre_actuation"] = p.pre_actuation;
  root["post_actuation"] = p.post_actuation;
  root["sample_rate"] = p.sample_rate;
  if (!p.options_yaml.empty()) root["options"] = parse_part(p.options_yaml, origin, "options");
  if (!p.method_options_yaml.empty())
    root[p.method] = parse_part(p.method_options_yaml, origin, p.method);
  return load_request_core(Field(root, origin), p.model_yaml, p.model_origin, cache);
}

bool yaml_may_name(const std::string& text, const std::string& key) {
  return text.find(key) != std::string::npos || text.find('\\') != std::string::npos;
}

double time_limit_of(const RequestParts& p, const std::string& origin) {
  if (!yaml_may_name(p.options_yaml, "time_limit")) return 0;
  YAML::Node root(YAML::NodeType::Map);
  root["options"] = parse_part(p.options_yaml, origin, "options");
  const Field o = Field(root, origin)["options"];
  return o.is_map() && o.has("time_limit") ? o["time_limit"].non_negative("s") : 0.0;
}

std::string canonical_text(const RequestParts& p) {
  // Numbers with 17 significant digits: equal requests give equal text, and vice versa.
  char num[3][40];
  std::snprintf(num[0], sizeof num[0], "%.17g", p.pre_actuation);
  std::snprintf(num[1], sizeof num[1], "%.17g", p.post_actuation);
  std::snprintf(num[2], sizeof num[2], "%.17g", p.sample_rate);
  std::string s =
      "flexinv-request-v1\nmodel:\n" + p.model_yaml + "\nmethod: " + p.method + "\noutputs:";
  for (const auto& o : p.outputs) s += " " + o;
  s += "\npath:\n" + p.path_yaml + "\npre: " + num[0] + "\npost: " + num[1] + "\nrate: " + num[2] +
       "\noptions:\n" + p.options_yaml + "\n";
  // (Appended only when present, so that the hashes of requests without one stay as they were.)
  if (!p.method_options_yaml.empty()) s += p.method + ":\n" + p.method_options_yaml + "\n";
  return s;
}

}  // namespace flexinv

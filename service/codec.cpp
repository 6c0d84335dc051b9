#include "service/codec.hpp"

#include <yaml-cpp/yaml.h>

#include <openssl/evp.h>

#include <cstdio>

#include "problems/errors.hpp"

namespace flexinv::service {

std::string sha256_hex(const std::string& text) {
  unsigned char md[EVP_MAX_MD_SIZE];
  unsigned int len = 0;
  EVP_Digest(text.data(), text.size(), md, &len, EVP_sha256(), nullptr);
  std::string hex(2 * len, '0');
  static const char* digits = "0123456789abcdef";
  for (unsigned i = 0; i < len; ++i) {
    hex[2 * i] = digits[md[i] >> 4];
    hex[2 * i + 1] = digits[md[i] & 15];
  }
  return hex;
}

std::string request_hash(const RequestParts& parts) { return sha256_hex(canonical_text(parts)); }

std::string model_hash(const std::string& model_yaml) {
  try {
    YAML::Emitter e;
    e << YAML::Load(model_yaml);
    return sha256_hex(e.c_str());
  } catch (const YAML::Exception&) {
    return sha256_hex(model_yaml);
  }
}

void to_msg(const RequestParts& p, flexinv_msgs::Request& m) {
  m.model_yaml(p.model_yaml);
  m.method(p.method);
  m.outputs(p.outputs);
  m.path_yaml(p.path_yaml);
  m.pre_actuation(p.pre_actuation);
  m.post_actuation(p.post_actuation);
  m.sample_rate(p.sample_rate);
  m.options_yaml(p.options_yaml);
  m.method_options_yaml(p.method_options_yaml);
}

RequestParts from_msg(const flexinv_msgs::Request& m) {
  RequestParts p;
  p.model_yaml = m.model_yaml();
  p.model_origin = "request " + m.request_id() + ": model";
  p.method = m.method();
  p.outputs = m.outputs();
  p.path_yaml = m.path_yaml();
  p.pre_actuation = m.pre_actuation();
  p.post_actuation = m.post_actuation();
  p.sample_rate = m.sample_rate();
  p.options_yaml = m.options_yaml();
  p.method_options_yaml = m.method_options_yaml();
  return p;
}

Table2D table_of(const Trajectory& tr) { return {tr.columns(), tr.units(), tr.table()}; }

void to_msg(const Table2D& t, const std::string& name, flexinv_msgs::Matrix& m) {
  m.name(name);
  m.rows(static_cast<uint32_t>(t.data.rows()));
  m.cols(static_cast<uint32_t>(t.data.cols()));
  m.columns(t.columns);
  m.units(t.units);
  std::vector<double>& d = m.data();
  d.resize(static_cast<size_t>(t.data.size()));
  // row-major
  Eigen::Map<Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(
      d.data(), t.data.rows(), t.data.cols()) = t.data;
}

Table2D from_msg(const flexinv_msgs::Matrix& m) {
  const size_t rows = m.rows(), cols = m.cols();
  if (m.data().size() != rows * cols || m.columns().size() != cols)
    throw InputError("matrix '" + m.name() + "': shape " + std::to_string(rows) + " x " +
                     std::to_string(cols) + " does not match " + std::to_string(m.data().size()) +
                     " values and " + std::to_string(m.columns().size()) + " column names");
  Table2D t;
  t.columns = m.columns();
  t.units = m.units();
  t.data = Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(
      m.data().data(), static_cast<Eigen::Index>(rows), static_cast<Eigen::Index>(cols));
  return t;
}

void to_msg(const Summary& s, flexinv_msgs::SummaryNumbers& m) {
  m.method(s.method);
  m.termination(termination_name(s.termination));
  m.t_start(s.t_start);
  m.t_end(s.t_end);
  m.sample_rate_hz(s.sample_rate_hz);
  m.samples(static_cast<uint32_t>(s.samples));
  m.solve_time_s(s.solve_time_s);
  m.replay_time_s(s.replay_time_s);
  m.residual_max(s.residual_max);
  m.path_error_max(s.path_error_max);
  m.replay_error_max(s.replay_error_max);
  m.peak_inputs(s.peak_inputs);
  m.rms_inputs(s.rms_inputs);
  std::vector<std::string> names;
  std::vector<double> values;
  for (const auto& [k, v] : s.extra) names.push_back(k), values.push_back(v);
  m.extra_names(names);
  m.extra_values(values);
}

Summary summary_of(const flexinv_msgs::Reply& r, const std::vector<std::string>& outputs) {
  const flexinv_msgs::SummaryNumbers& m = r.summary();
  Summary s;
  s.method = m.method();
  s.termination = termination_from_name(m.termination());
  if (r.status() != "ok" && s.usable()) s.termination = Termination::not_solved;
  s.message = r.message();
  s.outputs = outputs;
  s.t_start = m.t_start();
  s.t_end = m.t_end();
  s.sample_rate_hz = m.sample_rate_hz();
  s.samples = m.samples();
  s.solve_time_s = m.solve_time_s();
  s.replay_time_s = m.replay_time_s();
  s.residual_max = m.residual_max();
  s.path_error_max = m.path_error_max();
  s.replay_error_max = m.replay_error_max();
  s.peak_inputs = m.peak_inputs();
  s.rms_inputs = m.rms_inputs();
  for (size_t i = 0; i < m.extra_names().size() && i < m.extra_values().size(); ++i)
    s.extra[m.extra_names()[i]] = m.extra_values()[i];
  return s;
}

}  // namespace flexinv::service

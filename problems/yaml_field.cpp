#include "problems/yaml_field.hpp"

#include "problems/limits.hpp"
#include "problems/text.hpp"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <map>
#include <sstream>

namespace flexinv {

namespace {
std::string with_unit(const std::string& unit) { return unit.empty() ? "" : " [" + unit + "]"; }

/// The nodes a document may expand to through its aliases (a 16 MiB file has fewer without).
constexpr size_t kMaxNodes = size_t(16) << 20;

void reject_repeated_keys_below(const YAML::Node& n, const std::string& origin,
                                const std::string& path, size_t& visits) {
  if (++visits > kMaxNodes)
    throw InputError(origin + ": the document expands to more than " + std::to_string(kMaxNodes) +
                     " nodes through its aliases (anchors & used again by *): write it out");
  auto child = [&](const std::string& key) { return path.empty() ? key : path + "." + key; };
  if (n.IsSequence()) {
    for (size_t i = 0; i < n.size(); ++i)
      reject_repeated_keys_below(n[i], origin, path + "[" + std::to_string(i) + "]", visits);
  } else if (n.IsMap()) {
    std::map<std::string, int> line_of;  // scalar key -> its line
    for (auto it = n.begin(); it != n.end(); ++it) {
      std::string key = it->first.IsScalar() ? it->first.Scalar() : std::string();
      if (it->first.IsScalar()) {
        const int line = it->first.Mark().line + 1;
        if (auto [at, fresh] = line_of.emplace(key, line); !fresh)
          throw InputError(origin + ": " + child(key) + " is given twice (lines " +
                           std::to_string(at->second) + " and " + std::to_string(line) +
                           "): only one may be given");
      }
      reject_repeated_keys_below(it->second, origin, child(key.empty() ? "?" : key), visits);
    }
  }
}
}  // namespace

std::string read_text_file(const std::string& path) {
  return read_bounded_file(path, resource_limits().max_yaml_bytes, "YAML");
}

void reject_repeated_keys(const YAML::Node& root, const std::string& origin) {
  size_t visits = 0;
  reject_repeated_keys_below(root, origin, "", visits);
}

Field Field::load_file(const std::string& file) { return load_string(read_text_file(file), file); }

Field Field::load_string(const std::string& text, const std::string& origin) {
  try {
    YAML::Node n = YAML::Load(text);
    if (!n.IsDefined() || n.IsNull()) throw InputError(origin + ": the document is empty");
    reject_repeated_keys(n, origin);
    return Field(n, origin, "");
  } catch (const YAML::ParserException& e) {
    throw InputError(origin + ": YAML syntax error at line " + std::to_string(e.mark.line + 1) +
                     ", column " + std::to_string(e.mark.column + 1) + ": " + e.msg);
  }
}

std::string Field::child_path(const std::string& key) const {
  return path_.empty() ? key : path_ + "." + key;
}

std::string Field::where() const { return path_.empty() ? file_ : file_ + ": " + path_; }

std::string Field::value_text() const {
  if (!node_.IsDefined() || node_.IsNull()) return "(missing)";
  if (node_.IsScalar()) {  // (a long text, e.g. a CSV's samples inline, only described)
    const std::string& s = node_.Scalar();
    const auto lines = std::count(s.begin(), s.end(), '\n');
    if (s.size() <= 80 && lines == 0) return s;
    return "(a text of " + format_bytes(static_cast<double>(s.size())) +
           (lines ? ", " + std::to_string(lines + (s.back() != '\n')) + " lines" : "") +
           ", beginning '" + s.substr(0, std::min(s.find('\n'), size_t(40))) + "')";
  }
  if (node_.IsSequence()) return "(a list of " + std::to_string(node_.size()) + ")";
  return "(a map)";
}

void Field::fail(const std::string& what) const {
  if (!node_.IsDefined() || node_.IsNull()) throw InputError(where() + ": " + what);
  throw InputError(where() + " = " + value_text() + ": " + what);
}

bool Field::has(const std::string& key) const {
  if (!node_.IsMap()) return false;
  YAML::Node c = node_[key];
  return c.IsDefined() && !c.IsNull();
}

Field Field::operator[](const std::string& key) const {
  if (!node_.IsMap()) fail("expected a map with the key '" + key + "'");
  return Field(node_[key], file_, child_path(key));
}

Field Field::required(const std::string& key) const {
  Field c = (*this)[key];
  if (!c.defined()) throw InputError(where() + ": missing required field '" + key + "'");
  return c;
}

Field Field::at(size_t i) const {
  if (!node_.IsSequence()) fail("expected a list");
  return Field(node_[i], file_, path_ + "[" + std::to_string(i) + "]");
}

std::vector<Field> Field::items() const {
  if (!node_.IsSequence()) fail("expected a list");
  std::vector<Field> out;
  for (size_t i = 0; i < node_.size(); ++i) out.push_back(at(i));
  return out;
}

double Field::number(const std::string& unit) const {
  if (!defined()) fail("a number is required" + with_unit(unit));
  if (!node_.IsScalar()) fail("expected a number" + with_unit(unit));
  const std::string& s = node_.Scalar();
  size_t used = 0;
  double x = 0;
  try {
    x = std::stod(s, &used);
  } catch (...) {
    used = 0;
  }
  while (used < s.size() && std::isspace(static_cast<unsigned char>(s[used]))) ++used;
  if (used != s.size() || s.empty()) {
    fail("expected a number" + with_unit(unit) +
         " (units are SI and implied; write 0.387, not '387 mm')");
  }
  if (!std::isfinite(x)) fail("must be finite" + with_unit(unit));
  return x;
}

double Field::positive(const std::string& unit) const {
  double x = number(unit);
  if (!(x > 0)) fail("must be > 0" + with_unit(unit));
  return x;
}

double Field::non_negative(const std::string& unit) const {
  double x = number(unit);
  if (!(x >= 0)) fail("must be >= 0" + with_unit(unit));
  return x;
}

double Field::in_range(double lo, double hi, const std::string& unit) const {
  double x = number(unit);
  if (!(x >= lo && x <= hi)) {
    if (std::isinf(hi) && !std::isinf(lo))  // a lower bound only: "between 0 and inf" reads odd
      fail("must be >= " + num_text(lo, 12) + with_unit(unit));
    fail("must be between " + num_text(lo, 12) + " and " + num_text(hi, 12) + with_unit(unit));
  }
  return x;
}

int Field::integer() const {
  double x = number();
  if (std::floor(x) != x || std::abs(x) > 1e9) fail("expected a whole number");
  return static_cast<int>(x);
}

int Field::integer_at_least(int lo) const {
  int k = integer();
  if (k < lo) fail("must be a whole number >= " + std::to_string(lo));
  return k;
}

bool Field::boolean() const {
  if (!defined() || !node_.IsScalar()) fail("expected true or false");
  const std::string& s = node_.Scalar();
  if (s == "true" || s == "True" || s == "yes") return true;
  if (s == "false" || s == "False" || s == "no") return false;
  fail("expected true or false");
}

std::string Field::text() const {
  if (!defined()) fail("a text value is required");
  if (!node_.IsScalar()) fail("expected a text value");
  return node_.Scalar();
}

std::string Field::one_of(const std::vector<std::string>& choices) const {
  std::string s = text();
  for (const auto& c : choices)
    if (c == s) return s;
  fail("expected one of: " + join(choices));
}

std::vector<double> Field::numbers(const std::string& unit) const {
  if (defined() && node_.IsScalar()) return {number(unit)};
  std::vector<double> out;
  for (const Field& f : items()) out.push_back(f.number(unit));
  return out;
}

std::vector<std::string> Field::texts() const {
  if (defined() && node_.IsScalar()) return {text()};
  std::vector<std::string> out;
  for (const Field& f : items()) out.push_back(f.text());
  return out;
}

double Field::number_or(const std::string& key, double fallback, const std::string& unit) const {
  return has(key) ? (*this)[key].number(unit) : fallback;
}
double Field::positive_or(const std::string& key, double fallback, const std::string& unit) const {
  return has(key) ? (*this)[key].positive(unit) : fallback;
}
double Field::non_negative_or(const std::string& key, double fallback,
                              const std::string& unit) const {
  return has(key) ? (*this)[key].non_negative(unit) : fallback;
}

void Field::only_keys(const std::set<std::string>& known) const {
  if (!node_.IsMap()) fail("expected a map");
  for (auto it = node_.begin(); it != node_.end(); ++it) {
    // (a key can be any YAML node: `? {a: b}` or `[1]: x`; found by fuzzing, tests/fuzz/)
    if (!it->first.IsScalar()) fail("every key must be a name (found a list or map as a key)");
    std::string k = it->first.Scalar();
    if (!known.count(k)) {
      std::vector<std::string> v(known.begin(), known.end());
      throw InputError(where() + ": unknown field '" + k + "' (known: " + join(v) + ")");
    }
  }
}

}  // namespace flexinv

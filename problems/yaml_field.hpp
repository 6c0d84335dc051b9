// Checked access to YAML documents. A Field is a node together with the file it came from and its
// dotted path inside the document, so that every rejection reads
//   "arm.yaml: parameters.E = -3e9: must be > 0 [Pa]".
#pragma once

#include <yaml-cpp/yaml.h>

#include <set>
#include <string>
#include <vector>

#include "problems/errors.hpp"

namespace flexinv {

/// The whole file as text; throws InputError naming the file when it cannot be read, is not a
/// regular file or is larger than the YAML file limit (problems/limits.hpp).
std::string read_text_file(const std::string& path);

/// Rejects a key given twice in one map of the document: yaml-cpp keeps both and every lookup
/// finds the first, so a second `method: dae` would be ignored without a word. InputError
/// "<origin>: method is given twice (lines 2 and 5): only one may be given". Visits every node (an
/// alias's target once per use), at most 16 Mi of them: a document that expands beyond through
/// its aliases (an alias bomb) is refused here rather than walked for minutes later.
void reject_repeated_keys(const YAML::Node& root, const std::string& origin);

class Field {
 public:
  Field(YAML::Node node, std::string file, std::string path = "")
      : node_(std::move(node)), file_(std::move(file)), path_(std::move(path)) {}

  /// Parses a whole YAML file; a syntax error names the file and line.
  static Field load_file(const std::string& file);
  /// Parses YAML text; `origin` names it in messages (a file name or "<request>").
  static Field load_string(const std::string& text, const std::string& origin);

  const YAML::Node& node() const { return node_; }
  const std::string& file() const { return file_; }
  const std::string& path() const { return path_; }
  bool defined() const { return node_.IsDefined() && !node_.IsNull(); }
  bool is_map() const { return node_.IsMap(); }
  bool is_sequence() const { return node_.IsSequence(); }
  bool is_scalar() const { return node_.IsScalar(); }
  size_t size() const { return node_.size(); }

  bool has(const std::string& key) const;
  /// Child of a map (undefined if absent); throws if this node is not a map.
  Field operator[](const std::string& key) const;
  /// Child that must be present.
  Field required(const std::string& key) const;
  /// Element of a sequence.
  Field at(size_t i) const;
  std::vector<Field> items() const;  ///< elements of a sequence (throws if not a sequence)

  /// "file: path = value: what" — the standard message for this field.
  [[noreturn]] void fail(const std::string& what) const;
  std::string where() const;       ///< "file: path"
  std::string value_text() const;  ///< the scalar as written, or a short description

  double number(const std::string& unit = "") const;
  double positive(const std::string& unit = "") const;                        ///< > 0
  double non_negative(const std::string& unit = "") const;                    ///< >= 0
  double in_range(double lo, double hi, const std::string& unit = "") const;  ///< lo <= x <= hi
  int integer() const;
  int integer_at_least(int lo) const;
  bool boolean() const;
  std::string text() const;
  std::string one_of(const std::vector<std::string>& choices) const;
  std::vector<double> numbers(const std::string& unit = "") const;
  std::vector<std::string> texts() const;

  double number_or(const std::string& key, double fallback, const std::string& unit = "") const;
  double positive_or(const std::string& key, double fallback, const std::string& unit = "") const;
  double non_negative_or(const std::string& key, double fallback,
                         const std::string& unit = "") const;

  /// Rejects keys of this map that are not in `known` (catches misspelt fields).
  void only_keys(const std::set<std::string>& known) const;

 private:
  std::string child_path(const std::string& key) const;
  YAML::Node node_;
  std::string file_;
  std::string path_;
};

}  // namespace flexinv

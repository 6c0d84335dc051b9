#include "problems/signal.hpp"

#include <algorithm>
#include <cctype>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <sstream>

#include "problems/errors.hpp"
#include "problems/limits.hpp"

namespace flexinv {

std::string trim_csv_cell(const std::string& s) {
  size_t a = s.find_first_not_of(" \t\r"), b = s.find_last_not_of(" \t\r");
  if (a == std::string::npos) return "";
  std::string r = s.substr(a, b - a + 1);
  if (r.size() >= 2 && r.front() == '"' && r.back() == '"') r = r.substr(1, r.size() - 2);
  return r;
}

std::vector<std::string> split_csv_line(const std::string& line) {
  std::vector<std::string> out;
  std::stringstream ss(line);
  std::string cell;
  while (std::getline(ss, cell, ',')) out.push_back(trim_csv_cell(cell));
  if (!line.empty() && line.back() == ',') out.push_back("");
  return out;
}

int header_index(const std::vector<std::string>& header, const std::string& name) {
  const auto it = std::find(header.begin(), header.end(), name);
  if (it == header.end()) return -1;
  if (std::find(it + 1, header.end(), name) != header.end()) return -2;
  return static_cast<int>(it - header.begin());
}

int Table::find(const std::string& name) const {
  const int i = header_index(columns, name);
  if (i == -2)
    throw InputError(origin + ": line " + std::to_string(header_line) + ": the column " +
                     shown_cell(name) + " appears twice in the header");
  return i;
}

int Table::require(const std::string& name) const {
  int i = find(name);
  if (i >= 0) return i;
  throw InputError(origin + ": no column '" + name +
                   "' (columns present: " + shown_header(columns) + ")" + missing_hint(name));
}

std::string Table::missing_hint(const std::string& name) const {
  if (std::find(commented_header.begin(), commented_header.end(), name) == commented_header.end())
    return "";
  return "; line " + std::to_string(commented_header_line) +
         " names it but starts with '#', so it was read as a comment (numpy.savetxt writes its "
         "header so by default): remove the '#', e.g. savetxt(..., comments='')";
}

bool read_csv_cells(const std::string& path, CsvCells& out, std::string& why) {
  if (!bounded_regular_file(path, resource_limits().max_csv_bytes, why)) return false;
  std::ifstream in(path);
  if (!in) {
    why = "cannot open file (does it exist and is it readable?)";
    return false;
  }
  parse_csv_cells(in, out);
  return true;
}

void parse_csv_cells(std::istream& in, CsvCells& out) {
  out = CsvCells();
  std::string line;
  int lineno = 0;
  while (std::getline(in, line)) {
    ++lineno;
    if (lineno == 1 && line.rfind("\xEF\xBB\xBF", 0) == 0)
      line.erase(0, 3);  // (Excel's UTF-8 mark)
    const std::string s = trim_csv_cell(line);
    if (s.empty()) continue;
    if (s[0] == '#') {
      if (out.header_line == 0) {
        std::vector<std::string> names = split_csv_line(s.substr(1));
        for (std::string& n : names) n = trim_csv_cell(n);
        out.commented_header = std::move(names);
        out.commented_header_line = lineno;
      }
      continue;
    }
    if (out.header_line == 0) {
      out.header = split_csv_line(line);
      out.header_line = lineno;
      continue;
    }
    out.rows.push_back(split_csv_line(line));
    out.line.push_back(lineno);
  }
}

std::string shown_cell(const std::string& cell) {
  if (cell.empty()) return "(empty)";
  if (cell.size() > 24) return "(" + std::to_string(cell.size()) + " characters)";
  for (char c : cell)
    if (!std::isalnum(static_cast<unsigned char>(c)) && !std::strchr("+-._ ()[]/", c))
      return "(" + std::to_string(cell.size()) + " characters)";
  return "'" + cell + "'";
}

std::string shown_header(const std::vector<std::string>& header) {
  std::string s;
  for (size_t k = 0; k < header.size(); ++k) {
    const std::string c = shown_cell(header[k]);
    s += (k ? ", " : "") + (c.front() == '\'' ? header[k] : c);  // plain names unquoted
  }
  return s;
}

std::string separator_hint(const std::vector<std::string>& header) {
  // One name holding another separator: a file of another locale or a spreadsheet's export.
  if (header.size() == 1)
    for (const char* sep : {";", "\t"})
      if (header[0].find(sep) != std::string::npos)
        return std::string(" — a header without commas but with ") +
               (*sep == ';' ? "semicolons" : "tabs") +
               ": flexinv reads comma-separated values with decimal points";
  return "";
}

Table read_csv(const std::string& path) {
  CsvCells cells;
  std::string why;
  if (!read_csv_cells(path, cells, why)) throw InputError(path + ": " + why);
  if (cells.header.empty()) throw InputError(path + ": empty file (expected a header row)");
  Table t;
  t.origin = path;
  t.columns = cells.header;
  t.commented_header = cells.commented_header;
  t.commented_header_line = cells.commented_header_line;
  if (const std::string hint = separator_hint(t.columns); !hint.empty())
    throw InputError(path + ": line " + std::to_string(cells.header_line) + ": the header" + hint);
  t.header_line = cells.header_line;
  for (const auto& c : t.columns)
    if (c.empty())
      throw InputError(path + ": line " + std::to_string(cells.header_line) +
                       ": empty column name in the header");
  t.data.resize(static_cast<Eigen::Index>(cells.rows.size()),
                static_cast<Eigen::Index>(t.columns.size()));
  for (size_t i = 0; i < cells.rows.size(); ++i) {
    const std::vector<std::string>& row = cells.rows[i];
    const int lineno = cells.line[i];
    if (row.size() != t.columns.size())
      throw InputError(path + ": line " + std::to_string(lineno) + ": " +
                       std::to_string(row.size()) + " values, header has " +
                       std::to_string(t.columns.size()) + " columns");
    for (size_t c = 0; c < row.size(); ++c) {
      char* end = nullptr;
      const double x = std::strtod(row[c].c_str(), &end);
      if (row[c].empty() || *end != '\0' || !std::isfinite(x))
        throw InputError(path + ": line " + std::to_string(lineno) + ", column " +
                         shown_cell(t.columns[c]) + " = " + shown_cell(row[c]) +
                         ": expected a finite number");
      t.data(static_cast<Eigen::Index>(i), static_cast<Eigen::Index>(c)) = x;
    }
  }
  return t;
}

void write_csv(const std::string& path, const std::vector<std::string>& columns,
               const Eigen::MatrixXd& data) {
  FILE* f = std::fopen(path.c_str(), "w");
  if (!f) throw InputError(path + ": cannot write file");
  for (size_t c = 0; c < columns.size(); ++c)
    std::fprintf(f, "%s%s", c ? "," : "", columns[c].c_str());
  std::fprintf(f, "\n");
  // Rows formatted with std::to_chars (the same text as printf's %.17g, several times faster:
  // formatting was a third of `flexinv solve` on large grids).
  std::string line;
  char num[32];
  for (Eigen::Index i = 0; i < data.rows(); ++i) {
    line.clear();
    for (Eigen::Index c = 0; c < data.cols(); ++c) {
      if (c) line += ',';
      const auto res =
          std::to_chars(num, num + sizeof num, data(i, c), std::chars_format::general, 17);
      line.append(num, res.ptr);
    }
    line += '\n';
    std::fwrite(line.data(), 1, line.size(), f);
  }
  if (std::fclose(f) != 0) throw InputError(path + ": write failed (disk full?)");
}

Interpolation parse_interpolation(const std::string& s) {
  if (s == "zoh") return Interpolation::zoh;
  if (s == "linear") return Interpolation::linear;
  if (s == "cubic") return Interpolation::cubic;
  throw InputError("interpolation '" + s + "': expected one of zoh, linear, cubic");
}

SampledSignal::SampledSignal(Eigen::VectorXd t, Eigen::MatrixXd values, Interpolation kind,
                             const std::string& origin)
    : t_(std::move(t)), u_(std::move(values)), kind_(kind) {
  if (t_.size() < 2 || u_.rows() != t_.size())
    throw InputError(origin + ": a sampled signal needs at least 2 samples");
  for (Eigen::Index i = 1; i < t_.size(); ++i)
    if (!(t_[i] > t_[i - 1]))
      throw InputError(origin + ": time must increase strictly; sample " + std::to_string(i + 1) +
                       " has t = " + std::to_string(t_[i]) + " after " + std::to_string(t_[i - 1]));
  if (kind_ == Interpolation::cubic) {
    // Monotone (Fritsch–Carlson) Hermite slopes: no overshoot between samples.
    const Eigen::Index n = t_.size();
    m_.resize(n, u_.cols());
    for (Eigen::Index c = 0; c < u_.cols(); ++c) {
      std::vector<double> d(n - 1);
      for (Eigen::Index i = 0; i + 1 < n; ++i)
        d[i] = (u_(i + 1, c) - u_(i, c)) / (t_[i + 1] - t_[i]);
      m_(0, c) = d[0];
      m_(n - 1, c) = d[n - 2];
      for (Eigen::Index i = 1; i + 1 < n; ++i)
        m_(i, c) = (d[i - 1] * d[i] <= 0) ? 0.0 : 2.0 / (1.0 / d[i - 1] + 1.0 / d[i]);
    }
  }
}

void SampledSignal::eval(double t, double* out) const {
  const Eigen::Index n = t_.size();
  if (t <= t_[0]) {
    for (Eigen::Index c = 0; c < u_.cols(); ++c) out[c] = u_(0, c);
    return;
  }
  if (t >= t_[n - 1]) {
    for (Eigen::Index c = 0; c < u_.cols(); ++c) out[c] = u_(n - 1, c);
    return;
  }
  Eigen::Index i = std::upper_bound(t_.data(), t_.data() + n, t) - t_.data() - 1;
  const double h = t_[i + 1] - t_[i], s = (t - t_[i]) / h;
  for (Eigen::Index c = 0; c < u_.cols(); ++c) {
    switch (kind_) {
      case Interpolation::zoh:
        out[c] = u_(i, c);
        break;
      case Interpolation::linear:
        out[c] = (1 - s) * u_(i, c) + s * u_(i + 1, c);
        break;
      case Interpolation::cubic: {
        double h00 = (1 + 2 * s) * (1 - s) * (1 - s), h10 = s * (1 - s) * (1 - s);
        double h01 = s * s * (3 - 2 * s), h11 = s * s * (s - 1);
        out[c] = h00 * u_(i, c) + h10 * h * m_(i, c) + h01 * u_(i + 1, c) + h11 * h * m_(i + 1, c);
        break;
      }
    }
  }
}

}  // namespace flexinv

// Time series in CSV files: reading with row/column-precise errors, writing at full precision, and
// interpolation of sampled inputs for forward simulation.
//
// File format: a header row of column names, comma-separated numbers below it, one row per
// sample; lines starting with '#' are comments. The time column is named `t` [s].
#pragma once

#include <Eigen/Dense>
#include <istream>
#include <string>
#include <vector>

namespace flexinv {

struct Table {
  std::string origin;                ///< file name, for messages
  std::vector<std::string> columns;  ///< header
  Eigen::MatrixXd data;              ///< rows × columns
  int header_line = 0;               ///< of the header, for messages
  /// Column index by name, −1 if absent; InputError if the header names it twice.
  int find(const std::string& name) const;
  /// Column index by name; throws InputError listing the present columns.
  int require(const std::string& name) const;
  /// The names of a comment line just before the header ("# t,tau,..." as numpy.savetxt writes
  /// by default), so that a missing column can be explained.
  std::vector<std::string> commented_header;
  int commented_header_line = 0;
  /// Why `name` is missing when the commented header holds it (else ""): the error's last part.
  std::string missing_hint(const std::string& name) const;
};

/// The cells of a CSV file: the header and the data rows with their file line numbers (1-based);
/// blank lines and lines starting with '#' are skipped. Cell counts are not checked here.
struct CsvCells {
  std::vector<std::string> header;
  int header_line = 0;
  std::vector<std::string> commented_header;  ///< the last '#' line before the header, split
  int commented_header_line = 0;
  std::vector<std::vector<std::string>> rows;
  std::vector<int> line;  ///< of each row
};
/// Every CSV reader of flexinv starts here. False (and `why` says so) unless `path` is a regular
/// file within the CSV size limit (problems/limits.hpp) that could be read.
bool read_csv_cells(const std::string& path, CsvCells& out, std::string& why);
/// The same from text (a samples file sent inside a request).
void parse_csv_cells(std::istream& in, CsvCells& out);
/// A cell or header name as shown in an error: quoted if short and plain, else only its length
/// (errors never echo a file's content: a server may be asked to read anything).
std::string shown_cell(const std::string& cell);
/// The header's names: the plain ones as they are, the others as shown_cell() shows them.
std::string shown_header(const std::vector<std::string>& header);
/// The index of `name` in `header`: −1 if absent, −2 if it is there twice (which one is meant
/// cannot be known).
int header_index(const std::vector<std::string>& header, const std::string& name);
/// " — a header without commas but with semicolons: …" if the header is one name holding ';' or
/// a tab (a file of another locale, a spreadsheet's export), else "".
std::string separator_hint(const std::vector<std::string>& header);

/// A numeric CSV file (every cell a finite number); errors name the file, line and column.
Table read_csv(const std::string& path);
/// One CSV line split at commas, each cell trimmed of blanks and of surrounding double quotes.
std::vector<std::string> split_csv_line(const std::string& line);
std::string trim_csv_cell(const std::string& cell);
/// Writes a header and rows with 17 significant digits (round-trips doubles exactly).
void write_csv(const std::string& path, const std::vector<std::string>& columns,
               const Eigen::MatrixXd& data);

enum class Interpolation { zoh, linear, cubic };
Interpolation parse_interpolation(const std::string& s);  ///< "zoh" | "linear" | "cubic"

/// A sampled vector signal u(t); outside the sampled range it holds the end values.
class SampledSignal {
 public:
  SampledSignal() = default;
  /// t strictly increasing (throws InputError naming `origin` otherwise); values: samples × dim.
  SampledSignal(Eigen::VectorXd t, Eigen::MatrixXd values, Interpolation kind,
                const std::string& origin = "signal");
  int dim() const { return static_cast<int>(u_.cols()); }
  const Eigen::VectorXd& times() const { return t_; }
  void eval(double t, double* out) const;

 private:
  Eigen::VectorXd t_;
  Eigen::MatrixXd u_, m_;  // samples and (cubic) Hermite slopes
  Interpolation kind_ = Interpolation::linear;
};

}  // namespace flexinv

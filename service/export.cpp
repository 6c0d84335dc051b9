#include "service/export.hpp"

#include <hdf5.h>
#include <matio.h>

#include <cctype>
#include <set>

#include "problems/errors.hpp"
#include "problems/signal.hpp"

namespace flexinv::service {

namespace {

using RowMajor = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

std::string join(const std::vector<std::string>& v) {
  std::string s;
  for (size_t i = 0; i < v.size(); ++i) s += (i ? "," : "") + v[i];
  return s;
}

void h5_string_attr(hid_t obj, const char* name, const std::string& value) {
  hid_t type = H5Tcopy(H5T_C_S1);
  H5Tset_size(type, std::max<size_t>(value.size(), 1));
  H5Tset_strpad(type, H5T_STR_NULLTERM);
  hid_t space = H5Screate(H5S_SCALAR);
  hid_t attr = H5Acreate2(obj, name, type, space, H5P_DEFAULT, H5P_DEFAULT);
  std::string padded = value.empty() ? std::string(1, '\0') : value;
  H5Awrite(attr, type, padded.data());
  H5Aclose(attr);
  H5Sclose(space);
  H5Tclose(type);
}

void write_hdf5(const StoredTrajectory& t, const std::string& out) {
  hid_t f = H5Fcreate(out.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
  if (f < 0) throw InputError(out + ": cannot create the HDF5 file");
  const RowMajor rm = t.table.data;
  hsize_t dims[2] = {static_cast<hsize_t>(rm.rows()), static_cast<hsize_t>(rm.cols())};
  hid_t space = H5Screate_simple(2, dims, nullptr);
  hid_t ds =
      H5Dcreate2(f, "/trajectory", H5T_IEEE_F64LE, space, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
  H5Dwrite(ds, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, rm.data());
  h5_string_attr(ds, "columns", join(t.table.columns));
  h5_string_attr(ds, "units", join(t.table.units));
  h5_string_attr(ds, "summary_json", t.summary_json);
  h5_string_attr(ds, "request_hash", t.request_hash);
  h5_string_attr(ds, "id", t.id);
  H5Dclose(ds);
  H5Sclose(space);
  hid_t g = H5Gcreate2(f, "/columns", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
  hsize_t n = dims[0];
  hid_t s1 = H5Screate_simple(1, &n, nullptr);
  for (Eigen::Index c = 0; c < rm.cols(); ++c) {
    Eigen::VectorXd col = t.table.data.col(c);
    hid_t d = H5Dcreate2(g, t.table.columns[c].c_str(), H5T_IEEE_F64LE, s1, H5P_DEFAULT,
                         H5P_DEFAULT, H5P_DEFAULT);
    H5Dwrite(d, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, col.data());
    if (c < static_cast<Eigen::Index>(t.table.units.size()))
      h5_string_attr(d, "unit", t.table.units[c]);
    H5Dclose(d);
  }
  H5Sclose(s1);
  H5Gclose(g);
  if (H5Fclose(f) < 0) throw InputError(out + ": writing the HDF5 file failed");
}

matvar_t* mat_double(const char* name, size_t rows, size_t cols, const double* data) {
  size_t dims[2] = {rows, cols};
  return Mat_VarCreate(name, MAT_C_DOUBLE, MAT_T_DOUBLE, 2, dims, const_cast<double*>(data), 0);
}

matvar_t* mat_text(const char* name, const std::string& s) {
  size_t dims[2] = {1, s.size()};
  return Mat_VarCreate(name, MAT_C_CHAR, MAT_T_UTF8, 2, dims, const_cast<char*>(s.data()), 0);
}

void write_mat(const StoredTrajectory& t, const std::string& out) {
  mat_t* mat = Mat_CreateVer(out.c_str(), nullptr, MAT_FT_MAT5);
  if (!mat) throw InputError(out + ": cannot create the MAT file");
  std::vector<std::string> names;
  std::set<std::string> used = {"data", "columns", "summary_json"};
  for (const auto& c : t.table.columns) {
    std::string n = matlab_name(c);
    while (used.count(n)) n += "_";
    used.insert(n);
    names.push_back(n);
  }
  std::vector<const char*> fields;
  for (const auto& n : names) fields.push_back(n.c_str());
  fields.push_back("data");
  fields.push_back("columns");
  fields.push_back("summary_json");
  size_t sdims[2] = {1, 1};
  matvar_t* st = Mat_VarCreateStruct("trajectory", 2, sdims, fields.data(),
                                     static_cast<unsigned>(fields.size()));
  const Eigen::Index rows = t.table.data.rows();
  // column-major storage is what MATLAB expects: Eigen's default
  const Mat& data = t.table.data;
  for (size_t c = 0; c < names.size(); ++c)
    Mat_VarSetStructFieldByName(
        st, names[c].c_str(), 0,
        mat_double(names[c].c_str(), static_cast<size_t>(rows), 1, data.col(c).data()));
  Mat_VarSetStructFieldByName(
      st, "data", 0,
      mat_double("data", static_cast<size_t>(rows), static_cast<size_t>(data.cols()), data.data()));
  Mat_VarSetStructFieldByName(st, "columns", 0, mat_text("columns", join(t.table.columns)));
  Mat_VarSetStructFieldByName(st, "summary_json", 0, mat_text("summary_json", t.summary_json));
  int rc = Mat_VarWrite(mat, st, MAT_COMPRESSION_NONE);
  Mat_VarFree(st);
  Mat_Close(mat);
  if (rc != 0) throw InputError(out + ": writing the MAT file failed");
}

}  // namespace

std::string matlab_name(const std::string& column) {
  std::string n;
  for (char ch : column) n += std::isalnum(static_cast<unsigned char>(ch)) ? ch : '_';
  if (n.empty() || !std::isalpha(static_cast<unsigned char>(n[0]))) n = "c_" + n;
  return n.substr(0, 63);
}

void export_trajectory(const StoredTrajectory& t, const std::string& format,
                       const std::string& out) {
  if (format == "csv") {
    write_csv(out, t.table.columns, t.table.data);
  } else if (format == "hdf5") {
    write_hdf5(t, out);
  } else if (format == "mat") {
    write_mat(t, out);
  } else {
    throw InputError("export: format = " + format + ": expected one of csv, hdf5, mat");
  }
}

}  // namespace flexinv::service

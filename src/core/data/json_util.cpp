// Tolerant JSON access for the DAIR-V2X readers (see json_util.h).
#include "json_util.h"

#include "dh_vlm/common/error.h"

#include <cctype>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>

namespace dh_vlm
{
namespace data
{
namespace detail
{
namespace fs = std::filesystem;

Json readJsonFile(const std::string& path)
{
  std::ifstream in(path);
  if (!in)
    throw Error(path, "", fileExists(path) ? "cannot open file" : "file not found");
  try
  {
    return Json::parse(in);
  }
  catch (const nlohmann::json::exception& e)
  {
    throw Error(path, "", std::string("malformed JSON: ") + e.what());
  }
}

void createParentDirs(const std::string& path)
{
  const fs::path parent = fs::path(path).parent_path();
  if (!parent.empty())
  {
    std::error_code ec;
    fs::create_directories(parent, ec);
    if (ec)
      throw Error(path, "", "cannot create directory " + parent.string() + ": " + ec.message());
  }
}

void writeJsonFile(const std::string& path, const Json& value)
{
  createParentDirs(path);
  std::ofstream out(path);
  if (!out)
    throw Error(path, "", "cannot open file for writing");
  out << value.dump();
  out.close();
  if (!out)
    throw Error(path, "", "write failed");
}

bool fileExists(const std::string& path)
{
  std::error_code ec;
  return fs::is_regular_file(path, ec);
}

std::string joinField(const std::string& parent, const std::string& key)
{
  return parent.empty() ? key : parent + "." + key;
}

std::string indexField(const std::string& parent, std::size_t index)
{
  return parent + "[" + std::to_string(index) + "]";
}

const Json& member(const Json& j, const std::string& key, const std::string& file, const std::string& parent)
{
  if (!j.is_object())
    throw Error(file, parent.empty() ? key : parent, "expected a JSON object");
  const auto it = j.find(key);
  if (it == j.end())
    throw Error(file, joinField(parent, key), "missing");
  return *it;
}

bool hasMember(const Json& j, const std::string& key)
{
  return j.is_object() && j.find(key) != j.end() && !j.at(key).is_null();
}

double toNumber(const Json& v, const std::string& file, const std::string& field)
{
  if (v.is_number())
    return v.get<double>();
  if (v.is_string())
  {
    const std::string s = v.get<std::string>();
    std::size_t used = 0;
    double value = 0.0;
    try
    {
      value = std::stod(s, &used);
    }
    catch (const std::exception&)
    {
      throw Error(file, field, "expected a number, got \"" + s + "\"");
    }
    while (used < s.size() && std::isspace(static_cast<unsigned char>(s[used])))
      ++used;
    if (used != s.size())
      throw Error(file, field, "expected a number, got \"" + s + "\"");
    return value;
  }
  throw Error(file, field, "expected a number, got " + v.dump());
}

int toInt(const Json& v, const std::string& file, const std::string& field)
{
  const double d = toNumber(v, file, field);
  if (!std::isfinite(d) || std::abs(d) > 2e9)
    throw Error(file, field, "integer out of range: " + v.dump());
  return static_cast<int>(std::lround(d));
}

std::string toString(const Json& v, const std::string& file, const std::string& field)
{
  if (v.is_string())
    return v.get<std::string>();
  if (v.is_number_integer())
    return std::to_string(v.get<long long>());
  if (v.is_number())
    return v.dump();
  throw Error(file, field, "expected a string, got " + v.dump());
}

std::int64_t toTimestampUs(const Json& v, const std::string& file, const std::string& field)
{
  if (v.is_number_integer())
    return v.get<std::int64_t>();
  if (v.is_string())
  {
    const std::string s = v.get<std::string>();
    if (s.find_first_of(".eE") == std::string::npos)
    {
      try
      {
        std::size_t used = 0;
        const long long value = std::stoll(s, &used);
        if (used == s.size())
          return value;
      }
      catch (const std::exception&)
      {
      }
      throw Error(file, field, "expected a timestamp, got \"" + s + "\"");
    }
  }
  const double d = toNumber(v, file, field);
  // Seconds when written with a fraction and small enough to be a Unix time in seconds.
  if (std::abs(d) < 1e11)
    return static_cast<std::int64_t>(std::llround(d * 1e6));
  return static_cast<std::int64_t>(std::llround(d));
}

double numberAt(const Json& j, const std::string& key, const std::string& file, const std::string& parent)
{
  return toNumber(member(j, key, file, parent), file, joinField(parent, key));
}

std::string stringAt(const Json& j, const std::string& key, const std::string& file, const std::string& parent)
{
  return toString(member(j, key, file, parent), file, joinField(parent, key));
}

std::string optionalStringAt(const Json& j, const std::string& key, const std::string& file, const std::string& parent,
                             const std::string& fallback)
{
  if (!hasMember(j, key))
    return fallback;
  return toString(j.at(key), file, joinField(parent, key));
}

Eigen::MatrixXd toMatrix(const Json& v, int rows, int cols, const std::string& file, const std::string& field)
{
  const std::string want = "expected " + std::to_string(rows) + "x" + std::to_string(cols) + " matrix";
  if (!v.is_array())
    throw Error(file, field, want + ", got " + v.dump());
  Eigen::MatrixXd m(rows, cols);
  const bool nested = !v.empty() && v.front().is_array();
  if (nested)
  {
    if (static_cast<int>(v.size()) != rows)
      throw Error(file, field, want + ", got " + std::to_string(v.size()) + " rows");
    for (int r = 0; r < rows; ++r)
    {
      const Json& row = v[r];
      if (!row.is_array() || static_cast<int>(row.size()) != cols)
        throw Error(
            file, indexField(field, r),
            want + ", row has " + (row.is_array() ? std::to_string(row.size()) : std::string("no")) + " columns");
      for (int c = 0; c < cols; ++c)
        m(r, c) = toNumber(row[c], file, indexField(indexField(field, r), c));
    }
    return m;
  }
  if (static_cast<int>(v.size()) != rows * cols)
    throw Error(file, field, want + ", got " + std::to_string(v.size()) + " values");
  for (int i = 0; i < rows * cols; ++i)
    m(i / cols, i % cols) = toNumber(v[i], file, indexField(field, i));
  return m;
}

Json matrixToJson(const Eigen::MatrixXd& m)
{
  Json rows = Json::array();
  for (int r = 0; r < m.rows(); ++r)
  {
    Json row = Json::array();
    for (int c = 0; c < m.cols(); ++c)
      row.push_back(m(r, c));
    rows.push_back(row);
  }
  return rows;
}

}  // namespace detail
}  // namespace data
}  // namespace dh_vlm

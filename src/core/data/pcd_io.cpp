// PCD reading/writing through PCL's PCLPointCloud2 so that any field layout (the vehicle
// files' uint8 intensity and float64 timestamp included) is read without a custom point type.
#include "dh_vlm/data/pcd_io.h"

#include "dh_vlm/common/error.h"
#include "json_util.h"

#include <pcl/PCLPointCloud2.h>
#include <pcl/io/pcd_io.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <vector>

namespace dh_vlm
{
namespace data
{
namespace
{
using pcl::PCLPointField;

const PCLPointField* findField(const pcl::PCLPointCloud2& cloud, const std::string& name)
{
  for (const auto& f : cloud.fields)
    if (f.name == name)
      return &f;
  return nullptr;
}

std::size_t fieldTypeSize(std::uint8_t datatype)
{
  switch (datatype)
  {
    case PCLPointField::INT8:
    case PCLPointField::UINT8:
      return 1;
    case PCLPointField::INT16:
    case PCLPointField::UINT16:
      return 2;
    case PCLPointField::INT32:
    case PCLPointField::UINT32:
    case PCLPointField::FLOAT32:
      return 4;
    case PCLPointField::FLOAT64:
      return 8;
    default:
      return 0;
  }
}

template <typename T>
double loadAs(const std::uint8_t* p)
{
  T v;
  std::memcpy(&v, p, sizeof(T));
  return static_cast<double>(v);
}

double readValue(const std::uint8_t* p, std::uint8_t datatype)
{
  switch (datatype)
  {
    case PCLPointField::INT8:
      return loadAs<std::int8_t>(p);
    case PCLPointField::UINT8:
      return loadAs<std::uint8_t>(p);
    case PCLPointField::INT16:
      return loadAs<std::int16_t>(p);
    case PCLPointField::UINT16:
      return loadAs<std::uint16_t>(p);
    case PCLPointField::INT32:
      return loadAs<std::int32_t>(p);
    case PCLPointField::UINT32:
      return loadAs<std::uint32_t>(p);
    case PCLPointField::FLOAT32:
      return loadAs<float>(p);
    case PCLPointField::FLOAT64:
      return loadAs<double>(p);
    default:
      return std::numeric_limits<double>::quiet_NaN();
  }
}

const PCLPointField* requireField(const pcl::PCLPointCloud2& cloud, const std::string& name, const std::string& path)
{
  const PCLPointField* f = findField(cloud, name);
  if (f == nullptr)
    throw Error(path, "FIELDS", "no field \"" + name + "\"");
  if (fieldTypeSize(f->datatype) == 0)
    throw Error(path, "TYPE", "field \"" + name + "\" has an unsupported type");
  if (f->offset + fieldTypeSize(f->datatype) > cloud.point_step)
    throw Error(path, "SIZE", "field \"" + name + "\" lies outside the point");
  return f;
}

// What the header claims, read by checkHeader before PCL sees the file.
struct HeaderClaims
{
  std::uint64_t points = 0;
  std::uint64_t point_step = 0;  // bytes per point: sum of SIZE x COUNT
  std::uint64_t elements = 0;    // values per point: sum of COUNT
  std::uint64_t body_bytes = 0;  // file bytes after the DATA line
};

bool parseHeaderUint(const std::string& token, std::uint64_t max, std::uint64_t* value)
{
  if (token.empty() || token.size() > 12 || token.find_first_not_of("0123456789") != std::string::npos)
    return false;
  *value = std::stoull(token);
  return *value <= max;
}

// PCL's readHeader does not stop at the DATA line: it goes on reading lines as header lines
// (skipping empty ones and comments) until one whose first word it does not know, so a body that
// starts with "POINTS ..." would resize the point buffer again past every check here. Refuses a
// body whose first line PCL would take for a header line. head holds the file's first bytes
// (cut when the file is longer), pos is where the body starts.
void checkNoHeaderAfterData(const std::string& path, const std::string& head, std::size_t pos, bool cut)
{
  const char* const blanks = " \t\n\v\f\r";  // what PCL's istream >> skips
  const char* const keywords[] = {"VERSION", "FIELDS", "COLUMNS",   "SIZE",   "TYPE", "COUNT",
                                  "WIDTH",   "HEIGHT", "VIEWPOINT", "POINTS", "DATA"};
  while (pos < head.size())
  {
    const std::size_t eol = std::min(head.find('\n', pos), head.size());
    const std::string line = head.substr(pos, eol - pos);
    pos = eol + 1;
    const std::size_t first = line.find_first_not_of(blanks);
    if (line.empty() || (first != std::string::npos && line[first] == '#'))
      continue;  // PCL skips these and reads on
    if (first == std::string::npos && eol == head.size() && cut)
      break;  // a blank run reaching past what was read: decided below
    if (first == std::string::npos)
      return;  // a blank line ends PCL's header
    const std::string word = line.substr(first, line.find_first_of(blanks, first) - first);
    for (const char* key : keywords)
      if (word.rfind(key, 0) == 0)
        throw Error(path, "DATA", "the body starts with a header line (\"" + line.substr(0, 40) + "\")");
    return;
  }
  if (cut)
    throw Error(path, "DATA", "the body starts with over 1 MiB of blank lines and comments");
}

// PCL's readHeader sizes the point buffer from the header (POINTS x the point size of SIZE and
// COUNT) before anything is checked, parses numbers leniently (a negative COUNT, "4abc") and
// stops at the first line it does not know. So the header is checked here first, strictly: the
// lines PCL knows, each once and in PCL's order, plain integers, and a claimed body that the
// file's real length can hold (a malformed header must not make us allocate what it claims).
HeaderClaims checkHeader(const std::string& path)
{
  std::error_code ec;
  const std::uint64_t file_size = std::filesystem::file_size(path, ec);
  if (ec)
    throw Error(path, "", "cannot stat file: " + ec.message());
  constexpr std::size_t kMaxHeaderBytes = 1 << 20;
  std::ifstream in(path, std::ios::binary);
  std::string head(static_cast<std::size_t>(std::min<std::uint64_t>(file_size, kMaxHeaderBytes)), '\0');
  in.read(head.data(), static_cast<std::streamsize>(head.size()));
  head.resize(static_cast<std::size_t>(in.gcount()));

  const char* const keywords[] = {"VERSION", "FIELDS", "COLUMNS", "SIZE",      "TYPE",
                                  "COUNT",   "WIDTH",  "HEIGHT",  "VIEWPOINT", "POINTS"};
  std::map<std::string, std::vector<std::string>> lines;  // keyword -> values
  std::vector<std::string> order;
  std::string encoding;
  std::size_t pos = 0;
  while (true)
  {
    const std::size_t eol = head.find('\n', pos);
    if (eol == std::string::npos)
      throw Error(path, "DATA", "no DATA line: header truncated or not a PCD file");
    std::string line = head.substr(pos, eol - pos);
    pos = eol + 1;
    if (!line.empty() && line.back() == '\r')
      line.pop_back();
    if (line.empty() || line[0] == '#')
      continue;
    std::vector<std::string> tokens;
    std::size_t t = 0;
    while (t < line.size())
    {
      const std::size_t end = std::min(line.find_first_of(" \t\r", t), line.size());
      if (end > t)
        tokens.push_back(line.substr(t, end - t));
      t = end + 1;
    }
    if (std::isspace(static_cast<unsigned char>(line[0])) || tokens.empty())
      throw Error(path, "header", "line \"" + line + "\" starts with a blank");
    std::string key = tokens[0];
    tokens.erase(tokens.begin());
    if (key == "DATA")
    {
      if (tokens.size() != 1 || (tokens[0] != "ascii" && tokens[0] != "binary" && tokens[0] != "binary_compressed"))
        throw Error(path, "DATA", "expected ascii, binary or binary_compressed, got \"" + line + "\"");
      encoding = tokens[0];
      break;
    }
    if (key == "COLUMNS")
      key = "FIELDS";
    if (std::find(std::begin(keywords), std::end(keywords), key) == std::end(keywords))
      throw Error(path, lines.count("FIELDS") != 0 ? "header" : "FIELDS",
                  "unknown header line \"" + line.substr(0, 80) + "\"" +
                      (lines.count("FIELDS") != 0 ? "" : " before FIELDS: not a PCD file"));
    if (lines.count(key) != 0)
      throw Error(path, key, "given twice");
    lines[key] = tokens;
    order.push_back(key);
  }
  const auto at = [&](const std::string& key) { return std::find(order.begin(), order.end(), key) - order.begin(); };
  for (const char* key : {"FIELDS", "SIZE", "TYPE"})
    if (lines.count(key) == 0)
      throw Error(path, key, "missing");
  const bool has_count = lines.count("COUNT") != 0;
  if (!(at("FIELDS") < at("SIZE") && at("SIZE") < at("TYPE")) || (has_count && at("COUNT") < at("TYPE")) ||
      (lines.count("POINTS") != 0 && (at("POINTS") < at("TYPE") || (has_count && at("POINTS") < at("COUNT")))))
    throw Error(path, "header", "lines out of order (FIELDS, SIZE, TYPE, COUNT, then POINTS)");
  const std::vector<std::string>& names = lines["FIELDS"];
  if (names.empty())
    throw Error(path, "FIELDS", "no field names");
  for (const char* key : {"SIZE", "TYPE", "COUNT"})
    if (lines.count(key) != 0 && lines[key].size() != names.size())
      throw Error(path, key,
                  std::to_string(lines[key].size()) + " values for " + std::to_string(names.size()) + " FIELDS");
  HeaderClaims claims;
  for (std::size_t i = 0; i < names.size(); ++i)
  {
    std::uint64_t size = 0;
    if (!parseHeaderUint(lines["SIZE"][i], 8, &size) || (size != 1 && size != 2 && size != 4 && size != 8))
      throw Error(path, "SIZE", "field \"" + names[i] + "\": expected 1, 2, 4 or 8, got " + lines["SIZE"][i]);
    const std::string& type = lines["TYPE"][i];
    if (type.size() != 1 || (type != "F" && type != "U" && type != "I") || (type == "F" && size < 4))
      throw Error(path, "TYPE", "field \"" + names[i] + "\": " + type + " of size " + std::to_string(size));
    std::uint64_t count = 1;
    // Real files have COUNT 1 (or a few, for descriptors); 2^20 bounds the point size.
    if (lines.count("COUNT") != 0 && (!parseHeaderUint(lines["COUNT"][i], 1 << 20, &count) || count == 0))
      throw Error(path, "COUNT", "field \"" + names[i] + "\": expected 1 to 2^20, got " + lines["COUNT"][i]);
    claims.point_step += size * count;
    claims.elements += count;
  }
  constexpr std::uint64_t kMaxUint32 = 0xffffffffULL;
  std::uint64_t width = 0;
  std::uint64_t height = 1;
  std::uint64_t points = 0;
  for (const auto& [key, dst] :
       {std::pair<const char*, std::uint64_t*>{"WIDTH", &width}, {"HEIGHT", &height}, {"POINTS", &points}})
    if (lines.count(key) != 0 && (lines[key].size() != 1 || !parseHeaderUint(lines[key][0], kMaxUint32, dst)))
      throw Error(path, key, "expected one integer below 2^32");
  if (lines.count("POINTS") == 0)
    throw Error(path, "POINTS", "missing");
  if (lines.count("WIDTH") != 0 && width * height != points)
    throw Error(path, "POINTS",
                "WIDTH x HEIGHT = " + std::to_string(width * height) + " but POINTS " + std::to_string(points));
  claims.points = points;
  claims.body_bytes = file_size - pos;
  checkNoHeaderAfterData(path, head, pos, head.size() < file_size);

  const std::uint64_t claimed = points * claims.point_step;  // < 2^32 x 2^24: no overflow
  bool fits = true;
  if (encoding == "binary_compressed")
    // LZF expands a 3-byte back reference to at most 264 bytes (< 128x overall).
    fits = claimed <= 128 * claims.body_bytes;
  else if (encoding == "binary")
    fits = claimed <= claims.body_bytes;
  else
    fits = points * claims.elements <= claims.body_bytes;  // every ascii value takes >= 1 byte
  if (!fits)
    throw Error(path, "DATA",
                "truncated body: POINTS " + std::to_string(points) + " of " + std::to_string(claims.point_step) +
                    " bytes do not fit in the " + std::to_string(claims.body_bytes) + " bytes after the header");
  return claims;
}

// PCL does not reliably reject a body that ends early, so the expected size is checked here.
void checkBodySize(const std::string& path, const pcl::PCLPointCloud2& header, int data_type, unsigned int data_idx)
{
  std::error_code ec;
  const auto file_size = std::filesystem::file_size(path, ec);
  if (ec)
    throw Error(path, "", "cannot stat file: " + ec.message());
  const std::uint64_t points = static_cast<std::uint64_t>(header.width) * header.height;
  if (data_type == 1)
  {
    const std::uint64_t need = data_idx + points * header.point_step;
    if (file_size < need)
      throw Error(path, "DATA",
                  "truncated binary body: " + std::to_string(file_size) + " bytes, need " + std::to_string(need) +
                      " for " + std::to_string(points) + " points");
  }
  else if (data_type == 2)
  {
    if (file_size < data_idx + 8ULL)
      throw Error(path, "DATA", "truncated binary_compressed body: no size header");
    std::ifstream in(path, std::ios::binary);
    in.seekg(data_idx);
    std::uint32_t sizes[2] = {0, 0};
    in.read(reinterpret_cast<char*>(sizes), sizeof(sizes));
    if (!in)
      throw Error(path, "DATA", "cannot read binary_compressed size header");
    const std::uint64_t need = data_idx + 8ULL + sizes[0];
    if (file_size < need)
      throw Error(
          path, "DATA",
          "truncated binary_compressed body: " + std::to_string(file_size) + " bytes, need " + std::to_string(need));
    if (sizes[1] != points * header.point_step)
      throw Error(path, "DATA",
                  "binary_compressed body holds " + std::to_string(sizes[1]) + " bytes, header says " +
                      std::to_string(points * header.point_step));
  }
}

// Runs a PCL reader call; an exception from inside PCL becomes an Error naming the file.
template <typename Call>
int pclCall(const std::string& path, const std::string& field, const Call& call)
{
  try
  {
    return call();
  }
  catch (const Error&)
  {
    throw;
  }
  catch (const std::exception& e)
  {
    throw Error(path, field, std::string("PCL could not parse the file: ") + e.what());
  }
}

PCLPointField makeField(const std::string& name, std::uint32_t offset, std::uint8_t datatype)
{
  PCLPointField f;
  f.name = name;
  f.offset = offset;
  f.datatype = datatype;
  f.count = 1;
  return f;
}
}  // namespace

PointCloud readPcd(const std::string& path)
{
  if (!detail::fileExists(path))
    throw Error(path, "", "file not found");
  checkHeader(path);
  pcl::PCDReader reader;
  pcl::PCLPointCloud2 header;
  Eigen::Vector4f origin;
  Eigen::Quaternionf orientation;
  int version = 0;
  int data_type = 0;
  unsigned int data_idx = 0;
  // PCL indexes the header's FIELDS/SIZE/TYPE/COUNT lists with .at() and throws
  // std::out_of_range when they differ in length; such exceptions are turned into Errors here.
  if (pclCall(path, "header",
              [&] { return reader.readHeader(path, header, origin, orientation, version, data_type, data_idx); }) < 0)
    throw Error(path, "header", "not a readable PCD header");
  // PCL's body reader dereferences the field list unchecked, so a text file with a DATA line
  // but no FIELDS (or no x/y/z) would crash it: reject those before reading the body.
  if (header.fields.empty() || header.point_step == 0)
    throw Error(path, "FIELDS", "no point fields declared: not a PCD file");
  requireField(header, "x", path);
  requireField(header, "y", path);
  requireField(header, "z", path);
  checkBodySize(path, header, data_type, data_idx);

  pcl::PCLPointCloud2 cloud;
  if (pclCall(path, "DATA", [&] { return reader.read(path, cloud, origin, orientation, version); }) < 0)
    throw Error(path, "DATA", "PCL could not read the point data (truncated or corrupt file)");
  const std::uint64_t n = static_cast<std::uint64_t>(cloud.width) * cloud.height;
  if (cloud.data.size() < n * cloud.point_step)
    throw Error(path, "DATA", "point data shorter than WIDTH x HEIGHT points");

  const PCLPointField* fx = requireField(cloud, "x", path);
  const PCLPointField* fy = requireField(cloud, "y", path);
  const PCLPointField* fz = requireField(cloud, "z", path);
  const PCLPointField* fi = findField(cloud, "intensity");
  const PCLPointField* ft = findField(cloud, "timestamp");
  if (fi != nullptr)
    fi = requireField(cloud, "intensity", path);
  if (ft != nullptr)
    ft = requireField(cloud, "timestamp", path);

  PointCloud out;
  out.points.reserve(n);
  out.intensity.reserve(n);
  if (ft != nullptr)
    out.timestamp.reserve(n);
  for (std::uint64_t i = 0; i < n; ++i)
  {
    const std::uint8_t* p = cloud.data.data() + i * cloud.point_step;
    const double x = readValue(p + fx->offset, fx->datatype);
    const double y = readValue(p + fy->offset, fy->datatype);
    const double z = readValue(p + fz->offset, fz->datatype);
    if (!std::isfinite(x) || !std::isfinite(y) || !std::isfinite(z))
      continue;
    out.points.emplace_back(static_cast<float>(x), static_cast<float>(y), static_cast<float>(z));
    out.intensity.push_back(fi != nullptr ? static_cast<float>(readValue(p + fi->offset, fi->datatype)) : 0.0f);
    if (ft != nullptr)
      out.timestamp.push_back(readValue(p + ft->offset, ft->datatype));
  }
  return out;
}

void writePcd(const std::string& path, const PointCloud& cloud, PcdLayout layout, PcdEncoding encoding)
{
  cloud.checkConsistent(path);
  const bool vehicle = layout == PcdLayout::kVehicle;
  if (vehicle && !cloud.hasTimestamp() && cloud.size() > 0)
    throw Error(path, "timestamp", "the vehicle layout needs a per-point timestamp");

  pcl::PCLPointCloud2 pc;
  pc.fields.push_back(makeField("x", 0, PCLPointField::FLOAT32));
  pc.fields.push_back(makeField("y", 4, PCLPointField::FLOAT32));
  pc.fields.push_back(makeField("z", 8, PCLPointField::FLOAT32));
  if (vehicle)
  {
    pc.fields.push_back(makeField("intensity", 12, PCLPointField::UINT8));
    pc.fields.push_back(makeField("timestamp", 13, PCLPointField::FLOAT64));
    pc.point_step = 21;
  }
  else
  {
    pc.fields.push_back(makeField("intensity", 12, PCLPointField::FLOAT32));
    pc.point_step = 16;
  }
  pc.width = static_cast<std::uint32_t>(cloud.size());
  pc.height = 1;
  pc.is_dense = true;
  pc.is_bigendian = false;
  pc.row_step = pc.point_step * pc.width;
  pc.data.resize(static_cast<std::size_t>(pc.row_step));
  for (std::size_t i = 0; i < cloud.size(); ++i)
  {
    std::uint8_t* p = pc.data.data() + i * pc.point_step;
    std::memcpy(p, cloud.points[i].data(), 12);
    if (vehicle)
    {
      const float v = std::round(std::clamp(cloud.intensity[i], 0.0f, 255.0f));
      const std::uint8_t u = static_cast<std::uint8_t>(v);
      std::memcpy(p + 12, &u, 1);
      std::memcpy(p + 13, &cloud.timestamp[i], 8);  // non-empty: checked above
    }
    else
    {
      std::memcpy(p + 12, &cloud.intensity[i], 4);
    }
  }

  detail::createParentDirs(path);
  pcl::PCDWriter writer;
  const Eigen::Vector4f origin = Eigen::Vector4f::Zero();
  const Eigen::Quaternionf orientation = Eigen::Quaternionf::Identity();
  int rc = 0;
  // PCL refuses to write an empty binary cloud, but an empty ASCII one is a valid PCD.
  if (encoding == PcdEncoding::kAscii || cloud.size() == 0)
    rc = writer.writeASCII(path, pc, origin, orientation, 17);
  else if (encoding == PcdEncoding::kBinary)
    rc = writer.writeBinary(path, pc, origin, orientation);
  else
    rc = writer.writeBinaryCompressed(path, pc, origin, orientation);
  if (rc < 0)
    throw Error(path, "", "PCL could not write the point cloud");
}

}  // namespace data
}  // namespace dh_vlm

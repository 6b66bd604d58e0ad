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

// PCL reads a header cut short as a valid cloud of zero points, so the DATA line is required.
void checkHeaderComplete(const std::string& path)
{
  std::ifstream in(path, std::ios::binary);
  std::string line;
  for (int i = 0; i < 64 && std::getline(in, line); ++i)
    if (line.rfind("DATA ", 0) == 0)
      return;
  throw Error(path, "DATA", "no DATA line: header truncated or not a PCD file");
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
  checkHeaderComplete(path);
  pcl::PCDReader reader;
  pcl::PCLPointCloud2 header;
  Eigen::Vector4f origin;
  Eigen::Quaternionf orientation;
  int version = 0;
  int data_type = 0;
  unsigned int data_idx = 0;
  if (reader.readHeader(path, header, origin, orientation, version, data_type, data_idx) < 0)
    throw Error(path, "header", "not a readable PCD header");
  checkBodySize(path, header, data_type, data_idx);

  pcl::PCLPointCloud2 cloud;
  if (reader.read(path, cloud, origin, orientation, version) < 0)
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

// PCD reading and writing for DAIR-V2X point clouds through PCL (ascii, binary and
// binary_compressed). The reader accepts any numeric type for x, y, z, intensity and the
// vehicle files' extra float64 `timestamp` field, and drops points with a NaN coordinate.
#pragma once

#include "dh_vlm/data/types.h"

#include <string>

namespace dh_vlm
{
namespace data
{
enum class PcdLayout
{
  // FIELDS x y z intensity, SIZE 4 4 4 4, TYPE F F F F (infrastructure-side files).
  kInfrastructure,
  // FIELDS x y z intensity timestamp, SIZE 4 4 4 1 8, TYPE F F F U F (vehicle-side files).
  // Intensity is rounded and clamped to 0..255; timestamp is required (cloud.timestamp filled).
  kVehicle
};

enum class PcdEncoding
{
  kAscii,
  kBinary,
  kBinaryCompressed
};

// Reads a PCD file. Throws dh_vlm::Error(path, field, ...) on a missing or truncated file, or
// when x, y or z is absent. A missing intensity field gives zeros; a missing timestamp field
// leaves cloud.timestamp empty.
PointCloud readPcd(const std::string& path);

// Writes a PCD file (DAIR-V2X files are binary_compressed). Creates parent directories.
void writePcd(const std::string& path, const PointCloud& cloud, PcdLayout layout,
              PcdEncoding encoding = PcdEncoding::kBinaryCompressed);

}  // namespace data
}  // namespace dh_vlm

// Object classes, box geometry and id formatting of the DAIR-V2X data types.
#include "dh_vlm/data/types.h"

#include "dh_vlm/common/error.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>

namespace dh_vlm
{
namespace data
{
namespace
{
struct ClassName
{
  ObjectClass cls;
  const char* name;
};
constexpr ClassName kClassNames[] = {
    {ObjectClass::kCar, "Car"},
    {ObjectClass::kTruck, "Truck"},
    {ObjectClass::kVan, "Van"},
    {ObjectClass::kBus, "Bus"},
    {ObjectClass::kPedestrian, "Pedestrian"},
    {ObjectClass::kCyclist, "Cyclist"},
    {ObjectClass::kTricyclist, "Tricyclist"},
    {ObjectClass::kMotorcyclist, "Motorcyclist"},
    {ObjectClass::kBarrowlist, "Barrowlist"},
    {ObjectClass::kTrafficCone, "TrafficCone"},
};

std::string lower(const std::string& s)
{
  std::string out = s;
  std::transform(out.begin(), out.end(), out.begin(), [](unsigned char c) { return std::tolower(c); });
  return out;
}
}  // namespace

void PointCloud::checkConsistent(const std::string& context) const
{
  if (intensity.size() != points.size())
    throw Error(context, "intensity",
                std::to_string(intensity.size()) + " values for " + std::to_string(points.size()) + " points");
  if (!timestamp.empty() && timestamp.size() != points.size())
    throw Error(context, "timestamp",
                std::to_string(timestamp.size()) + " values for " + std::to_string(points.size()) + " points");
}

ObjectClass parseObjectClass(const std::string& name)
{
  std::string key = lower(name);
  // Tolerate surrounding spaces and the "Traffic_cone" / "traffic cone" spellings.
  key.erase(std::remove_if(key.begin(), key.end(), [](char c) { return c == ' ' || c == '_' || c == '-'; }), key.end());
  for (const auto& entry : kClassNames)
    if (lower(entry.name) == key)
      return entry.cls;
  return ObjectClass::kUnknown;
}

std::string objectClassName(ObjectClass cls)
{
  for (const auto& entry : kClassNames)
    if (entry.cls == cls)
      return entry.name;
  return "Unknown";
}

std::array<Eigen::Vector3d, 8> boxCorners(const Box3d& box)
{
  const double c = std::cos(box.yaw);
  const double s = std::sin(box.yaw);
  const double hl = box.l / 2.0;
  const double hw = box.w / 2.0;
  const double hh = box.h / 2.0;
  const double xs[4] = {hl, -hl, -hl, hl};
  const double ys[4] = {hw, hw, -hw, -hw};
  std::array<Eigen::Vector3d, 8> out;
  for (int level = 0; level < 2; ++level)
  {
    const double z = level == 0 ? -hh : hh;
    for (int i = 0; i < 4; ++i)
      out[level * 4 + i] = box.center + Eigen::Vector3d(c * xs[i] - s * ys[i], s * xs[i] + c * ys[i], z);
  }
  return out;
}

std::string formatFrameId(int index)
{
  char buf[16];
  std::snprintf(buf, sizeof(buf), "%06d", index);
  return buf;
}

std::string formatSequenceId(int index)
{
  char buf[16];
  std::snprintf(buf, sizeof(buf), "%04d", index);
  return buf;
}

}  // namespace data
}  // namespace dh_vlm

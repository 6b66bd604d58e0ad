// Detector + tracker + map queries of one side per sweep (side_perception.h).
#include "dh_vlm/perception/side_perception.h"

#include "dh_vlm/common/error.h"

#include <algorithm>
#include <cctype>
#include <chrono>

namespace dh_vlm
{
namespace perception
{
namespace
{
double msSince(std::chrono::steady_clock::time_point start)
{
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
}

}  // namespace

const char* sideName(Side side)
{
  return side == Side::kVehicle ? "vehicle" : "infrastructure";
}

Side parseSide(const std::string& text, const std::string& field)
{
  std::string lower = text;
  std::transform(lower.begin(), lower.end(), lower.begin(), [](unsigned char c) { return std::tolower(c); });
  if (lower == "vehicle" || lower == "veh")
  {
    return Side::kVehicle;
  }
  if (lower == "infrastructure" || lower == "inf")
  {
    return Side::kInfrastructure;
  }
  throw Error("", field, "expected 'vehicle' or 'infrastructure', got '" + text + "'");
}

QuerySource sideSource(Side side)
{
  return side == Side::kVehicle ? QuerySource::kVehicle : QuerySource::kInfrastructure;
}

SidePerceptionConfig SidePerceptionConfig::defaults(Side side)
{
  SidePerceptionConfig config;
  config.side = side;
  return config;
}

SidePerception::SidePerception(const SidePerceptionConfig& config)
    : config_(config), detector_(config.detector), tracker_(config.tracker)
{
}

SideOutput SidePerception::process(const data::PointCloud& cloud, double stamp, const Eigen::Isometry3d& sensor_to_map,
                                   const data::HdMap* map)
{
  const auto start = std::chrono::steady_clock::now();
  SideOutput out;
  out.side = config_.side;
  out.stamp = stamp;

  auto t = std::chrono::steady_clock::now();
  out.detections = detector_.detect(cloud, &out.detector);
  out.timing.detect_ms = msSince(t);

  t = std::chrono::steady_clock::now();
  tracker_.update(stamp, out.detections);
  out.timing.track_ms = msSince(t);

  t = std::chrono::steady_clock::now();
  out.agents = makeAgentQueries(tracker_, sideSource(config_.side), config_.include_coasting);
  out.timing.queries_ms = msSince(t);

  if (map && config_.map_queries)
  {
    t = std::chrono::steady_clock::now();
    try
    {
      out.map = makeMapQueries(*map, sensor_to_map, config_.lanes);
    }
    catch (const Error& e)
    {
      out.map = MapQueries();
      out.map_error = e.what();
    }
    out.timing.map_ms = msSince(t);
  }
  out.timing.total_ms = msSince(start);
  return out;
}

void SidePerception::reset()
{
  tracker_.reset();
}

}  // namespace perception
}  // namespace dh_vlm

// Plain data types shared by the DAIR-V2X / V2X-Seq-SPD readers and writers: point clouds,
// 3D box labels, object classes and the cross-agent system error offset. No PCL, OpenCV or
// JSON types appear here so that every consumer of the core can use them cheaply.
#pragma once

#include <Eigen/Core>

#include <array>
#include <cstdint>
#include <string>
#include <vector>

namespace dh_vlm
{
namespace data
{
// A LiDAR sweep. points, intensity and (when present) timestamp have the same length.
struct PointCloud
{
  // x, y, z in the sensor frame (m).
  std::vector<Eigen::Vector3f> points;
  // Intensity as stored in the file: 0..255 for the vehicle files (uint8 on disk), the raw float
  // value for infrastructure files. No rescaling is applied, because tools disagree (/255, /256).
  std::vector<float> intensity;
  // Per-point time as stored in the vehicle files' `timestamp` field (float64); empty when the
  // file has no such field (infrastructure files).
  std::vector<double> timestamp;

  std::size_t size() const
  {
    return points.size();
  }
  bool hasTimestamp() const
  {
    return !timestamp.empty();
  }
  // Throws dh_vlm::Error when the per-point arrays disagree in length.
  void checkConsistent(const std::string& context) const;
};

// DAIR-V2X object classes. Real files vary in casing ("Trafficcone"); parsing ignores case.
enum class ObjectClass
{
  kCar,
  kTruck,
  kVan,
  kBus,
  kPedestrian,
  kCyclist,
  kTricyclist,
  kMotorcyclist,
  kBarrowlist,
  kTrafficCone,
  kUnknown
};

// Case-insensitive; anything unrecognised gives kUnknown.
ObjectClass parseObjectClass(const std::string& name);
// Canonical spelling ("Car", ..., "TrafficCone"; "Unknown" for kUnknown).
std::string objectClassName(ObjectClass cls);

// Axis-aligned image box (pixels).
struct Box2d
{
  double xmin = 0.0;
  double ymin = 0.0;
  double xmax = 0.0;
  double ymax = 0.0;
};

// Oriented 3D box: centre, size, yaw about +z. l lies along +x at yaw 0, w along +y, h along +z.
struct Box3d
{
  Eigen::Vector3d center = Eigen::Vector3d::Zero();
  double l = 0.0;
  double w = 0.0;
  double h = 0.0;
  double yaw = 0.0;
};

// The 8 corners of a box: bottom face (z = cz - h/2) counter-clockwise from (+l/2, +w/2), then
// the top face in the same order.
std::array<Eigen::Vector3d, 8> boxCorners(const Box3d& box);

// Fields only present in cooperative labels (cooperative/label/*.json). Empty strings / -1 when
// the field is absent or "-1" in the file.
struct CooperativeLabelInfo
{
  std::string from_side;  // "veh", "inf" or "coop"
  std::int64_t veh_pointcloud_timestamp_us = -1;
  std::int64_t inf_pointcloud_timestamp_us = -1;
  std::string veh_frame_id;
  std::string inf_frame_id;
  std::string veh_track_id;
  std::string inf_track_id;
  std::string veh_token;
  std::string inf_token;
};

// One labelled object (an element of a DAIR-V2X label list).
struct Label
{
  std::string token;
  ObjectClass type = ObjectClass::kUnknown;
  // The class string exactly as read (or to be written); when empty the writer writes
  // objectClassName(type).
  std::string type_name;
  std::string track_id;
  int truncated_state = 0;
  int occluded_state = 0;
  double alpha = 0.0;
  Box2d box_2d;
  // 3d_location (centre), 3d_dimensions {h, w, l}, rotation (yaw).
  Box3d box;
  // True when the record carries the cooperative fields (from_side, veh_*/inf_*).
  bool has_cooperative = false;
  CooperativeLabelInfo cooperative;
  // DAIR-V2X-C label_world boxes carry their 8 corners in world coordinates; empty otherwise.
  std::vector<Eigen::Vector3d> world_8_points;
};

// Cooperative calibration correction of the infrastructure pose (m). How it is applied differs
// between data sets: see alignment.h.
struct SystemErrorOffset
{
  double delta_x = 0.0;
  double delta_y = 0.0;
};

// Frame ids are zero-padded 6-digit strings, sequence ids 4-digit strings.
std::string formatFrameId(int index);
std::string formatSequenceId(int index);

}  // namespace data
}  // namespace dh_vlm

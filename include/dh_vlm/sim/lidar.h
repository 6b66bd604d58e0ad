// Ray-cast LiDAR of the synthetic scenarios: a roof-mounted 360-degree spinning vehicle LiDAR
// and a pole-mounted, down-tilted infrastructure LiDAR with a ~100-degree field of view, both
// cast analytically against upright oriented boxes (agents and occluders) and the ground plane
// z = 0, with Gaussian range noise and random drop-out. Besides the points it counts, per box,
// the rays that reached it and the rays that would have reached it without anything in front,
// which give the labels' visibility and occlusion state.
#pragma once

#include "dh_vlm/data/types.h"
#include "dh_vlm/sim/rng.h"

#include <Eigen/Geometry>

#include <vector>

namespace dh_vlm
{
namespace sim
{
struct LidarConfig
{
  // Beam elevations (rad) of the physical sensor and its horizontal field of view (rad,
  // azimuth in [azimuth_min, azimuth_max)), sampled in `columns` firings.
  std::vector<double> elevations;
  double azimuth_min = -M_PI;
  double azimuth_max = M_PI;
  int columns = 1800;
  // The physical sensor is pitched down by this angle (rad) relative to the output frame, whose
  // z axis stays up (the DAIR-V2X "virtual LiDAR" convention for the roadside).
  double pitch_down = 0.0;
  double min_range = 1.0;
  double max_range = 100.0;
  double range_noise = 0.02;    // sigma (m)
  double dropout = 0.02;        // base probability; grows linearly to 3x at max_range
  double sweep_duration = 0.1;  // s, spread of the per-point timestamps
};

// 32 beams from -25 to +15 degrees, 0.2 degree azimuth steps, 100 m.
LidarConfig vehicleLidarConfig();
// 80 beams over 30 degrees, 100-degree horizontal field of view, tilted 12 degrees down, 100 m.
LidarConfig infrastructureLidarConfig();

struct RayBox
{
  data::Box3d box;  // world (local frame) box, centre at half height
  float intensity = 80.0f;
  bool labelled = true;  // false: occluder (its counts are left at zero)
};

struct ScanResult
{
  // Points in the sensor's output frame; timestamp filled when with_time is set.
  data::PointCloud cloud;
  std::vector<int> returns;         // per box: points kept in the cloud
  std::vector<int> visible_rays;    // per box: rays whose first hit was the box (before drop-out)
  std::vector<int> potential_rays;  // per box: rays crossing the box within range, ignoring others
  int rays = 0;
};

class LidarSimulator
{
public:
  explicit LidarSimulator(const LidarConfig& config);

  const LidarConfig& config() const
  {
    return config_;
  }
  // sensor_to_world: pose of the output frame. with_time: write per-point times
  // time_center_s + (column fraction - 0.5) * sweep_duration.
  ScanResult scan(const Eigen::Isometry3d& sensor_to_world, const std::vector<RayBox>& boxes, Rng& rng, bool with_time,
                  double time_center_s) const;

  // Analytic ray/box entry distance (slab method) in the world frame; false when the ray misses
  // or the box lies behind. Exposed for tests.
  static bool intersectBox(const Eigen::Vector3d& origin, const Eigen::Vector3d& dir, const data::Box3d& box,
                           double& t_enter);

private:
  LidarConfig config_;
  std::vector<Eigen::Vector3d> dirs_;  // unit directions in the output frame
  std::vector<double> time_fraction_;
  std::vector<int> bin_;  // azimuth bin of each ray (output frame)
  static constexpr int kBins = 720;
};

}  // namespace sim
}  // namespace dh_vlm

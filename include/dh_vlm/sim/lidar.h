// Ray-cast LiDAR of the synthetic scenarios: a roof-mounted 360-degree 40-beam vehicle LiDAR
// and a pole-mounted, forward-looking long-range infrastructure LiDAR with a ~95-degree field
// of view, both cast analytically against upright oriented boxes (agents and occluders) and
// the ground plane z = 0, with Gaussian range noise, random drop-out and a per-surface
// reflectivity turned into the side's intensity convention (vehicle files: uint8 0..255;
// infrastructure files: float 0..1, see docs/architecture.md). Besides the points it counts,
// per box, the rays that reached it and the rays that would have reached it without anything
// in front, which give the labels' visibility and occlusion state.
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
  // Stored intensity = clamp(intensity_gain * intensity_max * reflectivity^intensity_gamma *
  // exp(N(0, sigma)), 0, intensity_max), rounded when integer_intensity: the two sides' files
  // follow different conventions and their distributions differ in spread (the vehicle
  // sensor's is compressed, gamma < 1).
  double intensity_max = 255.0;
  double intensity_gain = 1.0;
  double intensity_gamma = 1.0;
  double intensity_log_sigma = 0.4;
  bool integer_intensity = true;
  float ground_reflectivity = 0.1f;
};

// 40 beams from -25 to +15 degrees, dense near the horizon (a Pandar40-like pattern), 0.2
// degree azimuth steps, 200 m, uint8 intensity.
LidarConfig vehicleLidarConfig();
// Forward-looking long-range roadside sensor: 95-degree horizontal field of view, many beams
// concentrated a few degrees below the horizon (where the far road lies), 300 m, float
// intensity in [0, 1]. Level physical sensor; its output frame sits below it (see scan).
LidarConfig infrastructureLidarConfig();

struct RayBox
{
  data::Box3d box;            // world (local frame) box, centre at half height
  float reflectivity = 0.3f;  // 0..1
  bool labelled = true;       // false: occluder (its counts are left at zero)
  // Share of rays that pass through (tree crowns); decided per ray and box by a hash, so that
  // it draws nothing from the noise stream.
  float porosity = 0.0f;
  // Foliage: a ray that stops in the box returns from a depth spread over this share of its
  // path through the box (hashed per ray like porosity), so that a crown gives points through
  // its volume as leaves do, not one closed surface. 0: the entry surface.
  float scatter = 0.0f;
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
  // time_center_s + (column fraction - 0.5) * sweep_duration. origin_height: height of the
  // physical sensor above the output frame's origin (the roadside's virtual LiDAR frame lies
  // ~1.7 m above the road while the scanner sits on top of its pole).
  ScanResult scan(const Eigen::Isometry3d& sensor_to_world, const std::vector<RayBox>& boxes, Rng& rng, bool with_time,
                  double time_center_s, double origin_height = 0.0) const;

  // Analytic ray/box entry distance (slab method) in the world frame; false when the ray misses
  // or the box lies behind. Exposed for tests.
  static bool intersectBox(const Eigen::Vector3d& origin, const Eigen::Vector3d& dir, const data::Box3d& box,
                           double& t_enter);
  // The same with the exit distance.
  static bool intersectBox(const Eigen::Vector3d& origin, const Eigen::Vector3d& dir, const data::Box3d& box,
                           double& t_enter, double& t_exit);

private:
  LidarConfig config_;
  std::vector<Eigen::Vector3d> dirs_;  // unit directions in the output frame
  std::vector<double> time_fraction_;
  std::vector<int> bin_;  // azimuth bin of each ray (output frame)
  static constexpr int kBins = 720;
};

}  // namespace sim
}  // namespace dh_vlm

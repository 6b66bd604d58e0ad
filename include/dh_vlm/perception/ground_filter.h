// Ground segmentation of one LiDAR sweep that works for the vehicle roof LiDAR and for the
// roadside LiDAR (level virtual-LiDAR frame ~1.7 m above the road) without a hand-set sensor
// height, after Autoware's scan ground filter: the ground height under the sensor comes from
// a robust plane fit to the lowest points of a coarse grid, then each azimuth ray is walked
// outward in radial cells and a cell is ground while its lowest point stays within the global
// slope (from the sensor's foot) and the local slope (from the previous ground cell), with a
// non-ground height as the floor of both limits (kerbs below it stay ground).
#pragma once

#include <Eigen/Core>

#include <cstdint>
#include <vector>

namespace dh_vlm
{
namespace perception
{
struct GroundFilterConfig
{
  // Radial length of a scan cell (m) and angular width of a ray (deg).
  double cell_size = 0.5;
  double ray_angle_deg = 1.0;
  // Largest slope of the ground as seen from the sensor's foot, and between neighbouring
  // ground cells of a ray (deg).
  double global_slope_deg = 10.0;
  double local_slope_deg = 13.0;
  // Points more than this above their cell's ground are non-ground (m); it is also the least
  // height step that the slope limits allow. 0.15, not Autoware's 0.2: a 0.42 m cone seen
  // from the pole keeps enough of itself (evaluate_perception: vehicle-hidden recall
  // 0.65 -> 0.68 on seed 1, 0.1 gained nothing more).
  double non_ground_height = 0.15;
  // The plane fit that gives the ground height under the sensor uses the lowest point of each
  // cell of this size (m) within this radius (m).
  double fit_cell_size = 1.0;
  double fit_radius = 40.0;
  int fit_iterations = 200;
};

// The estimated ground: the fitted plane and, per ray, the ground cells found by the scan.
class GroundModel
{
public:
  // z = plane[0] + plane[1] x + plane[2] y (sensor frame). valid is false when the cloud held
  // no point; heights then read 0.
  Eigen::Vector3d plane = Eigen::Vector3d::Zero();
  bool valid = false;

  double planeHeightAt(double x, double y) const
  {
    return plane[0] + plane[1] * x + plane[2] * y;
  }
  // Ground height below (x, y) from the ground cells of its ray: interpolated between the
  // ground cells before and after that range, the nearest one's height outside them, the
  // plane when the ray has none.
  double heightAt(double x, double y) const;

private:
  friend class GroundFilter;
  struct RayGround
  {
    std::vector<float> range;
    std::vector<float> height;
  };
  std::vector<RayGround> rays_;
  double ray_angle_ = 0.0;
};

class GroundFilter
{
public:
  explicit GroundFilter(const GroundFilterConfig& config = GroundFilterConfig());

  // is_ground[i] = 1 for ground points (same length as points). Non-finite points are marked
  // non-ground and otherwise ignored; an empty cloud gives an empty result and an invalid model.
  std::vector<std::uint8_t> segment(const std::vector<Eigen::Vector3f>& points, GroundModel* model = nullptr) const;
  // The same by the plain definition (the fit cells' lowest points through a hash map, the scan
  // order by a comparison sort); segment() uses a dense grid and a counting sort and must
  // give identical labels and ground. For tests.
  std::vector<std::uint8_t> segmentReference(const std::vector<Eigen::Vector3f>& points,
                                             GroundModel* model = nullptr) const;

  // The plane fit alone (exposed for tests): robust fit to the per-cell lowest points with the
  // slope limited to global_slope_deg; fewer than 3 cells give a level plane at the lowest point.
  GroundModel fitPlane(const std::vector<Eigen::Vector3f>& points) const;

private:
  GroundModel fitPlane(const std::vector<Eigen::Vector3f>& points, bool reference) const;
  std::vector<std::uint8_t> segment(const std::vector<Eigen::Vector3f>& points, GroundModel* model,
                                    bool reference) const;

  GroundFilterConfig config_;
};

}  // namespace perception
}  // namespace dh_vlm

// Detection from one LiDAR sweep: region-of-interest crop, voxel grid, ground filter,
// Euclidean clustering of the non-ground points, a fitted rectangle and a size-rule class per
// cluster. The same defaults serve the vehicle roof LiDAR and the roadside LiDAR.
#pragma once

#include "dh_vlm/data/types.h"
#include "dh_vlm/perception/background_model.h"
#include "dh_vlm/perception/detection.h"
#include "dh_vlm/perception/ground_filter.h"
#include "dh_vlm/perception/object_fit.h"

#include <vector>

namespace dh_vlm
{
namespace perception
{
struct RegionOfInterest
{
  // Kept box in the sensor frame (m).
  double x_min = -100.0, x_max = 100.0;
  double y_min = -100.0, y_max = 100.0;
  double z_min = -6.0, z_max = 6.0;
  // Dropped box around the sensor (m): the roof LiDAR sees its own car; for the roadside frame
  // it is the pole's foot. An empty box (min >= max) drops nothing.
  double exclude_x_min = -2.5, exclude_x_max = 2.5;
  double exclude_y_min = -1.2, exclude_y_max = 1.2;
};

struct DetectorConfig
{
  RegionOfInterest roi;
  // Voxel edge (m); <= 0 keeps every point.
  double voxel_size = 0.3;
  GroundFilterConfig ground;
  // Euclidean clustering of the non-ground points (m, points after the voxel grid).
  double cluster_tolerance = 0.7;
  // Tolerance growth with BEV range (m per m, clustering.h): 0.015 joins the roof scan lines of
  // a car 70 m from the roadside pole (~1 m apart) and keeps 0.7 m within 47 m.
  double cluster_tolerance_per_metre = 0.015;
  // 2, not PCL's usual 10: a traffic cone 50 m from the roadside pole is 2 voxels; the size
  // rule and the floating / height checks reject the clutter that lets through.
  int min_cluster_points = 2;
  int max_cluster_points = 3000;
  // A cluster whose lowest point lies more than this above the ground below its centre
  // floats (tree crown, sign, overhang) and is no road user (m).
  double max_floating_gap = 1.0;
  // A cluster taller than this (z extent, m) is a facade, pole or tree, not a road user.
  double max_object_height = 5.0;
  RectangleFitConfig fit;
  ClassRuleConfig classes;
  // Grow vehicle boxes to their class's mean size away from the sensor (object_fit.h): a
  // partial view's box centre otherwise lies metres from the vehicle's.
  bool complete_vehicle_boxes = true;
};

// Point counts and wall time (ms, steady clock) at each stage of the latest call.
struct DetectorStats
{
  int input_points = 0;
  // Points dropped for a non-finite coordinate.
  int non_finite_points = 0;
  int roi_points = 0;
  int voxel_points = 0;
  int ground_points = 0;
  // Non-ground points that the background model took out before clustering.
  int background_points = 0;
  int clusters = 0;
  // Clusters that the size rule rejected (walls, hedges, fragments).
  int rejected_clusters = 0;
  // Clusters dropped before the box fit: floating above the ground, taller than any vehicle.
  int floating_clusters = 0;
  int tall_clusters = 0;
  int detections = 0;
  // Stage times: crop (finite check + ROI), voxel grid, ground filter, clustering (kd-tree and
  // Euclidean extraction), box fit and classification of every cluster, and the whole call.
  double crop_ms = 0.0;
  double voxel_ms = 0.0;
  double ground_ms = 0.0;
  double background_ms = 0.0;
  double cluster_ms = 0.0;
  double fit_ms = 0.0;
  double total_ms = 0.0;
};

class LidarDetector
{
public:
  explicit LidarDetector(const DetectorConfig& config = DetectorConfig());

  // Detections in the cloud's frame. Intensity and per-point time are not used. An empty cloud
  // (or one with no finite point) gives no detection; this never throws on cloud content.
  // With a background model, the non-ground points (voxel centroids) that it calls background
  // are dropped before clustering: the ground filter still sees the whole sweep.
  std::vector<Detection> detect(const data::PointCloud& cloud, DetectorStats* stats = nullptr,
                                const BackgroundModel* background = nullptr) const;

  const DetectorConfig& config() const
  {
    return config_;
  }

private:
  DetectorConfig config_;
  GroundFilter ground_filter_;
};

}  // namespace perception
}  // namespace dh_vlm

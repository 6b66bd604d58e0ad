// Object clusters of one LiDAR sweep, simple enough for the data library (no PCL filters or
// kd-trees): a local ground estimate (the lowest point of the cells around each point), the
// points above it, and exact Euclidean clustering of those on a hash grid (two points share a
// cluster when a chain of points, each within `tolerance` of the next, joins them). Used by
// cloud_stats to compare the clutter of real and synthetic clouds; a plain O(n^2) reference
// lives beside the fast one for the tests.
#pragma once

#include "dh_vlm/data/types.h"

#include <Eigen/Core>

#include <vector>

namespace dh_vlm
{
namespace data
{
struct ClusterParams
{
  // Horizontal cells of the ground estimate (m) and how many cells each side the lowest point is
  // looked for: the ground under a point is the lowest point within about +-2.5 m.
  double ground_cell = 1.0;
  int ground_window = 2;
  // Points this far above their ground are object points (m).
  double ground_clearance = 0.25;
  // A cell's ground is capped this far above the sweep's dominant ground height, so that a
  // roof whose ground is hidden is still an object; points more than ground_noise below the
  // dominant height are noise (multipath) and dropped.
  double ground_cap = 1.0;
  double ground_noise = 1.5;
  // Euclidean clustering distance (m), smallest cluster kept, horizontal range of the points
  // clustered (m, from the sensor).
  double tolerance = 0.5;
  int min_points = 3;
  double max_range = 80.0;
};

struct PointCluster
{
  std::vector<int> indices;  // into the sweep's points
  Eigen::Vector3f min = Eigen::Vector3f::Zero();
  Eigen::Vector3f max = Eigen::Vector3f::Zero();
  // Largest horizontal extent over 8 directions (every 22.5 deg; within 2 % of the diameter),
  // and the highest point above its ground.
  double footprint = 0.0;
  double height = 0.0;
};

// Ground height under every point (NaN for dropped noise points and points beyond max_range).
std::vector<float> localGround(const PointCloud& cloud, const ClusterParams& params);

// Groups of point indices, each a connected component of the "within tolerance" relation over
// the given points; clusters sorted by their smallest index, indices ascending inside.
std::vector<std::vector<int>> euclideanClusters(const std::vector<Eigen::Vector3f>& points, double tolerance);
// The same by breadth-first search over all pairs (the reference of the tests).
std::vector<std::vector<int>> euclideanClustersPlain(const std::vector<Eigen::Vector3f>& points, double tolerance);

// Ground removal, clustering and the measures of each cluster with at least min_points points.
std::vector<PointCluster> clusterCloud(const PointCloud& cloud, const ClusterParams& params);

// Size classes by footprint (< 0.5, 0.5-2, 2-6, >= 6 m) and height bands by the highest point
// above ground (< 1, 1-2.5, 2.5-5, >= 5 m).
int footprintClass(double footprint);
int heightBand(double height);

}  // namespace data
}  // namespace dh_vlm

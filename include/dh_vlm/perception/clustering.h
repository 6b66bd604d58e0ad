// Voxel-grid downsampling and Euclidean clustering (the connected components of the graph that links points closer than
// a tolerance, as PCL's EuclideanClusterExtraction) on a dense BEV grid of cells as wide as the base tolerance: a point
// searches the columns within its reach (its own and the 8 adjacent ones near the sensor, more where the tolerance
// grows with range), so no kd-tree is built. Voxel grid: one point per occupied voxel, the centroid of its points, as
// PCL's VoxelGrid (voxel index floor(p / leaf) per axis), ordered by voxel (x index, then y, then z), found by a
// counting sort over BEV columns instead of a comparison sort. The detector's hot path; the *Reference functions are
// the plain definitions that the tests hold them against.
#pragma once

#include <Eigen/Core>

#include <vector>

namespace dh_vlm
{
namespace perception
{
struct ClusteringConfig
{
  // Points closer than this (m, 3-D distance) are in one cluster.
  double tolerance = 0.7;
  // Far from the sensor the tolerance grows to this many metres per metre of BEV range (0:
  // constant): a point's tolerance is max(tolerance, tolerance_per_metre * range), and two
  // points link when closer than the larger of theirs. Scan lines on a far car's roof, seen
  // from a roadside pole, lie about a metre apart.
  double tolerance_per_metre = 0.0;
  // Clusters with fewer or more points are dropped whole (not split), as PCL does.
  int min_points = 10;
  int max_points = 3000;
};

// Centroids of the occupied voxels of edge `leaf` (m). Non-finite points are skipped; leaf <= 0
// returns the finite points unchanged.
std::vector<Eigen::Vector3f> voxelDownsample(const std::vector<Eigen::Vector3f>& points, double leaf);
// The same through a std::map keyed by voxel index.
std::vector<Eigen::Vector3f> voxelDownsampleReference(const std::vector<Eigen::Vector3f>& points, double leaf);

// Clusters as lists of point indices: each list ascending, lists ordered by their first index.
// Non-finite points belong to no cluster.
std::vector<std::vector<int>> euclideanClusters(const std::vector<Eigen::Vector3f>& points,
                                                const ClusteringConfig& config = ClusteringConfig());

// The same result by breadth-first search over all pairs (O(n^2)); for tests.
std::vector<std::vector<int>> euclideanClustersReference(const std::vector<Eigen::Vector3f>& points,
                                                         const ClusteringConfig& config = ClusteringConfig());

}  // namespace perception
}  // namespace dh_vlm

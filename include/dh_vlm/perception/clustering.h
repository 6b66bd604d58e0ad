// Euclidean clustering (the connected components of the graph that links points closer than a
// tolerance, as PCL's EuclideanClusterExtraction) on a dense BEV grid of tolerance-sized cells:
// every neighbour of a point lies in its own or one of the 8 adjacent columns, so no kd-tree is
// built. The detector's hot path; euclideanClustersReference is the plain O(n^2) definition
// that the tests hold it against.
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
  // Clusters with fewer or more points are dropped whole (not split), as PCL does.
  int min_points = 10;
  int max_points = 3000;
};

// Clusters as lists of point indices: each list ascending, lists ordered by their first index.
// Non-finite points belong to no cluster.
std::vector<std::vector<int>> euclideanClusters(const std::vector<Eigen::Vector3f>& points,
                                                const ClusteringConfig& config = ClusteringConfig());

// The same result by breadth-first search over all pairs (O(n^2)); for tests.
std::vector<std::vector<int>> euclideanClustersReference(const std::vector<Eigen::Vector3f>& points,
                                                         const ClusteringConfig& config = ClusteringConfig());

}  // namespace perception
}  // namespace dh_vlm

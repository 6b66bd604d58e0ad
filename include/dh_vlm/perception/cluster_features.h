// Features of one point cluster for the learned object-versus-clutter and class model
// (cluster_classifier.h): the fitted box's extent, the point count and density, the height
// profile above the ground (fractions of the points in height bands, lowest and highest point),
// how well the box's edges explain the points (an L-shape or a single face has its points on
// the edges, a tree crown or a hedge inside), the BEV shape (linearity of the points' spread),
// the range and the sensor's height above the ground. Computed by the detector for every
// cluster and by train_cluster_classifier on labelled clusters, so training and inference see
// the same numbers.
#pragma once

#include "dh_vlm/data/types.h"

#include <Eigen/Core>

#include <array>
#include <string>
#include <vector>

namespace dh_vlm
{
namespace perception
{
// Feature order (the model file names them, and loading checks the names).
enum ClusterFeature
{
  kFeatLength = 0,    // box l (m, fitted rectangle, before vehicle completion)
  kFeatWidth,         // box w (m)
  kFeatHeight,        // box h (m, bottom on the ground where known)
  kFeatLogPoints,     // log(number of points)
  kFeatRange,         // BEV distance of the points' centroid from the sensor (m)
  kFeatBottomGap,     // lowest point above the ground below the centroid (m)
  kFeatTopHeight,     // highest point above that ground (m)
  kFeatBand0,         // fraction of points 0 .. 0.3 m above the ground (below 0 counts here)
  kFeatBand1,         // 0.3 .. 0.8 m
  kFeatBand2,         // 0.8 .. 1.3 m
  kFeatBand3,         // 1.3 .. 1.8 m
  kFeatBand4,         // 1.8 .. 2.5 m
  kFeatBand5,         // above 2.5 m
  kFeatHeightMean,    // mean point height above the ground (m)
  kFeatHeightStd,     // its standard deviation (m)
  kFeatEdgeFill,      // fraction of points within kEdgeBand of the box's nearest BEV edge
  kFeatEdgeDistance,  // mean BEV distance to the nearest edge over half the width (0: all on edges)
  kFeatLinearity,     // 1 - minor / major eigenvalue of the points' BEV covariance
  kFeatDensity,       // points per m^2 of the box's largest vertical face, times (range / 10 m)^2
  kFeatSensorHeight,  // sensor above the ground below it (m): tells the roof LiDAR from the pole
  kNumClusterFeatures
};

using ClusterFeatureVector = std::array<float, kNumClusterFeatures>;

// Names in feature order ("length", "width", ...).
const std::vector<std::string>& clusterFeatureNames();

// Half-width (m) of the band along the box edges in which a point counts as on an edge.
constexpr double kEdgeBand = 0.2;

// Features of `points` (sensor frame, non-finite points skipped) with `box` their fitted
// rectangle (fitRectangle), ground_z the ground height below their centroid and sensor_height
// the sensor's height above the ground below it. No finite point gives all zeros; a
// non-finite ground_z counts as the lowest point's height.
ClusterFeatureVector clusterFeatures(const std::vector<Eigen::Vector3f>& points, const data::Box3d& box,
                                     double ground_z, double sensor_height);

}  // namespace perception
}  // namespace dh_vlm

// Cluster features for the learned classifier (cluster_features.h).
#include "dh_vlm/perception/cluster_features.h"

#include <algorithm>
#include <cmath>

namespace dh_vlm
{
namespace perception
{
const std::vector<std::string>& clusterFeatureNames()
{
  static const std::vector<std::string> names = {
      "length",     "width",        "height",        "log_points",   "range",        "bottom_gap",   "top_height",
      "band_0_0.3", "band_0.3_0.8", "band_0.8_1.3",  "band_1.3_1.8", "band_1.8_2.5", "band_2.5_up",  "height_mean",
      "height_std", "edge_fill",    "edge_distance", "linearity",    "density",      "sensor_height"};
  return names;
}

ClusterFeatureVector clusterFeatures(const std::vector<Eigen::Vector3f>& points, const data::Box3d& box,
                                     double ground_z, double sensor_height)
{
  ClusterFeatureVector f{};
  std::vector<Eigen::Vector3d> pts;
  pts.reserve(points.size());
  Eigen::Vector2d centroid = Eigen::Vector2d::Zero();
  double zmin = INFINITY, zmax = -INFINITY;
  for (const Eigen::Vector3f& p : points)
  {
    if (!p.allFinite())
    {
      continue;
    }
    pts.push_back(p.cast<double>());
    centroid += pts.back().head<2>();
    zmin = std::min(zmin, pts.back().z());
    zmax = std::max(zmax, pts.back().z());
  }
  if (pts.empty())
  {
    return f;
  }
  const double n = static_cast<double>(pts.size());
  centroid /= n;
  const double ground = std::isfinite(ground_z) ? ground_z : zmin;
  const double l = std::isfinite(box.l) ? box.l : 0.0;
  const double w = std::isfinite(box.w) ? box.w : 0.0;
  const double h = std::isfinite(box.h) ? box.h : 0.0;
  const double range = centroid.norm();
  f[kFeatLength] = static_cast<float>(l);
  f[kFeatWidth] = static_cast<float>(w);
  f[kFeatHeight] = static_cast<float>(h);
  f[kFeatLogPoints] = static_cast<float>(std::log(n));
  f[kFeatRange] = static_cast<float>(range);
  f[kFeatBottomGap] = static_cast<float>(zmin - ground);
  f[kFeatTopHeight] = static_cast<float>(zmax - ground);

  // Height profile, edge distances and the BEV covariance in one pass.
  static constexpr double kBandTops[] = {0.3, 0.8, 1.3, 1.8, 2.5};
  const double c = std::isfinite(box.yaw) ? std::cos(box.yaw) : 1.0;
  const double s = std::isfinite(box.yaw) ? std::sin(box.yaw) : 0.0;
  const Eigen::Vector2d box_centre = box.center.allFinite() ? box.center.head<2>() : centroid;
  double sum_h = 0.0, sum_h2 = 0.0, sum_edge = 0.0;
  int on_edge = 0;
  double cxx = 0.0, cxy = 0.0, cyy = 0.0;
  for (const Eigen::Vector3d& p : pts)
  {
    const double hz = p.z() - ground;
    sum_h += hz;
    sum_h2 += hz * hz;
    int band = 5;
    for (int b = 0; b < 5; ++b)
    {
      if (hz < kBandTops[b])
      {
        band = b;
        break;
      }
    }
    f[kFeatBand0 + band] += 1.0f;
    const Eigen::Vector2d d = p.head<2>() - box_centre;
    const double u = c * d.x() + s * d.y();
    const double v = -s * d.x() + c * d.y();
    const double edge = std::max(0.0, std::min(l / 2 - std::abs(u), w / 2 - std::abs(v)));
    sum_edge += edge;
    if (edge <= kEdgeBand)
    {
      ++on_edge;
    }
    const Eigen::Vector2d e = p.head<2>() - centroid;
    cxx += e.x() * e.x();
    cxy += e.x() * e.y();
    cyy += e.y() * e.y();
  }
  for (int b = 0; b < 6; ++b)
  {
    f[kFeatBand0 + b] = static_cast<float>(f[kFeatBand0 + b] / n);
  }
  const double mean_h = sum_h / n;
  f[kFeatHeightMean] = static_cast<float>(mean_h);
  f[kFeatHeightStd] = static_cast<float>(std::sqrt(std::max(0.0, sum_h2 / n - mean_h * mean_h)));
  f[kFeatEdgeFill] = static_cast<float>(on_edge / n);
  f[kFeatEdgeDistance] = static_cast<float>(sum_edge / n / std::max(w / 2, 0.05));
  cxx /= n;
  cxy /= n;
  cyy /= n;
  // Eigenvalues of the symmetric 2x2 covariance.
  const double tr = cxx + cyy;
  const double disc = std::sqrt(std::max(0.0, (cxx - cyy) * (cxx - cyy) / 4 + cxy * cxy));
  const double major = tr / 2 + disc, minor = std::max(0.0, tr / 2 - disc);
  f[kFeatLinearity] = major > 1e-12 ? static_cast<float>(1.0 - minor / major) : 0.0f;
  f[kFeatDensity] = static_cast<float>(n / std::max(l * h, 0.05) * (range / 10.0) * (range / 10.0));
  f[kFeatSensorHeight] = static_cast<float>(std::isfinite(sensor_height) ? sensor_height : 0.0);
  return f;
}

}  // namespace perception
}  // namespace dh_vlm

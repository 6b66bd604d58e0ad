// Point-cloud and label statistics of one side of a data set (points per sweep, ground height,
// elevation / range / azimuth percentiles, intensity storage type and percentiles, class
// counts, object clusters per sweep by footprint class and height band with points-per-cluster
// quantiles), the numbers that tell whether a synthetic data set looks like the real release.
// The accumulator works on plain clouds and labels, so it is tested on hand-built clouds;
// cloudStatsOfDataset reads a V2X-Seq-SPD or DAIR-V2X-C root through the data set readers.
#pragma once

#include "dh_vlm/data/cloud_clusters.h"
#include "dh_vlm/data/types.h"

#include <array>
#include <map>
#include <string>
#include <vector>

namespace dh_vlm
{
namespace data
{
struct SideCloudStats
{
  std::string side;  // "vehicle", "infrastructure" or "cooperative" (labels only)
  int sweeps = 0;
  double points_per_sweep = 0.0;
  // Storage type of the intensity field in the PCD files ("uint8", "float32", ...; "mixed"
  // when the files disagree, empty when no file was read).
  std::string intensity_type;
  // z (m, sensor frame) at percentiles 1 / 5 / 50 of all points, and the densest 0.05 m z bin
  // among the points below the sensor (the ground in a level frame).
  std::vector<double> z_percentiles;  // 1, 5, 50
  double ground_z = 0.0;
  // Median bottom (z - h/2) of the Car labels in the sensor frame; NaN without car labels.
  double car_bottom_z = 0.0;
  // Elevation (deg) at percentiles 0.5 / 99.5 and the extremes.
  std::vector<double> elevation_percentiles;  // 0.5, 99.5
  double elevation_min = 0.0;
  double elevation_max = 0.0;
  // Horizontal range (m) at percentiles 5 / 25 / 50 / 75 / 95 and the farthest point.
  std::vector<double> range_percentiles;
  double range_max = 0.0;
  // Azimuth (deg, atan2(y, x)) at percentiles 0.5 / 99.5 and the share of points with x > 0.
  std::vector<double> azimuth_percentiles;
  double ahead_fraction = 0.0;
  // Intensity as stored, at percentiles 5 / 50 / 95, and its maximum.
  std::vector<double> intensity_percentiles;
  double intensity_max = 0.0;
  // Labels per class name (canonical spelling) over the sweeps read.
  std::map<std::string, int> class_counts;
  int labels = 0;
  // Object clusters (cloud_clusters.h: local ground removed, Euclidean clusters of at least
  // min_points points within max_range), per sweep: all of them, by footprint class (< 0.5,
  // 0.5-2, 2-6, >= 6 m), by height band (< 1, 1-2.5, 2.5-5, >= 5 m above ground) and by both
  // ([footprint][height]); points per cluster at percentiles 10 / 50 / 90 and the share of
  // the sweep's points that lie in clusters.
  double clusters_per_sweep = 0.0;
  std::array<double, 4> clusters_by_footprint{};
  std::array<double, 4> clusters_by_height{};
  std::array<std::array<double, 4>, 4> clusters_by_footprint_height{};
  std::vector<double> cluster_points_percentiles;  // 10, 50, 90
  double clustered_fraction = 0.0;
};

// Collects the points and labels of one side, then summarises them.
class CloudStatsAccumulator
{
public:
  explicit CloudStatsAccumulator(const std::string& side, const ClusterParams& clusters = ClusterParams())
      : side_(side), cluster_params_(clusters)
  {
  }
  // One sweep; intensity_type is the PCD storage type of its intensity field.
  void addCloud(const PointCloud& cloud, const std::string& intensity_type);
  // Labels in the same sensor frame as the clouds (world-frame labels: pass in_sensor_frame
  // false and only the class counts are kept).
  void addLabels(const std::vector<Label>& labels, bool in_sensor_frame = true);
  SideCloudStats finish() const;

private:
  std::string side_;
  ClusterParams cluster_params_;
  std::size_t clusters_ = 0;
  std::size_t clustered_points_ = 0;
  std::array<std::array<std::size_t, 4>, 4> cluster_counts_{};
  std::vector<float> cluster_points_;
  int sweeps_ = 0;
  std::size_t points_ = 0;
  std::string type_;
  std::vector<float> z_;
  std::vector<float> elevation_;
  std::vector<float> range_;
  std::vector<float> azimuth_;
  std::vector<float> intensity_;
  std::size_t ahead_ = 0;
  std::vector<double> car_bottoms_;
  std::map<std::string, int> classes_;
  int labels_ = 0;
};

// Storage type of a field in a PCD file's header ("uint8", "int16", "float32", "float64", ...);
// empty when the header has no such field. Throws dh_vlm::Error naming the file when it cannot
// be read or has no FIELDS / SIZE / TYPE lines.
std::string pcdFieldType(const std::string& path, const std::string& field);

// Statistics of `frames` sweeps per side spread evenly over a data set (0: every frame).
// format: "spd" (vehicle and infrastructure sides with their LiDAR labels) or "dair-v2x-c"
// (both sides' clouds, cooperative world-frame labels counted by class).
std::vector<SideCloudStats> cloudStatsOfDataset(const std::string& root, const std::string& format, int frames,
                                                const ClusterParams& clusters = ClusterParams());

// Human-readable table and JSON of the statistics.
std::string cloudStatsToText(const std::vector<SideCloudStats>& stats);
std::string cloudStatsToJson(const std::vector<SideCloudStats>& stats);

}  // namespace data
}  // namespace dh_vlm

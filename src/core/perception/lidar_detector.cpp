// Crop -> voxel grid -> ground filter -> Euclidean clusters -> rectangle + features -> learned
// class and score, or the size rule (lidar_detector.h). The voxel grid and the clustering are this package's
// (clustering.h): PCL's VoxelGrid and kd-tree clustering took ~80 % of a sweep.
#include "dh_vlm/perception/lidar_detector.h"

#include "dh_vlm/common/error.h"
#include "dh_vlm/common/package_paths.h"
#include "dh_vlm/perception/clustering.h"

#include <algorithm>
#include <cctype>
#include <chrono>
#include <cmath>
#include <limits>

namespace dh_vlm
{
namespace perception
{
namespace
{
using Clock = std::chrono::steady_clock;
double msBetween(Clock::time_point a, Clock::time_point b)
{
  return std::chrono::duration<double, std::milli>(b - a).count();
}

bool isVehicle(data::ObjectClass cls)
{
  const ClassGroup g = classGroup(cls);
  return g == ClassGroup::kVehicle || g == ClassGroup::kLargeVehicle;
}

// True when `p` (BEV) lies in `box` grown by `margin` on each side.
bool insideBev(const Eigen::Vector2d& p, const data::Box3d& box, double margin)
{
  const Eigen::Vector2d d = p - box.center.head<2>();
  const double c = std::cos(box.yaw), s = std::sin(box.yaw);
  return std::abs(c * d.x() + s * d.y()) <= box.l / 2 + margin &&
         std::abs(-s * d.x() + c * d.y()) <= box.w / 2 + margin;
}

// Wall time of consecutive stages: lap() returns the ms since the previous lap.
class StageClock
{
public:
  StageClock() : start_(Clock::now()), last_(start_) {}
  double lap()
  {
    const Clock::time_point now = Clock::now();
    const double ms = msBetween(last_, now);
    last_ = now;
    return ms;
  }
  double total() const
  {
    return msBetween(start_, Clock::now());
  }

private:
  Clock::time_point start_, last_;
};

// Stage 1: finite points inside the region of interest, outside the box around the sensor.
std::vector<Eigen::Vector3f> cropToRegion(const data::PointCloud& cloud, const RegionOfInterest& roi,
                                          DetectorStats& stats)
{
  std::vector<Eigen::Vector3f> cropped;
  cropped.reserve(cloud.points.size());
  for (const Eigen::Vector3f& p : cloud.points)
  {
    if (!p.allFinite())
    {
      ++stats.non_finite_points;
      continue;
    }
    if (p.x() < roi.x_min || p.x() > roi.x_max || p.y() < roi.y_min || p.y() > roi.y_max || p.z() < roi.z_min ||
        p.z() > roi.z_max)
    {
      continue;
    }
    if (p.x() > roi.exclude_x_min && p.x() < roi.exclude_x_max && p.y() > roi.exclude_y_min &&
        p.y() < roi.exclude_y_max)
    {
      continue;
    }
    cropped.push_back(p);
  }
  stats.roi_points = static_cast<int>(cropped.size());
  return cropped;
}

// Stage 3: the points that the ground filter leaves (the filter sees the whole sweep).
std::vector<Eigen::Vector3f> nonGroundPoints(const std::vector<Eigen::Vector3f>& pts, const GroundFilter& filter,
                                             GroundModel* ground, DetectorStats& stats)
{
  const std::vector<std::uint8_t> is_ground = filter.segment(pts, ground);
  std::vector<Eigen::Vector3f> objects;
  objects.reserve(pts.size());
  for (std::size_t i = 0; i < pts.size(); ++i)
  {
    if (is_ground[i])
    {
      ++stats.ground_points;
    }
    else
    {
      objects.push_back(pts[i]);
    }
  }
  return objects;
}

// Stage 4: the fixed sensor's static scene out before clustering.
void dropBackground(std::vector<Eigen::Vector3f>& objects, const BackgroundModel& background, DetectorStats& stats)
{
  const std::size_t before = objects.size();
  objects.erase(std::remove_if(objects.begin(), objects.end(),
                               [&background](const Eigen::Vector3f& p) { return background.isBackground(p); }),
                objects.end());
  stats.background_points = static_cast<int>(before - objects.size());
}

// Stage 6: one cluster's box and features, or false for a cluster that floats above the
// ground or rises higher than any road user (checked before the costlier box fit).
bool buildCandidate(const std::vector<Eigen::Vector3f>& objects, const std::vector<int>& cluster,
                    const GroundModel& ground, double sensor_height, const DetectorConfig& config, bool want_features,
                    std::vector<Eigen::Vector3f>& members, Detection& d, ClusterFeatureVector& features,
                    DetectorStats& stats)
{
  members.clear();
  Eigen::Vector2d centre = Eigen::Vector2d::Zero();
  float zmin = std::numeric_limits<float>::infinity(), zmax = -zmin;
  for (const int i : cluster)
  {
    const Eigen::Vector3f& p = objects[i];
    members.push_back(p);
    centre += p.head<2>().cast<double>();
    zmin = std::min(zmin, p.z());
    zmax = std::max(zmax, p.z());
  }
  centre /= static_cast<double>(members.size());
  const double ground_z = ground.heightAt(centre.x(), centre.y());
  if (zmin - ground_z > config.max_floating_gap)
  {
    ++stats.floating_clusters;
    return false;
  }
  if (zmax - zmin > config.max_object_height)
  {
    ++stats.tall_clusters;
    return false;
  }
  const Clock::time_point t0 = Clock::now();
  d = Detection();
  // The box bottom goes down to the lower of the ray's ground and the fitted plane: far from
  // the sensor the scan takes the lowest points of a vehicle for ground (ground rings lie
  // metres apart there), which would cut the box short.
  const double bottom_z = std::min(ground_z, ground.planeHeightAt(centre.x(), centre.y()));
  d.box = fitRectangle(members, bottom_z, config.fit);
  d.num_points = static_cast<int>(members.size());
  const double bottom = d.box.center.z() - d.box.h / 2;
  double sum = 0.0, sum2 = 0.0;
  for (const Eigen::Vector3f& p : members)
  {
    const double hz = p.z() - bottom;
    sum += hz;
    sum2 += hz * hz;
  }
  d.height_mean = sum / members.size();
  d.height_std = std::sqrt(std::max(0.0, sum2 / members.size() - d.height_mean * d.height_mean));
  const Clock::time_point t1 = Clock::now();
  stats.box_ms += msBetween(t0, t1);
  features = ClusterFeatureVector{};
  if (want_features)
  {
    features = clusterFeatures(members, d.box, bottom_z, sensor_height);
    stats.features_ms += msBetween(t1, Clock::now());
  }
  return true;
}

// Stage 7: class and score of every candidate (the model, all clusters in one batch, or the
// size rule); clutter out, vehicle boxes completed.
std::vector<Detection> classifyCandidates(std::vector<Detection>& boxes,
                                          const std::vector<ClusterFeatureVector>& features,
                                          const DetectorConfig& config, const ClusterClassifier* model,
                                          std::vector<Eigen::Vector2d>& seen, DetectorStats& stats)
{
  const Clock::time_point t0 = Clock::now();
  std::vector<ClusterScores> raw;
  if (model)
  {
    raw.resize(boxes.size());
    model->rawScores(features.data(), features.size(), raw.data());
  }
  std::vector<Detection> detections;
  for (std::size_t k = 0; k < boxes.size(); ++k)
  {
    Detection& d = boxes[k];
    bool kept = true;
    if (model)
    {
      ClusterClassifier::classifyFromRawScores(d, raw[k]);
      kept = d.score >= config.min_detection_score;
    }
    else
    {
      kept = classifyBySize(d, config.classes);
    }
    if (!kept)
    {
      ++stats.rejected_clusters;
      continue;
    }
    seen.push_back(d.box.center.head<2>());
    if (config.complete_vehicle_boxes)
    {
      completeVehicleBox(d, config.classes);
    }
    detections.push_back(d);
  }
  stats.classify_ms += msBetween(t0, Clock::now());
  return detections;
}

}  // namespace

// Drops vehicle detections that are fragments of a better-scored one (DetectorConfig). seen[i]
// is detection i's BEV centre before the amodal completion (its points' rectangle): a fragment
// whose points lie in the better box is part of that vehicle even when its own completed box,
// grown away from the sensor, ends up beside it (far cars split into near face and roof line
// gave a second Car 1-3 m to the side on generated seeds 201-203).
int suppressDuplicateVehicles(std::vector<Detection>& detections, const std::vector<Eigen::Vector2d>& seen,
                              double margin)
{
  std::vector<std::size_t> order(detections.size());
  for (std::size_t i = 0; i < order.size(); ++i)
  {
    order[i] = i;
  }
  std::stable_sort(order.begin(), order.end(),
                   [&](std::size_t a, std::size_t b) { return detections[a].score > detections[b].score; });
  std::vector<std::uint8_t> keep(detections.size(), 1);
  std::vector<std::size_t> kept_vehicles;
  for (const std::size_t i : order)
  {
    const Detection& d = detections[i];
    if (!isVehicle(d.cls))
    {
      continue;
    }
    for (const std::size_t k : kept_vehicles)
    {
      const Detection& better = detections[k];
      // Only within a group: a queue merged into one "bus" cluster must not hide its cars.
      if (classGroup(better.cls) == classGroup(d.cls) && (insideBev(d.box.center.head<2>(), better.box, margin) ||
                                                          insideBev(better.box.center.head<2>(), d.box, margin) ||
                                                          (i < seen.size() && insideBev(seen[i], better.box, margin))))
      {
        keep[i] = 0;
        break;
      }
    }
    if (keep[i])
    {
      kept_vehicles.push_back(i);
    }
  }
  std::vector<Detection> out;
  out.reserve(detections.size());
  for (std::size_t i = 0; i < detections.size(); ++i)
  {
    if (keep[i])
    {
      out.push_back(detections[i]);
    }
  }
  const int dropped = static_cast<int>(detections.size() - out.size());
  detections = std::move(out);
  return dropped;
}

ClusterClassifierKind parseClusterClassifierKind(const std::string& text, const std::string& field)
{
  std::string lower = text;
  std::transform(lower.begin(), lower.end(), lower.begin(), [](unsigned char c) { return std::tolower(c); });
  if (lower == "model")
  {
    return ClusterClassifierKind::kModel;
  }
  if (lower == "size_rules")
  {
    return ClusterClassifierKind::kSizeRules;
  }
  throw Error("", field, "expected 'model' or 'size_rules', got '" + text + "'");
}

const char* clusterClassifierKindName(ClusterClassifierKind kind)
{
  return kind == ClusterClassifierKind::kModel ? "model" : "size_rules";
}

LidarDetector::LidarDetector(const DetectorConfig& config) : LidarDetector(config, nullptr) {}

LidarDetector::LidarDetector(const DetectorConfig& config, std::shared_ptr<const ClusterClassifier> model)
    : config_(config), ground_filter_(config.ground), model_(std::move(model))
{
  if (config_.classifier != ClusterClassifierKind::kModel)
  {
    model_.reset();
    return;
  }
  if (!model_)
  {
    const std::string file = config_.classifier_file.empty()
                                 ? findPackagePath(kDefaultClusterClassifierFile, "DH_VLM_MODELS_DIR")
                                 : config_.classifier_file;
    model_ = std::make_shared<const ClusterClassifier>(ClusterClassifier::load(file));
  }
  if (model_->empty())
  {
    throw Error(config_.classifier_file, "trees", "the cluster classifier has no tree");
  }
}

std::vector<Detection> LidarDetector::detect(const data::PointCloud& cloud, DetectorStats* stats,
                                             const BackgroundModel* background) const
{
  std::vector<Detection> detections;
  run(cloud, true, &detections, nullptr, stats, background);
  return detections;
}

std::vector<ClusterCandidate> LidarDetector::candidates(const data::PointCloud& cloud, DetectorStats* stats,
                                                        const BackgroundModel* background) const
{
  std::vector<ClusterCandidate> out;
  run(cloud, false, nullptr, &out, stats, background);
  return out;
}

void LidarDetector::run(const data::PointCloud& cloud, bool classify, std::vector<Detection>* detections_out,
                        std::vector<ClusterCandidate>* candidates_out, DetectorStats* stats_out,
                        const BackgroundModel* background) const
{
  StageClock clock;
  DetectorStats stats;
  stats.input_points = static_cast<int>(cloud.points.size());
  std::vector<Detection> detections;
  std::vector<ClusterCandidate> candidates;
  const std::vector<Eigen::Vector3f> cropped = cropToRegion(cloud, config_.roi, stats);
  stats.crop_ms = clock.lap();
  if (!cropped.empty())
  {
    const std::vector<Eigen::Vector3f> pts = voxelDownsample(cropped, config_.voxel_size);
    stats.voxel_points = static_cast<int>(pts.size());
    stats.voxel_ms = clock.lap();

    GroundModel ground;
    std::vector<Eigen::Vector3f> objects = nonGroundPoints(pts, ground_filter_, &ground, stats);
    stats.ground_ms = clock.lap();
    if (background)
    {
      dropBackground(objects, *background, stats);
      stats.background_ms = clock.lap();
    }

    ClusteringConfig cc;
    cc.tolerance = config_.cluster_tolerance;
    cc.tolerance_per_metre = config_.cluster_tolerance_per_metre;
    cc.min_points = config_.min_cluster_points;
    cc.max_points = config_.max_cluster_points;
    const std::vector<std::vector<int>> clusters = euclideanClusters(objects, cc);
    stats.clusters = static_cast<int>(clusters.size());
    stats.cluster_ms = clock.lap();

    // The sensor's height above the ground under it: tells the roof LiDAR from the pole's.
    const double sensor_height = -ground.planeHeightAt(0.0, 0.0);
    const ClusterClassifier* model = config_.classifier == ClusterClassifierKind::kModel ? model_.get() : nullptr;
    std::vector<Eigen::Vector3f> members;
    std::vector<Detection> boxes;
    std::vector<ClusterFeatureVector> features;
    std::vector<Eigen::Vector2d> seen;
    Detection d;
    ClusterFeatureVector f{};
    for (const std::vector<int>& cluster : clusters)
    {
      if (!buildCandidate(objects, cluster, ground, sensor_height, config_, model != nullptr || !classify, members, d,
                          f, stats))
      {
        continue;
      }
      if (classify)
      {
        boxes.push_back(d);
        features.push_back(f);
      }
      else
      {
        candidates.push_back({d, f, members});
      }
    }
    if (classify)
    {
      detections = classifyCandidates(boxes, features, config_, model, seen, stats);
    }
    if (classify && model && config_.duplicate_margin >= 0.0)
    {
      stats.duplicate_detections = suppressDuplicateVehicles(detections, seen, config_.duplicate_margin);
    }
    stats.fit_ms = clock.lap();
  }
  stats.detections = static_cast<int>(classify ? detections.size() : candidates.size());
  stats.total_ms = clock.total();
  if (stats_out)
  {
    *stats_out = stats;
  }
  if (detections_out)
  {
    *detections_out = std::move(detections);
  }
  if (candidates_out)
  {
    *candidates_out = std::move(candidates);
  }
}

}  // namespace perception
}  // namespace dh_vlm

// Detection from one LiDAR sweep: region-of-interest crop, voxel grid, ground filter,
// Euclidean clustering of the non-ground points, a fitted rectangle per cluster and its class
// and score from the learned cluster classifier (cluster_classifier.h; the size rule of
// object_fit.h stays available for comparison). The same defaults serve the vehicle roof LiDAR
// and the roadside LiDAR.
#pragma once

#include "dh_vlm/data/types.h"
#include "dh_vlm/perception/background_model.h"
#include "dh_vlm/perception/cluster_classifier.h"
#include "dh_vlm/perception/cluster_features.h"
#include "dh_vlm/perception/detection.h"
#include "dh_vlm/perception/ground_filter.h"
#include "dh_vlm/perception/object_fit.h"

#include <memory>
#include <string>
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

// What names the class and scores a cluster.
enum class ClusterClassifierKind
{
  kModel,     // the learned classifier (cluster_classifier.h)
  kSizeRules  // classifyBySize (object_fit.h), the rule before the model
};

// "model" / "size_rules"; throws dh_vlm::Error naming `field` otherwise.
ClusterClassifierKind parseClusterClassifierKind(const std::string& text, const std::string& field = "classifier");
const char* clusterClassifierKindName(ClusterClassifierKind kind);

// Relative path of the shipped model (found by findPackagePath, DH_VLM_MODELS_DIR).
constexpr const char* kDefaultClusterClassifierFile = "models/perception/cluster_classifier.json";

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
  ClusterClassifierKind classifier = ClusterClassifierKind::kModel;
  // Model file of the learned classifier; "" = the shipped kDefaultClusterClassifierFile.
  std::string classifier_file;
  // Clusters that the model scores below this (1 - P(clutter)) are no detection; the tracker
  // confirms only tracks above its own confirm_score (tracker.h).
  double min_detection_score = 0.3;
  // Grow vehicle boxes to their class's mean size away from the sensor (object_fit.h): a
  // partial view's box centre otherwise lies metres from the vehicle's.
  bool complete_vehicle_boxes = true;
  // One vehicle in several clusters (faces split by an occluder, sparse far points): each
  // fragment scores as a vehicle and grows to a whole one. A vehicle detection whose centre lies
  // within another, better-scored vehicle detection's box of the same class group grown by this
  // (m, BEV), that holds the other's centre, or whose points' centre (before the growth) lies
  // in the other's grown box, is dropped (suppressDuplicateVehicles; the model only; < 0: keep
  // all).
  double duplicate_margin = 0.3;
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
  // Clusters that the size rule rejected or the model scored below min_detection_score
  // (walls, hedges, trees, fragments).
  int rejected_clusters = 0;
  // Clusters dropped before the box fit: floating above the ground, taller than any vehicle.
  int floating_clusters = 0;
  int tall_clusters = 0;
  int detections = 0;
  // Vehicle fragments dropped as duplicates of a better-scored vehicle detection.
  int duplicate_detections = 0;
  // Stage times: crop (finite check + ROI), voxel grid, ground filter, background lookup,
  // clustering (clustering.h), then box fit, features and classification of every cluster
  // (fit_ms, which box_ms, features_ms and classify_ms split up; the rest of fit_ms is the
  // floating / height checks and the duplicate suppression), and the whole call.
  double crop_ms = 0.0;
  double voxel_ms = 0.0;
  double ground_ms = 0.0;
  double background_ms = 0.0;
  double cluster_ms = 0.0;
  double fit_ms = 0.0;
  double box_ms = 0.0;
  double features_ms = 0.0;
  double classify_ms = 0.0;
  double total_ms = 0.0;
};

// One cluster before classification: its box (fitted rectangle, not completed), features and
// points (after the voxel grid, sensor frame). What train_cluster_classifier labels.
struct ClusterCandidate
{
  Detection detection;
  ClusterFeatureVector features{};
  std::vector<Eigen::Vector3f> points;
};

// Drops the vehicle detections (Car, Van, Truck, Bus) that are fragments of a better-scored
// one of the same class group: its centre lies in the better box grown by `margin` (m, BEV),
// the better centre lies in its box grown so, or its seen centre (seen[i], the BEV centre of
// detection i's points before completeVehicleBox) lies in the better box grown so. Returns how
// many were dropped; the others keep their order. A detection without a seen entry (seen
// shorter) is tested on its box alone.
int suppressDuplicateVehicles(std::vector<Detection>& detections, const std::vector<Eigen::Vector2d>& seen,
                              double margin);

class LidarDetector
{
public:
  // With the model classifier, loads config.classifier_file (dh_vlm::Error naming the file and
  // field when it is missing or malformed).
  explicit LidarDetector(const DetectorConfig& config = DetectorConfig());
  // With a model given (nullptr: load as above); the size rules ignore it.
  LidarDetector(const DetectorConfig& config, std::shared_ptr<const ClusterClassifier> model);

  // Detections in the cloud's frame. Intensity and per-point time are not used. An empty cloud
  // (or one with no finite point) gives no detection; this never throws on cloud content.
  // With a background model, the non-ground points (voxel centroids) that it calls background
  // are dropped before clustering: the ground filter still sees the whole sweep.
  std::vector<Detection> detect(const data::PointCloud& cloud, DetectorStats* stats = nullptr,
                                const BackgroundModel* background = nullptr) const;
  // Every cluster that passes the floating and height checks, unclassified, with its points.
  std::vector<ClusterCandidate> candidates(const data::PointCloud& cloud, DetectorStats* stats = nullptr,
                                           const BackgroundModel* background = nullptr) const;

  const DetectorConfig& config() const
  {
    return config_;
  }

  // The learned model (nullptr with the size rules).
  const std::shared_ptr<const ClusterClassifier>& model() const
  {
    return model_;
  }

private:
  // detect() (keep_points false: classified detections only) and candidates() in one pass.
  void run(const data::PointCloud& cloud, bool classify, std::vector<Detection>* detections,
           std::vector<ClusterCandidate>* candidates, DetectorStats* stats, const BackgroundModel* background) const;

  DetectorConfig config_;
  GroundFilter ground_filter_;
  std::shared_ptr<const ClusterClassifier> model_;
};

}  // namespace perception
}  // namespace dh_vlm

// Detection and tracking metrics of a perception output against labels, frame by frame:
// precision, recall and average precision at a BEV centre-distance threshold (2 m by default,
// as nuScenes' distance-based matching) per class, id switches of tracked outputs, velocity
// error of matched pairs, and the recall of a tagged subset of the labels (the agents that the
// vehicle does not see, for the fused set).
//
// Matching, per frame (and per class when class-aware): predictions in descending score (ties
// in input order) each take the nearest still unmatched label within max_distance (BEV centre
// distance), as the nuScenes / DAIR-V2X evaluations do. A range limit drops predictions and
// labels whose BEV centre is farther than max_range from the sensor origin before matching.
// Average precision: the area under the precision-recall curve of all predictions of a class
// ranked by score, with precision made monotone (the maximum at any higher recall), summed
// over every recall step (the all-point interpolation of PASCAL VOC 2010+).
// Id switches (CLEAR MOT): a label whose matched prediction's track id differs from the id it
// was last matched to in the same sequence counts one switch.
#pragma once

#include "dh_vlm/data/types.h"

#include <Eigen/Core>

#include <array>
#include <limits>
#include <map>
#include <string>
#include <utility>
#include <vector>

namespace dh_vlm
{
namespace perception
{
// A predicted or a labelled object of one frame.
struct EvalBox
{
  data::Box3d box;
  data::ObjectClass cls = data::ObjectClass::kUnknown;
  // Predictions: the confidence (ranking for AP). Ignored for labels.
  double score = 1.0;
  // Track id (predictions: the tracker's, labels: the data set's); empty when there is none,
  // which leaves the object out of the id-switch count.
  std::string track_id;
  // BEV velocity (m/s) in the frame of the boxes, when known.
  Eigen::Vector2d velocity = Eigen::Vector2d::Zero();
  bool has_velocity = false;
  // Labels only: counted in subsetRecall() (e.g. agents only the roadside labels).
  bool in_subset = false;
};

struct MatchConfig
{
  // Largest BEV centre distance of a match (m).
  double max_distance = 2.0;
  // Match only within one class; false: any classes (one bucket).
  bool class_aware = true;
  // Objects farther than this (BEV, m) from the sensor origin are left out.
  double max_range = std::numeric_limits<double>::infinity();
};

// Matches of one frame: pred_to_gt[i] = index of the label matched to prediction i or -1, and
// gt_to_pred the other way.
struct FrameMatch
{
  std::vector<int> pred_to_gt;
  std::vector<int> gt_to_pred;
};

// Greedy matching of one frame (see the file comment); the range limit is not applied here.
FrameMatch matchFrame(const std::vector<EvalBox>& preds, const std::vector<EvalBox>& gts, double max_distance = 2.0,
                      bool class_aware = true);

// All-point interpolated average precision of predictions given as (score, is true positive)
// against num_gt labels. 0 when num_gt is 0 or nothing is given.
double averagePrecision(std::vector<std::pair<double, bool>> ranked, int num_gt);

struct ClassMetrics
{
  int num_gt = 0;
  int num_pred = 0;
  int true_positives = 0;
  // tp / num_pred and tp / num_gt; 0 when the denominator is 0.
  double precision = 0.0;
  double recall = 0.0;
  double ap = 0.0;
};

class DetectionEvaluator
{
public:
  explicit DetectionEvaluator(const MatchConfig& config = MatchConfig());

  // Adds one frame of a sequence (the id-switch memory is per sequence). Boxes with a
  // non-finite centre are ignored (counted in invalidBoxes()).
  void addFrame(const std::string& sequence, const std::vector<EvalBox>& preds, const std::vector<EvalBox>& gts);

  // Per class (class-aware) or data::ObjectClass::kUnknown for the single bucket when the
  // evaluation is class-agnostic.
  ClassMetrics metrics(data::ObjectClass cls) const;
  // Summed counts over every class (precision and recall of all predictions), AP the mean over
  // the classes that have labels.
  ClassMetrics overall() const;
  // Classes with at least one label or prediction, in data::ObjectClass order.
  std::vector<data::ObjectClass> classes() const;

  int frames() const
  {
    return frames_;
  }
  int idSwitches() const
  {
    return id_switches_;
  }
  // Switches per 100 frames (0 without frames).
  double idSwitchesPer100Frames() const;
  // Mean BEV velocity error (m/s) over matched pairs that both have a velocity; NaN when none.
  double meanVelocityError() const;
  int velocityPairs() const
  {
    return velocity_pairs_;
  }
  // Matched share of the labels tagged in_subset; NaN when there is none.
  double subsetRecall() const;
  int subsetLabels() const
  {
    return subset_gt_;
  }
  int subsetMatched() const
  {
    return subset_tp_;
  }
  int invalidBoxes() const
  {
    return invalid_;
  }
  const MatchConfig& config() const
  {
    return config_;
  }

private:
  struct Bucket
  {
    int num_gt = 0;
    std::vector<std::pair<double, bool>> ranked;
  };
  static constexpr int kBuckets = static_cast<int>(data::ObjectClass::kUnknown) + 1;
  int bucketOf(data::ObjectClass cls) const;

  MatchConfig config_;
  std::array<Bucket, kBuckets> buckets_;
  // sequence -> label track id -> the prediction track id it was last matched to.
  std::map<std::string, std::map<std::string, std::string>> last_match_;
  int frames_ = 0;
  int id_switches_ = 0;
  double velocity_error_sum_ = 0.0;
  int velocity_pairs_ = 0;
  int subset_gt_ = 0;
  int subset_tp_ = 0;
  int invalid_ = 0;
};

}  // namespace perception
}  // namespace dh_vlm

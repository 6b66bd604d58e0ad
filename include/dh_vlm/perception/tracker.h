// Multi-object tracker of one side (vehicle or infrastructure): class-aware gated association
// solved by optimal assignment (assignment.h), a constant-velocity Kalman filter on the box
// centre per track, birth after a few hits and removal after a time unseen. Tracks keep their
// id for life; ids are handed out when a track is confirmed, so tentative clutter uses none.
#pragma once

#include "dh_vlm/perception/detection.h"

#include <Eigen/Core>

#include <vector>

namespace dh_vlm
{
namespace perception
{
struct TrackerConfig
{
  // Association gates on the BEV centre distance (m) between a track's prediction and a
  // detection; a pair uses the larger gate of the two classes' groups.
  double vehicle_gate = 2.0;
  double large_vehicle_gate = 5.0;
  double pedestrian_gate = 2.0;
  double rider_gate = 2.0;
  double static_gate = 1.0;
  // Added to the cost (m) when track and detection are in different class groups, so that a
  // same-group candidate at a similar distance wins.
  double group_change_cost = 1.0;
  // Hits before a track is confirmed (and gets an id).
  int min_hits = 3;
  // A track is confirmed only once its score (smoothed detection scores) reaches this, and a
  // confirmed track whose score has fallen below it is not output (confirmedTracks): with the
  // learned classifier's scores, clutter that recurs sweep after sweep stays out. 0: hits alone.
  double confirm_score = 0.0;
  // A track whose score reaches this is confirmed at once, before min_hits: a car the
  // classifier is sure of is an agent from its first sweep (the start of a sequence, a car
  // coming out of occlusion). Above 1: never.
  double instant_confirm_score = 2.0;
  // A confirmed track is removed after this long without a detection (s); a tentative one at
  // its first miss.
  double max_unseen_s = 1.0;
  // Measurement noise of a box centre (m, standard deviation).
  double position_sigma = 0.15;
  // Process noise: white acceleration (m/s^2, standard deviation).
  double acceleration_sigma = 0.8;
  // Velocity uncertainty of a new track (m/s, standard deviation).
  double initial_velocity_sigma = 10.0;
  // Smoothing weight of a new measurement for yaw and size (0..1).
  double shape_gain = 0.3;
  // Above this speed (m/s) the heading follows the velocity direction (resolves the 180 deg
  // ambiguity of a fitted rectangle).
  double heading_from_velocity_speed = 1.0;
};

struct Track
{
  // Stable id (>= 0) once confirmed, -1 while tentative.
  int id = -1;
  bool confirmed = false;
  data::ObjectClass cls = data::ObjectClass::kUnknown;
  // Running mean of the detections' class probabilities.
  std::array<float, kNumClasses> class_probs{};
  // Box at the time of the last update (centre from the filter, size and yaw smoothed).
  data::Box3d box;
  // Filtered BEV velocity of the centre (m/s, sensor frame).
  Eigen::Vector2d velocity = Eigen::Vector2d::Zero();
  double score = 0.0;
  int hits = 0;
  // Sweep time of the first and the latest detection (s).
  double first_seen = 0.0;
  double last_seen = 0.0;
  // The last detection's point statistics.
  int num_points = 0;
  double height_mean = 0.0;
  double height_std = 0.0;
  // Kalman state [x, y, vx, vy] and its covariance.
  Eigen::Vector4d state = Eigen::Vector4d::Zero();
  Eigen::Matrix4d covariance = Eigen::Matrix4d::Identity();

  double age() const
  {
    return last_seen - first_seen;
  }
};

struct TrackerCounters
{
  // Detections ignored because a box field was not finite.
  int invalid_detections = 0;
  // Sweeps ignored because their stamp was not finite.
  int invalid_stamps = 0;
  // Resets because time went backwards (a replayed bag).
  int time_resets = 0;
};

class Tracker
{
public:
  explicit Tracker(const TrackerConfig& config = TrackerConfig());

  // Processes the detections of one sweep taken at `stamp` (s). A stamp earlier than the
  // previous one resets the tracker (counted); a non-finite stamp or box is skipped (counted).
  void update(double stamp, const std::vector<Detection>& detections);

  // Confirmed tracks at or above confirm_score that were detected in the latest sweep; with
  // include_coasting also those still alive without a detection in it.
  std::vector<Track> confirmedTracks(bool include_coasting = false) const;
  // Every live track, tentative ones included.
  const std::vector<Track>& tracks() const
  {
    return tracks_;
  }
  // Stamp of the latest processed sweep (s); 0 before the first.
  double lastStamp() const
  {
    return last_stamp_;
  }
  const TrackerCounters& counters() const
  {
    return counters_;
  }
  void reset();

  // The gate (m) for a pair of classes: the larger of their groups' gates.
  double gate(data::ObjectClass a, data::ObjectClass b) const;

private:
  void predict(Track& track, double dt) const;
  void correct(Track& track, const Detection& detection, double stamp) const;
  Track birth(const Detection& detection, double stamp) const;
  double groupGate(data::ObjectClass cls) const;

  TrackerConfig config_;
  std::vector<Track> tracks_;
  TrackerCounters counters_;
  double last_stamp_ = 0.0;
  bool has_stamp_ = false;
  int next_id_ = 0;
};

}  // namespace perception
}  // namespace dh_vlm

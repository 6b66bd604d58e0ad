// Gated assignment + constant-velocity Kalman tracker (tracker.h).
#include "dh_vlm/perception/tracker.h"

#include "dh_vlm/perception/assignment.h"

#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <limits>

namespace dh_vlm
{
namespace perception
{
namespace
{
double wrapAngle(double a)
{
  return std::atan2(std::sin(a), std::cos(a));
}

// The measured yaw plus a multiple of pi closest to `reference`: a fitted rectangle does not
// tell front from back.
double alignYaw(double measured, double reference)
{
  double d = wrapAngle(measured - reference);
  if (d > M_PI / 2)
  {
    d -= M_PI;
  }
  else if (d < -M_PI / 2)
  {
    d += M_PI;
  }
  return reference + d;
}

bool finiteBox(const data::Box3d& b)
{
  return b.center.allFinite() && std::isfinite(b.l) && std::isfinite(b.w) && std::isfinite(b.h) && std::isfinite(b.yaw);
}

data::ObjectClass argmaxClass(const std::array<float, kNumClasses>& p, data::ObjectClass fallback)
{
  int best = -1;
  float best_p = 0.0f;
  for (int i = 0; i < kNumClasses; ++i)
  {
    if (p[i] > best_p)
    {
      best_p = p[i];
      best = i;
    }
  }
  return best < 0 ? fallback : classAt(best);
}

}  // namespace

Tracker::Tracker(const TrackerConfig& config) : config_(config) {}

void Tracker::reset()
{
  tracks_.clear();
  has_stamp_ = false;
  next_id_ = 0;
}

double Tracker::groupGate(data::ObjectClass cls) const
{
  switch (classGroup(cls))
  {
    case ClassGroup::kVehicle:
      return config_.vehicle_gate;
    case ClassGroup::kLargeVehicle:
      return config_.large_vehicle_gate;
    case ClassGroup::kPedestrian:
      return config_.pedestrian_gate;
    case ClassGroup::kRider:
      return config_.rider_gate;
    case ClassGroup::kStatic:
      return config_.static_gate;
    default:
      return config_.vehicle_gate;
  }
}

double Tracker::gate(data::ObjectClass a, data::ObjectClass b) const
{
  return std::max(groupGate(a), groupGate(b));
}

void Tracker::predict(Track& track, double dt) const
{
  if (dt <= 0.0)
  {
    return;
  }
  Eigen::Matrix4d f = Eigen::Matrix4d::Identity();
  f(0, 2) = dt;
  f(1, 3) = dt;
  // Discrete white-noise acceleration model per axis.
  const double q = config_.acceleration_sigma * config_.acceleration_sigma;
  const double dt2 = dt * dt;
  Eigen::Matrix4d qm = Eigen::Matrix4d::Zero();
  for (int axis = 0; axis < 2; ++axis)
  {
    qm(axis, axis) = q * dt2 * dt2 / 4.0;
    qm(axis, axis + 2) = q * dt2 * dt / 2.0;
    qm(axis + 2, axis) = q * dt2 * dt / 2.0;
    qm(axis + 2, axis + 2) = q * dt2;
  }
  track.state = f * track.state;
  track.covariance = f * track.covariance * f.transpose() + qm;
  track.box.center.x() = track.state(0);
  track.box.center.y() = track.state(1);
  track.velocity = track.state.tail<2>();
}

Track Tracker::birth(const Detection& detection, double stamp) const
{
  Track t;
  t.cls = detection.cls;
  t.class_probs = detection.class_probs;
  t.box = detection.box;
  t.score = detection.score;
  t.hits = 1;
  t.first_seen = stamp;
  t.last_seen = stamp;
  t.num_points = detection.num_points;
  t.height_mean = detection.height_mean;
  t.height_std = detection.height_std;
  t.state << detection.box.center.x(), detection.box.center.y(), 0.0, 0.0;
  const double r = config_.position_sigma * config_.position_sigma;
  const double v = config_.initial_velocity_sigma * config_.initial_velocity_sigma;
  t.covariance = Eigen::Vector4d(r, r, v, v).asDiagonal();
  return t;
}

void Tracker::correct(Track& track, const Detection& detection, double stamp) const
{
  Eigen::Matrix<double, 2, 4> h = Eigen::Matrix<double, 2, 4>::Zero();
  h(0, 0) = 1.0;
  h(1, 1) = 1.0;
  const double r = config_.position_sigma * config_.position_sigma;
  const Eigen::Vector2d z = detection.box.center.head<2>();
  const Eigen::Matrix2d s = h * track.covariance * h.transpose() + r * Eigen::Matrix2d::Identity();
  const Eigen::Matrix<double, 4, 2> k = track.covariance * h.transpose() * s.inverse();
  track.state += k * (z - h * track.state);
  // Joseph form keeps the covariance symmetric positive definite.
  const Eigen::Matrix4d ikh = Eigen::Matrix4d::Identity() - k * h;
  track.covariance = ikh * track.covariance * ikh.transpose() + k * (r * Eigen::Matrix2d::Identity()) * k.transpose();

  const double g = config_.shape_gain;
  track.box.center.x() = track.state(0);
  track.box.center.y() = track.state(1);
  track.box.center.z() += g * (detection.box.center.z() - track.box.center.z());
  track.box.l += g * (detection.box.l - track.box.l);
  track.box.w += g * (detection.box.w - track.box.w);
  track.box.h += g * (detection.box.h - track.box.h);
  const double measured_yaw = alignYaw(detection.box.yaw, track.box.yaw);
  track.box.yaw = wrapAngle(track.box.yaw + g * (measured_yaw - track.box.yaw));
  track.velocity = track.state.tail<2>();
  ++track.hits;
  if (track.hits >= config_.min_hits && track.velocity.norm() > config_.heading_from_velocity_speed &&
      std::cos(track.box.yaw - std::atan2(track.velocity.y(), track.velocity.x())) < 0.0)
  {
    track.box.yaw = wrapAngle(track.box.yaw + M_PI);
  }
  for (int i = 0; i < kNumClasses; ++i)
  {
    track.class_probs[i] += (detection.class_probs[i] - track.class_probs[i]) / std::min(track.hits, 10);
  }
  track.cls = argmaxClass(track.class_probs, detection.cls);
  track.score += g * (detection.score - track.score);
  track.last_seen = stamp;
  track.num_points = detection.num_points;
  track.height_mean = detection.height_mean;
  track.height_std = detection.height_std;
}

void Tracker::update(double stamp, const std::vector<Detection>& detections)
{
  if (!std::isfinite(stamp))
  {
    ++counters_.invalid_stamps;
    return;
  }
  if (has_stamp_ && stamp < last_stamp_)
  {
    ++counters_.time_resets;
    reset();
  }
  const double dt = has_stamp_ ? stamp - last_stamp_ : 0.0;
  last_stamp_ = stamp;
  has_stamp_ = true;

  std::vector<const Detection*> valid;
  valid.reserve(detections.size());
  for (const Detection& d : detections)
  {
    if (finiteBox(d.box) && std::isfinite(d.score))
    {
      valid.push_back(&d);
    }
    else
    {
      ++counters_.invalid_detections;
    }
  }
  for (Track& t : tracks_)
  {
    predict(t, dt);
  }

  const double inf = std::numeric_limits<double>::infinity();
  Eigen::MatrixXd cost(tracks_.size(), valid.size());
  for (std::size_t i = 0; i < tracks_.size(); ++i)
  {
    for (std::size_t j = 0; j < valid.size(); ++j)
    {
      const Detection& d = *valid[j];
      const double dist = (tracks_[i].box.center.head<2>() - d.box.center.head<2>()).norm();
      cost(i, j) = dist <= gate(tracks_[i].cls, d.cls) ? dist : inf;
      if (std::isfinite(cost(i, j)) && classGroup(tracks_[i].cls) != classGroup(d.cls))
      {
        cost(i, j) += config_.group_change_cost;
      }
    }
  }
  const Assignment assignment = solveAssignment(cost);

  std::vector<Track> kept;
  kept.reserve(tracks_.size() + valid.size());
  for (std::size_t i = 0; i < tracks_.size(); ++i)
  {
    Track& t = tracks_[i];
    const int j = assignment.row_to_col[i];
    if (j >= 0)
    {
      correct(t, *valid[j], stamp);
      if (!t.confirmed && ((t.hits >= config_.min_hits && t.score >= config_.confirm_score) ||
                           t.score >= config_.instant_confirm_score))
      {
        t.confirmed = true;
        t.id = next_id_++;
      }
      kept.push_back(t);
    }
    else if (t.confirmed && stamp - t.last_seen <= config_.max_unseen_s)
    {
      kept.push_back(t);
    }
  }
  for (std::size_t j = 0; j < valid.size(); ++j)
  {
    if (assignment.col_to_row[j] < 0)
    {
      kept.push_back(birth(*valid[j], stamp));
      const double score = kept.back().score;
      if ((config_.min_hits <= 1 && score >= config_.confirm_score) || score >= config_.instant_confirm_score)
      {
        kept.back().confirmed = true;
        kept.back().id = next_id_++;
      }
    }
  }
  tracks_ = std::move(kept);
}

std::vector<Track> Tracker::confirmedTracks(bool include_coasting) const
{
  std::vector<Track> out;
  for (const Track& t : tracks_)
  {
    if (t.confirmed && t.score >= config_.confirm_score && (include_coasting || t.last_seen == last_stamp_))
    {
      out.push_back(t);
    }
  }
  return out;
}

}  // namespace perception
}  // namespace dh_vlm

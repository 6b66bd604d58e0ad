// L-shape rectangle fitting and the size rule (object_fit.h).
#include "dh_vlm/perception/object_fit.h"

#include <algorithm>
#include <cmath>
#include <limits>

namespace dh_vlm
{
namespace perception
{
namespace
{
constexpr double kDegToRad = M_PI / 180.0;

// `proj` is scratch space: the projections of the first pass are kept for the second (the
// same numbers as computing them twice, the box fit's hot loop).
double closeness(const std::vector<Eigen::Vector2d>& pts, double theta, double d0, std::vector<Eigen::Vector2d>& proj)
{
  const Eigen::Vector2d e1(std::cos(theta), std::sin(theta));
  const Eigen::Vector2d e2(-std::sin(theta), std::cos(theta));
  double min1 = std::numeric_limits<double>::infinity(), max1 = -min1, min2 = min1, max2 = -min1;
  proj.resize(pts.size());
  for (std::size_t k = 0; k < pts.size(); ++k)
  {
    const double c1 = pts[k].dot(e1), c2 = pts[k].dot(e2);
    proj[k] = Eigen::Vector2d(c1, c2);
    min1 = std::min(min1, c1);
    max1 = std::max(max1, c1);
    min2 = std::min(min2, c2);
    max2 = std::max(max2, c2);
  }
  double score = 0.0;
  for (const Eigen::Vector2d& c : proj)
  {
    const double d1 = std::min(max1 - c.x(), c.x() - min1);
    const double d2 = std::min(max2 - c.y(), c.y() - min2);
    score += 1.0 / std::max(std::min(d1, d2), d0);
  }
  return score;
}

// Class priors: intersections hold mostly cars, but the real shares (Car ~ 10x Van) would let
// the prior overrule the size, so they are flattened to a factor of 4 at most. Cyclist and
// Motorcyclist share one prior: their sizes barely differ.
constexpr double kPrior[kNumClasses] = {0.2, 0.1, 0.1, 0.08, 0.12, 0.1, 0.08, 0.1, 0.05, 0.1};

}  // namespace

data::Box3d fitRectangle(const std::vector<Eigen::Vector3f>& points, double ground_z, const RectangleFitConfig& config,
                         double max_ground_gap)
{
  data::Box3d box;
  std::vector<Eigen::Vector2d> pts;
  pts.reserve(points.size());
  double zmin = std::numeric_limits<double>::infinity(), zmax = -zmin;
  Eigen::Vector2d mean = Eigen::Vector2d::Zero();
  for (const Eigen::Vector3f& p : points)
  {
    if (!p.allFinite())
    {
      continue;
    }
    pts.emplace_back(p.x(), p.y());
    mean += pts.back();
    zmin = std::min(zmin, static_cast<double>(p.z()));
    zmax = std::max(zmax, static_cast<double>(p.z()));
  }
  if (pts.empty())
  {
    return box;
  }
  // Centred coordinates keep the projections well conditioned far from the sensor.
  mean /= static_cast<double>(pts.size());
  for (Eigen::Vector2d& p : pts)
  {
    p -= mean;
  }
  const double d0 = config.min_edge_distance;
  const double coarse = std::max(config.coarse_step_deg, 0.01) * kDegToRad;
  std::vector<Eigen::Vector2d> subset;
  const std::vector<Eigen::Vector2d>* search = &pts;
  if (config.max_search_points > 0 && static_cast<int>(pts.size()) > config.max_search_points)
  {
    const double stride = static_cast<double>(pts.size()) / config.max_search_points;
    for (int k = 0; k < config.max_search_points; ++k)
    {
      subset.push_back(pts[static_cast<std::size_t>(k * stride)]);
    }
    search = &subset;
  }
  double best_theta = 0.0, best_score = -1.0;
  std::vector<Eigen::Vector2d> proj;
  for (double theta = 0.0; theta < M_PI / 2; theta += coarse)
  {
    const double s = closeness(*search, theta, d0, proj);
    if (s > best_score)
    {
      best_score = s;
      best_theta = theta;
    }
  }
  const double fine = std::max(config.fine_step_deg, 0.001) * kDegToRad;
  const double centre = best_theta;
  for (double theta = centre - coarse; theta <= centre + coarse; theta += fine)
  {
    const double s = closeness(*search, theta, d0, proj);
    if (s > best_score)
    {
      best_score = s;
      best_theta = theta;
    }
  }
  const Eigen::Vector2d e1(std::cos(best_theta), std::sin(best_theta));
  const Eigen::Vector2d e2(-std::sin(best_theta), std::cos(best_theta));
  double min1 = std::numeric_limits<double>::infinity(), max1 = -min1, min2 = min1, max2 = -min1;
  for (const Eigen::Vector2d& p : pts)
  {
    min1 = std::min(min1, p.dot(e1));
    max1 = std::max(max1, p.dot(e1));
    min2 = std::min(min2, p.dot(e2));
    max2 = std::max(max2, p.dot(e2));
  }
  const Eigen::Vector2d c = mean + e1 * (min1 + max1) / 2 + e2 * (min2 + max2) / 2;
  double len1 = max1 - min1, len2 = max2 - min2;
  double yaw = best_theta;
  if (len2 > len1)
  {
    std::swap(len1, len2);
    yaw += M_PI / 2;
  }
  yaw = std::atan2(std::sin(yaw), std::cos(yaw));
  if (yaw <= -M_PI / 2)
  {
    yaw += M_PI;
  }
  else if (yaw > M_PI / 2)
  {
    yaw -= M_PI;
  }
  double bottom = zmin;
  if (std::isfinite(ground_z) && ground_z <= zmin && zmin - ground_z <= max_ground_gap)
  {
    bottom = ground_z;
  }
  box.center = Eigen::Vector3d(c.x(), c.y(), (bottom + zmax) / 2);
  box.l = len1;
  box.w = len2;
  box.h = zmax - bottom;
  box.yaw = yaw;
  return box;
}

Eigen::Vector3d classMeanSize(data::ObjectClass cls)
{
  switch (cls)
  {
    case data::ObjectClass::kCar:
      return {4.55, 1.85, 1.52};
    case data::ObjectClass::kTruck:
      return {9.0, 2.5, 3.5};
    case data::ObjectClass::kVan:
      return {5.1, 2.0, 2.1};
    case data::ObjectClass::kBus:
      return {11.3, 2.55, 3.25};
    case data::ObjectClass::kPedestrian:
      return {0.58, 0.58, 1.68};
    case data::ObjectClass::kCyclist:
      return {1.7, 0.68, 1.65};
    case data::ObjectClass::kTricyclist:
      return {2.65, 1.22, 1.65};
    case data::ObjectClass::kMotorcyclist:
      return {1.8, 0.8, 1.6};
    case data::ObjectClass::kBarrowlist:
      return {1.6, 0.8, 1.25};
    case data::ObjectClass::kTrafficCone:
      return {0.31, 0.31, 0.42};
    default:
      return {0.0, 0.0, 0.0};
  }
}

bool classifyBySize(Detection& d, const ClassRuleConfig& config)
{
  d.cls = data::ObjectClass::kUnknown;
  d.score = 0.0;
  d.class_probs.fill(0.0f);
  const data::Box3d& b = d.box;
  if (!(std::isfinite(b.l) && std::isfinite(b.w) && std::isfinite(b.h)))
  {
    return false;
  }
  // Thin clusters (one scan line on a wall edge) are still sized: floor at 5 cm.
  const Eigen::Vector3d size(std::max(b.l, 0.05), std::max(b.w, 0.05), std::max(b.h, 0.05));
  double dist[kNumClasses];
  double best = std::numeric_limits<double>::infinity();
  auto term = [&](double observed, double mean, bool height)
  {
    const double diff = std::log(observed / mean);
    const double sigma = height ? (diff < 0 ? config.sigma_height : config.sigma_height_larger)
                                : (diff < 0 ? config.sigma_smaller : config.sigma_larger);
    return (diff / sigma) * (diff / sigma);
  };
  const bool single_face = b.w < config.single_face_width;
  auto distance = [&](const Eigen::Vector3d& mean)
  {
    double sum = term(size[2], mean[2], true);
    if (single_face)
    {
      // One face: its length is the object's length or width; its width is no measurement
      // unless it is already larger than the class's.
      sum += std::min(term(size[0], mean[0], false), term(size[0], mean[1], false));
      sum += size[1] > mean[1] ? term(size[1], mean[1], false) : 0.0;
    }
    else
    {
      sum += term(size[0], mean[0], false) + term(size[1], mean[1], false);
    }
    return sum;
  };
  for (int i = 0; i < kNumClasses; ++i)
  {
    dist[i] = distance(classMeanSize(classAt(i)));
    if (classAt(i) == data::ObjectClass::kTrafficCone)
    {
      // The class holds cones and barrels (README: synthetic data sizes).
      dist[i] = std::min(dist[i], distance(Eigen::Vector3d(0.55, 0.55, 0.9)));
    }
    best = std::min(best, dist[i]);
  }
  if (!(best <= config.max_distance))
  {
    return false;
  }
  double weight[kNumClasses];
  double total = 0.0;
  for (int i = 0; i < kNumClasses; ++i)
  {
    // Relative to the best class so that exp() cannot underflow to an all-zero sum.
    weight[i] = kPrior[i] * std::exp(-0.5 * (dist[i] - best));
    total += weight[i];
  }
  int arg = 0;
  for (int i = 0; i < kNumClasses; ++i)
  {
    d.class_probs[i] = static_cast<float>(weight[i] / total);
    if (d.class_probs[i] > d.class_probs[arg])
    {
      arg = i;
    }
  }
  d.cls = classAt(arg);
  // Confidence: class certainty x how well the size fits x how many points back the box.
  const double fit = std::exp(-0.5 * best / 3.0);
  const double support = std::min(1.0, std::sqrt(std::max(d.num_points, 0) / double(config.full_score_points)));
  d.score = std::clamp(d.class_probs[arg] * fit * support, 0.0, 1.0);
  return true;
}

bool completeVehicleBox(Detection& d, const ClassRuleConfig& config)
{
  const ClassGroup group = classGroup(d.cls);
  if (group != ClassGroup::kVehicle && group != ClassGroup::kLargeVehicle)
  {
    return false;
  }
  data::Box3d& b = d.box;
  if (!(b.center.allFinite() && std::isfinite(b.l) && std::isfinite(b.w) && std::isfinite(b.yaw)))
  {
    return false;
  }
  const Eigen::Vector3d mean = classMeanSize(d.cls);
  if (b.w < config.single_face_width)
  {
    const double as_length = std::abs(std::log(std::max(b.l, 0.05) / mean[0]));
    const double as_width = std::abs(std::log(std::max(b.l, 0.05) / mean[1]));
    if (as_width < as_length)
    {
      // The vehicle's end: its length runs across the seen face.
      std::swap(b.l, b.w);
      b.yaw += b.yaw > 0 ? -M_PI / 2 : M_PI / 2;
    }
  }
  const Eigen::Vector2d e1(std::cos(b.yaw), std::sin(b.yaw));
  const Eigen::Vector2d e2(-std::sin(b.yaw), std::cos(b.yaw));
  Eigen::Vector2d c = b.center.head<2>();
  // Grow each axis away from the sensor: the far faces are the unseen ones.
  const double grow_l = std::max(0.0, mean[0] - b.l);
  const double grow_w = std::max(0.0, mean[1] - b.w);
  c += e1 * (c.dot(e1) >= 0 ? 0.5 : -0.5) * grow_l;
  c += e2 * (c.dot(e2) >= 0 ? 0.5 : -0.5) * grow_w;
  b.center.x() = c.x();
  b.center.y() = c.y();
  b.l += grow_l;
  b.w += grow_w;
  if (b.w > b.l)
  {
    std::swap(b.l, b.w);
    b.yaw += b.yaw > 0 ? -M_PI / 2 : M_PI / 2;
  }
  return true;
}

}  // namespace perception
}  // namespace dh_vlm

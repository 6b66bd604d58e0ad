// Polyline and oriented-rectangle geometry of the traffic simulation.
#include "dh_vlm/sim/geometry.h"

#include <algorithm>
#include <cmath>
#include <limits>

namespace dh_vlm
{
namespace sim
{
Path2::Path2(const std::vector<Eigen::Vector2d>& points)
{
  // Drop repeated points so that every segment has a direction.
  for (const auto& p : points)
  {
    if (points_.empty() || (p - points_.back()).norm() > 1e-6)
    {
      points_.push_back(p);
    }
  }
  s_.resize(points_.size(), 0.0);
  for (std::size_t i = 1; i < points_.size(); ++i)
  {
    s_[i] = s_[i - 1] + (points_[i] - points_[i - 1]).norm();
  }
}

std::size_t Path2::segmentAt(double s) const
{
  if (points_.size() < 2)
  {
    return 0;
  }
  auto it = std::upper_bound(s_.begin(), s_.end(), s);
  std::size_t idx = it == s_.begin() ? 0 : static_cast<std::size_t>(it - s_.begin()) - 1;
  return std::min(idx, points_.size() - 2);
}

Eigen::Vector2d Path2::pointAt(double s) const
{
  if (points_.empty())
  {
    return Eigen::Vector2d::Zero();
  }
  if (points_.size() < 2)
  {
    return points_.front();
  }
  const std::size_t i = segmentAt(s);
  const double len = s_[i + 1] - s_[i];
  const Eigen::Vector2d dir = (points_[i + 1] - points_[i]) / len;
  return points_[i] + dir * (s - s_[i]);
}

Eigen::Vector2d Path2::tangentAt(double s) const
{
  if (points_.size() < 2)
  {
    return Eigen::Vector2d(1.0, 0.0);
  }
  const std::size_t i = segmentAt(s);
  return (points_[i + 1] - points_[i]).normalized();
}

double Path2::headingAt(double s) const
{
  const Eigen::Vector2d t = tangentAt(s);
  return std::atan2(t.y(), t.x());
}

double Path2::curvatureAt(double s) const
{
  const double h0 = headingAt(s - 1.5);
  const double h1 = headingAt(s + 1.5);
  return std::fabs(wrapAngle(h1 - h0)) / 3.0;
}

double Path2::project(const Eigen::Vector2d& p) const
{
  double best = std::numeric_limits<double>::max();
  double best_s = 0.0;
  for (std::size_t i = 0; i + 1 < points_.size(); ++i)
  {
    const Eigen::Vector2d d = points_[i + 1] - points_[i];
    const double len2 = d.squaredNorm();
    const double u = std::clamp((p - points_[i]).dot(d) / len2, 0.0, 1.0);
    const double dist = (points_[i] + u * d - p).squaredNorm();
    if (dist < best)
    {
      best = dist;
      best_s = s_[i] + u * std::sqrt(len2);
    }
  }
  return best_s;
}

Path2 Path2::resampled(double step) const
{
  return Path2(slice(0.0, length(), step));
}

std::vector<Eigen::Vector2d> Path2::slice(double s0, double s1, double step) const
{
  std::vector<Eigen::Vector2d> out;
  if (s1 < s0)
  {
    return out;
  }
  const int n = std::max(1, static_cast<int>(std::ceil((s1 - s0) / step)));
  out.reserve(n + 1);
  for (int k = 0; k <= n; ++k)
  {
    out.push_back(pointAt(s0 + (s1 - s0) * k / n));
  }
  return out;
}

std::vector<Eigen::Vector2d> rectCorners(const Rect2& r)
{
  const Eigen::Vector2d f(std::cos(r.yaw), std::sin(r.yaw));
  const Eigen::Vector2d left(-f.y(), f.x());
  const Eigen::Vector2d a = f * (r.l / 2.0);
  const Eigen::Vector2d b = left * (r.w / 2.0);
  return {r.center + a + b, r.center - a + b, r.center - a - b, r.center + a - b};
}

bool rectsOverlap(const Rect2& a, const Rect2& b, double margin)
{
  const Rect2 ga{a.center, a.yaw, a.l + 2.0 * margin, a.w + 2.0 * margin};
  const Rect2 gb{b.center, b.yaw, b.l + 2.0 * margin, b.w + 2.0 * margin};
  const auto ca = rectCorners(ga);
  const auto cb = rectCorners(gb);
  for (double yaw : {ga.yaw, ga.yaw + M_PI / 2.0, gb.yaw, gb.yaw + M_PI / 2.0})
  {
    const Eigen::Vector2d axis(std::cos(yaw), std::sin(yaw));
    double amin = std::numeric_limits<double>::max();
    double amax = -amin;
    double bmin = amin;
    double bmax = -amin;
    for (int i = 0; i < 4; ++i)
    {
      const double pa = ca[i].dot(axis);
      const double pb = cb[i].dot(axis);
      amin = std::min(amin, pa);
      amax = std::max(amax, pa);
      bmin = std::min(bmin, pb);
      bmax = std::max(bmax, pb);
    }
    if (amax < bmin || bmax < amin)
    {
      return false;
    }
  }
  return true;
}

double pointRectDistance(const Eigen::Vector2d& p, const Rect2& r)
{
  const double c = std::cos(r.yaw);
  const double s = std::sin(r.yaw);
  const Eigen::Vector2d d = p - r.center;
  const double lx = std::fabs(c * d.x() + s * d.y()) - r.l / 2.0;
  const double ly = std::fabs(-s * d.x() + c * d.y()) - r.w / 2.0;
  const double ox = std::max(lx, 0.0);
  const double oy = std::max(ly, 0.0);
  return std::sqrt(ox * ox + oy * oy);
}

namespace
{
double pointSegmentDistance(const Eigen::Vector2d& p, const Eigen::Vector2d& a, const Eigen::Vector2d& b)
{
  const Eigen::Vector2d d = b - a;
  const double len2 = d.squaredNorm();
  const double u = len2 > 0.0 ? std::clamp((p - a).dot(d) / len2, 0.0, 1.0) : 0.0;
  return (a + u * d - p).norm();
}

double cross(const Eigen::Vector2d& a, const Eigen::Vector2d& b)
{
  return a.x() * b.y() - a.y() * b.x();
}
}  // namespace

double segmentDistance(const Eigen::Vector2d& a0, const Eigen::Vector2d& a1, const Eigen::Vector2d& b0,
                       const Eigen::Vector2d& b1)
{
  const double d1 = cross(a1 - a0, b0 - a0);
  const double d2 = cross(a1 - a0, b1 - a0);
  const double d3 = cross(b1 - b0, a0 - b0);
  const double d4 = cross(b1 - b0, a1 - b0);
  if (((d1 > 0 && d2 < 0) || (d1 < 0 && d2 > 0)) && ((d3 > 0 && d4 < 0) || (d3 < 0 && d4 > 0)))
  {
    return 0.0;
  }
  return std::min({pointSegmentDistance(a0, b0, b1), pointSegmentDistance(a1, b0, b1), pointSegmentDistance(b0, a0, a1),
                   pointSegmentDistance(b1, a0, a1)});
}

double wrapAngle(double a)
{
  while (a > M_PI)
  {
    a -= 2.0 * M_PI;
  }
  while (a <= -M_PI)
  {
    a += 2.0 * M_PI;
  }
  return a;
}

std::vector<Eigen::Vector2d> bezierConnector(const Eigen::Vector2d& p0, const Eigen::Vector2d& t0,
                                             const Eigen::Vector2d& p3, const Eigen::Vector2d& t1, double arm,
                                             double step)
{
  const Eigen::Vector2d p1 = p0 + t0 * arm;
  const Eigen::Vector2d p2 = p3 - t1 * arm;
  // Fine parameter sampling, then resampling by arc length.
  std::vector<Eigen::Vector2d> fine;
  const int n = 400;
  for (int i = 0; i <= n; ++i)
  {
    const double u = static_cast<double>(i) / n;
    const double v = 1.0 - u;
    fine.push_back(v * v * v * p0 + 3.0 * v * v * u * p1 + 3.0 * v * u * u * p2 + u * u * u * p3);
  }
  return Path2(fine).resampled(step).points();
}

}  // namespace sim
}  // namespace dh_vlm

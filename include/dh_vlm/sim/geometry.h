// 2D geometry of the traffic simulation: arc-length parametrised polylines (lane centre lines,
// routes, walk lines) and oriented rectangles (agent footprints) with the overlap and distance
// tests that car-following and the no-overlap guard rely on.
#pragma once

#include <Eigen/Core>

#include <vector>

namespace dh_vlm
{
namespace sim
{
// A polyline with cumulative arc length; queries beyond either end extrapolate along the end
// segment, so that look-ahead past the end of a route stays well defined.
class Path2
{
public:
  Path2() = default;
  explicit Path2(const std::vector<Eigen::Vector2d>& points);

  const std::vector<Eigen::Vector2d>& points() const
  {
    return points_;
  }
  double length() const
  {
    return s_.empty() ? 0.0 : s_.back();
  }
  bool empty() const
  {
    return points_.size() < 2;
  }
  Eigen::Vector2d pointAt(double s) const;
  // Unit tangent and its angle at arc length s.
  Eigen::Vector2d tangentAt(double s) const;
  double headingAt(double s) const;
  // Unsigned curvature (1/m) from the heading change over +-1.5 m around s.
  double curvatureAt(double s) const;
  // Arc length of the point of the path nearest to p.
  double project(const Eigen::Vector2d& p) const;
  // The path resampled every `step` metres (end point included).
  Path2 resampled(double step) const;
  // Points between arc lengths s0 and s1, both ends included.
  std::vector<Eigen::Vector2d> slice(double s0, double s1, double step) const;

private:
  std::size_t segmentAt(double s) const;

  std::vector<Eigen::Vector2d> points_;
  std::vector<double> s_;
};

// An oriented rectangle: centre, heading, length along the heading, width across it.
struct Rect2
{
  Eigen::Vector2d center = Eigen::Vector2d::Zero();
  double yaw = 0.0;
  double l = 0.0;
  double w = 0.0;
};

std::vector<Eigen::Vector2d> rectCorners(const Rect2& r);
// Separating-axis test; touching counts as overlap when margin > 0 grows both rectangles.
bool rectsOverlap(const Rect2& a, const Rect2& b, double margin = 0.0);
// Euclidean distance from p to the rectangle (0 inside).
double pointRectDistance(const Eigen::Vector2d& p, const Rect2& r);
// Distance between two segments (0 when they cross).
double segmentDistance(const Eigen::Vector2d& a0, const Eigen::Vector2d& a1, const Eigen::Vector2d& b0,
                       const Eigen::Vector2d& b1);
// Wraps an angle to (-pi, pi].
double wrapAngle(double a);
// Cubic Bezier from p0 (leaving along unit t0) to p3 (arriving along unit t1), sampled every
// `step` metres approximately; control arms are `arm` metres long.
std::vector<Eigen::Vector2d> bezierConnector(const Eigen::Vector2d& p0, const Eigen::Vector2d& t0,
                                             const Eigen::Vector2d& p3, const Eigen::Vector2d& t1, double arm,
                                             double step);

}  // namespace sim
}  // namespace dh_vlm

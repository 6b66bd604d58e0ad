// BEV rectangle overlap (geometry.h).
#include "dh_vlm/dataset/geometry.h"

#include <algorithm>
#include <cmath>

namespace dh_vlm
{
namespace dataset
{
OrientedRect footprint(const data::Box3d& box)
{
  return OrientedRect{box.center.head<2>(), box.yaw, box.l, box.w};
}

std::array<Eigen::Vector2d, 4> corners(const OrientedRect& r)
{
  const Eigen::Vector2d u(std::cos(r.yaw), std::sin(r.yaw));
  const Eigen::Vector2d v(-u.y(), u.x());
  const Eigen::Vector2d a = u * (r.length / 2.0);
  const Eigen::Vector2d b = v * (r.width / 2.0);
  return {r.center + a + b, r.center - a + b, r.center - a - b, r.center + a - b};
}

namespace
{
// Projection interval of a rectangle on a unit axis.
void project(const std::array<Eigen::Vector2d, 4>& c, const Eigen::Vector2d& axis, double& lo, double& hi)
{
  lo = hi = c[0].dot(axis);
  for (int i = 1; i < 4; ++i)
  {
    const double p = c[i].dot(axis);
    lo = std::min(lo, p);
    hi = std::max(hi, p);
  }
}
}  // namespace

bool overlaps(const OrientedRect& a, const OrientedRect& b, double tolerance)
{
  const auto ca = corners(a);
  const auto cb = corners(b);
  const Eigen::Vector2d axes[4] = {{std::cos(a.yaw), std::sin(a.yaw)},
                                   {-std::sin(a.yaw), std::cos(a.yaw)},
                                   {std::cos(b.yaw), std::sin(b.yaw)},
                                   {-std::sin(b.yaw), std::cos(b.yaw)}};
  for (const auto& axis : axes)
  {
    double alo = 0, ahi = 0, blo = 0, bhi = 0;
    project(ca, axis, alo, ahi);
    project(cb, axis, blo, bhi);
    if (std::min(ahi, bhi) - std::max(alo, blo) <= tolerance)
    {
      return false;
    }
  }
  return true;
}

bool contains(const OrientedRect& r, const Eigen::Vector2d& p)
{
  const Eigen::Vector2d d = p - r.center;
  const double c = std::cos(r.yaw);
  const double s = std::sin(r.yaw);
  const double along = c * d.x() + s * d.y();
  const double across = -s * d.x() + c * d.y();
  return std::abs(along) <= r.length / 2.0 + 1e-12 && std::abs(across) <= r.width / 2.0 + 1e-12;
}

}  // namespace dataset
}  // namespace dh_vlm

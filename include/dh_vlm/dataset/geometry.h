// BEV rectangles and their overlap test (separating axes), shared by the occupancy target and
// the collision metric so that both use one definition of "overlaps".
#pragma once

#include "dh_vlm/data/types.h"

#include <Eigen/Core>

#include <array>

namespace dh_vlm
{
namespace dataset
{
// A rectangle in the plane: centre, heading of its length axis (rad), full length and width (m).
struct OrientedRect
{
  Eigen::Vector2d center = Eigen::Vector2d::Zero();
  double yaw = 0.0;
  double length = 0.0;
  double width = 0.0;
};

// The BEV footprint of a box.
OrientedRect footprint(const data::Box3d& box);

// Corners counter-clockwise from (+length/2, +width/2).
std::array<Eigen::Vector2d, 4> corners(const OrientedRect& r);

// True when the two rectangles share an area: their projections overlap by more than
// `tolerance` (m) on each of the four axes. Touching edges (tolerance 0) do not overlap.
bool overlaps(const OrientedRect& a, const OrientedRect& b, double tolerance = 0.0);

// True when the point lies inside the rectangle (boundary included).
bool contains(const OrientedRect& r, const Eigen::Vector2d& p);

}  // namespace dataset
}  // namespace dh_vlm

// Occupancy rasterisation and the 5:1 guidance schedule (sample.h).
#include "dh_vlm/dataset/sample.h"

#include "dh_vlm/common/error.h"
#include "dh_vlm/dataset/geometry.h"

#include <algorithm>
#include <cmath>

namespace dh_vlm
{
namespace dataset
{
int BevGrid::occupiedCount() const
{
  return static_cast<int>(std::count(cells.begin(), cells.end(), std::uint8_t{1}));
}

BevGrid rasterizeOccupancy(const std::vector<GtAgent>& agents, const BevGridConfig& config)
{
  if (config.width <= 0 || config.height <= 0 || !(config.resolution > 0.0) || !std::isfinite(config.x_min) ||
      !std::isfinite(config.y_min))
  {
    throw Error("", "occupancy", "grid needs width, height > 0, resolution > 0 and a finite origin");
  }
  BevGrid grid;
  grid.config = config;
  grid.cells.assign(static_cast<std::size_t>(config.width) * config.height, 0);
  const double res = config.resolution;
  for (const GtAgent& a : agents)
  {
    const OrientedRect fp = footprint(a.box);
    if (!fp.center.allFinite() || !std::isfinite(fp.yaw) || !(fp.length > 0.0) || !(fp.width > 0.0))
    {
      continue;
    }
    // Candidate cells: the footprint's bounding box.
    double xlo = 1e300, xhi = -1e300, ylo = 1e300, yhi = -1e300;
    for (const auto& c : corners(fp))
    {
      xlo = std::min(xlo, c.x());
      xhi = std::max(xhi, c.x());
      ylo = std::min(ylo, c.y());
      yhi = std::max(yhi, c.y());
    }
    const int ix0 = std::max(0, static_cast<int>(std::floor((xlo - config.x_min) / res)));
    const int ix1 = std::min(config.width - 1, static_cast<int>(std::floor((xhi - config.x_min) / res)));
    const int iy0 = std::max(0, static_cast<int>(std::floor((ylo - config.y_min) / res)));
    const int iy1 = std::min(config.height - 1, static_cast<int>(std::floor((yhi - config.y_min) / res)));
    for (int iy = iy0; iy <= iy1; ++iy)
    {
      for (int ix = ix0; ix <= ix1; ++ix)
      {
        const OrientedRect cell{Eigen::Vector2d(config.x_min + (ix + 0.5) * res, config.y_min + (iy + 0.5) * res), 0.0,
                                res, res};
        if (overlaps(fp, cell, 1e-9))
        {
          grid.cells[static_cast<std::size_t>(iy) * config.width + ix] = 1;
        }
      }
    }
  }
  return grid;
}

GuidanceSlot scheduledGuidance(const Sample& sample, const SequenceInfo& sequence, int ratio)
{
  if (ratio < 1)
  {
    throw Error("", "ratio", "must be at least 1");
  }
  GuidanceSlot slot;
  const int i = sample.infrastructure_frame_index;
  if (i < 0 || i >= static_cast<int>(sequence.infrastructure_frames.size()))
  {
    return slot;
  }
  slot.infrastructure_frame_index = i - i % ratio;
  slot.age_s = sample.vehicle_stamp - sequence.infrastructure_frames[slot.infrastructure_frame_index].stamp;
  return slot;
}

std::vector<int> guidanceWindow(const GuidanceSlot& slot, int ratio, int window)
{
  std::vector<int> out;
  for (int j = slot.infrastructure_frame_index; j >= 0 && static_cast<int>(out.size()) < window; j -= ratio)
  {
    out.push_back(j);
  }
  return out;
}

}  // namespace dataset
}  // namespace dh_vlm

// dair_parts.h: the time halves of a DAIR-V2X-C root that train_cluster_classifier and
// evaluate_perception share, so that a model trained on one half is scored on the other.
// "early" / "late": the sweeps of each side before / from the median vehicle time of the
// cooperative pairs (both sides cut at the same time, so each half holds cooperative pairs);
// "all": every sweep. Header-only: every src/tools/*.cpp is built as an executable.
#pragma once

#include "dh_vlm/common/error.h"
#include "dh_vlm/data/dair_v2x_c.h"
#include "dh_vlm/data/dair_v2x_c_sides.h"

#include <algorithm>
#include <cstdint>
#include <limits>
#include <string>
#include <vector>

namespace dh_vlm
{
namespace tools
{
inline const std::vector<std::string>& dairPartChoices()
{
  static const std::vector<std::string> choices = {"all", "early", "late"};
  return choices;
}

// The cut time (us): the median vehicle point-cloud time of the cooperative pairs (the upper
// one of an even count); the lowest int64 when there is no pair (everything is "late").
inline std::int64_t dairPartCut(const std::string& root)
{
  data::DatasetOptions options;
  options.skip_missing = true;
  const data::DairV2xCDataset coop(root, options);
  const std::vector<data::DairSideSweep> veh = data::readDairV2xCSideFrames(root, data::DairSide::kVehicle);
  std::vector<std::int64_t> stamps;
  for (const data::DairV2xCFrame& f : coop.frames())
  {
    for (const data::DairSideSweep& v : veh)
    {
      if (v.frame_id == f.vehicle_frame)
      {
        stamps.push_back(v.pointcloud_timestamp_us);
      }
    }
  }
  if (stamps.empty())
  {
    return std::numeric_limits<std::int64_t>::min();
  }
  std::sort(stamps.begin(), stamps.end());
  return stamps[stamps.size() / 2];
}

inline bool inDairPart(std::int64_t stamp_us, const std::string& part, std::int64_t cut)
{
  if (part == "all")
  {
    return true;
  }
  if (part == "early")
  {
    return stamp_us < cut;
  }
  if (part == "late")
  {
    return stamp_us >= cut;
  }
  throw Error("", "part", "expected all, early or late, got '" + part + "'");
}

}  // namespace tools
}  // namespace dh_vlm

// DAIR-V2X-C -> V2X-Seq-SPD layout: each DAIR-V2X-C record (batch) becomes one SPD sequence so
// that everything built on SPD (samples, planning labels, evaluation) reads DAIR-V2X-C too.
//
// What changes on the way:
//   - cooperative labels: label_world (world frame) -> cooperative/label/{vehicle_frame}.json
//     in the vehicle LiDAR frame at the vehicle sweep (the frame's lidar_to_novatel +
//     novatel_to_world); world_8_points are dropped (SPD labels have none);
//   - system_error_offset: DAIR-V2X-C's is a world-frame shift of the roadside pose, SPD's a
//     shift in the vehicle LiDAR frame; the SPD value is the world shift rotated into the
//     vehicle LiDAR frame at the paired sweep, its x and y kept (SPD has no z; the z part of a
//     0.66 m shift under 1 degree of vehicle pitch is about 1 cm);
//   - each side's own labels, calibration, clouds (rewritten as binary_compressed PCD) and
//     timestamps are kept, frame ids unchanged; vehicle frames without a pose file are left out
//     (named in the summary); images are not copied.
#pragma once

#include "dh_vlm/data/dair_v2x_c.h"

#include <cstddef>
#include <string>
#include <vector>

namespace dh_vlm
{
namespace data
{
struct DairV2xCToSpdSummary
{
  // SPD sequence id per converted record ("0000", "0001", ... in records() order).
  std::vector<std::pair<std::string, std::string>> sequences;  // (batch_id, sequence_id)
  std::size_t vehicle_frames = 0;
  std::size_t infrastructure_frames = 0;
  std::size_t pairs = 0;
  std::vector<std::string> skipped;  // frames left out, each with its reason
};

// Writes the records of `dataset` (all when batch_ids is empty) as an SPD root at out_root.
// Throws dh_vlm::Error naming the file and field on unreadable input, and when the dataset has
// no side data_info.json files.
DairV2xCToSpdSummary writeDairV2xCAsSpd(const DairV2xCDataset& dataset, const std::string& out_root,
                                        const std::vector<std::string>& batch_ids = {});

}  // namespace data
}  // namespace dh_vlm

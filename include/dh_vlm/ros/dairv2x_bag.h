// DAIR-V2X / V2X-Seq-SPD -> rosbag conversion (the library behind `dairv2x_to_bag`, reused by
// the bag tests): point clouds at their own sensor times, optional camera images, the tf tree of
// docs/architecture.md ("Frames") on /tf and /tf_static, ground-truth boxes, the ego's future path, the
// driving command and (SPD) the sequence's HD map, latched on /map and /map/markers.
//
// Where the system_error_offset goes. The devkits define the corrected infrastructure ->
// vehicle LiDAR transform T_i2v; the tf tree must reproduce it in a lookup
// vehicle_lidar <- infrastructure_lidar through `world`:
//  - V2X-Seq-SPD adds [dx, dy, 0] in the VEHICLE LiDAR frame: T_i2v = D * T_w2v * T_i2w. A
//    static world -> infrastructure_lidar cannot carry that once the ego turns (the world-frame
//    image of D rotates with the ego, error 2|d| sin(dpsi/2)), so the correction is put on the
//    per-frame world -> vehicle_novatel edge: the ego pose is shifted by -d in its own LiDAR
//    frame, and world -> infrastructure_lidar stays virtuallidar_to_world (static when it is
//    one value over the sequence, as for a fixed roadside LiDAR; else per sweep on /tf). The
//    lookup (vehicle_lidar at the vehicle sweep time) <- (infrastructure_lidar at the paired
//    infrastructure sweep time) then equals the devkit's T_i2v of that pair exactly.
//  - DAIR-V2X-C adds [dx, dy, 0] to the infrastructure LiDAR -> world translation (world
//    frame): that is what world -> infrastructure_lidar carries, per cooperative frame on /tf
//    (the frames of DAIR-V2X-C come from many intersections, so it is not static).
#pragma once

#include "dh_vlm/data/alignment.h"
#include "dh_vlm/data/dair_v2x_c.h"
#include "dh_vlm/data/spd_dataset.h"

#include <ros/time.h>

#include <Eigen/Geometry>

#include <cstdint>
#include <functional>
#include <map>
#include <string>
#include <vector>

namespace dh_vlm
{
namespace rosglue
{
enum class DatasetFormat
{
  kSpd,      // V2X-Seq-SPD ("spd")
  kDairV2xC  // DAIR-V2X-C ("dair-v2x-c")
};

// "spd" or "dair-v2x-c"; throws dh_vlm::Error("", "data set format", ...) otherwise.
DatasetFormat parseDatasetFormat(const std::string& text);

struct BagWriterOptions
{
  // Also write /vehicle|infrastructure/camera/image_raw. Only then are image files read at all;
  // a missing one leaves that image out of its frame (see BagSummary::missing_images).
  bool images = false;
  // A frame whose files fail to load is left out and counted instead of aborting.
  bool skip_missing = false;
  // Called after each written frame (vehicle or infrastructure) with (done, total).
  std::function<void(std::size_t, std::size_t)> progress;
};

struct TopicStats
{
  std::size_t messages = 0;
  std::uint64_t bytes = 0;  // serialized message bytes
};

struct BagSummary
{
  std::string bag_path;
  std::string sequence_id;         // SPD sequence id; DAIR-V2X-C: the record's batch_id
  std::string intersection;        // DAIR-V2X-C: the record's intersection_loc
  std::size_t vehicle_frames = 0;  // written
  std::size_t infrastructure_frames = 0;
  std::size_t cooperative_frames = 0;  // vehicle frames with a cooperative pair
  std::size_t skipped_frames = 0;      // left out by skip_missing while writing
  // Where each written vehicle frame's /ground_truth/objects came from: cooperative labels on
  // paired frames, the vehicle's own LiDAR labels elsewhere; DAIR-V2X-C roadside frames carry
  // their own labels on /ground_truth/infrastructure/objects.
  std::size_t cooperative_label_frames = 0;
  std::size_t vehicle_label_frames = 0;
  std::size_t infrastructure_label_frames = 0;
  // DAIR-V2X-C vehicle frames written without a pose file (no tf, ego future nor command), each
  // named in warnings.
  std::size_t frames_without_pose = 0;
  // With images: image files not found, each named in skip_reasons; their frames are written
  // without them (not counted in skipped_frames).
  std::size_t missing_images = 0;
  // SPD: world -> infrastructure_lidar on /tf_static (true) or per sweep on /tf (false, when
  // virtuallidar_to_world varies within the sequence).
  bool infrastructure_pose_static = true;
  // SPD: the map written on /map and /map/markers (maps/{location}.json stem); empty when the
  // sequence has none (a warning says so) and for DAIR-V2X-C, which ships no maps.
  std::string map_location;
  std::vector<std::string> skip_reasons;
  std::vector<std::string> warnings;
  ros::Time start;  // first and last message time
  ros::Time end;
  std::map<std::string, TopicStats> topics;
  std::uint64_t file_bytes = 0;  // size of the bag file

  double durationSeconds() const
  {
    return (end - start).toSec();
  }
};

// The world -> vehicle_novatel edge (novatel pose in world) that makes the tf chain
// vehicle_lidar <- world <- infrastructure_lidar equal to the SPD devkit's corrected T_i2v,
// given the static world -> infrastructure_lidar = virtuallidar_to_world:
//   N' = N * L * Translation(-d) * L^-1   (N = novatel_to_world, L = lidar_to_novatel).
Eigen::Isometry3d spdCorrectedNovatelToWorld(const Eigen::Isometry3d& novatel_to_world,
                                             const Eigen::Isometry3d& lidar_to_novatel,
                                             const data::SystemErrorOffset& offset);

// The offset that applies to each vehicle frame of a sequence (same order as
// sequence.vehicle_frames): the frame's own cooperative pair, else the pair nearest in time,
// else zero (a sequence without pairs).
std::vector<data::SystemErrorOffset> spdOffsetsPerVehicleFrame(const data::SpdDataset& dataset,
                                                               const data::SpdSequence& sequence);

// Writes one SPD sequence into bag_path (overwritten). Throws dh_vlm::Error on bad input
// unless options.skip_missing, which skips and counts the frame instead.
BagSummary writeSpdSequenceBag(const data::SpdDataset& dataset, const std::string& sequence_id,
                               const std::string& bag_path, const BagWriterOptions& options);

// Writes one DAIR-V2X-C record (batch_id; data::DairV2xCDataset::records) into bag_path: every
// vehicle and every roadside frame of the record listed in the side data_info.json files, each
// side at its own sweep times, so that a DAIR-V2X-C bag looks to the pipeline as an SPD one:
//   - tf: vehicle_novatel -> vehicle_lidar static (the first frame's lidar_to_novatel),
//     world -> vehicle_novatel per vehicle sweep; world -> infrastructure_lidar =
//     virtuallidar_to_world plus the DAIR-V2X-C offset (a world-frame shift) of the frame's own
//     pair, else of the pair nearest in roadside time: static when one value holds for every
//     roadside sweep, else per sweep on /tf;
//   - /ground_truth/objects + /ground_truth/object_list at every vehicle sweep: the cooperative
//     label_world boxes (frame world) on paired frames, the vehicle's own label/lidar boxes
//     (vehicle_lidar) elsewhere; the roadside's own label/virtuallidar boxes on
//     /ground_truth/infrastructure/objects + object_list at each roadside sweep;
//   - /ground_truth/ego_future and /vehicle/command from the record's novatel_to_world poses by
//     the SPD planning-label rule (data::computeEgoFuture); a vehicle frame without a pose file
//     is written without tf, ego future and command (BagSummary::frames_without_pose, warnings);
//   - no map (DAIR-V2X-C ships none; a warning says so).
BagSummary writeDairV2xCRecordBag(const data::DairV2xCDataset& dataset, const std::string& batch_id,
                                  const std::string& bag_path, const BagWriterOptions& options);

// writeDairV2xCRecordBag of the root's only record; throws naming the records when there are
// several (one bag per record).
BagSummary writeDairV2xCBag(const data::DairV2xCDataset& dataset, const std::string& bag_path,
                            const BagWriterOptions& options);

}  // namespace rosglue
}  // namespace dh_vlm

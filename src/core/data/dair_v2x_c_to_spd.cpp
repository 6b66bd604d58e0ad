// DAIR-V2X-C records written as V2X-Seq-SPD sequences (see include/dh_vlm/data/dair_v2x_c_to_spd.h).
#include "dh_vlm/data/dair_v2x_c_to_spd.h"

#include "dh_vlm/common/error.h"
#include "dh_vlm/data/alignment.h"
#include "dh_vlm/data/spd_writer.h"

#include <filesystem>
#include <map>
#include <optional>
#include <set>

namespace dh_vlm
{
namespace data
{
namespace
{
// A world-frame label moved into the vehicle LiDAR frame.
Label toVehicleLidar(Label label, const Eigen::Isometry3d& world_to_lidar)
{
  label.box = transformBox(label.box, world_to_lidar);
  label.world_8_points.clear();
  return label;
}
}  // namespace

DairV2xCToSpdSummary writeDairV2xCAsSpd(const DairV2xCDataset& dataset, const std::string& out_root,
                                        const std::vector<std::string>& batch_ids)
{
  namespace fs = std::filesystem;
  if (!dataset.hasSideFrames())
  {
    throw Error(dataset.root(), "vehicle-side/data_info.json, infrastructure-side/data_info.json",
                "not found: the side records are needed for every frame's time and pose");
  }
  std::vector<const DairV2xCRecord*> records;
  if (batch_ids.empty())
  {
    for (const DairV2xCRecord& r : dataset.records())
      records.push_back(&r);
  }
  else
  {
    for (const std::string& id : batch_ids)
      records.push_back(&dataset.record(id));
  }

  DairV2xCToSpdSummary summary;
  SpdWriter writer(out_root);
  for (std::size_t r = 0; r < records.size(); ++r)
  {
    const DairV2xCRecord& record = *records[r];
    const std::string sequence_id = formatSequenceId(static_cast<int>(r));
    summary.sequences.emplace_back(record.batch_id, sequence_id);
    writer.beginSequence(sequence_id, record.intersection_loc);

    std::map<std::string, Eigen::Isometry3d> vehicle_pose;  // frame id -> lidar_to_world
    for (std::size_t i : record.vehicle_frames)
    {
      const DairV2xCSideFrame& f = dataset.vehicleFrames()[i];
      const fs::path calib = fs::path(dataset.root()) / "vehicle-side" / "calib";
      if (!fs::exists(calib / "novatel_to_world" / (f.frame_id + ".json")) ||
          !fs::exists(calib / "lidar_to_novatel" / (f.frame_id + ".json")))
      {
        summary.skipped.push_back("vehicle frame " + f.frame_id + ": no pose file (calib/novatel_to_world or " +
                                  "calib/lidar_to_novatel)");
        continue;
      }
      const VehicleCalib c = dataset.loadVehicleCalib(f.frame_id);
      SpdVehicleFrameData v;
      v.frame_id = f.frame_id;
      v.pointcloud_timestamp_us = f.pointcloud_timestamp_us;
      v.cloud = dataset.loadVehicleCloud(f);
      v.lidar_labels = dataset.loadVehicleLabels(f);
      v.lidar_to_novatel = c.lidar_to_novatel;
      v.novatel_to_world = c.novatel_to_world;
      writer.addVehicleFrame(v);
      vehicle_pose[f.frame_id] = c.lidarToWorld();
      ++summary.vehicle_frames;
    }
    std::set<std::string> written_infra;
    for (std::size_t i : record.infrastructure_frames)
    {
      const DairV2xCSideFrame& f = dataset.infrastructureFrames()[i];
      SpdInfraFrameData in;
      in.frame_id = f.frame_id;
      in.pointcloud_timestamp_us = f.pointcloud_timestamp_us;
      in.cloud = dataset.loadInfrastructureCloud(f);
      in.lidar_labels = dataset.loadInfrastructureLabels(f);
      in.virtuallidar_to_world = dataset.loadInfrastructureToWorld(f.frame_id).transform;
      writer.addInfrastructureFrame(in);
      written_infra.insert(f.frame_id);
      ++summary.infrastructure_frames;
    }
    for (std::size_t p : record.pairs)
    {
      const DairV2xCFrame& pair = dataset.frames()[p];
      const auto pose = vehicle_pose.find(pair.vehicle_frame);
      if (pose == vehicle_pose.end() || !written_infra.count(pair.infrastructure_frame))
      {
        summary.skipped.push_back("cooperative pair " + pair.vehicle_frame + " / " + pair.infrastructure_frame +
                                  ": a frame of it is not in the record or has no pose");
        continue;
      }
      const Eigen::Isometry3d world_to_lidar = pose->second.inverse();
      SpdCooperativePairData out;
      out.vehicle_frame = pair.vehicle_frame;
      out.infrastructure_frame = pair.infrastructure_frame;
      // DAIR-V2X-C shifts the roadside pose in the world; SPD shifts in the vehicle LiDAR frame.
      const Eigen::Vector3d shift =
          world_to_lidar.linear() * Eigen::Vector3d(pair.system_error_offset.delta_x, pair.system_error_offset.delta_y, 0.0);
      out.system_error_offset.delta_x = shift.x();
      out.system_error_offset.delta_y = shift.y();
      for (const Label& label : dataset.loadCooperativeLabels(pair))
        out.labels.push_back(toVehicleLidar(label, world_to_lidar));
      writer.addCooperativePair(out);
      ++summary.pairs;
    }
    writer.endSequence();
  }
  writer.finish();
  return summary;
}

}  // namespace data
}  // namespace dh_vlm

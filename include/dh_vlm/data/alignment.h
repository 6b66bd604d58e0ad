// Cross-agent alignment of DAIR-V2X / V2X-Seq-SPD exactly as the official devkits do it,
// including where each data set applies its system_error_offset:
//  - V2X-Seq-SPD: T_i2v = (T_veh_lidar->world)^-1 * T_inf_lidar->world, then the translation of
//    T_i2v gets [delta_x, delta_y, 0] added (vehicle LiDAR frame).
//  - DAIR-V2X-C: [delta_x, delta_y, 0] is added to the translation of T_inf_lidar->world (world
//    frame) before chaining (devkit trans_lidar_i2v).
// All transforms map points p' = T p.
#pragma once

#include "dh_vlm/data/types.h"

#include <Eigen/Geometry>

namespace dh_vlm
{
namespace data
{
enum class OffsetConvention
{
  kSpd,      // V2X-Seq-SPD
  kDairV2xC  // DAIR-V2X-C
};

// vehicle_lidar -> world = novatel_to_world * lidar_to_novatel.
Eigen::Isometry3d vehicleLidarToWorld(const Eigen::Isometry3d& lidar_to_novatel,
                                      const Eigen::Isometry3d& novatel_to_world);

// infrastructure (virtual) lidar -> world. SPD: virtuallidar_to_world unchanged (its offset
// belongs to the i2v transform). DAIR-V2X-C: translation + [delta_x, delta_y, 0].
Eigen::Isometry3d infraLidarToWorld(const Eigen::Isometry3d& virtuallidar_to_world, const SystemErrorOffset& offset,
                                    OffsetConvention convention);

// infrastructure lidar -> vehicle lidar with the offset applied per the convention.
Eigen::Isometry3d infraLidarToVehicleLidar(const Eigen::Isometry3d& virtuallidar_to_world,
                                           const Eigen::Isometry3d& lidar_to_novatel,
                                           const Eigen::Isometry3d& novatel_to_world, const SystemErrorOffset& offset,
                                           OffsetConvention convention);

// The infrastructure lidar -> world pose that, chained through the world frame with the vehicle
// pose, reproduces infraLidarToVehicleLidar exactly:
//   vehicle_lidar_to_world^-1 * result == infraLidarToVehicleLidar(...).
// For tf2 (one world frame shared by both agents): SPD's vehicle-frame offset becomes
// vehicle_lidar_to_world * Translation(delta_x, delta_y, 0) * vehicle_lidar_to_world^-1 *
// virtuallidar_to_world; DAIR-V2X-C's is infraLidarToWorld(..., kDairV2xC).
Eigen::Isometry3d correctedInfraLidarToWorld(const Eigen::Isometry3d& virtuallidar_to_world,
                                             const Eigen::Isometry3d& vehicle_lidar_to_world,
                                             const SystemErrorOffset& offset, OffsetConvention convention);

// Applies a transform to every point of a cloud (intensity and timestamp unchanged).
PointCloud transformCloud(const PointCloud& cloud, const Eigen::Isometry3d& transform);

// Applies a transform to a box: centre moved, yaw increased by the transform's rotation about z
// (the boxes are assumed upright, as in DAIR-V2X).
Box3d transformBox(const Box3d& box, const Eigen::Isometry3d& transform);

}  // namespace data
}  // namespace dh_vlm

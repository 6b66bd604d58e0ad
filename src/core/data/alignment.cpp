// Cross-agent transforms of DAIR-V2X / V2X-Seq-SPD with each data set's offset convention.
#include "dh_vlm/data/alignment.h"

#include <cmath>

namespace dh_vlm
{
namespace data
{
Eigen::Isometry3d vehicleLidarToWorld(const Eigen::Isometry3d& lidar_to_novatel,
                                      const Eigen::Isometry3d& novatel_to_world)
{
  return novatel_to_world * lidar_to_novatel;
}

Eigen::Isometry3d infraLidarToWorld(const Eigen::Isometry3d& virtuallidar_to_world, const SystemErrorOffset& offset,
                                    OffsetConvention convention)
{
  Eigen::Isometry3d out = virtuallidar_to_world;
  if (convention == OffsetConvention::kDairV2xC)
    out.translation() += Eigen::Vector3d(offset.delta_x, offset.delta_y, 0.0);
  return out;
}

Eigen::Isometry3d infraLidarToVehicleLidar(const Eigen::Isometry3d& virtuallidar_to_world,
                                           const Eigen::Isometry3d& lidar_to_novatel,
                                           const Eigen::Isometry3d& novatel_to_world, const SystemErrorOffset& offset,
                                           OffsetConvention convention)
{
  const Eigen::Isometry3d veh_to_world = vehicleLidarToWorld(lidar_to_novatel, novatel_to_world);
  Eigen::Isometry3d out = veh_to_world.inverse() * infraLidarToWorld(virtuallidar_to_world, offset, convention);
  if (convention == OffsetConvention::kSpd)
    out.translation() += Eigen::Vector3d(offset.delta_x, offset.delta_y, 0.0);
  return out;
}

Eigen::Isometry3d correctedInfraLidarToWorld(const Eigen::Isometry3d& virtuallidar_to_world,
                                             const Eigen::Isometry3d& vehicle_lidar_to_world,
                                             const SystemErrorOffset& offset, OffsetConvention convention)
{
  if (convention == OffsetConvention::kDairV2xC)
    return infraLidarToWorld(virtuallidar_to_world, offset, convention);
  Eigen::Isometry3d shift = Eigen::Isometry3d::Identity();
  shift.translation() = Eigen::Vector3d(offset.delta_x, offset.delta_y, 0.0);
  return vehicle_lidar_to_world * shift * vehicle_lidar_to_world.inverse() * virtuallidar_to_world;
}

PointCloud transformCloud(const PointCloud& cloud, const Eigen::Isometry3d& transform)
{
  PointCloud out = cloud;
  const Eigen::Isometry3f t = transform.cast<float>();
  for (auto& p : out.points)
    p = t * p;
  return out;
}

Box3d transformBox(const Box3d& box, const Eigen::Isometry3d& transform)
{
  Box3d out = box;
  out.center = transform * box.center;
  const Eigen::Matrix3d& r = transform.linear();
  out.yaw = std::remainder(box.yaw + std::atan2(r(1, 0), r(0, 0)), 2.0 * M_PI);
  return out;
}

}  // namespace data
}  // namespace dh_vlm

// Pinhole camera views of the synthetic scenes (--images): sky, ground, lane lines and shaded
// boxes drawn back to front with OpenCV, plus the camera calibration and the camera labels
// (LiDAR-frame boxes of the side's labelled objects that fall in the image, with 2d_box).
#pragma once

#include "dh_vlm/data/spd_writer.h"
#include "dh_vlm/sim/lidar.h"

#include <Eigen/Geometry>

#include <vector>

namespace dh_vlm
{
namespace sim
{
using Polyline3 = std::vector<Eigen::Vector3d>;

struct CameraRig
{
  data::CameraIntrinsic intrinsic;
  Eigen::Isometry3d camera_to_sensor = Eigen::Isometry3d::Identity();
};

// Forward-looking camera 1.2 m ahead of and 0.3 m below the roof LiDAR.
CameraRig vehicleCameraRig(int width, int height);
// Camera on the roadside pole, looking along the virtual LiDAR's x axis, tilted 15 degrees down.
CameraRig infrastructureCameraRig(int width, int height);

// Renders one view. sensor_to_local: pose of the LiDAR frame the labels are in; labels get their
// box_2d filled where they project into the image; the camera data carries those that do.
data::SpdCameraData renderCamera(const CameraRig& rig, const Eigen::Isometry3d& sensor_to_local,
                                 const std::vector<RayBox>& boxes, const std::vector<Polyline3>& lines,
                                 std::vector<data::Label>& labels);

}  // namespace sim
}  // namespace dh_vlm

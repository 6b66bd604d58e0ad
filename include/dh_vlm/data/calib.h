// Calibration files of DAIR-V2X / V2X-Seq-SPD: rigid transforms (rotation 3x3 +
// translation 3x1, p' = R p + t) and camera intrinsics, reading and writing.
#pragma once

#include "dh_vlm/data/types.h"

#include <Eigen/Core>
#include <Eigen/Geometry>

#include <optional>
#include <string>
#include <vector>

namespace dh_vlm
{
namespace data
{
// Camera intrinsics: cam_K (row-major 3x3), cam_D (distortion, any length), optional width and
// height (0 when absent). When the file only has P (3x4), K is its left 3x3 block.
struct CameraIntrinsic
{
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();
  std::vector<double> D;
  int width = 0;
  int height = 0;
};

// A rigid transform file, plus DAIR-V2X-C's optional "relative_error" {delta_x, delta_y}
// (absent or "" gives no value).
struct TransformCalib
{
  Eigen::Isometry3d transform = Eigen::Isometry3d::Identity();
  std::optional<SystemErrorOffset> relative_error;
};

// Reads {"rotation": 3x3, "translation": 3x1} (novatel_to_world, virtuallidar_to_world,
// lidar_to_camera, virtuallidar_to_camera, lidar_i2v). With nested = true the two keys sit under
// "transform" (lidar_to_novatel). Translation may be [[x],[y],[z]] or [x,y,z]; numbers may be
// strings. Throws dh_vlm::Error naming the file and the field on any problem.
TransformCalib readTransformCalib(const std::string& path, bool nested = false);
Eigen::Isometry3d readTransform(const std::string& path, bool nested = false);
// lidar_to_novatel convenience: nested under "transform".
Eigen::Isometry3d readLidarToNovatel(const std::string& path);

// Writes the inverse of readTransform (translation as [[x],[y],[z]]). Creates parent dirs.
void writeTransform(const std::string& path, const Eigen::Isometry3d& transform, bool nested = false);

// The transforms are returned exactly as stored. Real virtuallidar_to_world rotations are not
// quite orthonormal (UniV2X orthonormalises them before making quaternions); this returns the
// nearest proper rotation (polar decomposition, via SVD) with the translation unchanged. Use it
// before converting to quaternions (tf2) or inverting with Isometry3d::inverse().
Eigen::Isometry3d orthonormalized(const Eigen::Isometry3d& transform);

CameraIntrinsic readCameraIntrinsic(const std::string& path);
void writeCameraIntrinsic(const std::string& path, const CameraIntrinsic& intrinsic);

}  // namespace data
}  // namespace dh_vlm

// tf frame ids and topic names of docs/architecture.md (frames, topics), in one place so that the bag converter,
// the nodelets, the launch files and the tests cannot drift apart.
#pragma once

namespace dh_vlm
{
namespace rosglue
{
// tf frames (docs/architecture.md, "Frames").
constexpr const char* kWorldFrame = "world";
constexpr const char* kInfrastructureLidarFrame = "infrastructure_lidar";
constexpr const char* kVehicleNovatelFrame = "vehicle_novatel";
constexpr const char* kVehicleLidarFrame = "vehicle_lidar";
// Camera frames hang below their LiDARs (inverse of lidar_to_camera / virtuallidar_to_camera).
constexpr const char* kVehicleCameraFrame = "vehicle_camera";
constexpr const char* kInfrastructureCameraFrame = "infrastructure_camera";

// Topics recorded by dairv2x_to_bag (docs/architecture.md, "Topics").
constexpr const char* kVehiclePointsTopic = "/vehicle/lidar/points";
constexpr const char* kInfrastructurePointsTopic = "/infrastructure/lidar/points";
constexpr const char* kVehicleImageTopic = "/vehicle/camera/image_raw";
constexpr const char* kInfrastructureImageTopic = "/infrastructure/camera/image_raw";
constexpr const char* kVehicleCommandTopic = "/vehicle/command";
constexpr const char* kGroundTruthObjectsTopic = "/ground_truth/objects";
constexpr const char* kGroundTruthEgoFutureTopic = "/ground_truth/ego_future";
constexpr const char* kTfTopic = "/tf";
constexpr const char* kTfStaticTopic = "/tf_static";

}  // namespace rosglue
}  // namespace dh_vlm

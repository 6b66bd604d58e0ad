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
// The same boxes as dh_vlm/GroundTruthObjects (typed: class, track id, box, who saw it): what
// evaluation reads.
constexpr const char* kGroundTruthObjectListTopic = "/ground_truth/object_list";
// The roadside's own labels at its own sweeps (DAIR-V2X-C), markers and typed.
constexpr const char* kInfrastructureGroundTruthObjectsTopic = "/ground_truth/infrastructure/objects";
constexpr const char* kInfrastructureGroundTruthObjectListTopic = "/ground_truth/infrastructure/object_list";
constexpr const char* kGroundTruthEgoFutureTopic = "/ground_truth/ego_future";
constexpr const char* kTfTopic = "/tf";
constexpr const char* kTfStaticTopic = "/tf_static";
// The sequence's HD map (dh_vlm/HdMap, frame world) and its rviz line lists, both latched.
constexpr const char* kMapTopic = "/map";
constexpr const char* kMapMarkersTopic = "/map/markers";

// Perception and fusion outputs (perception.launch remaps the nodelets' ~queries / ~markers).
constexpr const char* kVehicleQueriesTopic = "/vehicle/perception/queries";
constexpr const char* kVehicleQueryMarkersTopic = "/vehicle/perception/markers";
constexpr const char* kInfrastructureQueriesTopic = "/infrastructure/perception/queries";
constexpr const char* kInfrastructureQueryMarkersTopic = "/infrastructure/perception/markers";
constexpr const char* kFusedQueriesTopic = "/infrastructure/fused_queries";
constexpr const char* kFusedQueryMarkersTopic = "/infrastructure/fused_queries/markers";

// The V2X link (launch/v2x_channel.launch remaps the V2xChannel's ~uplink_* / ~downlink_*):
// the vehicle's queries after the link (QueryFusion's input), the guidance before it (the
// infrastructure VLM's output) and after it (the ego VLM's input), the channel's statistics.
constexpr const char* kVehicleQueriesOverV2xTopic = "/infrastructure/vehicle_queries";
constexpr const char* kGuidanceTopic = "/v2x/guidance";
constexpr const char* kVehicleGuidanceTopic = "/vehicle/v2x/guidance";
constexpr const char* kV2xStatsTopic = "/v2x_channel/stats";

}  // namespace rosglue
}  // namespace dh_vlm

// Cross-agent alignment (SPD vs DAIR-V2X-C offset conventions) and ego planning labels,
// checked against values computed by hand in the comments.
#include <gtest/gtest.h>

#include "data_test_util.h"
#include "dh_vlm/data/alignment.h"
#include "dh_vlm/data/planning_labels.h"

#include <cmath>

using namespace dh_vlm::data;

namespace
{
Eigen::Isometry3d pose(double x, double y, double z, double yaw_deg)
{
  Eigen::Isometry3d t = Eigen::Isometry3d::Identity();
  t.linear() = Eigen::AngleAxisd(yaw_deg * M_PI / 180.0, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  t.translation() = Eigen::Vector3d(x, y, z);
  return t;
}

// Infrastructure lidar: 90 deg yaw at (10, 0, 3). Vehicle: lidar 1 m ahead of the novatel,
// novatel at (0, 5, 0) heading 90 deg (world +y).
const Eigen::Isometry3d kInfra = pose(10, 0, 3, 90);
const Eigen::Isometry3d kLidarToNovatel = pose(1, 0, 0, 0);
const Eigen::Isometry3d kNovatelToWorld = pose(0, 5, 0, 90);
const SystemErrorOffset kOffset{0.5, -0.25};
}  // namespace

TEST(DataAlignment, VehicleLidarToWorldChain)
{
  // Vehicle lidar origin: novatel (0,5,0) + Rz90 (1,0,0) = (0, 6, 0).
  const Eigen::Isometry3d t = vehicleLidarToWorld(kLidarToNovatel, kNovatelToWorld);
  EXPECT_TRUE((t * Eigen::Vector3d::Zero()).isApprox(Eigen::Vector3d(0, 6, 0)));
  // A point 2 m ahead of the lidar lies at (0, 8, 0).
  EXPECT_TRUE((t * Eigen::Vector3d(2, 0, 0)).isApprox(Eigen::Vector3d(0, 8, 0)));
}

TEST(DataAlignment, InfraLidarToWorldAppliesOffsetOnlyForDairV2xC)
{
  const Eigen::Vector3d p(1, 0, 0);
  // Rz90 (1,0,0) = (0,1,0); + (10,0,3) = (10, 1, 3).
  EXPECT_TRUE((infraLidarToWorld(kInfra, kOffset, OffsetConvention::kSpd) * p).isApprox(Eigen::Vector3d(10, 1, 3)));
  // DAIR-V2X-C adds the offset in the world frame: (10.5, 0.75, 3).
  EXPECT_TRUE(
      (infraLidarToWorld(kInfra, kOffset, OffsetConvention::kDairV2xC) * p).isApprox(Eigen::Vector3d(10.5, 0.75, 3)));
}

TEST(DataAlignment, InfraToVehicleSpdAddsOffsetInVehicleFrame)
{
  // World (10,1,3) - novatel (0,5,0) = (10,-4,3); Rz90^T maps (a,b) -> (b,-a): (-4,-10,3);
  // minus the lidar lever arm (1,0,0): (-5,-10,3); SPD adds (0.5,-0.25,0): (-4.5,-10.25,3).
  const Eigen::Isometry3d t =
      infraLidarToVehicleLidar(kInfra, kLidarToNovatel, kNovatelToWorld, kOffset, OffsetConvention::kSpd);
  EXPECT_TRUE((t * Eigen::Vector3d(1, 0, 0)).isApprox(Eigen::Vector3d(-4.5, -10.25, 3)));
  const Eigen::Isometry3d no_offset =
      infraLidarToVehicleLidar(kInfra, kLidarToNovatel, kNovatelToWorld, SystemErrorOffset{}, OffsetConvention::kSpd);
  EXPECT_TRUE((no_offset * Eigen::Vector3d(1, 0, 0)).isApprox(Eigen::Vector3d(-5, -10, 3)));
}

TEST(DataAlignment, InfraToVehicleDairV2xCAddsOffsetInWorldFrame)
{
  // World (10.5,0.75,3) - (0,5,0) = (10.5,-4.25,3); Rz90^T: (-4.25,-10.5,3); - (1,0,0): (-5.25,-10.5,3).
  const Eigen::Isometry3d t =
      infraLidarToVehicleLidar(kInfra, kLidarToNovatel, kNovatelToWorld, kOffset, OffsetConvention::kDairV2xC);
  EXPECT_TRUE((t * Eigen::Vector3d(1, 0, 0)).isApprox(Eigen::Vector3d(-5.25, -10.5, 3)));
  // The rotation is the same for both conventions: infra +x (world +y) is vehicle +x.
  EXPECT_TRUE(t.linear().isApprox(Eigen::Matrix3d::Identity()));
}

TEST(DataAlignment, CorrectedInfraPoseReproducesBothConventionsThroughTheWorld)
{
  const Eigen::Isometry3d veh = vehicleLidarToWorld(kLidarToNovatel, kNovatelToWorld);
  for (OffsetConvention c : {OffsetConvention::kSpd, OffsetConvention::kDairV2xC})
  {
    const Eigen::Isometry3d corrected = correctedInfraLidarToWorld(kInfra, veh, kOffset, c);
    EXPECT_TRUE((veh.inverse() * corrected)
                    .isApprox(infraLidarToVehicleLidar(kInfra, kLidarToNovatel, kNovatelToWorld, kOffset, c), 1e-12));
  }
  // SPD: the vehicle-frame offset (0.5, -0.25) is world (0.25, 0.5) for a vehicle heading +y, so
  // the infra point (1,0,0) moves from (10, 1, 3) to (10.25, 1.5, 3).
  EXPECT_TRUE((correctedInfraLidarToWorld(kInfra, veh, kOffset, OffsetConvention::kSpd) * Eigen::Vector3d(1, 0, 0))
                  .isApprox(Eigen::Vector3d(10.25, 1.5, 3)));
}

TEST(DataAlignment, TransformCloudAndBox)
{
  PointCloud c;
  c.points = {{1, 0, 0}, {0, 2, 0}};
  c.intensity = {5, 6};
  c.timestamp = {1.0, 2.0};
  const PointCloud out = transformCloud(c, kInfra);
  EXPECT_TRUE(out.points[0].isApprox(Eigen::Vector3f(10, 1, 3)));
  EXPECT_TRUE(out.points[1].isApprox(Eigen::Vector3f(8, 0, 3)));
  EXPECT_EQ(out.intensity, c.intensity);
  EXPECT_EQ(out.timestamp, c.timestamp);
  Box3d b;
  b.center = Eigen::Vector3d(1, 0, 0);
  b.yaw = M_PI * 0.75;
  b.l = 4;
  const Box3d tb = transformBox(b, kInfra);
  EXPECT_TRUE(tb.center.isApprox(Eigen::Vector3d(10, 1, 3)));
  // 135 + 90 = 225 deg, wrapped to -135 deg.
  EXPECT_NEAR(tb.yaw, -0.75 * M_PI, 1e-12);
  EXPECT_EQ(tb.l, 4);
}

TEST(DataAlignment, BoxCornersFollowTheDocumentedOrder)
{
  Box3d b;
  b.center = Eigen::Vector3d(1, 2, 3);
  b.l = 4;
  b.w = 2;
  b.h = 2;
  b.yaw = M_PI / 2;
  const auto c = boxCorners(b);
  // yaw 90: local (+2, +1) -> (-1, +2).
  EXPECT_TRUE(c[0].isApprox(Eigen::Vector3d(0, 4, 2)));
  EXPECT_TRUE(c[2].isApprox(Eigen::Vector3d(2, 0, 2)));
  EXPECT_TRUE(c[4].isApprox(Eigen::Vector3d(0, 4, 4)));
}

namespace
{
// Straight drive along world +y at 2 m/s from (5, 0), heading +y, 10 Hz for 3 s (31 frames).
std::vector<TimedPose> straightNorth()
{
  std::vector<TimedPose> poses;
  for (int i = 0; i <= 30; ++i)
    poses.push_back({1000000LL + 100000LL * i, pose(5, 0.2 * i, 0, 90)});
  return poses;
}
}  // namespace

TEST(DataPlanningLabels, StraightDriveWaypointsMaskAndCommand)
{
  const auto poses = straightNorth();
  const EgoFuture f = computeEgoFuture(poses, 0);
  ASSERT_EQ(f.xy.size(), 10u);
  // Step k at t = 0.5k s: 1 m per step straight ahead (lidar +x); the sequence ends at 3 s.
  for (int k = 1; k <= 10; ++k)
  {
    if (k <= 6)
    {
      EXPECT_EQ(f.valid[k - 1], 1) << k;
      EXPECT_NEAR(f.xy[k - 1].x(), 1.0 * k, 1e-12) << k;
      EXPECT_NEAR(f.xy[k - 1].y(), 0.0, 1e-12) << k;
      EXPECT_NEAR(f.yaw[k - 1], 0.0, 1e-12) << k;
    }
    else
    {
      EXPECT_EQ(f.valid[k - 1], 0) << k;
      EXPECT_EQ(f.xy[k - 1], Eigen::Vector2d::Zero()) << k;
    }
  }
  EXPECT_EQ(f.numValid(), 6);
  EXPECT_EQ(f.command, DrivingCommand::kStraight);
  // From frame 20 (t = 2 s) only steps 1 and 2 remain.
  EXPECT_EQ(computeEgoFuture(poses, 20).numValid(), 2);
  EXPECT_EQ(computeEgoFuture(poses, 30).numValid(), 0);
  EXPECT_NEAR(egoSpeed(poses, 10), 2.0, 1e-9);
}

TEST(DataPlanningLabels, NearestFrameInTimeWithJitterAndGaps)
{
  // Heading +x, x = 4 t, y = 0.5 t^2 (drifting left). Frames jittered by +20 ms; the frames at
  // 0.9 s to 1.1 s are missing.
  std::vector<TimedPose> poses;
  for (int i = 0; i <= 60; ++i)
  {
    const double t = 0.1 * i + (i > 0 ? 0.02 : 0.0);
    if (i >= 9 && i <= 11)
      continue;
    poses.push_back({static_cast<std::int64_t>(std::llround(t * 1e6)), pose(4 * t, 0.5 * t * t, 0, 0)});
  }
  const EgoFuture f = computeEgoFuture(poses, 0);
  // Step 1 (0.5 s) -> the frame at 0.52 s: (2.08, 0.1352).
  EXPECT_EQ(f.valid[0], 1);
  EXPECT_NEAR(f.xy[0].x(), 2.08, 1e-9);
  EXPECT_NEAR(f.xy[0].y(), 0.1352, 1e-9);
  // Step 2 (1.0 s): nearest frames at 0.82 s and 1.22 s are 0.18 s and 0.22 s away -> invalid.
  EXPECT_EQ(f.valid[1], 0);
  // Step 10 (5 s) -> frame at 5.02 s: y = 0.5 * 5.02^2 = 12.6002 -> LEFT (>= 2 m).
  EXPECT_EQ(f.valid[9], 1);
  EXPECT_NEAR(f.xy[9].y(), 12.6002, 1e-9);
  EXPECT_EQ(f.command, DrivingCommand::kLeft);
  // Mirrored drift is a right turn.
  for (auto& p : poses)
    p.lidar_to_world.translation().y() *= -1.0;
  EXPECT_EQ(computeEgoFuture(poses, 0).command, DrivingCommand::kRight);
}

TEST(DataPlanningLabels, RotatedCurrentFrameAndHeading)
{
  // Current pose at (10, 10) heading 180 deg; future pose at (8, 11) heading 90 deg.
  // In the current frame: d = (-2, 1) rotated by -180 deg -> (2, -1); heading 90 - 180 = -90 deg.
  std::vector<TimedPose> poses = {{0, pose(10, 10, 0, 180)}, {500000, pose(8, 11, 0, 90)}};
  const EgoFuture f = computeEgoFuture(poses, 0);
  EXPECT_EQ(f.numValid(), 1);
  EXPECT_NEAR(f.xy[0].x(), 2.0, 1e-12);
  EXPECT_NEAR(f.xy[0].y(), -1.0, 1e-12);
  EXPECT_NEAR(f.yaw[0], -M_PI / 2, 1e-12);
  // Last valid waypoint at -1 m lateral: within the 2 m threshold -> STRAIGHT; with 0.5 m, RIGHT.
  EXPECT_EQ(f.command, DrivingCommand::kStraight);
  EXPECT_EQ(commandFromFuture(f.xy, f.valid, 0.5), DrivingCommand::kRight);
}

TEST(DataPlanningLabels, CommandUsesLastValidWaypointAndNamesMatchMessage)
{
  const std::vector<Eigen::Vector2d> xy = {{1, 0}, {2, 3}, {3, -5}};
  EXPECT_EQ(commandFromFuture(xy, {1, 1, 0}), DrivingCommand::kLeft);
  EXPECT_EQ(commandFromFuture(xy, {1, 1, 1}), DrivingCommand::kRight);
  EXPECT_EQ(commandFromFuture(xy, {0, 0, 0}), DrivingCommand::kStraight);
  EXPECT_EQ(static_cast<int>(DrivingCommand::kLeft), 0);
  EXPECT_EQ(static_cast<int>(DrivingCommand::kStraight), 1);
  EXPECT_EQ(static_cast<int>(DrivingCommand::kRight), 2);
  EXPECT_EQ(drivingCommandName(DrivingCommand::kRight), "RIGHT");
  dh_vlm_test::expectError([] { computeEgoFuture({}, 0); }, {"current"});
}

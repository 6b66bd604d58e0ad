// Sample -> model inputs: the ego grounding against a hand-made transform, the scene contents,
// and the schedule's guidance inputs.
#include <gtest/gtest.h>

#include <cmath>

#include "dh_vlm/common/error.h"
#include "dh_vlm/training/scene_inputs.h"

namespace dh_vlm
{
namespace training
{
namespace
{
dataset::Sample sampleWithInfra(int infra_index)
{
  dataset::Sample s;
  s.sequence_id = "0001";
  s.vehicle_frame = "000010";
  s.infrastructure_frame_index = infra_index;
  return s;
}

TEST(SceneInputs, GroundingIsTheVehicleOriginAndHeadingInTheInfrastructureFrame)
{
  // The vehicle sits at (10, 5) in the infrastructure frame, heading +90 deg: a point p_v in
  // vehicle_lidar is R(90) p_v + (10, 5) in infrastructure_lidar, so infrastructure_to_vehicle
  // is the inverse of that.
  Eigen::Isometry3d vehicle_to_infra = Eigen::Isometry3d::Identity();
  vehicle_to_infra.linear() = Eigen::AngleAxisd(M_PI / 2, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  vehicle_to_infra.translation() = Eigen::Vector3d(10, 5, 1);
  dataset::Sample s = sampleWithInfra(3);
  s.infrastructure_to_vehicle = vehicle_to_infra.inverse();
  const model::EgoGrounding g = egoGrounding(s);
  EXPECT_NEAR(g.x, 10.0, 1e-9);
  EXPECT_NEAR(g.y, 5.0, 1e-9);
  EXPECT_NEAR(g.yaw, M_PI / 2, 1e-9);
}

TEST(SceneInputs, EgoSceneTakesVehicleQueriesInfraSceneTakesFusedOnes)
{
  dataset::Sample s = sampleWithInfra(0);
  s.vehicle.agents.resize(2);
  s.fused.agents.resize(5);
  s.fused.lanes.resize(1);
  s.future.command = data::DrivingCommand::kLeft;
  s.ego.speed = 7.5;
  s.ego.yaw_rate = 0.1;
  const model::SceneInput ego = egoScene(s);
  EXPECT_EQ(ego.agents.size(), 2u);
  EXPECT_FALSE(ego.grounding.has_value());
  EXPECT_EQ(ego.command, data::DrivingCommand::kLeft);
  EXPECT_DOUBLE_EQ(ego.ego.speed, 7.5);
  const model::SceneInput infra = infraScene(s);
  EXPECT_EQ(infra.agents.size(), 5u);
  EXPECT_EQ(infra.lanes.size(), 1u);
  ASSERT_TRUE(infra.grounding.has_value());
  EXPECT_DOUBLE_EQ(infra.ego.yaw_rate, 0.1);
}

TEST(SceneInputs, InfraSceneWithoutSweepIsAnError)
{
  try
  {
    infraScene(sampleWithInfra(-1));
    FAIL() << "expected an error";
  }
  catch (const Error& e)
  {
    EXPECT_NE(std::string(e.what()).find("000010"), std::string::npos) << e.what();
  }
}

TEST(SceneInputs, GuidanceInputsAreTheFirstSampleOfEachScheduledSweep)
{
  // Infrastructure indices of consecutive vehicle frames: -1 (no sweep yet), 0, 0, 1, 2, 4,
  // 6, 6, 10, 11. At 5:1 the scheduled sweeps are 0, 5, 10: sweep 0 first used by sample 1,
  // sweep 5 by none (the vehicle went from 4 to 6), sweep 10 by sample 8.
  std::vector<dataset::Sample> samples;
  for (int j : {-1, 0, 0, 1, 2, 4, 6, 6, 10, 11})
    samples.push_back(sampleWithInfra(j));
  const auto in = guidanceInputs(samples, 5);
  ASSERT_EQ(in.size(), 2u);
  EXPECT_EQ(in.at(0), 1u);
  EXPECT_EQ(in.at(10), 8u);
  const auto every = guidanceInputs(samples, 1);
  EXPECT_EQ(every.size(), 7u);  // 0, 1, 2, 4, 6, 10, 11
  EXPECT_EQ(every.at(6), 6u);
  EXPECT_THROW(guidanceInputs(samples, 0), Error);
}

}  // namespace
}  // namespace training
}  // namespace dh_vlm

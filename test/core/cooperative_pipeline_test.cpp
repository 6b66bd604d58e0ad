// The cooperative pipeline's ROS-free parts: guidance acceptance and freshness (GuidanceGate),
// the safety check and its braking fallback (hand-computed cases), the sweep schedule against
// dataset::scheduledGuidance's rule, the live ego state (an unknown first-sweep speed included),
// the latest-input worker, percentiles.
#include "dh_vlm/common/error.h"
#include "dh_vlm/cooperative/ego_state.h"
#include "dh_vlm/cooperative/guidance_gate.h"
#include "dh_vlm/cooperative/latest_worker.h"
#include "dh_vlm/cooperative/pipeline_stats.h"
#include "dh_vlm/cooperative/safety_check.h"
#include "dh_vlm/dataset/sample.h"

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <set>
#include <thread>
#include <vector>

namespace dh_vlm
{
namespace cooperative
{
namespace
{
model::GuidanceExpectation expectation()
{
  model::GuidanceExpectation e;
  e.model_fingerprint = std::string(64, 'a');
  e.layer_indices = {1, 3};
  e.num_latents = 1;
  e.dim = 4;
  return e;
}

model::GuidanceKey key(uint8_t fill = 7)
{
  return model::makeGuidanceKey(std::vector<uint8_t>(32, fill));
}

model::LatentGuidance guidance(double source_stamp, uint32_t sequence, float value = 1.0f,
                               const std::string& fingerprint = std::string(64, 'a'), uint8_t key_fill = 7)
{
  model::GuidanceMeta meta;
  meta.sequence = sequence;
  meta.source_stamp = model::GuidanceStamp::fromSec(source_stamp);
  meta.model_fingerprint = fingerprint;
  meta.layer_indices = {1, 3};
  return model::encodeGuidance(torch::full({1, 4}, value), model::GuidanceEncoding::Float32, meta, key(key_fill));
}

TEST(GuidanceGate, PicksTheFreshestGuidanceAtOrBeforeTheFrame)
{
  GuidanceGateConfig c;
  c.max_age_s = 0.5;
  GuidanceGate gate(key(), expectation(), c);
  ASSERT_TRUE(gate.offer(guidance(100.0, 1, 1.0f)).ok());
  ASSERT_TRUE(gate.offer(guidance(100.5, 2, 2.0f)).ok());
  // Frame at 100.4: guidance 2 describes a later instant and must not be used; 1 is 0.4 s old.
  GuidanceSelection s = gate.select(100.4);
  ASSERT_TRUE(s.choice);
  EXPECT_EQ(s.choice->sequence, 1u);
  EXPECT_NEAR(s.choice->age_s, 0.4, 1e-9);
  EXPECT_FLOAT_EQ(s.choice->z[0][0].item<float>(), 1.0f);
  // Frame at 100.5: guidance 2 at age 0.
  s = gate.select(100.5);
  ASSERT_TRUE(s.choice);
  EXPECT_EQ(s.choice->sequence, 2u);
  EXPECT_NEAR(s.choice->age_s, 0.0, 1e-9);
  // Age 0.5 is still fresh (inclusive), 0.5 + 1 ms is stale.
  EXPECT_TRUE(gate.select(101.0).choice);
  s = gate.select(101.001);
  EXPECT_FALSE(s.choice);
  EXPECT_EQ(s.reason, FallbackReason::Stale);
  // Before any guidance's source stamp: only newer ones.
  s = gate.select(99.6);  // back by less than restart_gap_s: not a bag loop
  EXPECT_FALSE(s.choice);
  EXPECT_EQ(s.reason, FallbackReason::OnlyNewer);
  const GuidanceGateCounters n = gate.counters();
  EXPECT_EQ(n.frames, 5);
  EXPECT_EQ(n.frames_cooperative, 3);
  EXPECT_EQ(n.frames_ego_only.at("stale"), 1);
  EXPECT_EQ(n.frames_ego_only.at("only_newer"), 1);
}

TEST(GuidanceGate, RejectsForgedForeignCorruptedAndReplayedGuidanceAndCountsThem)
{
  GuidanceGate gate(key(), expectation(), GuidanceGateConfig{});
  EXPECT_EQ(gate.select(10.0).reason, FallbackReason::NoGuidance);
  EXPECT_EQ(gate.offer(guidance(10.0, 1, 1.0f, std::string(64, 'b'))).rejection,
            model::GuidanceRejection::FingerprintMismatch);
  model::LatentGuidance corrupted = guidance(10.0, 2);
  corrupted.payload[0] ^= 0x40;
  EXPECT_EQ(gate.offer(corrupted).rejection, model::GuidanceRejection::BadTag);
  // Signed with another key: forged.
  EXPECT_EQ(gate.offer(guidance(10.0, 3, 1.0f, std::string(64, 'a'), 9)).rejection, model::GuidanceRejection::BadTag);
  EXPECT_FALSE(gate.select(10.1).choice);  // nothing accepted
  ASSERT_TRUE(gate.offer(guidance(10.0, 4)).ok());
  EXPECT_EQ(gate.offer(guidance(10.0, 4)).rejection, model::GuidanceRejection::Replayed);
  const GuidanceGateCounters n = gate.counters();
  EXPECT_EQ(n.received, 5);
  EXPECT_EQ(n.accepted, 1);
  long rejected = 0;
  for (const auto& kv : n.rejected)
  {
    rejected += kv.second;
  }
  EXPECT_EQ(rejected, 4);
  EXPECT_EQ(n.rejected.at(model::rejectionName(model::GuidanceRejection::BadTag)), 2);
  EXPECT_EQ(n.rejected.at(model::rejectionName(model::GuidanceRejection::FingerprintMismatch)), 1);
}

TEST(GuidanceGate, AFrameClockJumpingBackResetsHistoryAndReplayState)
{
  GuidanceGate gate(key(), expectation(), GuidanceGateConfig{});
  ASSERT_TRUE(gate.offer(guidance(200.0, 7)).ok());
  EXPECT_TRUE(gate.select(200.2).choice);
  // The same sequence replayed (a bag loop): before the frames' clock jumps back the old source
  // stamp is refused by the replay horizon ...
  EXPECT_EQ(gate.offer(guidance(100.0, 1)).rejection, model::GuidanceRejection::StaleSource);
  // ... the first frame of the new loop resets both, and the loop's guidance is accepted again.
  EXPECT_EQ(gate.select(100.05).reason, FallbackReason::NoGuidance);
  EXPECT_EQ(gate.counters().restarts, 1);
  ASSERT_TRUE(gate.offer(guidance(100.0, 1)).ok());
  EXPECT_TRUE(gate.select(100.1).choice);
}

TEST(SafetyCheck, AcceptsAConstantSpeedStraightPlan)
{
  std::vector<Eigen::Vector2d> w;
  for (int k = 1; k <= 10; ++k)
  {
    w.emplace_back(5.0 * 0.5 * k, 0.0);  // 5 m/s
  }
  EXPECT_TRUE(checkTrajectory(w, 0.5, 5.0, {}, SafetyConfig{}).ok());
}

TEST(SafetyCheck, ReportsEachKinematicLimit)
{
  SafetyConfig c;
  std::vector<Eigen::Vector2d> fast;
  for (int k = 1; k <= 10; ++k)
  {
    fast.emplace_back(30.0 * 0.5 * k, 0.0);
  }
  EXPECT_EQ(checkTrajectory(fast, 0.5, 30.0, {}, c).issue, SafetyIssue::Speed);
  // From 0 to 5 m/s in the first half step: a_0 = 5 / 0.25 = 20 m/s^2.
  std::vector<Eigen::Vector2d> jump;
  for (int k = 1; k <= 10; ++k)
  {
    jump.emplace_back(2.5 * k, 0.0);
  }
  SafetyResult r = checkTrajectory(jump, 0.5, 0.0, {}, c);
  EXPECT_EQ(r.issue, SafetyIssue::Acceleration);
  EXPECT_EQ(r.step, 0);
  // A 90 degree corner between two 2.5 m segments: curvature (pi/2) / 2.5 = 0.63 1/m > 0.25.
  std::vector<Eigen::Vector2d> corner = {{2.5, 0.0}, {2.5, 2.5}};
  r = checkTrajectory(corner, 0.5, 5.0, {}, c);
  EXPECT_EQ(r.issue, SafetyIssue::Curvature);
  EXPECT_EQ(r.step, 0);
  std::vector<Eigen::Vector2d> bad = {{1.0, NAN}};
  EXPECT_EQ(checkTrajectory(bad, 0.5, 0.0, {}, c).issue, SafetyIssue::NonFinite);
}

TEST(SafetyCheck, FindsTheCollisionWithAMovingBoxAtTheRightStep)
{
  // Ego at 5 m/s along +x. A car crossing from y = -20 at 8 m/s reaches y = 0 at t = 2.5 s,
  // when the ego is at x = 12.5 m; the car's centre is at x = 12.5 too.
  std::vector<Eigen::Vector2d> w;
  for (int k = 1; k <= 10; ++k)
  {
    w.emplace_back(2.5 * k, 0.0);
  }
  Obstacle car;
  car.center = {12.5, -20.0};
  car.yaw = M_PI / 2;
  car.length = 4.0;
  car.width = 1.8;
  car.velocity = {0.0, 8.0};
  car.id = 42;
  SafetyConfig c;
  c.margin = 0.0;
  SafetyResult r = checkTrajectory(w, 0.5, 5.0, {car}, c);
  ASSERT_EQ(r.issue, SafetyIssue::Collision);
  // Overlap in y needs |y_car| < 2.0 (half car length) + 0.925 (half ego width): y_car = -20 + 8 t
  // in (-2.925, 2.925) -> t in (2.13, 2.87) s: the step at t = 2.5 s (index 4) is the first.
  EXPECT_EQ(r.step, 4);
  EXPECT_EQ(r.obstacle, 0);
  // The same car standing still 20 m to the side never collides.
  car.velocity.setZero();
  EXPECT_TRUE(checkTrajectory(w, 0.5, 5.0, {car}, c).ok());
}

TEST(SafetyCheck, BrakingFallbackStopsAtTheConfiguredDeceleration)
{
  // 6 m/s at 4 m/s^2: stops after 1.5 s at 6 * 1.5 - 2 * 1.5^2 = 4.5 m.
  const auto b = brakingTrajectory(6.0, 10, 0.5, 4.0);
  ASSERT_EQ(b.size(), 10u);
  EXPECT_NEAR(b[0].x(), 6 * 0.5 - 2 * 0.25, 1e-12);
  EXPECT_NEAR(b[1].x(), 6 * 1.0 - 2 * 1.0, 1e-12);
  EXPECT_NEAR(b[2].x(), 4.5, 1e-12);
  EXPECT_NEAR(b[9].x(), 4.5, 1e-12);
  EXPECT_TRUE(checkTrajectory(b, 0.5, 6.0, {}, SafetyConfig{}).ok());
  EXPECT_NEAR(brakingTrajectory(-1.0, 3, 0.5, 4.0)[2].x(), 0.0, 1e-12);
}

TEST(SweepSchedule, MatchesTheDatasetRuleAndRestartsOnALoop)
{
  // The rule it is named after: the data set's dataset::scheduledGuidance, whose slot for a
  // sample on sweep i is the scheduled sweep feeding it; sweep i is scheduled when that is i.
  constexpr int kRatio = 5;
  dataset::SequenceInfo sequence;
  for (int i = 0; i < 12; ++i)
  {
    sequence.infrastructure_frames.push_back(dataset::InfraFrameRef{std::to_string(i), 10.0 + 0.1 * i});
  }
  SweepSchedule s(kRatio);
  int scheduled_count = 0;
  for (int i = 0; i < 12; ++i)
  {
    dataset::Sample sample;
    sample.infrastructure_frame_index = i;
    sample.vehicle_stamp = sequence.infrastructure_frames[i].stamp;
    const bool rule = dataset::scheduledGuidance(sample, sequence, kRatio).infrastructure_frame_index == i;
    const SweepSchedule::Tick t = s.next(sequence.infrastructure_frames[i].stamp);
    EXPECT_EQ(t.index, i);
    EXPECT_EQ(t.scheduled, rule) << "sweep " << i;
    scheduled_count += t.scheduled;
  }
  EXPECT_GT(scheduled_count, 1);  // the comparison above saw both outcomes
  EXPECT_LT(scheduled_count, 12);
  EXPECT_TRUE(s.next(11.1).repeated);  // same stamp again
  const SweepSchedule::Tick t = s.next(10.0);
  EXPECT_TRUE(t.restarted);
  EXPECT_EQ(t.index, 0);
  EXPECT_TRUE(t.scheduled);
  EXPECT_THROW(SweepSchedule(0), Error);
}

TEST(SweepSchedule, WithAPeriodLostSweepsKeepTheStreamNumbering)
{
  // 10 Hz sweeps 0..14 with 2, 3 and 9 lost before the schedule, stamps jittered by up to
  // 20 ms (consecutive gaps stay within a quarter period of a whole number of periods): the
  // indices are the stream's own, so the scheduled sweeps are 0, 5 and 10 (the data set's rule
  // on the full numbering), while counting arrivals (0, 1, 4, 5, 6, 7, ... as 0, 1, 2, ...)
  // would schedule the 1st, 6th and 11th arrival: sweeps 0, 7 and 13.
  constexpr int kRatio = 5;
  const std::set<int> lost = {2, 3, 9};
  const double jitter[] = {0.0, 0.02, -0.02, 0.01, 0.02, -0.02, 0.0, 0.01, -0.01, 0.02, 0.0, -0.02, 0.02, 0.0, 0.01};
  SweepSchedule with_period(kRatio, 0.1);
  SweepSchedule arrivals(kRatio);
  std::vector<int> scheduled_with_period, scheduled_arrivals;
  int missed = 0;
  for (int i = 0; i < 15; ++i)
  {
    if (lost.count(i))
    {
      continue;
    }
    const double stamp = 100.0 + 0.1 * i + jitter[i];
    const SweepSchedule::Tick t = with_period.next(stamp);
    EXPECT_EQ(t.index, i);
    missed += static_cast<int>(t.missed);
    if (t.scheduled)
    {
      scheduled_with_period.push_back(i);
    }
    if (arrivals.next(stamp).scheduled)
    {
      scheduled_arrivals.push_back(i);
    }
  }
  EXPECT_EQ(scheduled_with_period, (std::vector<int>{0, 5, 10}));
  EXPECT_EQ(scheduled_arrivals, (std::vector<int>{0, 7, 13}));
  EXPECT_EQ(missed, 3);
  // A loop still restarts at 0; a bad period is refused.
  const SweepSchedule::Tick t = with_period.next(100.0);
  EXPECT_TRUE(t.restarted);
  EXPECT_EQ(t.index, 0);
  EXPECT_EQ(t.missed, 0);
  EXPECT_THROW(SweepSchedule(kRatio, -0.1), Error);
  EXPECT_THROW(SweepSchedule(kRatio, std::nan("")), Error);
}

TEST(EgoStateEstimator, BackwardDifferences)
{
  EgoStateEstimator e;
  Eigen::Isometry3d p = Eigen::Isometry3d::Identity();
  model::EgoState s = e.update(1.0, 4.0, p);
  EXPECT_DOUBLE_EQ(s.speed, 4.0);
  EXPECT_DOUBLE_EQ(s.acceleration, 0.0);
  EXPECT_DOUBLE_EQ(s.yaw_rate, 0.0);
  p.linear() = Eigen::AngleAxisd(0.05, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  s = e.update(1.1, 4.2, p);
  EXPECT_NEAR(s.acceleration, 2.0, 1e-9);
  EXPECT_NEAR(s.yaw_rate, 0.5, 1e-9);
  s = e.update(1.2, 4.2, std::nullopt);  // no pose: no yaw rate
  EXPECT_DOUBLE_EQ(s.yaw_rate, 0.0);
}

TEST(EgoStateEstimator, AnUnknownSpeedIsNoBaseForTheAcceleration)
{
  // A stream's first vehicle sweep has no measured speed (sensor_velocity_known false). Reading
  // it as 0 m/s made the next sweep at 8 m/s accelerate at 80 m/s^2; it must give 0 instead.
  EgoStateEstimator e;
  Eigen::Isometry3d p = Eigen::Isometry3d::Identity();
  model::EgoState s = e.update(1.0, std::nullopt, p);
  EXPECT_DOUBLE_EQ(s.speed, 0.0);
  EXPECT_DOUBLE_EQ(s.acceleration, 0.0);
  p.linear() = Eigen::AngleAxisd(0.02, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  s = e.update(1.1, 8.0, p);
  EXPECT_DOUBLE_EQ(s.speed, 8.0);
  EXPECT_DOUBLE_EQ(s.acceleration, 0.0);
  EXPECT_NEAR(s.yaw_rate, 0.2, 1e-9);  // the unknown sweep's heading still counts
  s = e.update(1.2, 8.5, p);
  EXPECT_NEAR(s.acceleration, (8.5 - 8.0) / 0.1, 1e-9);
  // Mid-stream (a perception restart): the known speed before it is not differenced across it.
  s = e.update(1.3, std::nullopt, p);
  EXPECT_DOUBLE_EQ(s.acceleration, 0.0);
  s = e.update(1.4, 3.0, p);
  EXPECT_DOUBLE_EQ(s.acceleration, 0.0);
}

TEST(CommandHistory, LatestAtOrBeforeWithinMaxAge)
{
  CommandHistory h(1.0);
  h.add(1.0, data::DrivingCommand::kLeft);
  h.add(2.0, data::DrivingCommand::kRight);
  EXPECT_EQ(*h.at(1.5), data::DrivingCommand::kLeft);
  EXPECT_EQ(*h.at(2.0), data::DrivingCommand::kRight);
  EXPECT_FALSE(h.at(0.5));
  EXPECT_FALSE(h.at(3.5));
}

TEST(LatestWorker, KeepsOnlyTheNewestPendingInput)
{
  std::atomic<bool> started{false};
  std::atomic<bool> release{false};
  std::vector<int> seen;
  std::mutex m;
  LatestWorker<int> w(
      [&](int& v)
      {
        started = true;
        while (!release)
        {
          std::this_thread::sleep_for(std::chrono::milliseconds(1));
        }
        std::lock_guard<std::mutex> lock(m);
        seen.push_back(v);
      },
      [](const std::exception&) {});
  w.submit(1);
  while (!started)
  {
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  // 1 is running (the worker waits for release): 2 queues, 3 replaces it.
  EXPECT_FALSE(w.submit(2));
  EXPECT_TRUE(w.submit(3));
  release = true;
  while (!w.idle())
  {
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  w.stop();
  std::lock_guard<std::mutex> lock(m);
  EXPECT_EQ(seen, (std::vector<int>{1, 3}));
  EXPECT_EQ(w.dropped(), 1);
}

TEST(StreamStats, PercentilesAndRate)
{
  EXPECT_DOUBLE_EQ(percentile({3, 1, 2, 4}, 50), 2.5);
  EXPECT_DOUBLE_EQ(percentile({3, 1, 2, 4}, 100), 4.0);
  EXPECT_DOUBLE_EQ(percentile({}, 50), 0.0);
  StreamStats s;
  for (int i = 0; i < 11; ++i)
  {
    s.add(0.1 * i, 0.01 * i);
  }
  const StreamSummary r = s.summary();
  EXPECT_NEAR(r.rate_hz, 10.0, 1e-9);
  EXPECT_NEAR(r.latency_p50_s, 0.05, 1e-12);
  EXPECT_NEAR(r.latency_max_s, 0.1, 1e-12);
}

}  // namespace
}  // namespace cooperative
}  // namespace dh_vlm

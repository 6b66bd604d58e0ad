// The planning evaluator against hand-computed cases: constant-velocity L2 at each horizon,
// a planned collision counted at its horizon (and not at a half-second step between horizons),
// a frame whose ground-truth future collides excluded, bits per second from known message
// sizes, the 5:1 schedule (messages, which sweep each sample used, a sample whose own sweep is
// newer than its scheduled one, the age limit), advice re-timing, and that the ego plans on
// the decoded latent (float16 / int8 losses are real) with small random models.
#include <gtest/gtest.h>

#include <cmath>

#include "dh_vlm/common/error.h"
#include "dh_vlm/evaluation/planning_evaluator.h"
#include "dh_vlm/evaluation/report.h"
#include "dh_vlm/training/scene_inputs.h"
#include "model_scene_fixtures.h"

namespace dh_vlm
{
namespace evaluation
{
namespace
{
using dataset::kFutureSteps;

// A sample of sequence "s1" at `stamp` with the given truth waypoints, all steps' agents valid (empty).
dataset::Sample sampleWith(const std::string& family, const std::vector<Eigen::Vector2d>& truth,
                           const Eigen::Vector2d& velocity, double stamp = 0.0, int infra_index = -1)
{
  dataset::Sample s;
  s.sequence_id = "s1";
  s.scenario = family;
  s.vehicle_frame = std::to_string(static_cast<int>(std::lround(stamp * 10)));
  s.vehicle_stamp = stamp;
  s.infrastructure_frame_index = infra_index;
  s.ego.velocity = velocity;
  s.ego.speed = velocity.norm();
  for (const auto& p : truth)
  {
    s.future.xy.push_back(p);
    s.future.yaw.push_back(0.0);
    s.future.valid.push_back(1);
  }
  for (auto& f : s.future_agents)
    f.valid = 1;
  return s;
}

std::vector<Eigen::Vector2d> line(double vx, double vy)
{
  std::vector<Eigen::Vector2d> out;
  for (int k = 0; k < kFutureSteps; ++k)
    out.emplace_back(vx * 0.5 * (k + 1), vy * 0.5 * (k + 1));
  return out;
}

dataset::GtAgent car(double x, double y)
{
  dataset::GtAgent a;
  a.track_id = "c";
  a.type = data::ObjectClass::kCar;
  a.box.center = {x, y, -1.0};
  a.box.l = 4.5;
  a.box.w = 1.8;
  a.box.h = 1.5;
  return a;
}

dataset::SequenceInfo sequenceInfo(int sweeps)
{
  dataset::SequenceInfo q;
  q.sequence_id = "s1";
  for (int i = 0; i < sweeps; ++i)
    q.infrastructure_frames.push_back({std::to_string(i), 0.1 * i});
  return q;
}

EvaluatorOptions cvOnly()
{
  EvaluatorOptions o;
  o.modes = {Mode::kConstantVelocity};
  return o;
}

TEST(PlanningEvaluator, ConstantVelocityL2AtEachHorizon)
{
  // Sample a: v = (3, 1) m/s against a truth of (3, 0) m/s: the error at t is 1 m/s * t, i.e.
  // 1, 2, 3, 4, 5 m at 1..5 s. Sample b: v = (2, 0) along a truth of (2, 0): no error, but its
  // truth is invalid from 3.5 s on (steps 7..10), so 4 s and 5 s average sample a alone.
  dataset::Sample a = sampleWith("fam_a", line(3, 0), {3, 1}, 0.0);
  dataset::Sample b = sampleWith("fam_b", line(2, 0), {2, 0}, 0.1);
  for (int k = 6; k < kFutureSteps; ++k)
    b.future.valid[k] = 0;
  PlanningEvaluator ev(cvOnly(), nullptr, nullptr);
  ev.addSequence({a, b}, sequenceInfo(0));
  const EvaluationReport r = ev.report();
  ASSERT_EQ(r.modes.size(), 1u);
  const dataset::MetricsRow m = r.modes[0].metrics.overall();
  const double want[5] = {0.5, 1.0, 1.5, 4.0, 5.0};
  for (int h = 0; h < 5; ++h)
    EXPECT_NEAR(m.l2[h], want[h], 1e-12) << h;
  EXPECT_NEAR(m.l2_avg, 2.4, 1e-12);
  EXPECT_EQ(r.samples, 2u);
  EXPECT_EQ(r.modes[0].frames, 2u);
  const auto fam = r.modes[0].metrics.perFamily();
  EXPECT_NEAR(fam.at("fam_a").l2_avg, 3.0, 1e-12);
  EXPECT_NEAR(fam.at("fam_b").l2_avg, 0.0, 1e-12);
  // constantVelocityPlan itself: v (k + 1) 0.5 s.
  const auto plan = constantVelocityPlan(a);
  EXPECT_NEAR(plan[9].x(), 15.0, 1e-12);
  EXPECT_NEAR(plan[9].y(), 5.0, 1e-12);
}

TEST(PlanningEvaluator, CollisionCountedAtItsHorizonAndGtCollidingFrameExcluded)
{
  // The plan (constant velocity 4 m/s along x) is at x = 2 (k + 1) at step k. A car on it at
  // step index 5 (3.0 s) is a collision at the 3 s horizon; one at step index 4 (2.5 s) lies
  // between horizons and counts nowhere. The truth stands still, far from both.
  std::vector<Eigen::Vector2d> still(kFutureSteps, Eigen::Vector2d(0.0, 0.0));
  dataset::Sample s = sampleWith("f", still, {4, 0}, 0.0);
  s.future_agents[5].agents = {car(12.0, 0.0)};
  s.future_agents[4].agents = {car(10.0, 0.0)};
  // A second frame where the truth itself passes through the car at 3 s: excluded, but counted
  // in the denominator.
  dataset::Sample g = sampleWith("f", line(4, 0), {4, 0}, 0.1);
  g.future_agents[5].agents = {car(12.0, 0.0)};
  PlanningEvaluator ev(cvOnly(), nullptr, nullptr);
  ev.addSequence({s, g}, sequenceInfo(0));
  const dataset::MetricsRow m = ev.report().modes[0].metrics.overall();
  for (int p = 0; p < dataset::kNumProtocols; ++p)
  {
    for (int h = 0; h < 5; ++h)
    {
      EXPECT_EQ(m.collision_counted[h], 2u);
      EXPECT_NEAR(m.collision[p][h], h == 2 ? 0.5 : 0.0, 1e-12) << "protocol " << p << " horizon " << h;
      EXPECT_EQ(m.excluded[p][h], h == 2 ? 1u : 0u) << "protocol " << p << " horizon " << h;
    }
    EXPECT_NEAR(m.collision_avg[p], 0.1, 1e-12);
  }
}

TEST(PlanningEvaluator, FrameLogRecordsEachFramesScoresAndWhatThePlanHit)
{
  // The collision case above, with the frame log kept: frame s hits the car at 3 s, frame g's
  // hit is excluded (the truth collides too), and each row carries the L2 at each horizon.
  std::vector<Eigen::Vector2d> still(kFutureSteps, Eigen::Vector2d(0.0, 0.0));
  dataset::Sample s = sampleWith("f", still, {4, 0}, 0.0);
  s.future_agents[5].agents = {car(12.0, 0.0)};
  dataset::GtAgent hidden = car(40.0, 0.0);
  hidden.track_id = "c";
  hidden.seen_by = dataset::kSeenByInfrastructure;
  s.agents = {hidden};  // the car is labelled now by the roadside only
  dataset::Sample g = sampleWith("f", line(4, 0), {4, 0}, 0.1);
  g.future_agents[5].agents = {car(12.0, 0.0)};
  g.future.valid[9] = 0;  // 5 s not counted
  EvaluatorOptions o = cvOnly();
  o.keep_frames = true;
  PlanningEvaluator ev(o, nullptr, nullptr);
  ev.addSequence({s, g}, sequenceInfo(0));
  const EvaluationReport r = ev.report();
  const auto& log = r.modes[0].frame_log;
  ASSERT_EQ(log.size(), 2u);
  EXPECT_EQ(log[0].vehicle_frame, "0");
  EXPECT_EQ(log[0].roadside_only, 1u);
  EXPECT_EQ(log[1].roadside_only, 0u);
  for (int p = 0; p < dataset::kNumProtocols; ++p)
  {
    for (int h = 0; h < 5; ++h)
    {
      EXPECT_EQ(log[0].score.collides(p, h), h == 2) << p << " " << h;
      EXPECT_FALSE(log[1].score.collides(p, h)) << p << " " << h;
    }
    EXPECT_TRUE(log[1].score.truth_collides[p][2]);
    EXPECT_EQ(log[0].hit_track[p], "c");
    EXPECT_EQ(log[0].hit_type[p], data::ObjectClass::kCar);
    EXPECT_EQ(log[0].hit_seen_by[p], dataset::kSeenByInfrastructure);
    EXPECT_EQ(log[1].hit_track[p], "");
  }
  // Frame s: the plan is 2 (k + 1) m along x against a standing truth, 4 m per second of horizon.
  for (int h = 0; h < 5; ++h)
    EXPECT_NEAR(log[0].score.l2[h], 4.0 * (h + 1), 1e-12);
  EXPECT_FALSE(log[1].score.counted[4]);
  const std::string csv = frameLogCsv(r.modes);
  EXPECT_EQ(csv.substr(0, csv.find('\n')),
            "mode,sequence,frame,family,guided,roadside_only,l2_1s,l2_2s,l2_3s,l2_4s,l2_5s,univ2x_1s,univ2x_2s,"
            "univ2x_3s,univ2x_4s,univ2x_5s,univ2x_track,univ2x_class,univ2x_seen_by,oriented_1s,oriented_2s,"
            "oriented_3s,oriented_4s,oriented_5s,oriented_track,oriented_class,oriented_seen_by");
  EXPECT_NE(csv.find("\nconstant-velocity,s1,0,f,0,1,4,8,12,16,20,0,0,1,0,0,c,"), std::string::npos) << csv;
  EXPECT_NE(csv.find("\nconstant-velocity,s1,1,f,0,0,0,0,0,0,,0,0,x,0,,,,0,"), std::string::npos) << csv;
  // The metrics are those of the frames: the same rates as the case above.
  EXPECT_NEAR(r.modes[0].metrics.overall().collision[0][2], 0.5, 1e-12);
}

TEST(PlanningEvaluator, BitsPerSecondFromMessageSizes)
{
  // 3 messages of 100, 120, 140 bytes over 14 vehicle frames at 10 Hz (1.4 s): 360 bytes / 1.4 s.
  const BandwidthSummary b = summarizeBandwidth({100, 120, 140}, 14, 10.0, 5);
  EXPECT_EQ(b.messages, 3u);
  EXPECT_EQ(b.bytes, 360u);
  EXPECT_NEAR(b.seconds, 1.4, 1e-12);
  EXPECT_NEAR(b.bytes_per_second, 360.0 / 1.4, 1e-9);
  EXPECT_NEAR(b.bits_per_second, 8 * 360.0 / 1.4, 1e-9);
  EXPECT_NEAR(b.mean_message_bytes, 120.0, 1e-12);
  // Nominal: 120 bytes at 10 Hz / 5 = 2 Hz -> 1920 bits/s.
  EXPECT_NEAR(b.nominal_bits_per_second, 1920.0, 1e-9);
  EXPECT_THROW(summarizeBandwidth({1}, 1, 0.0, 5), Error);
  const BandwidthSummary none = summarizeBandwidth({}, 10, 10.0, 5);
  EXPECT_EQ(none.bits_per_second, 0.0);
}

TEST(PlanningEvaluator, LatencyMedianAndP90)
{
  const LatencyStats s = latencyStats({5, 1, 4, 2, 3, 10, 9, 8, 7, 6});
  EXPECT_EQ(s.count, 10u);
  EXPECT_DOUBLE_EQ(s.median_ms, 5.5);
  EXPECT_DOUBLE_EQ(s.p90_ms, 9.0);  // the 9th smallest of 10
  EXPECT_DOUBLE_EQ(s.mean_ms, 5.5);
  EXPECT_DOUBLE_EQ(latencyStats({3, 1, 2}).median_ms, 2.0);
  EXPECT_EQ(latencyStats({}).count, 0u);
}

TEST(PlanningEvaluator, ReportRowsInThePaperLayout)
{
  // The hand case above: one constant-velocity row with L2 0.5, 1, 1.5, 4, 5 (avg 2.4); with sample
  // b's truth cut from 3.5 s and sample a's from 4.5 s, 5 s has no sample: n/a, and the average
  // is over the four counted horizons, marked.
  dataset::Sample a = sampleWith("fam_a", line(3, 0), {3, 1}, 0.0);
  dataset::Sample b = sampleWith("fam_b", line(2, 0), {2, 0}, 0.1);
  for (int k = 6; k < kFutureSteps; ++k)
    b.future.valid[k] = 0;
  PlanningEvaluator full(cvOnly(), nullptr, nullptr);
  full.addSequence({a, b}, sequenceInfo(0));
  RunInfo info;
  info.source = "hand";
  const std::string md = markdownReport(full.report(), info);
  EXPECT_NE(md.find("| constant-velocity | 0.50 | 1.00 | 1.50 | 4.00 | 5.00 | 2.40 | 0.00 | 0.00 | 0.00 | 0.00 | "
                    "0.00 | 0.00 | 0 |"),
            std::string::npos)
      << md;
  for (int k = 8; k < kFutureSteps; ++k)
    a.future.valid[k] = 0;
  PlanningEvaluator cut(cvOnly(), nullptr, nullptr);
  cut.addSequence({a, b}, sequenceInfo(0));
  const EvaluationReport r = cut.report();
  const std::string md2 = markdownReport(r, info);
  EXPECT_NE(md2.find("| constant-velocity | 0.50 | 1.00 | 1.50 | 4.00 | n/a | 1.75* |"), std::string::npos) << md2;
  const nlohmann::json j = jsonReport(r, info);
  const auto& l2 = j["modes"][0]["overall"]["l2_m"];
  EXPECT_TRUE(l2["5s"].is_null());
  EXPECT_NEAR(l2["avg"].get<double>(), 1.75, 1e-12);
  EXPECT_EQ(j["modes"][0]["mode"], "constant-velocity");
}

// Infrastructure indices of consecutive vehicle frames: -1, 0, 0, 1, 2, 4, 6, 6, 10, 11 (sweep j
// at 0.1 j s; vehicle stamps below, each after its own sweep). At 5:1 sweeps 0, 5, 10 are
// scheduled; sweep 0 is fed by sample 1, sweep 5 by none, sweep 10 by sample 8; sample 9 (own
// sweep 11) uses sweep 10.
std::vector<dataset::Sample> scheduleSamples()
{
  const int idx[10] = {-1, 0, 0, 1, 2, 4, 6, 6, 10, 11};
  const double stamp[10] = {0.0, 0.02, 0.07, 0.12, 0.22, 0.42, 0.62, 0.67, 1.02, 1.12};
  std::vector<dataset::Sample> out;
  for (int i = 0; i < 10; ++i)
    out.push_back(sampleWith("f", line(2, 0), {2, 0}, stamp[i], idx[i]));
  return out;
}

TEST(PlanningEvaluator, ScheduleAtFiveToOne)
{
  const auto samples = scheduleSamples();
  const SequenceSchedule s = scheduleSequence(samples, sequenceInfo(12), 5, 0.5);
  ASSERT_EQ(s.inputs.size(), 2u);
  EXPECT_EQ(s.inputs.at(0), 1u);
  EXPECT_EQ(s.inputs.at(10), 8u);
  const int slot[10] = {-1, 0, 0, 0, 0, 0, 5, 5, 10, 10};
  const GuidanceUse use[10] = {GuidanceUse::kNoSweep,     GuidanceUse::kGuidance,    GuidanceUse::kGuidance,
                               GuidanceUse::kGuidance,    GuidanceUse::kGuidance,    GuidanceUse::kGuidance,
                               GuidanceUse::kSweepUnused, GuidanceUse::kSweepUnused, GuidanceUse::kGuidance,
                               GuidanceUse::kGuidance};
  for (int i = 0; i < 10; ++i)
  {
    EXPECT_EQ(s.slots[i].infrastructure_frame_index, slot[i]) << i;
    EXPECT_EQ(s.use[i], use[i]) << i;
  }
  // Sample 9: own sweep 11, guidance of sweep 10 (stamp 1.0) at age 1.12 - 1.0.
  EXPECT_NEAR(s.slots[9].age_s, 0.12, 1e-12);
  EXPECT_NEAR(s.slots[5].age_s, 0.42, 1e-12);
  // The age limit: at 0.4 s sample 5 (0.42 s after sweep 0) falls back, sample 4 (0.22 s) not.
  const SequenceSchedule tight = scheduleSequence(samples, sequenceInfo(12), 5, 0.4);
  EXPECT_EQ(tight.use[5], GuidanceUse::kTooOld);
  EXPECT_EQ(tight.use[4], GuidanceUse::kGuidance);
  EXPECT_EQ(tight.use[9], GuidanceUse::kGuidance);
  EXPECT_THROW(scheduleSequence(samples, sequenceInfo(12), 0, 0.5), Error);
  EXPECT_THROW(scheduleSequence(samples, sequenceInfo(12), 5, -1.0), Error);
}

TEST(PlanningEvaluator, RetimedAdviceMovesIntoTheTargetFrameAndAlongTheTrajectory)
{
  // Advice: 2 m/s straight along the source's x. The target is 0.3 m further along and 0.15 s
  // later: at its times 0.15 + 0.5 (k + 1) the advised trajectory is at 0.3 + (k + 1) in the
  // source frame, (k + 1) in the target's; beyond the last point (5 s) the last segment continues.
  std::vector<Eigen::Vector2d> advice = line(2, 0);
  Eigen::Isometry3d src = Eigen::Isometry3d::Identity();
  Eigen::Isometry3d dst = Eigen::Isometry3d::Identity();
  dst.translation() = Eigen::Vector3d(0.3, 0.0, 0.0);
  const auto out = retimeAdvice(advice, 0.5, src, dst, 0.15);
  ASSERT_EQ(out.size(), 10u);
  for (int k = 0; k < 10; ++k)
  {
    EXPECT_NEAR(out[k].x(), k + 1.0, 1e-12) << k;
    EXPECT_NEAR(out[k].y(), 0.0, 1e-12) << k;
  }
  // A target turned by +90 deg at the source origin, no shift: p_target = R(-90) p_source.
  dst = Eigen::Isometry3d::Identity();
  dst.linear() = Eigen::AngleAxisd(M_PI / 2, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  const auto turned = retimeAdvice(advice, 0.5, src, dst, 0.0);
  EXPECT_NEAR(turned[3].x(), 0.0, 1e-12);
  EXPECT_NEAR(turned[3].y(), -4.0, 1e-12);
  // Interpolation between two points of a bent trajectory: (0, 0) -> (1, 0) -> (1, 1) at 0.5 s
  // steps; at 0.75 s (shift 0.25 s, k = 0) halfway between (1, 0) and (1, 1).
  std::vector<Eigen::Vector2d> bent = {{1, 0}, {1, 1}};
  const auto b = retimeAdvice(bent, 0.5, src, src, 0.25, 1);
  EXPECT_NEAR(b[0].x(), 1.0, 1e-12);
  EXPECT_NEAR(b[0].y(), 0.5, 1e-12);
  EXPECT_THROW(retimeAdvice({{1, 0}}, 0.5, src, src, 0.0), Error);
  EXPECT_THROW(retimeAdvice(advice, 0.5, src, src, -0.1), Error);
}

TEST(PlanningEvaluator, ModesAndEncodingsParse)
{
  EXPECT_EQ(parseModes("all").size(), 4u);
  const auto two = parseModes("ego-only,cooperative");
  ASSERT_EQ(two.size(), 2u);
  EXPECT_EQ(two[0], Mode::kCooperative);  // table order
  EXPECT_THROW(parseModes("ego-only,bogus"), Error);
  EXPECT_THROW(parseModes("ego-only,ego-only"), Error);
  EXPECT_THROW(parseModes(""), Error);
  EXPECT_EQ(parseEncodingFlag("f16"), model::GuidanceEncoding::Float16);
  EXPECT_EQ(parseEncodingFlag("float32"), model::GuidanceEncoding::Float32);
  EXPECT_EQ(parseEncodingFlag("int8"), model::GuidanceEncoding::Int8);
  EXPECT_THROW(parseEncodingFlag("f8"), Error);
}

// ---------------------------------------------------------------- with small random models
struct SmallModels
{
  std::unique_ptr<model::InfraModel> infra = model::newInfraModel(model::test::smallInfraConfig(), "", 11);
  std::unique_ptr<model::EgoModel> ego = model::newEgoModel(model::test::smallEgoConfig(64), "", 12);
  SmallModels()
  {
    infra->buildPlan(nn::ComputeOptions());
    ego->buildPlan(nn::ComputeOptions());
    ego->setGuidanceSource(infra->fingerprint(), infra->config().hla.layers);
    model::test::randomiseCooperativeResidual(*ego, 13);
  }
};

std::vector<dataset::Sample> modelSamples()
{
  std::vector<dataset::Sample> out = scheduleSamples();
  for (std::size_t i = 0; i < out.size(); ++i)
  {
    out[i].vehicle.agents = model::test::scene(3, 1, perception::kAgentFeatureDim, false, 100 + i).agents;
    out[i].vehicle.lanes = model::test::scene(3, 1, perception::kAgentFeatureDim, false, 100 + i).lanes;
    const model::SceneInput f = model::test::scene(4, 2, fusion::kFusedFeatureDim, true, 200 + i);
    out[i].fused.agents = f.agents;
    out[i].fused.lanes = f.lanes;
  }
  return out;
}

EvaluationReport runCoop(const SmallModels& m, model::GuidanceEncoding enc,
                         std::vector<Mode> modes = {Mode::kCooperative})
{
  EvaluatorOptions o;
  o.modes = std::move(modes);
  o.encoding = enc;
  o.max_guidance_age_s = 0.4;
  PlanningEvaluator ev(o, m.infra.get(), m.ego.get());
  ev.addSequence(modelSamples(), sequenceInfo(12));
  return ev.report();
}

TEST(PlanningEvaluatorModels, CooperativeCountsMessagesFallbacksAndPlansOnTheDecodedLatent)
{
  SmallModels m;
  const EvaluationReport f32 = runCoop(m, model::GuidanceEncoding::Float32);
  // Two scheduled sweeps are fed (0 and 10): two messages. Samples 1-4 and 8-9 plan on guidance;
  // 0 has no sweep, 6 and 7 fall on the unfed sweep 5, 5 is 0.42 s old (limit 0.4 s).
  EXPECT_EQ(f32.guidance_messages, 2u);
  const ModeResult& r = f32.modes[0];
  EXPECT_EQ(r.frames, 10u);
  EXPECT_EQ(r.guided_frames, 6u);
  EXPECT_EQ(r.fallbacks.at("no_sweep"), 1u);
  EXPECT_EQ(r.fallbacks.at("sweep_unused"), 2u);
  EXPECT_EQ(r.fallbacks.at("too_old"), 1u);
  EXPECT_TRUE(f32.rejections.empty());
  EXPECT_EQ(r.bandwidth.messages, 2u);
  EXPECT_EQ(f32.latency.at("infra_step").count, 2u);
  EXPECT_EQ(f32.latency.at("ego_cooperative_frame").count, 6u);

  // Reference: the same pipeline by hand with the encoding's round trip, runCooperative /
  // runEgoOnly per sample.
  auto reference = [&](model::GuidanceEncoding enc, bool raw)
  {
    torch::NoGradGuard ng;
    const auto samples = modelSamples();
    const auto info = sequenceInfo(12);
    nn::RunState is = m.infra->plan().newState(), es = m.ego->plan().newState();
    model::TemporalWindow w = m.infra->newWindow();
    std::map<int, torch::Tensor> z;
    std::size_t bytes = 0;
    for (const auto& [j, feed] : training::guidanceInputs(samples, 5))
    {
      const model::InfraStep st = m.infra->step(training::infraScene(samples[feed]), j, is, w);
      model::GuidanceMeta meta;
      meta.model_fingerprint = m.infra->fingerprint();
      meta.layer_indices = m.infra->config().hla.layers;
      meta.stamp = meta.source_stamp = model::GuidanceStamp::fromSec(info.infrastructure_frames[j].stamp);
      const model::LatentGuidance msg =
          model::encodeGuidance(st.z_inf, enc, meta, model::makeGuidanceKey(std::vector<uint8_t>(16, 7)));
      bytes += model::guidanceSerializedBytes(msg);
      z[j] = raw ? st.z_inf : m.ego->decode(msg).z;
    }
    dataset::PlanningMetrics pm;
    for (std::size_t i = 0; i < samples.size(); ++i)
    {
      const auto slot = dataset::scheduledGuidance(samples[i], info, 5);
      const bool use = z.count(slot.infrastructure_frame_index) && slot.age_s <= 0.4;
      const model::EgoOutput out =
          use ? m.ego->runCooperative(training::egoScene(samples[i]), z.at(slot.infrastructure_frame_index), es)
              : m.ego->runEgoOnly(training::egoScene(samples[i]), es);
      std::vector<Eigen::Vector2d> wp;
      for (int k = 0; k < 10; ++k)
        wp.emplace_back(out.plan.waypoints[0][k][0].item<double>(), out.plan.waypoints[0][k][1].item<double>());
      pm.add(samples[i], wp);
    }
    return std::make_pair(pm.overall(), bytes);
  };
  const auto ref32 = reference(model::GuidanceEncoding::Float32, false);
  EXPECT_DOUBLE_EQ(r.metrics.overall().l2_avg, ref32.first.l2_avg);
  EXPECT_EQ(r.bandwidth.bytes, ref32.second);
  // 2 messages over 10 frames (1 s at 10 Hz).
  EXPECT_NEAR(r.bandwidth.bits_per_second, 8.0 * static_cast<double>(ref32.second), 1e-9);

  for (auto enc : {model::GuidanceEncoding::Float16, model::GuidanceEncoding::Int8})
  {
    const EvaluationReport got = runCoop(m, enc);
    const auto ref = reference(enc, false);
    const auto raw = reference(enc, true);
    const double l2 = got.modes[0].metrics.overall().l2_avg;
    EXPECT_DOUBLE_EQ(l2, ref.first.l2_avg) << model::encodingName(enc);
    // The decoded latent differs from z_inf, and so does the plan.
    EXPECT_NE(l2, raw.first.l2_avg) << model::encodingName(enc);
    EXPECT_LT(got.modes[0].bandwidth.bytes, ref32.second) << model::encodingName(enc);
  }
}

TEST(PlanningEvaluatorModels, UnparsableAdviceFallsBackToConstantVelocity)
{
  SmallModels m;
  const EvaluationReport r =
      runCoop(m, model::GuidanceEncoding::Float32, {Mode::kEgoOnly, Mode::kInfraAdvice, Mode::kConstantVelocity});
  ASSERT_EQ(r.modes.size(), 3u);
  // A random model's 8 tokens are no advice: every sweep fails to parse, every frame plans with
  // constant velocity (the documented fallback) and scores as that mode does.
  EXPECT_EQ(r.advice_generated, 2u);
  EXPECT_EQ(r.advice_parse_failures, 2u);
  const ModeResult& adv = r.modes[1];
  EXPECT_EQ(adv.mode, Mode::kInfraAdvice);
  EXPECT_EQ(adv.guided_frames, 0u);
  EXPECT_EQ(adv.fallbacks.at("parse_failed"), 6u);
  EXPECT_DOUBLE_EQ(adv.metrics.overall().l2_avg, r.modes[2].metrics.overall().l2_avg);
  EXPECT_EQ(r.modes[0].frames, 10u);
  EXPECT_EQ(r.guidance_messages, 0u);  // no cooperative mode: nothing encoded
  // Ego-only alone runs no infrastructure model at all.
  const EvaluationReport e = runCoop(m, model::GuidanceEncoding::Float32, {Mode::kEgoOnly});
  EXPECT_EQ(e.modes[0].frames, 10u);
  EXPECT_EQ(e.latency.count("infra_step"), 0u);
  EXPECT_DOUBLE_EQ(e.modes[0].metrics.overall().l2_avg, r.modes[0].metrics.overall().l2_avg);
}

TEST(PlanningEvaluatorModels, RefusesAMismatchedPairAndMissingModels)
{
  SmallModels m;
  m.ego->setGuidanceSource("someone-else", {});
  EvaluatorOptions o;
  o.modes = {Mode::kCooperative};
  try
  {
    PlanningEvaluator ev(o, m.infra.get(), m.ego.get());
    FAIL() << "expected an error";
  }
  catch (const Error& e)
  {
    EXPECT_NE(std::string(e.what()).find("someone-else"), std::string::npos) << e.what();
  }
  EXPECT_THROW(PlanningEvaluator(o, nullptr, m.ego.get()), Error);
  o.modes = {Mode::kEgoOnly};
  EXPECT_THROW(PlanningEvaluator(o, m.infra.get(), nullptr), Error);
}

TEST(PlanningEvaluatorModels, ActivationMassOnRoadsideOnlyCells)
{
  // A 16 x 16 grid at 1 m from -8: an agent of 1.6 x 0.8 m centred in cell (10, 4) covers that
  // cell only. Probabilities 0.9 there, 0.1 elsewhere.
  dataset::BevGridConfig g;
  g.x_min = g.y_min = -8.0;
  g.resolution = 1.0;
  g.width = g.height = 16;
  dataset::GtAgent a = car(2.5, -3.5);
  a.box.l = 0.8;
  a.box.w = 0.6;
  a.seen_by = dataset::kSeenByInfrastructure;
  torch::Tensor p = torch::full({16, 16}, 0.1f);
  p[4][10] = 0.9f;
  const ActivationMass mass = activationMass(p, {a}, g);
  EXPECT_EQ(mass.cells, 1u);
  EXPECT_NEAR(mass.mean_on, 0.9, 1e-6);
  EXPECT_NEAR(mass.mean_off, 0.1, 1e-6);
  EXPECT_NEAR(mass.share, 0.9 / (0.9 + 255 * 0.1), 1e-6);
  dataset::Sample s;
  dataset::GtAgent both = car(0, 0);
  both.seen_by = dataset::kSeenByInfrastructure | dataset::kSeenByVehicle;
  dataset::GtAgent outside = a;
  outside.box.center.x() = 20.0;
  s.agents = {a, both, outside};
  EXPECT_EQ(roadsideOnlyAgents(s, g).size(), 1u);
}

}  // namespace
}  // namespace evaluation
}  // namespace dh_vlm

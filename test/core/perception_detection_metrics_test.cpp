// Detection metrics against hand-computed values: AP of small ranked lists, greedy matching
// by score, precision / recall per class, range limits, id-switch counting, velocity error and
// the subset recall.
#include "dh_vlm/perception/detection_metrics.h"

#include <gtest/gtest.h>

#include <cmath>

namespace dh_vlm
{
namespace perception
{
namespace
{
EvalBox box(double x, double y, data::ObjectClass cls = data::ObjectClass::kCar, double score = 1.0,
            const std::string& id = "")
{
  EvalBox b;
  b.box.center = Eigen::Vector3d(x, y, 0.0);
  b.box.l = 4.0;
  b.box.w = 2.0;
  b.box.h = 1.5;
  b.cls = cls;
  b.score = score;
  b.track_id = id;
  return b;
}

TEST(AveragePrecision, HandComputedRankedList)
{
  // Ranked TP, FP, TP, FP, TP against 3 labels: precision 1, 1/2, 2/3, 1/2, 3/5 at recall
  // 1/3, 1/3, 2/3, 2/3, 1. Envelope at the recall steps: 1, 2/3, 3/5.
  // AP = 1/3 * 1 + 1/3 * 2/3 + 1/3 * 3/5 = 0.755556.
  const std::vector<std::pair<double, bool>> ranked = {
      {0.5, true}, {0.9, true}, {0.8, false}, {0.6, false}, {0.7, true}};  // given out of order
  EXPECT_NEAR(averagePrecision(ranked, 3), (1.0 + 2.0 / 3.0 + 0.6) / 3.0, 1e-12);
}

TEST(AveragePrecision, EnvelopeLiftsEarlierPrecision)
{
  // FP, TP, TP against 2 labels: precision 0, 1/2, 2/3 at recall 0, 1/2, 1; the envelope at
  // recall 1/2 is max(1/2, 2/3) = 2/3. AP = 1/2 * 2/3 + 1/2 * 2/3 = 2/3.
  EXPECT_NEAR(averagePrecision({{0.9, false}, {0.8, true}, {0.7, true}}, 2), 2.0 / 3.0, 1e-12);
  // A missed label caps AP at the recall reached: TP only against 2 labels -> 1/2.
  EXPECT_NEAR(averagePrecision({{0.9, true}}, 2), 0.5, 1e-12);
  EXPECT_EQ(averagePrecision({}, 3), 0.0);
  EXPECT_EQ(averagePrecision({{0.9, false}}, 0), 0.0);
}

TEST(MatchFrame, HigherScoreTakesTheNearestLabelFirst)
{
  // Labels at x = 0 and x = 3. Prediction A (score 0.9) at x = 1.6 is 1.6 from label 0 and 1.4
  // from label 1: it takes label 1. B (0.5) at x = 1.0 then takes label 0 (1.0 away).
  const std::vector<EvalBox> gts = {box(0, 0), box(3, 0)};
  const std::vector<EvalBox> preds = {box(1.0, 0, data::ObjectClass::kCar, 0.5),
                                      box(1.6, 0, data::ObjectClass::kCar, 0.9)};
  const FrameMatch m = matchFrame(preds, gts);
  EXPECT_EQ(m.pred_to_gt[1], 1);
  EXPECT_EQ(m.pred_to_gt[0], 0);
  EXPECT_EQ(m.gt_to_pred[0], 0);
  EXPECT_EQ(m.gt_to_pred[1], 1);
}

TEST(MatchFrame, DistanceThresholdAndClass)
{
  const std::vector<EvalBox> gts = {box(0, 0), box(20, 0, data::ObjectClass::kPedestrian)};
  // 2.0 m away matches (<= 2 m); 2.01 m does not; a Car near the pedestrian only class-agnostic.
  EXPECT_EQ(matchFrame({box(0, 2.0)}, gts).pred_to_gt[0], 0);
  EXPECT_EQ(matchFrame({box(0, 2.01)}, gts).pred_to_gt[0], -1);
  EXPECT_EQ(matchFrame({box(20.5, 0)}, gts).pred_to_gt[0], -1);
  EXPECT_EQ(matchFrame({box(20.5, 0)}, gts, 2.0, false).pred_to_gt[0], 1);
}

TEST(DetectionEvaluator, PrecisionRecallAndApPerClass)
{
  DetectionEvaluator ev;
  // Frame 1: cars at (10,0) and (20,0), a pedestrian at (5,5). Predictions: car 0.9 near the
  // first car (TP), car 0.8 at (40,0) (FP), pedestrian 0.7 at (5,5.5) (TP).
  ev.addFrame("s",
              {box(10.3, 0, data::ObjectClass::kCar, 0.9), box(40, 0, data::ObjectClass::kCar, 0.8),
               box(5, 5.5, data::ObjectClass::kPedestrian, 0.7)},
              {box(10, 0), box(20, 0), box(5, 5, data::ObjectClass::kPedestrian)});
  // Frame 2: one car at (0,10), predicted by a 0.6 car at (0,11) (TP).
  ev.addFrame("s", {box(0, 11, data::ObjectClass::kCar, 0.6)}, {box(0, 10)});
  const ClassMetrics car = ev.metrics(data::ObjectClass::kCar);
  EXPECT_EQ(car.num_gt, 3);
  EXPECT_EQ(car.num_pred, 3);
  EXPECT_EQ(car.true_positives, 2);
  EXPECT_NEAR(car.precision, 2.0 / 3.0, 1e-12);
  EXPECT_NEAR(car.recall, 2.0 / 3.0, 1e-12);
  // Car ranking TP(0.9), FP(0.8), TP(0.6) against 3: steps 1/3 at precision 1, 2/3 at 2/3.
  EXPECT_NEAR(car.ap, 1.0 / 3.0 + (1.0 / 3.0) * (2.0 / 3.0), 1e-12);
  const ClassMetrics ped = ev.metrics(data::ObjectClass::kPedestrian);
  EXPECT_EQ(ped.true_positives, 1);
  EXPECT_NEAR(ped.ap, 1.0, 1e-12);
  const ClassMetrics all = ev.overall();
  EXPECT_EQ(all.num_gt, 4);
  EXPECT_EQ(all.num_pred, 4);
  EXPECT_EQ(all.true_positives, 3);
  EXPECT_NEAR(all.ap, (car.ap + 1.0) / 2.0, 1e-12);
  EXPECT_EQ(ev.frames(), 2);
  EXPECT_EQ(ev.classes(), (std::vector<data::ObjectClass>{data::ObjectClass::kCar, data::ObjectClass::kPedestrian}));
}

TEST(DetectionEvaluator, RangeLimitDropsFarObjectsBeforeMatching)
{
  MatchConfig config;
  config.max_range = 50.0;
  DetectionEvaluator ev(config);
  // A car label at 49 m counts, one at 60 m does not; a prediction at 55 m neither.
  ev.addFrame("s", {box(49.5, 0, data::ObjectClass::kCar, 0.9), box(55, 0, data::ObjectClass::kCar, 0.9)},
              {box(49, 0), box(60, 0)});
  const ClassMetrics car = ev.metrics(data::ObjectClass::kCar);
  EXPECT_EQ(car.num_gt, 1);
  EXPECT_EQ(car.num_pred, 1);
  EXPECT_EQ(car.true_positives, 1);
}

TEST(DetectionEvaluator, CountsIdSwitchesPerLabelTrack)
{
  DetectionEvaluator ev;
  // Label track "a" matched to prediction ids 1, 1, 2, (missed), 2, 1: switches at frame 3
  // (1 -> 2) and frame 6 (2 -> 1); a miss in between is no switch. Label "b" in sequence t
  // keeps id 7 throughout; the same label id "a" in another sequence starts fresh.
  const char* ids[] = {"1", "1", "2", nullptr, "2", "1"};
  for (const char* id : ids)
  {
    std::vector<EvalBox> preds;
    if (id)
    {
      preds.push_back(box(0.2, 0, data::ObjectClass::kCar, 0.9, id));
    }
    ev.addFrame("s", preds, {box(0, 0, data::ObjectClass::kCar, 1.0, "a")});
  }
  for (int k = 0; k < 4; ++k)
  {
    ev.addFrame("t", {box(0, 0, data::ObjectClass::kCar, 0.9, "7"), box(30, 0, data::ObjectClass::kCar, 0.9, "3")},
                {box(0, 0, data::ObjectClass::kCar, 1.0, "b"), box(30, 0, data::ObjectClass::kCar, 1.0, "a")});
  }
  EXPECT_EQ(ev.idSwitches(), 2);
  EXPECT_EQ(ev.frames(), 10);
  EXPECT_NEAR(ev.idSwitchesPer100Frames(), 20.0, 1e-12);
}

TEST(DetectionEvaluator, VelocityErrorAndSubsetRecall)
{
  DetectionEvaluator ev(MatchConfig{2.0, false});
  EvalBox g1 = box(0, 0), g2 = box(10, 0), g3 = box(20, 0);
  g1.velocity = {1.0, 0.0};
  g1.has_velocity = true;
  g2.velocity = {0.0, 2.0};
  g2.has_velocity = true;
  g2.in_subset = true;
  g3.in_subset = true;  // missed
  EvalBox p1 = box(0.1, 0, data::ObjectClass::kPedestrian), p2 = box(10, 0.1);
  p1.velocity = {4.0, 4.0};  // error |(3, 4)| = 5
  p1.has_velocity = true;
  p2.velocity = {0.0, 1.0};  // error 1
  p2.has_velocity = true;
  ev.addFrame("s", {p1, p2}, {g1, g2, g3});
  EXPECT_EQ(ev.velocityPairs(), 2);
  EXPECT_NEAR(ev.meanVelocityError(), 3.0, 1e-12);
  EXPECT_EQ(ev.subsetLabels(), 2);
  EXPECT_EQ(ev.subsetMatched(), 1);
  EXPECT_NEAR(ev.subsetRecall(), 0.5, 1e-12);
  // Class-agnostic: one bucket, the pedestrian prediction matched the car label.
  EXPECT_EQ(ev.overall().true_positives, 2);
}

TEST(DetectionEvaluator, NonFiniteBoxesAreCountedNotMatched)
{
  DetectionEvaluator ev;
  EvalBox bad = box(0, 0);
  bad.box.center.x() = std::nan("");
  ev.addFrame("s", {bad}, {box(0, 0), bad});
  EXPECT_EQ(ev.invalidBoxes(), 2);
  EXPECT_EQ(ev.metrics(data::ObjectClass::kCar).num_gt, 1);
  EXPECT_EQ(ev.metrics(data::ObjectClass::kCar).num_pred, 0);
  EXPECT_TRUE(std::isnan(ev.meanVelocityError()));
  EXPECT_TRUE(std::isnan(ev.subsetRecall()));
}

}  // namespace
}  // namespace perception
}  // namespace dh_vlm

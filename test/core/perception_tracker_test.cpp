// Tracker on a scripted crossing: two cars on crossing paths that pass each other 2.5 m apart,
// a pedestrian crossing in front of them, noisy centres and yaws, missed detections and
// clutter. No id switch, velocities within 0.3 m/s once a track is 1.5 s old (20 seeds).
#include "dh_vlm/perception/tracker.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <map>
#include <random>

namespace dh_vlm
{
namespace perception
{
namespace
{
struct Actor
{
  data::ObjectClass cls;
  Eigen::Vector2d start;
  Eigen::Vector2d velocity;
  double l, w, h;
};

Detection detect(const Actor& a, double t, std::mt19937& rng)
{
  std::normal_distribution<double> pos(0.0, 0.1);
  std::normal_distribution<double> yaw(0.0, 0.05);
  Detection d;
  const Eigen::Vector2d p = a.start + a.velocity * t;
  d.box.center = Eigen::Vector3d(p.x() + pos(rng), p.y() + pos(rng), a.h / 2 - 1.7);
  d.box.l = a.l;
  d.box.w = a.w;
  d.box.h = a.h;
  // A fitted rectangle's heading is known up to 180 deg: flip it now and then.
  d.box.yaw = std::atan2(a.velocity.y(), a.velocity.x()) + yaw(rng) + (rng() % 3 == 0 ? M_PI : 0.0);
  d.cls = a.cls;
  d.class_probs[classIndex(a.cls)] = 1.0f;
  d.score = 0.8;
  d.num_points = 100;
  return d;
}

void runCrossing(unsigned seed)
{
  SCOPED_TRACE("seed " + std::to_string(seed));
  const std::vector<Actor> actors = {
      {data::ObjectClass::kCar, {-30.0, 0.0}, {8.0, 0.0}, 4.5, 1.8, 1.5},
      // Reaches the crossing 0.3 s after the first car: centres pass 2.5 m apart.
      {data::ObjectClass::kCar, {0.0, -24.0 - 2.5}, {0.0, 6.0}, 4.5, 1.8, 1.5},
      {data::ObjectClass::kPedestrian, {6.0, -6.0}, {0.0, 1.4}, 0.6, 0.6, 1.7},
  };
  Tracker tracker;
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  std::map<int, int> actor_of_id;  // track id -> actor
  std::map<int, int> id_of_actor;
  int velocity_checks = 0;
  for (int k = 0; k < 80; ++k)
  {
    const double t = 0.1 * k + (unit(rng) - 0.5) * 0.006;  // 10 Hz with clock jitter
    std::vector<Detection> dets;
    std::vector<int> truth;
    for (std::size_t a = 0; a < actors.size(); ++a)
    {
      if (unit(rng) < 0.1 && k > 5)
      {
        continue;  // missed
      }
      dets.push_back(detect(actors[a], t, rng));
      truth.push_back(static_cast<int>(a));
    }
    if (k % 7 == 3)
    {
      Detection clutter;  // one-frame false positive far from everything
      clutter.box.center = Eigen::Vector3d(15.0 + 10.0 * unit(rng), 10.0 + 10.0 * unit(rng), -1.0);
      clutter.box.l = clutter.box.w = clutter.box.h = 1.0;
      clutter.cls = data::ObjectClass::kCar;
      clutter.score = 0.3;
      dets.push_back(clutter);
    }
    tracker.update(t, dets);
    for (const Track& tr : tracker.confirmedTracks())
    {
      // The truth of a track is the actor nearest to it now.
      int best = -1;
      double best_d = 1e9;
      for (std::size_t a = 0; a < actors.size(); ++a)
      {
        const double dist = (actors[a].start + actors[a].velocity * t - tr.box.center.head<2>()).norm();
        if (dist < best_d)
        {
          best_d = dist;
          best = static_cast<int>(a);
        }
      }
      ASSERT_LT(best_d, 1.0) << "track " << tr.id << " far from every actor at t=" << t;
      if (actor_of_id.count(tr.id))
      {
        EXPECT_EQ(actor_of_id[tr.id], best) << "id switch of track " << tr.id << " at t=" << t;
      }
      actor_of_id[tr.id] = best;
      if (id_of_actor.count(best))
      {
        EXPECT_EQ(id_of_actor[best], tr.id) << "actor " << best << " changed id at t=" << t;
      }
      id_of_actor[best] = tr.id;
      if (tr.age() >= 1.5)
      {
        EXPECT_LT((tr.velocity - actors[best].velocity).norm(), 0.3) << "actor " << best << " at t=" << t;
        const double heading = std::atan2(actors[best].velocity.y(), actors[best].velocity.x());
        EXPECT_LT(std::abs(std::remainder(tr.box.yaw - heading, 2 * M_PI)), 0.15) << "actor " << best << " at t=" << t;
        ++velocity_checks;
      }
    }
  }
  EXPECT_EQ(id_of_actor.size(), actors.size());
  EXPECT_EQ(actor_of_id.size(), actors.size()) << "a clutter detection or a switch made an extra id";
  EXPECT_GT(velocity_checks, 150);
}

TEST(Tracker, ScriptedCrossingKeepsIdsAndVelocities)
{
  for (unsigned seed = 1; seed <= 20; ++seed)
  {
    runCrossing(seed);
  }
}

TEST(Tracker, BirthAfterHitsAndRemovalAfterUnseen)
{
  Tracker tracker;
  Detection d;
  d.box.center = Eigen::Vector3d(10, 0, -1);
  d.box.l = 4.5;
  d.box.w = 1.8;
  d.box.h = 1.5;
  d.cls = data::ObjectClass::kCar;
  d.score = 0.9;
  tracker.update(0.0, {d});
  tracker.update(0.1, {d});
  EXPECT_TRUE(tracker.confirmedTracks().empty());
  tracker.update(0.2, {d});
  ASSERT_EQ(tracker.confirmedTracks().size(), 1u);
  EXPECT_EQ(tracker.confirmedTracks()[0].id, 0);
  tracker.update(0.7, {});
  EXPECT_TRUE(tracker.confirmedTracks().empty());
  EXPECT_EQ(tracker.confirmedTracks(true).size(), 1u);  // coasting
  tracker.update(1.3, {});
  EXPECT_TRUE(tracker.tracks().empty());
}

TEST(Tracker, BadInputIsSkippedAndCounted)
{
  Tracker tracker;
  Detection bad;
  bad.box.center = Eigen::Vector3d(std::numeric_limits<double>::quiet_NaN(), 0, 0);
  tracker.update(0.0, {bad});
  EXPECT_EQ(tracker.counters().invalid_detections, 1);
  EXPECT_TRUE(tracker.tracks().empty());
  tracker.update(std::numeric_limits<double>::quiet_NaN(), {});
  EXPECT_EQ(tracker.counters().invalid_stamps, 1);
  Detection d;
  d.box.center = Eigen::Vector3d(1, 2, 0);
  tracker.update(5.0, {d});
  tracker.update(1.0, {d});  // replayed bag: time went backwards
  EXPECT_EQ(tracker.counters().time_resets, 1);
  EXPECT_EQ(tracker.tracks().size(), 1u);
}

Detection scoredCar(double x, double score)
{
  Detection d;
  d.box.center = Eigen::Vector3d(x, 0, 0);
  d.box.l = 4.5;
  d.box.w = 1.8;
  d.box.h = 1.5;
  d.cls = data::ObjectClass::kCar;
  d.class_probs[classIndex(d.cls)] = 1.0f;
  d.score = score;
  return d;
}

TEST(Tracker, ConfirmationNeedsTheScoreThreshold)
{
  TrackerConfig config;
  config.min_hits = 2;
  config.confirm_score = 0.5;
  config.shape_gain = 0.3;
  Tracker tracker(config);
  // Steady clutter at score 0.4: many hits, never confirmed, never output, no id used.
  for (int k = 0; k < 20; ++k)
  {
    tracker.update(0.1 * k, {scoredCar(10.0, 0.4)});
    EXPECT_TRUE(tracker.confirmedTracks(true).empty()) << k;
  }
  ASSERT_EQ(tracker.tracks().size(), 1u);
  EXPECT_FALSE(tracker.tracks()[0].confirmed);
  EXPECT_EQ(tracker.tracks()[0].hits, 20);
  // The score rises to 0.9: by hand, 0.4 + 0.3 (0.9 - 0.4) = 0.55 at the next hit: confirmed.
  tracker.update(2.0, {scoredCar(10.0, 0.9)});
  ASSERT_EQ(tracker.confirmedTracks().size(), 1u);
  EXPECT_NEAR(tracker.confirmedTracks()[0].score, 0.55, 1e-12);
  EXPECT_EQ(tracker.confirmedTracks()[0].id, 0);
  // Falling to 0.1: 0.55 -> 0.415, below the threshold: still confirmed but not output.
  tracker.update(2.1, {scoredCar(10.0, 0.1)});
  ASSERT_EQ(tracker.tracks().size(), 1u);
  EXPECT_TRUE(tracker.tracks()[0].confirmed);
  EXPECT_NEAR(tracker.tracks()[0].score, 0.415, 1e-12);
  EXPECT_TRUE(tracker.confirmedTracks().empty());
  EXPECT_TRUE(tracker.confirmedTracks(true).empty());
  // A single-hit tracker confirms at birth only above the threshold.
  config.min_hits = 1;
  Tracker single(config);
  single.update(0.0, {scoredCar(10.0, 0.45), scoredCar(30.0, 0.6)});
  ASSERT_EQ(single.confirmedTracks().size(), 1u);
  EXPECT_NEAR(single.confirmedTracks()[0].box.center.x(), 30.0, 1e-9);
  // Instant confirmation: a sure detection is output at its first sweep, a less sure one waits
  // for min_hits.
  config.min_hits = 2;
  config.instant_confirm_score = 0.9;
  Tracker instant(config);
  instant.update(0.0, {scoredCar(10.0, 0.95), scoredCar(30.0, 0.8)});
  ASSERT_EQ(instant.confirmedTracks().size(), 1u);
  EXPECT_NEAR(instant.confirmedTracks()[0].box.center.x(), 10.0, 1e-9);
  instant.update(0.1, {scoredCar(10.0, 0.95), scoredCar(30.0, 0.8)});
  EXPECT_EQ(instant.confirmedTracks().size(), 2u);
}

}  // namespace
}  // namespace perception
}  // namespace dh_vlm

// The QA set against the labels it came from: presence and counts against the agents,
// in-view masking against the sides' visibility, counterfactual verdicts against the metrics
// core's collision rule, the recommendation's fixed two-line form against the planning label;
// a hand-made sample whose keep-speed plan meets a pedestrian at 2.5 s; determinism and
// phrasing variety on a generated set.
#include "dh_vlm/dataset/builder.h"
#include "dh_vlm/dataset/qa.h"
#include "dh_vlm/dataset/sample_io.h"
#include "dh_vlm/sim/synthesize.h"

#include <gtest/gtest.h>

#include <unistd.h>
#include <filesystem>
#include <fstream>
#include <regex>
#include <set>

namespace dh_vlm
{
namespace dataset
{
namespace
{
std::string tmp(const std::string& name)
{
  return (std::filesystem::temp_directory_path() / ("dh_vlm_qa_" + name + "_" + std::to_string(::getpid()))).string();
}

// A sample with no map: the ego drives along +x at 4 m/s (keep-heading candidates).
Sample straightSample()
{
  Sample s;
  s.sequence_id = "0000";
  s.vehicle_frame = "000010";
  s.ego.speed = 4.0;
  s.ego.velocity = {4.0, 0.0};
  for (int k = 0; k < kFutureSteps; ++k)
  {
    s.future.xy.emplace_back(2.0 * (k + 1), 0.0);
    s.future.yaw.push_back(0.0);
    s.future.valid.push_back(1);
    s.future_agents[k].valid = 1;
  }
  s.occupancy = rasterizeOccupancy({}, BevGridConfig());
  return s;
}

GtAgent pedestrian(const std::string& id, double x, double y, std::uint8_t seen_by)
{
  GtAgent a;
  a.track_id = id;
  a.type = data::ObjectClass::kPedestrian;
  a.box.center = {x, y, -1.0};
  a.box.l = a.box.w = 0.6;
  a.box.h = 1.7;
  a.seen_by = seen_by;
  return a;
}

const QaRecord* find(const std::vector<QaRecord>& rs, const std::string& type, const std::string& profile = "")
{
  for (const auto& r : rs)
    if (r.type == type && (profile.empty() || r.facts.value("profile", "") == profile))
      return &r;
  return nullptr;
}

TEST(QaHandCase, KeepSpeedMeetsThePedestrianAtTwoAndAHalfSeconds)
{
  Sample s = straightSample();
  // The keep-speed candidate is at x = 10 at 2.5 s (index 4); a pedestrian stands there at that
  // step only (it walks in from the right: at the other steps it is 6 m aside). The truth brakes:
  // it stays at x <= 8.
  for (int k = 0; k < kFutureSteps; ++k)
  {
    s.future_agents[k].agents.push_back(pedestrian("p1", 10.0, k == 4 ? 0.0 : -6.0, kSeenByInfrastructure));
    s.future.xy[k].x() = std::min(2.0 * (k + 1), 7.0);
  }
  s.agents.push_back(pedestrian("p1", 10.0, -6.0, kSeenByInfrastructure));
  const auto records = generateSampleQa(s, nullptr, "signal", QaOptions());
  const QaRecord* keep = find(records, "counterfactual", "keep_speed");
  ASSERT_NE(keep, nullptr);
  EXPECT_EQ(keep->facts["collision_step"], 4);
  EXPECT_EQ(keep->facts["collision_class"], "Pedestrian");
  EXPECT_NE(keep->answer.find("collides with the pedestrian (hidden from the ego now, seen by the roadside) at 2.5 s"),
            std::string::npos)
      << keep->answer;
  const QaRecord* stop = find(records, "counterfactual", "stop");
  ASSERT_NE(stop, nullptr);
  EXPECT_EQ(stop->facts["collision_step"], -1);
  EXPECT_EQ(stop->answer.rfind("Safe", 0), 0u) << stop->answer;
  // The recommendation: the expert's future, with the reason from the unsafe candidate.
  const QaRecord* rec = find(records, "recommendation");
  ASSERT_NE(rec, nullptr);
  const std::regex form(R"(advice: [^\n]+\nwaypoints:( \(-?\d+\.\d, -?\d+\.\d\)){10})");
  EXPECT_TRUE(std::regex_match(rec->answer, form)) << rec->answer;
  EXPECT_NE(rec->answer.find("waypoints: (2.0, 0.0) (4.0, 0.0) (6.0, 0.0) (7.0, 0.0) (7.0, 0.0)"), std::string::npos)
      << rec->answer;
  EXPECT_NE(rec->answer.find("slow down to a stop"), std::string::npos) << rec->answer;
  EXPECT_NE(rec->answer.find("pedestrian"), std::string::npos) << rec->answer;
  // In-view masking: the pedestrian is hidden.
  const QaRecord* mask = find(records, "in_view_masking");
  ASSERT_NE(mask, nullptr);
  EXPECT_EQ(mask->facts["hidden"], nlohmann::json::array({"p1"}));
}

TEST(QaHandCase, NoRecommendationWhenTheExpertsFutureCollidesOrEndsEarly)
{
  Sample s = straightSample();
  s.future_agents[2].agents.push_back(pedestrian("p1", 6.0, 0.0, kSeenByVehicle));  // on the truth at 1.5 s
  EXPECT_EQ(find(generateSampleQa(s, nullptr, "unknown", QaOptions()), "recommendation"), nullptr);
  Sample t = straightSample();
  t.future.valid[9] = 0;
  EXPECT_EQ(find(generateSampleQa(t, nullptr, "unknown", QaOptions()), "recommendation"), nullptr);
}

class QaSetTest : public ::testing::Test
{
protected:
  static void SetUpTestSuite()
  {
    root_ = tmp("spd");
    sim::SynthesisOptions so;
    so.out_dir = root_;
    so.sequences = 2;  // occluded_pedestrian, unprotected_left
    so.frames = 56;    // samples 0..5 have all 10 waypoints (a recommendation)
    so.seed = 5;
    so.threads = false;
    sim::synthesizeSpd(so);
    samples_ = tmp("samples");
    BuildOptions o;
    o.root = root_;
    o.out_dir = samples_;
    o.queries = QueryMode::kLabels;
    o.label_point_stats = false;
    buildDataset(o);
    qa_ = tmp("qa.jsonl");
    stats_ = writeQaSet(SampleSet(samples_), qa_, QaOptions());
  }
  static void TearDownTestSuite()
  {
    std::filesystem::remove_all(root_);
    std::filesystem::remove_all(samples_);
    std::filesystem::remove(qa_);
  }
  static std::string root_, samples_, qa_;
  static QaStats stats_;
};
std::string QaSetTest::root_, QaSetTest::samples_, QaSetTest::qa_;
QaStats QaSetTest::stats_;

TEST_F(QaSetTest, AnswersAgreeWithTheLabelsTheyCameFrom)
{
  const SampleSet set(samples_);
  const QaOptions opt;
  std::size_t checked_cf = 0, collisions = 0, hidden_total = 0;
  for (std::size_t i = 0; i < set.header().sequences.size(); ++i)
  {
    const auto& info = set.header().sequences[i];
    const data::HdMap map = set.loadMap(info.location);
    for (const Sample& s : set.readSequence(i))
    {
      const auto records = generateSampleQa(s, &map, info.control, opt);
      const auto cands = candidateTrajectories(s, &map, opt.max_candidates);
      for (const QaRecord& r : records)
      {
        const nlohmann::json& f = r.facts;
        if (r.type == "presence" || r.type == "counting")
        {
          const double radius = f["radius"];
          const std::string group =
              r.type == "presence" ? f["class"].get<std::string>() : f["group"].get<std::string>();
          int n = 0;
          for (const GtAgent& a : s.agents)
          {
            if (a.box.center.head<2>().norm() > radius)
              continue;
            const data::ObjectClass c = a.type;
            const bool vehicle = c == data::ObjectClass::kCar || c == data::ObjectClass::kVan ||
                                 c == data::ObjectClass::kTruck || c == data::ObjectClass::kBus;
            const bool vulnerable = c == data::ObjectClass::kPedestrian || c == data::ObjectClass::kCyclist ||
                                    c == data::ObjectClass::kTricyclist || c == data::ObjectClass::kMotorcyclist ||
                                    c == data::ObjectClass::kBarrowlist;
            n += (group == "vehicles"     ? vehicle
                  : group == "vulnerable" ? vulnerable
                                          : data::objectClassName(c) == group)
                     ? 1
                     : 0;
          }
          EXPECT_EQ(f["count"].get<int>(), n) << r.id << ": " << r.answer;
          if (r.type == "presence")
          {
            EXPECT_EQ(r.answer.rfind(n > 0 ? "Yes" : "No", 0), 0u) << r.answer;
          }
          else
          {
            EXPECT_NE(r.answer.find(" " + std::to_string(n) + " "), std::string::npos) << r.answer;
          }
        }
        else if (r.type == "in_view_masking" && f.contains("hidden"))
        {
          std::set<std::string> want;
          for (const GtAgent& a : s.agents)
            if (a.seen_by == kSeenByInfrastructure && a.box.center.head<2>().norm() <= f["radius"].get<double>())
              want.insert(a.track_id);
          const std::set<std::string> got(f["hidden"].begin(), f["hidden"].end());
          EXPECT_EQ(got, want) << r.id;
          hidden_total += got.size();
        }
        else if (r.type == "in_view_masking")
        {
          for (const GtAgent& a : s.agents)
          {
            if (a.track_id == f["track_id"])
            {
              EXPECT_EQ(f["visible_to_ego"].get<bool>(), (a.seen_by & kSeenByVehicle) != 0) << r.id;
            }
          }
        }
        else if (r.type == "counterfactual")
        {
          // The candidate this question is about, checked again with the metrics core.
          const int index = std::stoi(r.id.substr(r.id.rfind('_') + 1));
          ASSERT_LT(index, static_cast<int>(cands.size()));
          const Candidate& c = cands[index];
          EXPECT_EQ(c.profile, f["profile"]);
          const auto hits = trajectoryCollisions(c.xy, {}, s.future_agents, opt.protocol, opt.collision);
          int first = -1;
          for (int k = 0; k < kFutureSteps && first < 0; ++k)
            if (hits[k] >= 0)
              first = k;
          EXPECT_EQ(f["collision_step"].get<int>(), first) << r.id;
          EXPECT_EQ(r.answer.rfind(first >= 0 ? "Unsafe" : "Safe", 0), 0u) << r.answer;
          if (first >= 0)
          {
            char t[32];
            std::snprintf(t, sizeof(t), " at %.1f s", (first + 1) * 0.5);
            EXPECT_NE(r.answer.find(t), std::string::npos) << r.answer;
            // The evaluator scores the same plan as a collision at that step's horizon, unless
            // the expert's own future collides there too.
            ++collisions;
          }
          ++checked_cf;
        }
        else if (r.type == "recommendation")
        {
          const std::regex form(R"(advice: [^\n]+\nwaypoints:( \(-?\d+\.\d, -?\d+\.\d\)){10})");
          EXPECT_TRUE(std::regex_match(r.answer, form)) << r.answer;
          for (int k = 0; k < kFutureSteps; ++k)
          {
            EXPECT_NEAR(f["waypoints"][k][0].get<double>(), s.future.xy[k].x(), 0.05 + 1e-9);
            EXPECT_NEAR(f["waypoints"][k][1].get<double>(), s.future.xy[k].y(), 0.05 + 1e-9);
          }
        }
      }
    }
  }
  EXPECT_GT(checked_cf, 300u);
  EXPECT_GT(collisions, 0u);  // some candidate plans are unsafe
  EXPECT_GT(hidden_total, 0u);
}

TEST_F(QaSetTest, EveryTypeAppearsWithSeveralPhrasingsAndTheSetIsDeterministic)
{
  for (const auto& type : qaTypes())
  {
    ASSERT_GT(stats_.per_type.count(type), 0u) << type;
    EXPECT_GT(stats_.per_type.at(type), 0u) << type;
  }
  std::map<std::string, std::vector<Sample>> samples;
  const SampleSet set(samples_);
  for (std::size_t i = 0; i < set.header().sequences.size(); ++i)
    samples[set.header().sequences[i].sequence_id] = set.readSequence(i);
  std::map<std::string, std::set<std::string>> questions;
  std::ifstream in(qa_);
  std::string line;
  std::size_t lines = 0;
  std::set<std::string> ids;
  while (std::getline(in, line))
  {
    const auto j = nlohmann::json::parse(line);
    for (const char* k : {"id", "sequence_id", "vehicle_frame", "sample_index", "type", "question", "answer", "facts"})
      ASSERT_TRUE(j.contains(k)) << k;
    // The record's scene: the sample at sample_index of its sequence is its vehicle frame.
    const long index = j["sample_index"];
    const std::string seq = j["sequence_id"];
    EXPECT_EQ(samples.at(seq).at(static_cast<std::size_t>(index)).vehicle_frame, j["vehicle_frame"]);
    EXPECT_TRUE(ids.insert(j["id"].get<std::string>()).second) << "duplicate id " << j["id"];
    // The question's first four words tell the phrasing apart.
    std::istringstream words(j["question"].get<std::string>());
    std::string w, head;
    for (int i = 0; i < 4 && words >> w; ++i)
      head += w + " ";
    questions[j["type"]].insert(head);
    ++lines;
  }
  EXPECT_EQ(lines, stats_.records);
  for (const auto& type : {"scene_description", "presence", "counterfactual", "recommendation", "in_view_masking"})
    EXPECT_GE(questions[type].size(), 2u) << type;
  const std::string again = tmp("again.jsonl");
  writeQaSet(SampleSet(samples_), again, QaOptions());
  std::ifstream a(qa_), b(again);
  EXPECT_EQ(std::string(std::istreambuf_iterator<char>(a), {}), std::string(std::istreambuf_iterator<char>(b), {}));
  std::filesystem::remove(again);
  // Stride 5 keeps every fifth sample.
  const std::string sparse = tmp("sparse.jsonl");
  QaOptions o;
  o.stride = 5;
  const QaStats st = writeQaSet(SampleSet(samples_), sparse, o);
  EXPECT_EQ(st.samples, 2u * 12u);  // 56 samples per sequence: 0, 5, .., 55
  std::filesystem::remove(sparse);
}

TEST_F(QaSetTest, CandidatesFollowTheMapLanes)
{
  const SampleSet set(samples_);
  const auto& info = set.header().sequences[1];  // unprotected_left: the ego turns left
  const data::HdMap map = set.loadMap(info.location);
  const Sample s = set.readSequence(1)[0];
  const auto cands = candidateTrajectories(s, &map, 8);
  std::set<std::string> maneuvers;
  for (const auto& c : cands)
  {
    maneuvers.insert(c.maneuver);
    ASSERT_EQ(c.xy.size(), 10u);
  }
  EXPECT_TRUE(maneuvers.count("keep_lane") || maneuvers.count("turn_left")) << *maneuvers.begin();
  // A keep-speed candidate covers v t along its path (arc length through the waypoints).
  for (const auto& c : cands)
  {
    if (c.profile != "keep_speed" || s.ego.speed < 0.5)
      continue;
    double arc = c.xy[0].norm();
    for (int k = 1; k < 10; ++k)
      arc += (c.xy[k] - c.xy[k - 1]).norm();
    EXPECT_NEAR(arc, s.ego.speed * 5.0, 0.1 * s.ego.speed * 5.0 + 1.0) << c.description;
  }
}

}  // namespace
}  // namespace dataset
}  // namespace dh_vlm

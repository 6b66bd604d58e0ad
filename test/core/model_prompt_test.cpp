// Prompt builder (ordering, caps, layout, text, errors, segments, padded batches) and the
// advice text form (round trip, every rejection).
#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "dh_vlm/common/error.h"
#include "dh_vlm/model/infra_advice.h"
#include "dh_vlm/model/scene_prompt.h"
#include "model_scene_fixtures.h"

namespace dh_vlm
{
namespace model
{
namespace
{
text::Tokenizer tok()
{
  return text::Tokenizer::fromFile(test::testTokenizer());
}

perception::AgentQuery agentAt(int id, double x, double y, int dim, float tag)
{
  perception::AgentQuery a;
  a.track_id = id;
  a.center = Eigen::Vector3d(x, y, 0.0);
  a.feature.assign(static_cast<size_t>(dim), tag);
  return a;
}

perception::LaneQuery laneFrom(double x, double y, float tag)
{
  perception::LaneQuery l;
  for (int k = 0; k < perception::kLanePoints; ++k)
    l.centerline.emplace_back(x + k, y, 0.0);
  l.feature.assign(perception::kLaneFeatureDim, tag);
  return l;
}

PromptConfig egoPromptConfig(int max_agents, int max_lanes)
{
  PromptConfig c;
  c.max_agents = max_agents;
  c.max_lanes = max_lanes;
  c.agent_feature_dim = perception::kAgentFeatureDim;
  return c;
}

TEST(ModelPrompt, OrdersByDistanceCapsAndSkipsNonFinite)
{
  PromptBuilder b(Role::kEgo, tok(), egoPromptConfig(3, 2));
  SceneInput s;
  const int d = perception::kAgentFeatureDim;
  s.agents = {agentAt(0, 30, 0, d, 0),
              agentAt(1, 3, 4, d, 1) /* 5 m */,
              agentAt(2, -10, 0, d, 2),
              agentAt(3, 0, std::nan(""), d, 3),
              agentAt(4, 0, -5, d, 4) /* 5 m, tie: id order */,
              agentAt(5, 1, 1, d, 5)};
  // Lane distance = nearest centreline point: lane 0 starts at x = -20 but reaches x = -11.
  s.lanes = {laneFrom(-20, 0, 0), laneFrom(2, 1, 1), laneFrom(30, 30, 2)};
  const ScenePrompt p = b.build(s);
  EXPECT_EQ(p.skipped_agents, 1);
  ASSERT_EQ(p.agent_index, (std::vector<size_t>{5, 1, 4}));
  ASSERT_EQ(p.lane_index, (std::vector<size_t>{1, 0}));
  ASSERT_EQ(p.agent_features.sizes(), (std::vector<int64_t>{3, d}));
  EXPECT_FLOAT_EQ(p.agent_features[0][0].item<float>(), 5.0f);
  EXPECT_FLOAT_EQ(p.agent_features[2][d - 1].item<float>(), 4.0f);
  EXPECT_FLOAT_EQ(p.lane_features[1][3].item<float>(), 0.0f);
  EXPECT_FLOAT_EQ(p.lane_features[0][3].item<float>(), 1.0f);
}

TEST(ModelPrompt, LayoutMatchesTokenRunsAndText)
{
  const text::Tokenizer t = tok();
  PromptBuilder b(Role::kEgo, t, egoPromptConfig(8, 8));
  SceneInput s = test::scene(4, 2, perception::kAgentFeatureDim, false, 3);
  s.command = data::DrivingCommand::kLeft;
  s.ego = {12.34, -0.04, 0.126};
  const ScenePrompt p = b.build(s);
  const PromptLayout& L = p.layout;
  EXPECT_EQ(L.agents_begin, static_cast<int64_t>(p.head.size()));
  EXPECT_EQ(L.agents_count, 4);
  EXPECT_EQ(L.lanes_begin, L.agents_begin + 4 + static_cast<int64_t>(p.middle.size()));
  EXPECT_EQ(L.lanes_count, 2);
  EXPECT_EQ(L.length, L.lanes_begin + 2 + static_cast<int64_t>(p.tail.size()));
  EXPECT_EQ(L.summary, (std::vector<int64_t>{L.agents_begin + 3, L.lanes_begin + 1, L.length - 1}));
  const std::string head = t.decode(std::vector<int32_t>(p.head.begin(), p.head.end()));
  EXPECT_EQ(head,
            "<|im_start|>user\nrole: ego. command: LEFT. ego speed 12.3 m/s, acceleration 0.0 m/s2, yaw rate 0.13 "
            "rad/s.\nagents:");
  EXPECT_EQ(t.decode(std::vector<int32_t>(p.tail.begin(), p.tail.end())),
            "\nplan the ego trajectory.<|im_end|>\n<|im_start|>assistant\n");
  EXPECT_NE(p.text.find("<agents:4>\nlanes:<lanes:2>"), std::string::npos);

  // Empty runs: summary falls back to the text token before them.
  const ScenePrompt e = b.build(SceneInput{});
  EXPECT_EQ(e.layout.agents_count, 0);
  EXPECT_EQ(e.layout.summary[0], e.layout.agents_begin - 1);
  EXPECT_EQ(e.layout.summary[1], e.layout.lanes_begin - 1);
}

TEST(ModelPrompt, InfrastructurePromptCarriesGrounding)
{
  const text::Tokenizer t = tok();
  PromptConfig c = egoPromptConfig(4, 4);
  c.agent_feature_dim = fusion::kFusedFeatureDim;
  PromptBuilder b(Role::kInfrastructure, t, c);
  SceneInput s = test::scene(2, 1, fusion::kFusedFeatureDim, true, 4);
  const ScenePrompt p = b.build(s);
  const std::string head = t.decode(std::vector<int32_t>(p.head.begin(), p.head.end()));
  EXPECT_NE(head.find("role: roadside. ego pose in the roadside frame: x 3.0 m, y -4.0 m, yaw 0.50 rad. command: "
                      "RIGHT."),
            std::string::npos)
      << head;
  s.grounding.reset();
  EXPECT_THROW(b.build(s), Error);
}

TEST(ModelPrompt, BadInputNamesTheField)
{
  PromptBuilder b(Role::kEgo, tok(), egoPromptConfig(4, 4));
  SceneInput s = test::scene(2, 1, perception::kAgentFeatureDim, false, 5);
  s.agents[1].feature.pop_back();
  try
  {
    b.build(s);
    FAIL();
  }
  catch (const Error& e)
  {
    EXPECT_EQ(e.field(), "agents[1].feature");
  }
  s = test::scene(1, 2, perception::kAgentFeatureDim, false, 5);
  s.lanes[1].feature.resize(3);
  EXPECT_THROW(b.build(s), Error);
  s = test::scene(1, 1, perception::kAgentFeatureDim, false, 5);
  s.ego.speed = std::numeric_limits<double>::infinity();
  try
  {
    b.build(s);
    FAIL();
  }
  catch (const Error& e)
  {
    EXPECT_EQ(e.field(), "ego.speed");
  }
  // A NaN feature value is written as 0, as the feature writers do.
  s = test::scene(1, 1, perception::kAgentFeatureDim, false, 5);
  s.agents[0].feature[2] = std::nanf("");
  EXPECT_EQ(b.build(s).agent_features[0][2].item<float>(), 0.0f);
}

TEST(ModelPrompt, SegmentsAndPaddedBatchPlaceTheTokens)
{
  nn::Qwen2Weights w(test::smallLlm(1, 16));
  w.initRandom(3);
  PromptBuilder b(Role::kEgo, tok(), egoPromptConfig(8, 8));
  const ScenePrompt p0 = b.build(test::scene(3, 2, perception::kAgentFeatureDim, false, 6));
  const ScenePrompt p1 = b.build(test::scene(1, 0, perception::kAgentFeatureDim, false, 7));
  const torch::Tensor a0 = torch::randn({3, 16}), l0 = torch::randn({2, 16}), a1 = torch::randn({1, 16});
  const auto segs = promptSegments(p0, a0, l0);
  ASSERT_EQ(segs.size(), 5u);
  int64_t n = 0;
  for (const auto& s : segs)
    n += s.size();
  EXPECT_EQ(n, p0.layout.length);
  EXPECT_THROW(promptSegments(p0, a0.narrow(0, 0, 2), l0), Error);
  EXPECT_EQ(promptSegments(p1, a1, torch::Tensor()).size(), 4u);  // empty lane run left out

  torch::NoGradGuard ng;
  const torch::Tensor extra = torch::randn({2, 16});
  const PromptBatch batch = assembleBatch({p0, p1}, {a0, a1}, {l0, torch::Tensor()}, w, {torch::Tensor(), extra});
  const int64_t t0 = p0.layout.length, t1 = p1.layout.length + 2;
  ASSERT_EQ(batch.lengths, (std::vector<int64_t>{t0, t1}));
  ASSERT_EQ(batch.embeds.size(1), std::max(t0, t1));
  EXPECT_EQ(batch.valid[0].sum().item<int64_t>(), t0);
  EXPECT_EQ(batch.valid[1].sum().item<int64_t>(), t1);
  // Text rows are the embedding table's rows, slots hold the given tokens, appended rows follow.
  EXPECT_TRUE(torch::equal(batch.embeds[0][0], w.embedding()[p0.head[0]]));
  EXPECT_TRUE(torch::equal(batch.embeds[0][p0.layout.agents_begin + 2], a0[2]));
  EXPECT_TRUE(torch::equal(batch.embeds[0][p0.layout.lanes_begin + 1], l0[1]));
  EXPECT_TRUE(torch::equal(batch.embeds[1][p1.layout.agents_begin], a1[0]));
  EXPECT_TRUE(torch::equal(batch.embeds[1][p1.layout.length + 1], extra[1]));
  EXPECT_EQ(batch.positions[1][5].item<int64_t>(), 5);
}

InfraAdvice sampleAdvice()
{
  InfraAdvice a;
  a.text = "slow down, a pedestrian is crossing behind the bus";
  for (int i = 0; i < kAdviceWaypoints; ++i)
    a.waypoints.emplace_back(1.5 * (i + 1), -0.25 * i);
  return a;
}

TEST(ModelAdvice, RoundTripAtOneDecimal)
{
  const InfraAdvice a = sampleAdvice();
  const std::string text = formatAdvice(a);
  EXPECT_EQ(text.substr(0, text.find('\n')), "advice: " + a.text);
  EXPECT_NE(text.find("waypoints: (1.5, 0.0) (3.0, -0.2) (4.5, -0.5)"), std::string::npos) << text;
  const AdviceParseResult r = parseAdvice(text + "\n\n");
  ASSERT_TRUE(r.ok) << r.error;
  EXPECT_EQ(r.advice.text, a.text);
  ASSERT_EQ(r.advice.waypoints.size(), 10u);
  for (int i = 0; i < kAdviceWaypoints; ++i)
  {
    EXPECT_NEAR(r.advice.waypoints[i].x(), a.waypoints[i].x(), 0.05 + 1e-9);
    EXPECT_NEAR(r.advice.waypoints[i].y(), a.waypoints[i].y(), 0.05 + 1e-9);
  }
  EXPECT_DOUBLE_EQ(r.advice.dt, 0.5);
  // Formatting what was parsed gives the same text (fixed point of the one-decimal form).
  EXPECT_EQ(formatAdvice(r.advice), text);
  // CRLF and more digits are accepted.
  const AdviceParseResult crlf = parseAdvice(
      "advice: go\r\nwaypoints: (1.25, 2) (3,4) (5, 6) (7, 8) (9, 10) (11, 12) (13, 14) (15, 16) "
      "(17, 18) (-1e1, 19)\r\n");
  ASSERT_TRUE(crlf.ok) << crlf.error;
  EXPECT_DOUBLE_EQ(crlf.advice.waypoints[0].x(), 1.25);
  EXPECT_DOUBLE_EQ(crlf.advice.waypoints[9].x(), -10.0);
}

std::string pairs(int n, const std::string& last = "(1.0, 2.0)")
{
  std::string s;
  for (int i = 0; i + 1 < n; ++i)
    s += "(1.0, 2.0) ";
  return s + last;
}

TEST(ModelAdvice, RejectsMalformedTextWithAReason)
{
  auto reason = [](const std::string& text)
  {
    const AdviceParseResult r = parseAdvice(text);
    EXPECT_FALSE(r.ok) << text;
    return r.error;
  };
  const std::string ok_line = "advice: keep the lane\n";
  EXPECT_NE(reason("").find("line 1: missing"), std::string::npos);
  EXPECT_NE(reason("keep the lane\nwaypoints: " + pairs(10)).find("line 1"), std::string::npos);
  EXPECT_NE(reason("advice:   \nwaypoints: " + pairs(10)).find("empty advice"), std::string::npos);
  EXPECT_NE(reason("advice: keep the lane").find("line 2: missing"), std::string::npos);
  EXPECT_NE(reason(ok_line + "waypoint: " + pairs(10)).find("line 2"), std::string::npos);
  EXPECT_NE(reason(ok_line + "waypoints: " + pairs(9)).find("9 waypoint pairs, expected 10"), std::string::npos);
  EXPECT_NE(reason(ok_line + "waypoints: " + pairs(11)).find("11 waypoint pairs"), std::string::npos);
  EXPECT_NE(reason(ok_line + "waypoints: " + pairs(10, "(1.0, abc)")).find("pair 10: y is not a number"),
            std::string::npos);
  EXPECT_NE(reason(ok_line + "waypoints: " + pairs(10, "(1.2.3, 4)")).find("x is not a number"), std::string::npos);
  EXPECT_NE(reason(ok_line + "waypoints: " + pairs(10, "(nan, 4)")).find("x is not a number"), std::string::npos);
  EXPECT_NE(reason(ok_line + "waypoints: " + pairs(10, "(1e999, 4)")).find("not finite"), std::string::npos);
  EXPECT_NE(reason(ok_line + "waypoints: " + pairs(10, "(1.0, 200.1)")).find("beyond 200.0 m"), std::string::npos);
  EXPECT_NE(reason(ok_line + "waypoints: " + pairs(10, "(1.0 2.0)")).find("expected ','"), std::string::npos);
  EXPECT_NE(reason(ok_line + "waypoints: " + pairs(10, "(1.0, 2.0")).find("expected ')'"), std::string::npos);
  EXPECT_NE(reason(ok_line + "waypoints: " + pairs(10) + "\nmore").find("line 3"), std::string::npos);
  EXPECT_TRUE(parseAdvice(ok_line + "waypoints: " + pairs(10, "(-200.0, 200)")).ok);
}

TEST(ModelAdvice, WriterRefusesWhatTheParserWouldReject)
{
  InfraAdvice a = sampleAdvice();
  a.text = "two\nlines";
  EXPECT_THROW(formatAdvice(a), Error);
  a = sampleAdvice();
  a.waypoints.pop_back();
  EXPECT_THROW(formatAdvice(a), Error);
  a = sampleAdvice();
  a.waypoints[3].y() = std::nan("");
  EXPECT_THROW(formatAdvice(a), Error);
  a = sampleAdvice();
  a.waypoints[3].x() = 200.06;  // prints as 200.1
  EXPECT_THROW(formatAdvice(a), Error);
  a.waypoints[3].x() = 200.04;  // prints as 200.0
  EXPECT_TRUE(parseAdvice(formatAdvice(a)).ok);
}

}  // namespace
}  // namespace model
}  // namespace dh_vlm

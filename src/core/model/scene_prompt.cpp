// Prompt builder: ordering and capping of the scene queries, the prompt text, segments and
// padded training batches (layout in the header).
#include "dh_vlm/model/scene_prompt.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <numeric>

#include "dh_vlm/common/error.h"

namespace dh_vlm
{
namespace model
{
namespace
{
std::string fixed(double v, int decimals)
{
  char buf[64];
  std::snprintf(buf, sizeof(buf), "%.*f", decimals, v);
  std::string s(buf);
  if (s.size() > 1 && s[0] == '-' && s.find_first_not_of("-0.") == std::string::npos)
    s.erase(0, 1);  // "-0.0" -> "0.0"
  return s;
}

double finiteOrThrow(double v, const std::string& field)
{
  if (!std::isfinite(v))
    throw Error("", field, "not finite");
  return v;
}

std::vector<int64_t> encode(const text::Tokenizer& tok, const std::string& s)
{
  const std::vector<int32_t> ids = tok.encode(s, /*parse_special=*/true);
  return std::vector<int64_t>(ids.begin(), ids.end());
}

double laneDistance(const perception::LaneQuery& lane)
{
  double best = std::numeric_limits<double>::infinity();
  for (const Eigen::Vector3d& p : lane.centerline)
    if (p.allFinite())
      best = std::min(best, std::hypot(p.x(), p.y()));
  if (lane.centerline.empty() && std::isfinite(lane.distance))
    best = lane.distance;
  return best;
}

torch::Tensor featureRows(const std::vector<const std::vector<float>*>& rows, int64_t width)
{
  torch::Tensor t = torch::zeros({static_cast<int64_t>(rows.size()), width});
  float* out = t.data_ptr<float>();
  for (size_t i = 0; i < rows.size(); ++i)
    for (int64_t j = 0; j < width; ++j)
    {
      const float v = (*rows[i])[static_cast<size_t>(j)];
      out[static_cast<int64_t>(i) * width + j] = std::isfinite(v) ? v : 0.0f;  // as the feature writers do
    }
  return t;
}

}  // namespace

const char* roleName(Role role)
{
  return role == Role::kInfrastructure ? "infrastructure" : "ego";
}

Role parseRole(const std::string& name, const std::string& source)
{
  if (name == "infrastructure")
    return Role::kInfrastructure;
  if (name == "ego")
    return Role::kEgo;
  throw Error(source, "role", "\"" + name + "\" is neither \"infrastructure\" nor \"ego\"");
}

PromptBuilder::PromptBuilder(Role role, text::Tokenizer tokenizer, const PromptConfig& config)
    : role_(role), tokenizer_(std::move(tokenizer)), config_(config)
{
  if (config_.max_agents < 0)
    throw Error("", "max_agents", "negative");
  if (config_.max_lanes < 0)
    throw Error("", "max_lanes", "negative");
  if (config_.agent_feature_dim <= 0)
    throw Error("", "agent_feature_dim", "must be > 0");
  if (config_.lane_feature_dim <= 0)
    throw Error("", "lane_feature_dim", "must be > 0");
}

ScenePrompt PromptBuilder::build(const SceneInput& scene) const
{
  ScenePrompt p;
  // Agents: finite centres, nearest first, capped.
  std::vector<std::pair<double, size_t>> agents;
  for (size_t i = 0; i < scene.agents.size(); ++i)
  {
    const perception::AgentQuery& a = scene.agents[i];
    if (a.feature.size() != static_cast<size_t>(config_.agent_feature_dim))
      throw Error("", "agents[" + std::to_string(i) + "].feature",
                  std::to_string(a.feature.size()) + " floats, expected " + std::to_string(config_.agent_feature_dim));
    if (!a.center.allFinite())
    {
      ++p.skipped_agents;
      continue;
    }
    agents.emplace_back(std::hypot(a.center.x(), a.center.y()), i);
  }
  std::sort(agents.begin(), agents.end(),
            [&](const auto& l, const auto& r)
            {
              if (l.first != r.first)
                return l.first < r.first;
              return scene.agents[l.second].track_id < scene.agents[r.second].track_id;
            });
  if (agents.size() > static_cast<size_t>(config_.max_agents))
    agents.resize(static_cast<size_t>(config_.max_agents));
  std::vector<const std::vector<float>*> rows;
  for (const auto& a : agents)
  {
    p.agent_index.push_back(a.second);
    rows.push_back(&scene.agents[a.second].feature);
  }
  p.agent_features = featureRows(rows, config_.agent_feature_dim);

  std::vector<std::pair<double, size_t>> lanes;
  for (size_t i = 0; i < scene.lanes.size(); ++i)
  {
    const perception::LaneQuery& l = scene.lanes[i];
    if (l.feature.size() != static_cast<size_t>(config_.lane_feature_dim))
      throw Error("", "lanes[" + std::to_string(i) + "].feature",
                  std::to_string(l.feature.size()) + " floats, expected " + std::to_string(config_.lane_feature_dim));
    const double d = laneDistance(l);
    if (!std::isfinite(d))
    {
      ++p.skipped_lanes;
      continue;
    }
    lanes.emplace_back(d, i);
  }
  std::stable_sort(lanes.begin(), lanes.end(), [](const auto& l, const auto& r) { return l.first < r.first; });
  if (lanes.size() > static_cast<size_t>(config_.max_lanes))
    lanes.resize(static_cast<size_t>(config_.max_lanes));
  rows.clear();
  for (const auto& l : lanes)
  {
    p.lane_index.push_back(l.second);
    rows.push_back(&scene.lanes[l.second].feature);
  }
  p.lane_features = featureRows(rows, config_.lane_feature_dim);

  // Text.
  std::string head = "<|im_start|>user\nrole: ";
  if (role_ == Role::kInfrastructure)
  {
    if (!scene.grounding)
      throw Error("", "grounding", "the infrastructure prompt needs the ego pose in its frame");
    const EgoGrounding& g = *scene.grounding;
    head += "roadside. ego pose in the roadside frame: x " + fixed(finiteOrThrow(g.x, "grounding.x"), 1) + " m, y " +
            fixed(finiteOrThrow(g.y, "grounding.y"), 1) + " m, yaw " + fixed(finiteOrThrow(g.yaw, "grounding.yaw"), 2) +
            " rad.";
  }
  else
  {
    head += "ego.";
  }
  const int cmd = static_cast<int>(scene.command);
  if (cmd < 0 || cmd > 2)
    throw Error("", "command", "value " + std::to_string(cmd) + " is not LEFT, STRAIGHT or RIGHT");
  head += " command: " + data::drivingCommandName(scene.command) + ". ego speed " +
          fixed(finiteOrThrow(scene.ego.speed, "ego.speed"), 1) + " m/s, acceleration " +
          fixed(finiteOrThrow(scene.ego.acceleration, "ego.acceleration"), 1) + " m/s2, yaw rate " +
          fixed(finiteOrThrow(scene.ego.yaw_rate, "ego.yaw_rate"), 2) + " rad/s.\nagents:";
  const std::string middle = "\nlanes:";
  const std::string tail = role_ == Role::kInfrastructure
                               ? "\nadvise the ego vehicle.<|im_end|>\n<|im_start|>assistant\n"
                               : "\nplan the ego trajectory.<|im_end|>\n<|im_start|>assistant\n";
  p.head = encode(tokenizer_, head);
  p.middle = encode(tokenizer_, middle);
  p.tail = encode(tokenizer_, tail);
  p.text = head + "<agents:" + std::to_string(agents.size()) + ">" + middle + "<lanes:" + std::to_string(lanes.size()) +
           ">" + tail;

  PromptLayout& L = p.layout;
  L.agents_begin = static_cast<int64_t>(p.head.size());
  L.agents_count = static_cast<int64_t>(agents.size());
  L.lanes_begin = L.agents_begin + L.agents_count + static_cast<int64_t>(p.middle.size());
  L.lanes_count = static_cast<int64_t>(lanes.size());
  L.length = L.lanes_begin + L.lanes_count + static_cast<int64_t>(p.tail.size());
  L.summary = {L.agents_begin + L.agents_count - 1, L.lanes_begin + L.lanes_count - 1, L.length - 1};
  return p;
}

std::vector<nn::Segment> promptSegments(const ScenePrompt& prompt, const torch::Tensor& agent_tokens,
                                        const torch::Tensor& lane_tokens)
{
  const PromptLayout& L = prompt.layout;
  if (L.agents_count > 0 &&
      (!agent_tokens.defined() || agent_tokens.dim() != 2 || agent_tokens.size(0) != L.agents_count))
    throw Error("", "agent_tokens", "expected [" + std::to_string(L.agents_count) + ", hidden]");
  if (L.lanes_count > 0 && (!lane_tokens.defined() || lane_tokens.dim() != 2 || lane_tokens.size(0) != L.lanes_count))
    throw Error("", "lane_tokens", "expected [" + std::to_string(L.lanes_count) + ", hidden]");
  std::vector<nn::Segment> s;
  if (!prompt.head.empty())
    s.push_back(nn::Segment::fromTokens(prompt.head));
  if (L.agents_count > 0)
    s.push_back(nn::Segment::fromEmbeddings(agent_tokens));
  if (!prompt.middle.empty())
    s.push_back(nn::Segment::fromTokens(prompt.middle));
  if (L.lanes_count > 0)
    s.push_back(nn::Segment::fromEmbeddings(lane_tokens));
  if (!prompt.tail.empty())
    s.push_back(nn::Segment::fromTokens(prompt.tail));
  return s;
}

PromptBatch assembleBatch(const std::vector<ScenePrompt>& prompts, const std::vector<torch::Tensor>& agent_tokens,
                          const std::vector<torch::Tensor>& lane_tokens, const nn::Qwen2Weights& weights,
                          const std::vector<torch::Tensor>& appended)
{
  if (prompts.empty())
    throw Error("", "prompts", "empty batch");
  if (agent_tokens.size() != prompts.size() || lane_tokens.size() != prompts.size() ||
      (!appended.empty() && appended.size() != prompts.size()))
    throw Error("", "agent_tokens", "one entry per prompt expected");
  const int64_t h = weights.config().hidden_size;
  auto textRows = [&](const std::vector<int64_t>& ids) { return weights.embed(torch::tensor(ids, torch::kInt64)); };
  std::vector<torch::Tensor> rows;
  PromptBatch batch;
  int64_t t_max = 0;
  for (size_t b = 0; b < prompts.size(); ++b)
  {
    const ScenePrompt& p = prompts[b];
    std::vector<torch::Tensor> parts;
    const std::string field = "prompts[" + std::to_string(b) + "]";
    if (!p.head.empty())
      parts.push_back(textRows(p.head));
    if (p.layout.agents_count > 0)
    {
      if (agent_tokens[b].dim() != 2 || agent_tokens[b].size(0) != p.layout.agents_count ||
          agent_tokens[b].size(1) != h)
        throw Error("", "agent_tokens[" + std::to_string(b) + "]", "wrong shape");
      parts.push_back(agent_tokens[b]);
    }
    if (!p.middle.empty())
      parts.push_back(textRows(p.middle));
    if (p.layout.lanes_count > 0)
    {
      if (lane_tokens[b].dim() != 2 || lane_tokens[b].size(0) != p.layout.lanes_count || lane_tokens[b].size(1) != h)
        throw Error("", "lane_tokens[" + std::to_string(b) + "]", "wrong shape");
      parts.push_back(lane_tokens[b]);
    }
    if (!p.tail.empty())
      parts.push_back(textRows(p.tail));
    if (!appended.empty() && appended[b].defined() && appended[b].size(0) > 0)
    {
      if (appended[b].dim() != 2 || appended[b].size(1) != h)
        throw Error("", "appended[" + std::to_string(b) + "]", "wrong shape");
      parts.push_back(appended[b]);
    }
    rows.push_back(torch::cat(parts, 0));
    batch.lengths.push_back(rows.back().size(0));
    t_max = std::max(t_max, rows.back().size(0));
  }
  const int64_t bsz = static_cast<int64_t>(prompts.size());
  std::vector<torch::Tensor> padded;
  batch.valid = torch::zeros({bsz, t_max}, torch::kBool);
  for (int64_t b = 0; b < bsz; ++b)
  {
    const int64_t n = batch.lengths[static_cast<size_t>(b)];
    padded.push_back(n < t_max ? torch::cat({rows[static_cast<size_t>(b)], torch::zeros({t_max - n, h})}, 0)
                               : rows[static_cast<size_t>(b)]);
    batch.valid[b].narrow(0, 0, n).fill_(true);
  }
  batch.embeds = torch::stack(padded, 0);
  batch.positions = torch::arange(t_max, torch::kInt64).unsqueeze(0).expand({bsz, t_max}).contiguous();
  return batch;
}

}  // namespace model
}  // namespace dh_vlm

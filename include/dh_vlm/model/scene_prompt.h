// Scene tokens and the prompt builder shared by the infrastructure and the ego model: core
// perception structs (agents + lanes from any source), the driving command and the ego state
// in; a prompt of text tokens with placeholder runs for the agent and lane tokens out, the
// runs filled with the projected queries as embedding segments (nn::Segment::fromEmbeddings).
//
// Token layout (one prompt; "[A] x Na" is a run of Na agent embeddings, nearest first, at
// most max_agents; "[L] x Nl" the same for lanes; text in ChatML, tokenized as written):
//
//   infrastructure prompt (fused scene in vehicle_lidar at the vehicle stamp):
//     head   "<|im_start|>user\nrole: roadside. ego pose in the roadside frame: x X m, y Y m,
//             yaw W rad. command: C. ego speed S m/s, acceleration A m/s2, yaw rate R rad/s.
//             \nagents:"
//     [A] x Na   (fused agent features, kFusedFeatureDim wide)
//     middle "\nlanes:"
//     [L] x Nl   (lane features, kLaneFeatureDim wide)
//     tail   "\nadvise the ego vehicle.<|im_end|>\n<|im_start|>assistant\n"
//   HLA pools every prompt position (padding excluded); the advice is generated after the
//   last tail token, continuing the prompt's KV cache.
//
//   ego prompt (own perception in vehicle_lidar):
//     head   "<|im_start|>user\nrole: ego. command: C. ego speed S m/s, acceleration A m/s2,
//             yaw rate R rad/s.\nagents:"
//     [A] x Na   (agent features, kAgentFeatureDim wide)
//     middle "\nlanes:"  [L] x Nl   tail "\nplan the ego trajectory.<|im_end|>\n<|im_start|>assistant\n"
//   pass 1 runs this prompt (T tokens) into the KV cache. IDLE reads the pass-1 final-norm
//   states at the summary positions (PromptLayout::summary): the last agent token, the last
//   lane token, the last prompt token T-1 (an empty run gives the text token before it). Pass 2
//   appends the refined latent tokens (one per summary position) at positions T .. T+P-1 and
//   the learned planning query at T+P; the planner reads the planning query's pass-2 state.
//   Ego-only mode: the planner reads the pass-1 state at T-1 (the planning state).
//
// Numbers in the text: one decimal (yaw rate two), "-0.0" written as "0.0". Agents are ordered
// by BEV distance of their centre from the frame origin (ties by track id); lanes by the BEV
// distance of their nearest centreline point (LaneQuery::distance when the centreline is
// empty). An agent with a non-finite centre or a lane without finite points is left out and
// counted; a feature of the wrong length or a non-finite ego state is an error naming it.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include <torch/types.h>
#include <torch/utils.h>

#include "dh_vlm/data/planning_labels.h"
#include "dh_vlm/nn/qwen2_weights.h"
#include "dh_vlm/perception/agent_query.h"
#include "dh_vlm/perception/lane_query.h"
#include "dh_vlm/text/tokenizer.h"

namespace dh_vlm
{
namespace model
{
enum class Role
{
  kInfrastructure,
  kEgo
};
const char* roleName(Role role);  // "infrastructure", "ego"
// Parses roleName's spelling; throws dh_vlm::Error(source, "role", ...).
Role parseRole(const std::string& name, const std::string& source);

struct EgoState
{
  double speed = 0.0;         // m/s along the heading
  double acceleration = 0.0;  // m/s^2 along the heading
  double yaw_rate = 0.0;      // rad/s, counter-clockwise positive
};

// Ego pose in the infrastructure frame ("ego grounding"): the vehicle_lidar origin and
// heading in infrastructure_lidar (m, m, rad).
struct EgoGrounding
{
  double x = 0.0;
  double y = 0.0;
  double yaw = 0.0;
};

struct SceneInput
{
  // Agents in the prompt's frame (vehicle_lidar); feature length = the role's agent width.
  std::vector<perception::AgentQuery> agents;
  std::vector<perception::LaneQuery> lanes;
  data::DrivingCommand command = data::DrivingCommand::kStraight;
  EgoState ego;
  // Required by the infrastructure prompt, ignored by the ego prompt.
  std::optional<EgoGrounding> grounding;
};

struct PromptConfig
{
  int max_agents = 32;        // nearest kept
  int max_lanes = 16;         // nearest kept
  int agent_feature_dim = 0;  // kFusedFeatureDim (infrastructure) or kAgentFeatureDim (ego)
  int lane_feature_dim = perception::kLaneFeatureDim;
};

// Positions (token indices from 0) in one prompt.
struct PromptLayout
{
  int64_t length = 0;
  int64_t agents_begin = 0, agents_count = 0;
  int64_t lanes_begin = 0, lanes_count = 0;
  // IDLE's pass-1 positions: last agent token, last lane token, last prompt token.
  std::vector<int64_t> summary;
  int64_t last() const
  {
    return length - 1;
  }
};

struct ScenePrompt
{
  std::vector<int64_t> head, middle, tail;  // text token runs around the two placeholder runs
  torch::Tensor agent_features;             // [Na, agent_feature_dim] fp32, nearest first
  torch::Tensor lane_features;              // [Nl, lane_feature_dim] fp32, nearest first
  std::vector<size_t> agent_index;          // input index of each agent slot
  std::vector<size_t> lane_index;           // input index of each lane slot
  int64_t skipped_agents = 0;               // non-finite centre
  int64_t skipped_lanes = 0;                // no finite centreline point
  std::string text;                         // the prompt text with "<agents:N>", "<lanes:N>" markers (logs)
  PromptLayout layout;
};

class PromptBuilder
{
public:
  PromptBuilder(Role role, text::Tokenizer tokenizer, const PromptConfig& config);
  ScenePrompt build(const SceneInput& scene) const;
  Role role() const
  {
    return role_;
  }
  const PromptConfig& config() const
  {
    return config_;
  }
  const text::Tokenizer& tokenizer() const
  {
    return tokenizer_;
  }

private:
  Role role_;
  text::Tokenizer tokenizer_;
  PromptConfig config_;
};

// The prompt's segments for Qwen2Plan / Qwen2Weights: head tokens, agent_tokens [Na, H],
// middle, lane_tokens [Nl, H], tail (empty runs left out). Throws naming the tensor when a
// row count differs from the prompt's.
std::vector<nn::Segment> promptSegments(const ScenePrompt& prompt, const torch::Tensor& agent_tokens,
                                        const torch::Tensor& lane_tokens);

// A right-padded batch for the differentiable forward (Qwen2Weights::forward).
struct PromptBatch
{
  torch::Tensor embeds;     // [B, T, H] fp32
  torch::Tensor positions;  // [B, T] int64 (0.. per row; padding continues the count)
  torch::Tensor valid;      // [B, T] bool
  std::vector<int64_t> lengths;
};

// Embeds each prompt (text rows from `weights`' table, differentiable; the agent and lane runs
// from agent_tokens[b] [Na_b, H] and lane_tokens[b] [Nl_b, H]), then appends appended[b]
// [n_b, H] when given (the pass-2 tokens of a full recompute), and pads on the right.
PromptBatch assembleBatch(const std::vector<ScenePrompt>& prompts, const std::vector<torch::Tensor>& agent_tokens,
                          const std::vector<torch::Tensor>& lane_tokens, const nn::Qwen2Weights& weights,
                          const std::vector<torch::Tensor>& appended = {});

}  // namespace model
}  // namespace dh_vlm

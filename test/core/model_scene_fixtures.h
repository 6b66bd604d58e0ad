// Fixtures of the prompt, ego, infra and folder tests (h4): small model configurations built in
// code, so that every test runs in well under a second, and synthetic scenes.
#pragma once

#include <random>
#include <string>

#include "dh_vlm/fusion/query_fusion.h"
#include "dh_vlm/model/model_folder.h"

namespace dh_vlm
{
namespace model
{
namespace test
{
inline std::string testTokenizer()
{
  return std::string(DH_VLM_TEST_DATA_DIR) + "/tokenizer/tokenizer.json";  // 512 ids
}

inline std::string configDir()
{
  return std::string(DH_VLM_TEST_DATA_DIR) + "/../../config/models";
}

inline nn::ModelConfig smallLlm(int64_t layers, int64_t hidden = 64)
{
  nn::ModelConfig c;
  c.name = "small";
  c.hidden_size = hidden;
  c.num_hidden_layers = layers;
  c.num_attention_heads = 4;
  c.num_key_value_heads = 2;
  c.intermediate_size = 2 * hidden;
  c.vocab_size = 512;
  c.rope_theta = 10000.0;
  c.tie_word_embeddings = true;
  return c;
}

inline DhVlmConfig smallInfraConfig(int64_t layers = 5, std::vector<int64_t> taps = {1, 2, 3})
{
  DhVlmConfig c;
  c.name = "infra-small";
  c.role = Role::kInfrastructure;
  c.llm = smallLlm(layers, 64);
  c.tokenizer = testTokenizer();
  c.prompt.max_agents = 6;
  c.prompt.max_lanes = 3;
  c.hla.layers = std::move(taps);
  c.hla.num_latents = 1;
  c.temporal.window = 5;
  c.advice_max_tokens = 8;
  c.finalize("test");
  return c;
}

inline DhVlmConfig smallEgoConfig(int64_t infra_hidden = 64, int64_t guidance_tokens = 1)
{
  DhVlmConfig c;
  c.name = "ego-small";
  c.role = Role::kEgo;
  c.llm = smallLlm(2, 32);
  c.tokenizer = testTokenizer();
  c.prompt.max_agents = 6;
  c.prompt.max_lanes = 3;
  c.idle.infra_hidden = infra_hidden;
  c.idle.num_heads = 2;
  c.guidance_tokens = guidance_tokens;
  c.activation.size_x_m = 16;
  c.activation.size_y_m = 16;
  c.activation.x_min_m = -8;
  c.activation.y_min_m = -8;
  c.activation.resolution_m = 1.0;
  c.activation.channels = 4;
  c.activation.upsample_stages = 2;
  c.finalize("test");
  return c;
}

inline SceneInput scene(int agents, int lanes, int feature_dim, bool grounding, uint64_t seed)
{
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> pos(-40.0, 40.0);
  std::normal_distribution<float> feat(0.0f, 1.0f);
  SceneInput s;
  for (int i = 0; i < agents; ++i)
  {
    perception::AgentQuery a;
    a.track_id = i;
    a.center = Eigen::Vector3d(pos(rng), pos(rng), 0.0);
    a.feature.resize(static_cast<size_t>(feature_dim));
    for (float& f : a.feature)
      f = feat(rng);
    s.agents.push_back(a);
  }
  for (int i = 0; i < lanes; ++i)
  {
    perception::LaneQuery l;
    const double x = pos(rng), y = pos(rng);
    for (int k = 0; k < perception::kLanePoints; ++k)
      l.centerline.emplace_back(x + k, y, 0.0);
    l.feature.resize(perception::kLaneFeatureDim);
    for (float& f : l.feature)
      f = feat(rng);
    s.lanes.push_back(l);
  }
  s.command = data::DrivingCommand::kRight;
  s.ego = {6.0, 0.5, -0.1};
  if (grounding)
    s.grounding = EgoGrounding{3.0, -4.0, 0.5};
  return s;
}

// The cooperative residual projections start at zero (ego_model.h), so a fresh model plans
// the same with and without guidance; tests that need the guidance to reach the heads give
// them seeded values, as stage 3 would.
inline void randomiseCooperativeResidual(EgoModel& ego, uint64_t seed)
{
  torch::NoGradGuard ng;
  auto gen = at::detail::createCPUGenerator(seed);
  for (auto& [name, t] : ego.heads().named("coop_residual\\..*"))
    t.copy_(torch::randn(t.sizes(), gen) * 0.2);
}

}  // namespace test
}  // namespace model
}  // namespace dh_vlm

// The bench_dhvlm tool as a function (the tool parses its flags into BenchDhvlmOptions and
// prints the JSON): speed and memory of the DH-VLM infrastructure and ego models on seeded
// random weights of real shapes (or model folders), on a synthetic scene of N agents and M
// lanes. Infrastructure frame ms (forward + HLA + G), advice generation ms, ego frame ms split
// into pass 1, IDLE, pass 2, planner + activation, the ego-only frame, guidance bytes per
// encoding, signing and verifying ms, parameter counts per part, the ego's peak RSS (measured
// before the infrastructure model is loaded) and the peak RSS. Times: best of the repetitions.
// Errors name "infrastructure model", "ego model", "weights", "compute dtype",
// "infrastructure architecture", "ego architecture", "infrastructure storage", "ego storage".
#pragma once

#include <cstdint>
#include <string>

#include <nlohmann/json.hpp>

namespace dh_vlm
{
namespace model
{
struct BenchDhvlmOptions
{
  // Per side exactly one: a shape (tiny | qwen2.5-7b for the infrastructure, tiny |
  // qwen2.5-0.5b for the ego, or a DH-VLM YAML) with random_weights, or a model folder.
  std::string infra_arch, ego_arch;
  std::string infra_model, ego_model;
  bool random_weights = false;  // needed with an arch, and only with one
  int agents = 32, lanes = 16;  // of the synthetic scene
  int gen_tokens = 32;          // advice tokens generated at most (>= 1)
  std::string dtype = "f32";    // compute: f32 | bf16 | int8 (int8 storage on both sides, f32 compute)
  // Weight storage per side (f32 | f16 | bf16 | int8); "": a model folder's inference_storage,
  // else f32, bf16 above 2B parameters.
  std::string infra_storage, ego_storage;
  int threads = 2;  // reported only: the caller sets the compute threads (configureToolProcess)
  int repeat = 0;   // timed repetitions, best kept; 0: 5 (1 above 2B parameters)
  uint64_t seed = 1;
};

// infra_arch, ego_arch, agents, lanes, dtype, infra_storage, ego_storage, threads,
// infra_prompt_tokens, ego_prompt_tokens, infra_frame_ms, advice_ms, advice_tokens,
// advice_ms_per_token, ego_frame_ms, ego_pass1_ms, ego_idle_ms, ego_pass2_ms, ego_heads_ms,
// ego_idle_pass2_over_pass1, ego_only_frame_ms, guidance_bytes (per encoding: payload,
// message), guidance_sign_ms, guidance_verify_ms, guidance_dim, params (per part),
// coop_waypoint_10, ego_peak_rss_mb, peak_rss_mb, repeat (ego, infra).
nlohmann::json runBenchDhvlm(const BenchDhvlmOptions& options);

}  // namespace model
}  // namespace dh_vlm

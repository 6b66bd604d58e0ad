// bench_dhvlm: speed and memory of the DH-VLM models (infrastructure and ego) on random
// weights of real shapes (or model folders), on a synthetic scene of N agents and M lanes.
// Prints one JSON line: infrastructure frame ms (forward + HLA + G), advice generation ms,
// ego frame ms split into pass 1, IDLE, pass 2, planner + activation, the ego-only frame,
// guidance bytes per encoding, parameter counts per part, the ego process RSS (measured
// before the infrastructure model is loaded) and the peak RSS. Times: best of --repeat runs.
//
//   rosrun dh_vlm bench_dhvlm --infra-arch tiny|qwen2.5-7b --ego-arch tiny|qwen2.5-0.5b --random-weights
//                             --agents N --lanes M --json      (--help: all flags)
#include <sys/resource.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <random>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "cli.h"
#include "dh_vlm/common/error.h"
#include "dh_vlm/common/package_paths.h"
#include "dh_vlm/fusion/query_fusion.h"
#include "dh_vlm/model/guidance_codec.h"
#include "dh_vlm/model/model_folder.h"
#include "dh_vlm/nn/compute_options.h"
#include "dh_vlm/nn/runtime.h"

namespace fs = std::filesystem;
namespace model = dh_vlm::model;
namespace nn = dh_vlm::nn;
using Clock = std::chrono::steady_clock;

namespace
{
double ms(Clock::time_point t0)
{
  return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
}

double peakRssMb()
{
  struct rusage u;
  getrusage(RUSAGE_SELF, &u);
  return static_cast<double>(u.ru_maxrss) / 1024.0;
}

// tiny: our YAML; a Qwen2.5 shape: its backbone YAML with the role's defaults; a path: our YAML.
model::DhVlmConfig archConfig(const std::string& arch, model::Role role, const std::string& flag)
{
  if (arch == "tiny")
    return model::loadDhVlmConfig(dh_vlm::findModelConfig(
        role == model::Role::kInfrastructure ? "dhvlm-infra-tiny.yaml" : "dhvlm-ego-tiny.yaml", flag));
  if (arch == "qwen2.5-7b" || arch == "qwen2.5-0.5b")
  {
    const nn::ModelConfig llm = nn::loadModelConfig(dh_vlm::findModelConfig(arch + ".yaml", flag));
    model::DhVlmConfig c;
    c.name = std::string("dhvlm-") + model::roleName(role) + "-" + arch;
    c.role = role;
    c.llm = llm;
    c.tokenizer = dh_vlm::findModelConfig("dhvlm_tokenizer/tokenizer.json", flag);
    c.hla.layers = model::defaultLayerSet(llm.num_hidden_layers);
    c.idle.infra_hidden = 1;  // set from the infrastructure model below
    c.finalize(arch);
    return c;
  }
  return model::loadDhVlmConfig(arch);
}

// A synthetic scene: agents uniformly within 60 m with random features, lanes as straight
// 20 m centrelines at random offsets.
model::SceneInput syntheticScene(int agents, int lanes, int feature_dim, bool grounding, uint64_t seed)
{
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> pos(-60.0, 60.0);
  std::normal_distribution<float> feat(0.0f, 0.5f);
  model::SceneInput s;
  for (int i = 0; i < agents; ++i)
  {
    dh_vlm::perception::AgentQuery a;
    a.track_id = i;
    a.center = Eigen::Vector3d(pos(rng), pos(rng), -1.0);
    a.feature.resize(static_cast<size_t>(feature_dim));
    for (float& f : a.feature)
      f = feat(rng);
    s.agents.push_back(a);
  }
  for (int i = 0; i < lanes; ++i)
  {
    dh_vlm::perception::LaneQuery l;
    l.lane_id = "lane" + std::to_string(i);
    const double x0 = pos(rng), y0 = pos(rng);
    for (int k = 0; k < dh_vlm::perception::kLanePoints; ++k)
      l.centerline.emplace_back(x0 + 2.0 * k, y0, 0.0);
    l.feature.resize(dh_vlm::perception::kLaneFeatureDim);
    for (float& f : l.feature)
      f = feat(rng);
    s.lanes.push_back(l);
  }
  s.command = dh_vlm::data::DrivingCommand::kLeft;
  s.ego = {8.3, -0.4, 0.05};
  if (grounding)
    s.grounding = model::EgoGrounding{12.5, -30.2, 1.57};
  return s;
}

torch::ScalarType storageFor(const std::string& flag, const std::string& name, const nn::ModelConfig& llm)
{
  if (!name.empty())
    return nn::parseDtype(name, flag);
  return llm.parameterCount() > 2000000000 ? torch::kBFloat16 : torch::kFloat32;  // 7B: 15 GB in bf16
}

template <typename Fn>
double best(int reps, Fn&& fn)
{
  double b = 1e30;
  for (int r = 0; r < reps; ++r)
  {
    const auto t0 = Clock::now();
    fn();
    b = std::min(b, ms(t0));
  }
  return b;
}

}  // namespace

int main(int argc, char** argv)
{
  CLI::App app("Speed and memory of the DH-VLM infrastructure and ego models: one JSON line.", "bench_dhvlm");
  dh_vlm::tools::configureApp(app);
  std::string infra_arch, ego_arch, infra_model, ego_model, dtype = "f32", infra_storage, ego_storage;
  bool random_weights = false, json = false;
  long long agents = 32, lanes = 16, threads = 2, repeat = 0, gen_tokens = 32;
  unsigned long long seed = 1;
  app.add_option("--infra-arch", infra_arch, "tiny | qwen2.5-7b | DHVLM.yaml (with --random-weights)");
  app.add_option("--ego-arch", ego_arch, "tiny | qwen2.5-0.5b | DHVLM.yaml (with --random-weights)");
  app.add_option("--infra-model", infra_model, "infrastructure model folder (instead of --infra-arch)");
  app.add_option("--ego-model", ego_model, "ego model folder (instead of --ego-arch)");
  app.add_flag("--random-weights", random_weights, "seeded random backbones and heads of the given archs");
  app.add_option("--agents", agents, "agents in the synthetic scene (>= 0)")->check(dh_vlm::tools::integerIn(0, 4096));
  app.add_option("--lanes", lanes, "lanes in the synthetic scene (>= 0)")->check(dh_vlm::tools::integerIn(0, 4096));
  app.add_option("--gen-tokens", gen_tokens, "advice tokens generated at most (>= 1)")
      ->check(dh_vlm::tools::integerIn(1, 4096));
  app.add_option("--dtype", dtype, "compute precision")->check(CLI::IsMember({"f32", "bf16"}));
  app.add_option("--infra-storage", infra_storage, "infrastructure weight storage (default f32; bf16 above 2B)")
      ->check(CLI::IsMember({"f32", "f16", "bf16"}));
  app.add_option("--ego-storage", ego_storage, "ego weight storage (default f32; bf16 above 2B)")
      ->check(CLI::IsMember({"f32", "f16", "bf16"}));
  app.add_option("--threads", threads, "compute threads (>= 1)")->check(dh_vlm::tools::integerIn(1, 256));
  app.add_option("--repeat", repeat, "timed repetitions, best kept (default 5; 1 above 2B parameters)")
      ->check(dh_vlm::tools::integerIn(1));
  app.add_option("--seed", seed, "seed of the weights and the scene");
  app.add_flag("--json", json, "one JSON line (default: indented)");
  if (const auto code = dh_vlm::tools::parseCommandLine(app, argc, argv))
    return *code;
  nn::configureToolProcess(argv, static_cast<int>(threads));
  try
  {
    if (infra_arch.empty() == infra_model.empty())
      throw dh_vlm::Error("", "--infra-arch", "give exactly one of --infra-arch and --infra-model");
    if (ego_arch.empty() == ego_model.empty())
      throw dh_vlm::Error("", "--ego-arch", "give exactly one of --ego-arch and --ego-model");
    if (random_weights != (!infra_arch.empty() || !ego_arch.empty()))
      throw dh_vlm::Error("", "--random-weights", "needed with --infra-arch / --ego-arch, and only with them");
    nn::ComputeOptions options;
    options.compute = nn::parseDtype(dtype, "--dtype");

    // Configs first: the ego's IDLE adapter takes the infrastructure model's width and M.
    model::DhVlmConfig infra_cfg = infra_model.empty()
                                       ? archConfig(infra_arch, model::Role::kInfrastructure, "--infra-arch")
                                       : model::loadDhVlmConfig(infra_model + "/dhvlm.yaml");
    model::DhVlmConfig ego_cfg = ego_model.empty() ? archConfig(ego_arch, model::Role::kEgo, "--ego-arch")
                                                   : model::loadDhVlmConfig(ego_model + "/dhvlm.yaml");
    if (ego_model.empty())
    {
      ego_cfg.idle.infra_hidden = infra_cfg.llm.hidden_size;
      ego_cfg.guidance_tokens = infra_cfg.hla.num_latents;
      ego_cfg.finalize(ego_cfg.name);
    }
    const int reps_ego = repeat > 0 ? static_cast<int>(repeat) : (ego_cfg.llm.parameterCount() > 2000000000 ? 1 : 5);
    const int reps_infra =
        repeat > 0 ? static_cast<int>(repeat) : (infra_cfg.llm.parameterCount() > 2000000000 ? 1 : 5);

    // ---- ego model alone (its process memory is what a vehicle pays)
    std::unique_ptr<model::EgoModel> ego;
    {
      nn::LoadHeapScope load_heap;
      const torch::ScalarType st = storageFor("--ego-storage", ego_storage, ego_cfg.llm);
      options.storage = st;
      ego = ego_model.empty() ? model::newEgoModel(ego_cfg, "", seed, st) : model::loadEgoModel(ego_model, st);
      ego->buildPlan(options, /*keep_weights=*/false);
    }
    torch::NoGradGuard no_grad;
    const model::SceneInput ego_scene = syntheticScene(static_cast<int>(agents), static_cast<int>(lanes),
                                                       dh_vlm::perception::kAgentFeatureDim, false, seed + 10);
    nn::RunState ego_state = ego->plan().newState();
    auto gen = at::make_generator<at::CPUGeneratorImpl>(seed + 11);
    const torch::Tensor z_stand_in =
        torch::randn({ego->config().guidance_tokens, ego->config().idle.infra_hidden}, gen);
    model::EgoPass1 p1;
    model::IdleOutput refined;
    torch::Tensor s2;
    const double pass1_ms = best(reps_ego, [&] { p1 = ego->pass1(ego_scene, ego_state); });
    const double idle_ms = best(reps_ego, [&] { refined = ego->refine(p1, z_stand_in); });
    const double pass2_ms = best(reps_ego, [&] { s2 = ego->pass2(p1, refined.refined, ego_state); });
    const double heads_ms = best(reps_ego, [&] { ego->headsCooperative(p1, s2); });
    const double coop_ms = best(reps_ego, [&] { ego->runCooperative(ego_scene, z_stand_in, ego_state); });
    const double ego_only_ms = best(reps_ego, [&] { ego->runEgoOnly(ego_scene, ego_state); });
    const double ego_peak_rss = peakRssMb();

    // ---- infrastructure model
    std::unique_ptr<model::InfraModel> infra;
    {
      nn::LoadHeapScope load_heap;
      const torch::ScalarType st = storageFor("--infra-storage", infra_storage, infra_cfg.llm);
      options.storage = st;
      infra = infra_model.empty() ? model::newInfraModel(infra_cfg, "", seed + 100, st)
                                  : model::loadInfraModel(infra_model, st);
      infra->buildPlan(options, /*keep_weights=*/false);
    }
    const model::SceneInput infra_scene = syntheticScene(static_cast<int>(agents), static_cast<int>(lanes),
                                                         dh_vlm::fusion::kFusedFeatureDim, true, seed + 20);
    nn::RunState infra_state = infra->plan().newState();
    model::TemporalWindow window = infra->newWindow();
    model::InfraStep step;
    int64_t frame = 0;
    const double infra_ms = best(reps_infra, [&] { step = infra->step(infra_scene, frame++, infra_state, window); });
    nn::GenerationOptions go;
    go.max_new_tokens = gen_tokens;
    model::InfraAdviceOutput advice;
    const double advice_ms = best(reps_infra, [&] { advice = infra->advise(step, infra_state, go); });

    // Guidance sizes per encoding, and one cooperative ego frame on the real guidance.
    nlohmann::json bytes;
    model::GuidanceMeta meta;
    meta.model_fingerprint = infra->fingerprint();
    meta.layer_indices = infra->config().hla.layers;
    meta.source_stamp = model::GuidanceStamp::fromSec(1.0);
    // A bench-only key (the link is simulated here; the nodelets read theirs from a key file).
    const model::GuidanceKey key = model::makeGuidanceKey(std::vector<uint8_t>(32, 0xb5));
    model::LatentGuidance sent;
    for (auto enc : {model::GuidanceEncoding::Float32, model::GuidanceEncoding::Float16, model::GuidanceEncoding::Int8})
    {
      const model::LatentGuidance g = model::encodeGuidance(step.z_inf, enc, meta, key);
      bytes[model::encodingName(enc)] = {{"payload", g.payload.size()}, {"message", model::guidanceSerializedBytes(g)}};
      if (enc == model::GuidanceEncoding::Float16)
        sent = g;
    }
    ego->setGuidanceSource(meta.model_fingerprint, meta.layer_indices);
    // Signing (encode + HMAC) and verifying (HMAC + checks + decode + replay window) one
    // float16 message; a fresh verifier per run so that the replay window accepts it.
    const double sign_ms =
        best(reps_ego, [&] { sent = model::encodeGuidance(step.z_inf, model::GuidanceEncoding::Float16, meta, key); });
    model::GuidanceDecodeResult received;
    const double verify_ms = best(reps_ego,
                                  [&]
                                  {
                                    model::GuidanceVerifier verifier(key, ego->guidanceExpectation());
                                    received = verifier.verify(sent);
                                  });
    if (!received.ok())
      throw dh_vlm::Error("", "guidance", "the ego refused the infrastructure's guidance: " + received.reason);
    const model::EgoOutput coop = ego->runCooperative(ego_scene, received.z, ego_state);

    auto headCount = [](const model::DhVlmModel& m, const char* re) { return m.heads().parameterCount(re); };
    nlohmann::json j;
    j["infra_arch"] = infra->config().name;
    j["ego_arch"] = ego->config().name;
    j["agents"] = agents;
    j["lanes"] = lanes;
    j["dtype"] = nn::dtypeName(options.compute);
    j["infra_storage"] = nn::dtypeName(infra->plan().storage());
    j["ego_storage"] = nn::dtypeName(ego->plan().storage());
    j["threads"] = threads;
    j["infra_prompt_tokens"] = step.prompt.layout.length;
    j["ego_prompt_tokens"] = p1.prompt.layout.length;
    j["infra_frame_ms"] = infra_ms;
    j["advice_ms"] = advice_ms;
    j["advice_tokens"] = advice.tokens.size();
    j["advice_ms_per_token"] = advice_ms / static_cast<double>(std::max<size_t>(1, advice.tokens.size()));
    j["ego_frame_ms"] = coop_ms;
    j["ego_pass1_ms"] = pass1_ms;
    j["ego_idle_ms"] = idle_ms;
    j["ego_pass2_ms"] = pass2_ms;
    j["ego_heads_ms"] = heads_ms;
    j["ego_idle_pass2_over_pass1"] = (idle_ms + pass2_ms) / pass1_ms;
    j["ego_only_frame_ms"] = ego_only_ms;
    j["guidance_bytes"] = bytes;
    j["guidance_sign_ms"] = sign_ms;
    j["guidance_verify_ms"] = verify_ms;
    j["guidance_dim"] = step.z_inf.numel();
    j["params"] = {{"infra_backbone", infra->backboneParameters()},
                   {"infra_projectors", headCount(*infra, "(agent|lane)_projector\\..*")},
                   {"infra_hla", headCount(*infra, "hla\\..*")},
                   {"infra_temporal", headCount(*infra, "temporal\\..*")},
                   {"ego_backbone", ego->backboneParameters()},
                   {"ego_projectors", headCount(*ego, "(agent|lane)_projector\\..*")},
                   {"ego_idle", headCount(*ego, "idle\\..*")},
                   {"ego_planner", headCount(*ego, "planner\\..*")},
                   {"ego_activation", headCount(*ego, "activation\\..*")},
                   {"ego_plan_query", headCount(*ego, "plan_query\\..*")}};
    j["coop_waypoint_10"] = {coop.plan.waypoints[0][9][0].item<double>(), coop.plan.waypoints[0][9][1].item<double>()};
    j["ego_peak_rss_mb"] = ego_peak_rss;
    j["peak_rss_mb"] = peakRssMb();
    j["repeat"] = {{"ego", reps_ego}, {"infra", reps_infra}};
    std::cout << (json ? j.dump() : j.dump(2)) << std::endl;
  }
  catch (const std::exception& e)
  {
    std::cerr << "bench_dhvlm: " << e.what() << "\n";
    return 1;
  }
  return 0;
}

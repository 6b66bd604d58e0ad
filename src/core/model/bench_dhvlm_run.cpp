// The bench_dhvlm tool's run (bench_dhvlm_run.h).
#include "dh_vlm/model/bench_dhvlm_run.h"

#include <sys/resource.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <memory>
#include <random>
#include <vector>

#include "dh_vlm/common/error.h"
#include "dh_vlm/common/package_paths.h"
#include "dh_vlm/fusion/query_fusion.h"
#include "dh_vlm/model/guidance_codec.h"
#include "dh_vlm/model/model_folder.h"
#include "dh_vlm/nn/compute_options.h"
#include "dh_vlm/nn/runtime.h"

namespace dh_vlm
{
namespace model
{
namespace
{
using Clock = std::chrono::steady_clock;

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

// `field` names the architecture in errors. tiny: our YAML; a Qwen2.5 shape: its backbone YAML with the role's
// defaults; a path: our YAML.
DhVlmConfig archConfig(const std::string& arch, Role role, const std::string& field)
{
  if (arch == "tiny")
    return loadDhVlmConfig(
        findModelConfig(role == Role::kInfrastructure ? "dhvlm-infra-tiny.yaml" : "dhvlm-ego-tiny.yaml", field));
  if (arch == "qwen2.5-7b" || arch == "qwen2.5-0.5b")
  {
    const nn::ModelConfig llm = nn::loadModelConfig(findModelConfig(arch + ".yaml", field));
    DhVlmConfig c;
    c.name = std::string("dhvlm-") + roleName(role) + "-" + arch;
    c.role = role;
    c.llm = llm;
    c.tokenizer = findModelConfig("dhvlm_tokenizer/tokenizer.json", field);
    c.hla.layers = defaultLayerSet(llm.num_hidden_layers);
    c.idle.infra_hidden = 1;  // set from the infrastructure model below
    c.finalize(arch);
    return c;
  }
  return loadDhVlmConfig(arch);
}

// A synthetic scene: agents uniformly within 60 m with random features, lanes as straight
// 20 m centrelines at random offsets.
SceneInput syntheticScene(int agents, int lanes, int feature_dim, bool grounding, uint64_t seed)
{
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> pos(-60.0, 60.0);
  std::normal_distribution<float> feat(0.0f, 0.5f);
  SceneInput s;
  for (int i = 0; i < agents; ++i)
  {
    perception::AgentQuery a;
    a.track_id = i;
    a.center = Eigen::Vector3d(pos(rng), pos(rng), -1.0);
    a.feature.resize(static_cast<size_t>(feature_dim));
    for (float& f : a.feature)
      f = feat(rng);
    s.agents.push_back(a);
  }
  for (int i = 0; i < lanes; ++i)
  {
    perception::LaneQuery l;
    l.lane_id = "lane" + std::to_string(i);
    const double x0 = pos(rng), y0 = pos(rng);
    for (int k = 0; k < perception::kLanePoints; ++k)
      l.centerline.emplace_back(x0 + 2.0 * k, y0, 0.0);
    l.feature.resize(perception::kLaneFeatureDim);
    for (float& f : l.feature)
      f = feat(rng);
    s.lanes.push_back(l);
  }
  s.command = data::DrivingCommand::kLeft;
  s.ego = {8.3, -0.4, 0.05};
  if (grounding)
    s.grounding = EgoGrounding{12.5, -30.2, 1.57};
  return s;
}

// The storage asked for, else the mode's (int8 for the int8 compute mode), else the config's
// inference_storage (a model folder's), else by size.
torch::ScalarType storageFor(const std::string& field, const std::string& name, const DhVlmConfig& config,
                             bool int8_mode)
{
  if (!name.empty())
    return nn::parseDtype(name, field);
  if (int8_mode)
    return torch::kInt8;
  if (!config.inference_storage.empty())
    return nn::parseDtype(config.inference_storage, field);
  return config.llm.parameterCount() > 2000000000 ? torch::kBFloat16 : torch::kFloat32;  // 7B: 15 GB in bf16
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

int repetitions(int repeat, const nn::ModelConfig& llm)
{
  return repeat > 0 ? repeat : (llm.parameterCount() > 2000000000 ? 1 : 5);
}

struct Configs
{
  DhVlmConfig infra, ego;
};

// Configs first: the ego's IDLE adapter takes the infrastructure model's width and M.
Configs configs(const BenchDhvlmOptions& o)
{
  Configs c;
  c.infra = o.infra_model.empty() ? archConfig(o.infra_arch, Role::kInfrastructure, "infrastructure architecture")
                                  : loadDhVlmConfig(o.infra_model + "/dhvlm.yaml");
  c.ego = o.ego_model.empty() ? archConfig(o.ego_arch, Role::kEgo, "ego architecture")
                              : loadDhVlmConfig(o.ego_model + "/dhvlm.yaml");
  if (o.ego_model.empty())
  {
    c.ego.idle.infra_hidden = c.infra.llm.hidden_size;
    c.ego.guidance_tokens = c.infra.hla.num_latents;
    c.ego.finalize(c.ego.name);
  }
  return c;
}

// The ego model's stages on the scene, with a random stand-in for the guidance.
struct EgoTimes
{
  double pass1_ms = 0.0, idle_ms = 0.0, pass2_ms = 0.0, heads_ms = 0.0, coop_ms = 0.0, ego_only_ms = 0.0;
  int64_t prompt_tokens = 0;
};

EgoTimes timeEgo(EgoModel& ego, const SceneInput& scene, nn::RunState& state, uint64_t seed, int reps)
{
  EgoTimes t;
  auto gen = at::make_generator<at::CPUGeneratorImpl>(seed + 11);
  const torch::Tensor z_stand_in = torch::randn({ego.config().guidance_tokens, ego.config().idle.infra_hidden}, gen);
  EgoPass1 p1;
  IdleOutput refined;
  torch::Tensor s2;
  t.pass1_ms = best(reps, [&] { p1 = ego.pass1(scene, state); });
  t.idle_ms = best(reps, [&] { refined = ego.refine(p1, z_stand_in); });
  t.pass2_ms = best(reps, [&] { s2 = ego.pass2(p1, refined.refined, state); });
  t.heads_ms = best(reps, [&] { ego.headsCooperative(p1, s2); });
  t.coop_ms = best(reps, [&] { ego.runCooperative(scene, z_stand_in, state); });
  t.ego_only_ms = best(reps, [&] { ego.runEgoOnly(scene, state); });
  t.prompt_tokens = p1.prompt.layout.length;
  return t;
}

// Guidance sizes per encoding, signing (encode + HMAC) and verifying (HMAC + checks + decode +
// replay window) one float16 message, and one cooperative ego frame on the real guidance.
struct GuidanceBench
{
  nlohmann::json bytes;
  double sign_ms = 0.0, verify_ms = 0.0;
  EgoOutput coop;
};

GuidanceBench benchGuidance(const InfraModel& infra, const torch::Tensor& z_inf, EgoModel& ego,
                            const SceneInput& ego_scene, nn::RunState& ego_state, int reps)
{
  GuidanceBench g;
  GuidanceMeta meta;
  meta.model_fingerprint = infra.fingerprint();
  meta.layer_indices = infra.config().hla.layers;
  meta.source_stamp = GuidanceStamp::fromSec(1.0);
  // A bench-only key (the link is simulated here; the nodelets read theirs from a key file).
  const GuidanceKey key = makeGuidanceKey(std::vector<uint8_t>(32, 0xb5));
  LatentGuidance sent;
  for (auto enc : {GuidanceEncoding::Float32, GuidanceEncoding::Float16, GuidanceEncoding::Int8})
  {
    const LatentGuidance m = encodeGuidance(z_inf, enc, meta, key);
    g.bytes[encodingName(enc)] = {{"payload", m.payload.size()}, {"message", guidanceSerializedBytes(m)}};
    if (enc == GuidanceEncoding::Float16)
      sent = m;
  }
  ego.setGuidanceSource(meta.model_fingerprint, meta.layer_indices);
  g.sign_ms = best(reps, [&] { sent = encodeGuidance(z_inf, GuidanceEncoding::Float16, meta, key); });
  GuidanceDecodeResult received;
  // A fresh verifier per run, so that the replay window accepts the message.
  g.verify_ms = best(reps,
                     [&]
                     {
                       GuidanceVerifier verifier(key, ego.guidanceExpectation());
                       received = verifier.verify(sent);
                     });
  if (!received.ok())
    throw Error("", "guidance", "the ego refused the infrastructure's guidance: " + received.reason);
  g.coop = ego.runCooperative(ego_scene, received.z, ego_state);
  return g;
}

nlohmann::json parameterJson(const InfraModel& infra, const EgoModel& ego)
{
  auto headCount = [](const DhVlmModel& m, const char* re) { return m.heads().parameterCount(re); };
  return {{"infra_backbone", infra.backboneParameters()},
          {"infra_projectors", headCount(infra, "(agent|lane)_projector\\..*")},
          {"infra_hla", headCount(infra, "hla\\..*")},
          {"infra_temporal", headCount(infra, "temporal\\..*")},
          {"ego_backbone", ego.backboneParameters()},
          {"ego_projectors", headCount(ego, "(agent|lane)_projector\\..*")},
          {"ego_idle", headCount(ego, "idle\\..*")},
          {"ego_planner", headCount(ego, "planner\\..*")},
          {"ego_activation", headCount(ego, "activation\\..*")},
          {"ego_plan_query", headCount(ego, "plan_query\\..*")}};
}
}  // namespace

nlohmann::json runBenchDhvlm(const BenchDhvlmOptions& o)
{
  if (o.infra_arch.empty() == o.infra_model.empty())
    throw Error("", "infrastructure model", "give exactly one of an architecture and a model folder");
  if (o.ego_arch.empty() == o.ego_model.empty())
    throw Error("", "ego model", "give exactly one of an architecture and a model folder");
  if (o.random_weights != (!o.infra_arch.empty() || !o.ego_arch.empty()))
    throw Error("", "weights", "random weights go with an architecture, and only with one");
  if (o.agents < 0 || o.lanes < 0 || o.gen_tokens < 1)
    throw Error("", "scene", "needs agents >= 0, lanes >= 0 and at least 1 advice token");
  nn::ComputeOptions options;
  options.compute = nn::parseDtype(o.dtype, "compute dtype");
  // "int8" as the compute dtype names the int8 weight mode: int8 storage, fp32 compute.
  const bool int8_mode = options.compute == torch::kInt8;
  if (int8_mode)
    options.compute = torch::kFloat32;
  const Configs cfg = configs(o);
  const int reps_ego = repetitions(o.repeat, cfg.ego.llm);
  const int reps_infra = repetitions(o.repeat, cfg.infra.llm);

  // ---- ego model alone (its process memory is what a vehicle pays)
  std::unique_ptr<EgoModel> ego;
  {
    nn::LoadHeapScope load_heap;
    const torch::ScalarType st = storageFor("ego storage", o.ego_storage, cfg.ego, int8_mode);
    options.storage = st;
    ego = o.ego_model.empty() ? newEgoModel(cfg.ego, "", o.seed, st) : loadEgoModel(o.ego_model, st);
    ego->buildPlan(options, /*keep_weights=*/false);
  }
  torch::NoGradGuard no_grad;
  const SceneInput ego_scene = syntheticScene(o.agents, o.lanes, perception::kAgentFeatureDim, false, o.seed + 10);
  nn::RunState ego_state = ego->plan().newState();
  const EgoTimes e = timeEgo(*ego, ego_scene, ego_state, o.seed, reps_ego);
  const double ego_peak_rss = peakRssMb();

  // ---- infrastructure model
  std::unique_ptr<InfraModel> infra;
  {
    nn::LoadHeapScope load_heap;
    const torch::ScalarType st = storageFor("infrastructure storage", o.infra_storage, cfg.infra, int8_mode);
    options.storage = st;
    infra = o.infra_model.empty() ? newInfraModel(cfg.infra, "", o.seed + 100, st) : loadInfraModel(o.infra_model, st);
    infra->buildPlan(options, /*keep_weights=*/false);
  }
  const SceneInput infra_scene = syntheticScene(o.agents, o.lanes, fusion::kFusedFeatureDim, true, o.seed + 20);
  nn::RunState infra_state = infra->plan().newState();
  TemporalWindow window = infra->newWindow();
  InfraStep step;
  int64_t frame = 0;
  const double infra_ms = best(reps_infra, [&] { step = infra->step(infra_scene, frame++, infra_state, window); });
  nn::GenerationOptions go;
  go.max_new_tokens = o.gen_tokens;
  InfraAdviceOutput advice;
  const double advice_ms = best(reps_infra, [&] { advice = infra->advise(step, infra_state, go); });

  const GuidanceBench g = benchGuidance(*infra, step.z_inf, *ego, ego_scene, ego_state, reps_ego);

  nlohmann::json j;
  j["infra_arch"] = infra->config().name;
  j["ego_arch"] = ego->config().name;
  j["agents"] = o.agents;
  j["lanes"] = o.lanes;
  j["dtype"] = nn::dtypeName(options.compute);
  j["infra_storage"] = nn::dtypeName(infra->plan().storage());
  j["ego_storage"] = nn::dtypeName(ego->plan().storage());
  j["threads"] = o.threads;
  j["infra_prompt_tokens"] = step.prompt.layout.length;
  j["ego_prompt_tokens"] = e.prompt_tokens;
  j["infra_frame_ms"] = infra_ms;
  j["advice_ms"] = advice_ms;
  j["advice_tokens"] = advice.tokens.size();
  j["advice_ms_per_token"] = advice_ms / static_cast<double>(std::max<size_t>(1, advice.tokens.size()));
  j["ego_frame_ms"] = e.coop_ms;
  j["ego_pass1_ms"] = e.pass1_ms;
  j["ego_idle_ms"] = e.idle_ms;
  j["ego_pass2_ms"] = e.pass2_ms;
  j["ego_heads_ms"] = e.heads_ms;
  j["ego_idle_pass2_over_pass1"] = (e.idle_ms + e.pass2_ms) / e.pass1_ms;
  j["ego_only_frame_ms"] = e.ego_only_ms;
  j["guidance_bytes"] = g.bytes;
  j["guidance_sign_ms"] = g.sign_ms;
  j["guidance_verify_ms"] = g.verify_ms;
  j["guidance_dim"] = step.z_inf.numel();
  j["params"] = parameterJson(*infra, *ego);
  j["coop_waypoint_10"] = {g.coop.plan.waypoints[0][9][0].item<double>(),
                           g.coop.plan.waypoints[0][9][1].item<double>()};
  j["ego_peak_rss_mb"] = ego_peak_rss;
  j["peak_rss_mb"] = peakRssMb();
  j["repeat"] = {{"ego", reps_ego}, {"infra", reps_infra}};
  return j;
}

}  // namespace model
}  // namespace dh_vlm

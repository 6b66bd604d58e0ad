// Markdown and JSON output of the planning evaluation (report.h).
#include "dh_vlm/evaluation/report.h"

#include <cstdio>
#include <sstream>

namespace dh_vlm
{
namespace evaluation
{
namespace
{
std::string fmt(const char* f, double v)
{
  char buf[64];
  std::snprintf(buf, sizeof(buf), f, v);
  return buf;
}

std::string bpsText(const ModeResult& r)
{
  if (r.mode == Mode::kEgoOnly || r.mode == Mode::kConstantVelocity)
    return "0";
  return fmt("%.3g", r.bandwidth.bits_per_second);
}

constexpr int kUniV2X = static_cast<int>(dataset::CollisionProtocol::kUniV2X);
constexpr int kOriented = static_cast<int>(dataset::CollisionProtocol::kOriented);

// PlanningMetrics averages all five horizons, an empty one (no sample with a valid truth at t,
// e.g. sequences shorter than 5 s) as 0. The report shows such a horizon as n/a and averages
// the horizons that have samples, marked with a '*' (JSON: null and "avg" over the counted ones).
double l2Average(const dataset::MetricsRow& m, bool* partial = nullptr)
{
  double sum = 0.0;
  int n = 0;
  for (int h = 0; h < dataset::kHorizons; ++h)
    if (m.counted[h] > 0)
    {
      sum += m.l2[h];
      ++n;
    }
  if (partial != nullptr)
    *partial = n < dataset::kHorizons;
  return n > 0 ? sum / n : 0.0;
}

double collisionAverage(const dataset::MetricsRow& m, int protocol, bool* partial = nullptr)
{
  double sum = 0.0;
  int n = 0;
  for (int h = 0; h < dataset::kHorizons; ++h)
    if (m.collision_counted[h] > 0)
    {
      sum += m.collision[protocol][h];
      ++n;
    }
  if (partial != nullptr)
    *partial = n < dataset::kHorizons;
  return n > 0 ? sum / n : 0.0;
}

std::string avgText(double v, bool partial, double scale = 1.0)
{
  return fmt("%.2f", scale * v) + (partial ? "*" : "");
}

// | L2 1..5 avg | collision 1..5 avg (protocol p, %) |
std::string metricCells(const dataset::MetricsRow& m, int protocol)
{
  std::string s;
  bool partial = false;
  for (int h = 0; h < dataset::kHorizons; ++h)
    s += " " + (m.counted[h] > 0 ? fmt("%.2f", m.l2[h]) : std::string("n/a")) + " |";
  const double l2 = l2Average(m, &partial);
  s += " " + avgText(l2, partial) + " |";
  for (int h = 0; h < dataset::kHorizons; ++h)
    s += " " + (m.collision_counted[h] > 0 ? fmt("%.2f", 100.0 * m.collision[protocol][h]) : std::string("n/a")) + " |";
  const double col = collisionAverage(m, protocol, &partial);
  s += " " + avgText(col, partial, 100.0) + " |";
  return s;
}

bool anyPartial(const EvaluationReport& rep)
{
  for (const auto& r : rep.modes)
  {
    const dataset::MetricsRow m = r.metrics.overall();
    for (int h = 0; h < dataset::kHorizons; ++h)
      if (m.counted[h] == 0 || m.collision_counted[h] == 0)
        return true;
  }
  return false;
}

const char* kTableHead =
    "| Mode | L2 1s | L2 2s | L2 3s | L2 4s | L2 5s | L2 avg | Col 1s | Col 2s | Col 3s | Col 4s | Col 5s | Col avg "
    "| bits/s |\n"
    "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n";

nlohmann::json rowJson(const dataset::MetricsRow& m)
{
  nlohmann::json j;
  j["samples"] = m.samples;
  const char* names[dataset::kHorizons] = {"1s", "2s", "3s", "4s", "5s"};
  for (int h = 0; h < dataset::kHorizons; ++h)
    j["l2_m"][names[h]] = m.counted[h] > 0 ? nlohmann::json(m.l2[h]) : nlohmann::json(nullptr);
  j["l2_m"]["avg"] = l2Average(m);
  j["l2_counted"] = m.counted;
  j["collision_counted"] = m.collision_counted;
  for (int p = 0; p < dataset::kNumProtocols; ++p)
  {
    const char* name = dataset::collisionProtocolName(static_cast<dataset::CollisionProtocol>(p));
    for (int h = 0; h < dataset::kHorizons; ++h)
      j["collision_rate"][name][names[h]] =
          m.collision_counted[h] > 0 ? nlohmann::json(m.collision[p][h]) : nlohmann::json(nullptr);
    j["collision_rate"][name]["avg"] = collisionAverage(m, p);
    j["collision_excluded_gt_colliding"][name] = m.excluded[p];
  }
  return j;
}

nlohmann::json massJson(const ActivationMass& m)
{
  return {{"cells", m.cells}, {"share_of_mass", m.share}, {"mean_on_cells", m.mean_on}, {"mean_elsewhere", m.mean_off}};
}

std::string familyName(const std::string& f)
{
  return f.empty() ? "(unknown)" : f;
}
}  // namespace

std::vector<ParameterCount> parameterCounts(const model::InfraModel* infra, const model::EgoModel* ego)
{
  std::vector<ParameterCount> out;
  auto heads = [](const model::DhVlmModel& m, const char* re) { return m.heads().parameterCount(re); };
  if (infra != nullptr)
  {
    out.push_back({"infrastructure", "backbone", infra->backboneParameters()});
    out.push_back({"infrastructure", "projectors", heads(*infra, "(agent|lane)_projector\\..*")});
    out.push_back({"infrastructure", "hla", heads(*infra, "hla\\..*")});
    out.push_back({"infrastructure", "temporal", heads(*infra, "temporal\\..*")});
    out.push_back({"infrastructure", "total", infra->backboneParameters() + heads(*infra, ".*")});
  }
  if (ego != nullptr)
  {
    out.push_back({"ego", "backbone", ego->backboneParameters()});
    out.push_back({"ego", "projectors", heads(*ego, "(agent|lane)_projector\\..*")});
    out.push_back({"ego", "idle", heads(*ego, "idle\\..*")});
    out.push_back({"ego", "planner", heads(*ego, "planner\\..*")});
    out.push_back({"ego", "activation", heads(*ego, "activation\\..*")});
    out.push_back({"ego", "plan_query", heads(*ego, "plan_query\\..*")});
    out.push_back({"ego", "coop_residual", heads(*ego, "coop_residual\\..*")});
    out.push_back({"ego", "total", ego->backboneParameters() + heads(*ego, ".*")});
  }
  return out;
}

std::string markdownReport(const EvaluationReport& rep, const RunInfo& info)
{
  std::ostringstream o;
  o << "## Open-loop planning: " << info.source << " (split " << info.split;
  if (!info.queries.empty())
    o << ", " << info.queries << " queries";
  o << "), " << rep.samples << " samples in " << rep.sequences << " sequences\n\n";
  if (!info.infra_variant.empty() || !info.ego_variant.empty())
  {
    o << "Models:";
    if (!info.infra_variant.empty())
      o << " " << info.infra_model << " (" << info.infra_variant << ")";
    if (!info.ego_variant.empty())
      o << (info.infra_variant.empty() ? " " : "; ") << info.ego_model << " (" << info.ego_variant << ")";
    o << ".\n\n";
  }
  o << "ratio " << info.ratio << ":1, guidance " << info.encoding << ", max guidance age " << info.max_guidance_age_s
    << " s. L2 in m (value at t); collision rate in % (UniV2X protocol: vehicles and riders rasterised at 0.5 m, "
       "axis-aligned ego box; frames whose ground-truth future collides not counted); bits/s = all guidance "
       "bits sent / evaluated vehicle time (frames / 10 Hz).\n\n";
  o << kTableHead;
  for (const auto& r : rep.modes)
    o << "| " << modeName(r.mode) << " |" << metricCells(r.metrics.overall(), kUniV2X) << " " << bpsText(r) << " |\n";
  if (anyPartial(rep))
    o << "\nn/a: no sample has a valid ground truth at that horizon; * average over the horizons with samples.\n";
  o << "\nCollision, oriented protocol (every labelled agent, ego box turned with the trajectory, exact overlap):\n\n";
  o << kTableHead;
  for (const auto& r : rep.modes)
    o << "| " << modeName(r.mode) << " |" << metricCells(r.metrics.overall(), kOriented) << " " << bpsText(r) << " |\n";

  // Per family: the averages.
  o << "\n### Per scenario family (averages; collision in %)\n\n";
  o << "| Family | Mode | Samples | L2 avg | L2 3s | Col avg (UniV2X) | Col avg (oriented) |\n"
       "|---|---|---:|---:|---:|---:|---:|\n";
  std::map<std::string, std::vector<std::pair<Mode, dataset::MetricsRow>>> families;
  for (const auto& r : rep.modes)
    for (const auto& [f, row] : r.metrics.perFamily())
      families[f].emplace_back(r.mode, row);
  for (const auto& [f, rows] : families)
    for (const auto& [mode, row] : rows)
    {
      bool pl = false, pu = false, po = false;
      const double l2 = l2Average(row, &pl), cu = collisionAverage(row, kUniV2X, &pu),
                   co = collisionAverage(row, kOriented, &po);
      o << "| " << familyName(f) << " | " << modeName(mode) << " | " << row.samples << " | " << avgText(l2, pl) << " | "
        << (row.counted[2] > 0 ? fmt("%.2f", row.l2[2]) : std::string("n/a")) << " | " << avgText(cu, pu, 100.0)
        << " | " << avgText(co, po, 100.0) << " |\n";
    }

  // Schedule and fallbacks.
  o << "\n### Guidance and fallbacks\n\n";
  for (const auto& r : rep.modes)
  {
    if (r.mode == Mode::kCooperative)
    {
      o << "- cooperative: " << r.guided_frames << " / " << r.frames << " frames on guidance ("
        << fmt("%.1f", r.frames ? 100.0 * r.guided_frames / r.frames : 0.0) << " %), the rest ego-only:";
      for (const auto& [why, n] : r.fallbacks)
        o << " " << why << " " << n;
      o << ". " << rep.guidance_messages << " messages, " << fmt("%.0f", r.bandwidth.mean_message_bytes)
        << " bytes each on average, " << r.bandwidth.bytes << " bytes over " << fmt("%.1f", r.bandwidth.seconds)
        << " s: " << fmt("%.4g", r.bandwidth.bits_per_second) << " bits/s ("
        << fmt("%.4g", r.bandwidth.bytes_per_second)
        << " bytes/s; nominal at 10 Hz / ratio: " << fmt("%.4g", r.bandwidth.nominal_bits_per_second) << " bits/s).";
      if (!rep.rejections.empty())
      {
        o << " Refused:";
        for (const auto& [why, n] : rep.rejections)
          o << " " << why << " " << n;
      }
      o << "\n";
    }
    if (r.mode == Mode::kInfraAdvice)
    {
      o << "- infra-advice: " << rep.advice_generated << " advice texts, " << rep.advice_parse_failures
        << " failed to parse ("
        << fmt("%.1f", rep.advice_generated ? 100.0 * rep.advice_parse_failures / rep.advice_generated : 0.0) << " %); "
        << r.guided_frames << " / " << r.frames << " frames scored on advice, the rest on constant velocity:";
      for (const auto& [why, n] : r.fallbacks)
        o << " " << why << " " << n;
      o << ". Text: " << fmt("%.4g", r.bandwidth.bits_per_second) << " bits/s.\n";
      for (const auto& e : rep.advice_errors)
        o << "  - parse error: " << e << "\n";
    }
  }

  o << "\n### Parameters\n\n| Model | Part | Parameters |\n|---|---|---:|\n";
  for (const auto& p : info.params)
    o << "| " << p.model << " | " << p.part << " | " << p.count << " |\n";
  o << "\n### Latency per frame (ms)\n\n| Stage | Frames | Median | p90 |\n|---|---:|---:|---:|\n";
  for (const auto& [stage, s] : rep.latency)
    o << "| " << stage << " | " << s.count << " | " << fmt("%.2f", s.median_ms) << " | " << fmt("%.2f", s.p90_ms)
      << " |\n";
  o << "\nPeak memory (max RSS): " << fmt("%.1f", info.peak_rss_mb) << " MB. Run time: " << fmt("%.1f", info.seconds)
    << " s";
  if (info.build_seconds > 0.0)
    o << " (" << fmt("%.1f", info.build_seconds) << " s building samples)";
  o << ".\n";

  if (rep.activation.found)
  {
    const auto& a = rep.activation;
    o << "\n### Activation (roadside-only agents)\n\n";
    o << "Example: sequence " << a.sample.sequence_id << ", vehicle frame " << a.sample.vehicle_frame << " ("
      << familyName(a.sample.scenario) << "), " << a.roadside_only_agents << " roadside-only agents on "
      << a.mass_cooperative.cells << " cells";
    if (!info.activation_png.empty())
      o << " (" << info.activation_png << ")";
    o << ": share of activation mass on them ego-only " << fmt("%.4f", a.mass_ego_only.share) << ", cooperative "
      << fmt("%.4f", a.mass_cooperative.share) << "; mean activation on them ego-only "
      << fmt("%.3f", a.mass_ego_only.mean_on) << " (elsewhere " << fmt("%.3f", a.mass_ego_only.mean_off)
      << "), cooperative " << fmt("%.3f", a.mass_cooperative.mean_on) << " (elsewhere "
      << fmt("%.3f", a.mass_cooperative.mean_off) << ").\n";
    o << "Mean over the " << rep.activation_frames
      << " cooperative frames with roadside-only agents in the grid: share ego-only "
      << fmt("%.4f", rep.activation_mean_ego_only.share) << ", cooperative "
      << fmt("%.4f", rep.activation_mean_cooperative.share) << "; mean on them ego-only "
      << fmt("%.3f", rep.activation_mean_ego_only.mean_on) << ", cooperative "
      << fmt("%.3f", rep.activation_mean_cooperative.mean_on) << ".\n";
  }
  return o.str();
}

nlohmann::json jsonReport(const EvaluationReport& rep, const RunInfo& info)
{
  nlohmann::json j;
  j["source"] = info.source;
  j["split"] = info.split;
  j["queries"] = info.queries;
  j["infra_model"] = info.infra_model;
  j["ego_model"] = info.ego_model;
  j["infra_storage"] = info.infra_storage;
  j["ego_storage"] = info.ego_storage;
  j["infra_variant"] = info.infra_variant;
  j["ego_variant"] = info.ego_variant;
  j["ratio"] = info.ratio;
  j["encoding"] = info.encoding;
  j["max_guidance_age_s"] = info.max_guidance_age_s;
  j["sequences"] = rep.sequences;
  j["samples"] = rep.samples;
  j["headline_collision_protocol"] = "univ2x";
  j["bits_per_second_definition"] = "total bits of the messages sent / (vehicle frames / 10 Hz)";
  nlohmann::json modes = nlohmann::json::array();
  for (const auto& r : rep.modes)
  {
    nlohmann::json m;
    m["mode"] = modeName(r.mode);
    m["frames"] = r.frames;
    m["overall"] = rowJson(r.metrics.overall());
    for (const auto& [f, row] : r.metrics.perFamily())
      m["per_family"][familyName(f)] = rowJson(row);
    if (r.mode == Mode::kCooperative || r.mode == Mode::kInfraAdvice)
    {
      m["guided_frames"] = r.guided_frames;
      m["guided_share"] = r.frames ? static_cast<double>(r.guided_frames) / static_cast<double>(r.frames) : 0.0;
      m["fallbacks"] = r.fallbacks;
      m["bandwidth"] = {{"messages", r.bandwidth.messages},
                        {"bytes", r.bandwidth.bytes},
                        {"seconds", r.bandwidth.seconds},
                        {"bits_per_second", r.bandwidth.bits_per_second},
                        {"bytes_per_second", r.bandwidth.bytes_per_second},
                        {"mean_message_bytes", r.bandwidth.mean_message_bytes},
                        {"nominal_bits_per_second", r.bandwidth.nominal_bits_per_second}};
    }
    else
      m["bandwidth"] = {{"bits_per_second", 0.0}};
    modes.push_back(m);
  }
  j["modes"] = modes;
  j["guidance_messages"] = rep.guidance_messages;
  j["guidance_rejections"] = rep.rejections;
  j["advice"] = {{"generated", rep.advice_generated},
                 {"parse_failures", rep.advice_parse_failures},
                 {"parse_failure_share", rep.advice_generated ? static_cast<double>(rep.advice_parse_failures) /
                                                                    static_cast<double>(rep.advice_generated)
                                                              : 0.0},
                 {"first_errors", rep.advice_errors}};
  nlohmann::json params;
  for (const auto& p : info.params)
    params[p.model][p.part] = p.count;
  j["params"] = params;
  nlohmann::json lat;
  for (const auto& [stage, s] : rep.latency)
    lat[stage] = {{"frames", s.count}, {"median_ms", s.median_ms}, {"p90_ms", s.p90_ms}, {"mean_ms", s.mean_ms}};
  j["latency_ms"] = lat;
  j["peak_rss_mb"] = info.peak_rss_mb;
  j["seconds"] = info.seconds;
  j["build_seconds"] = info.build_seconds;
  if (rep.activation.found)
  {
    const auto& a = rep.activation;
    j["activation"] = {{"sequence_id", a.sample.sequence_id},
                       {"vehicle_frame", a.sample.vehicle_frame},
                       {"scenario", a.sample.scenario},
                       {"roadside_only_agents", a.roadside_only_agents},
                       {"ego_only", massJson(a.mass_ego_only)},
                       {"cooperative", massJson(a.mass_cooperative)},
                       {"png", info.activation_png},
                       {"mean_over_frames",
                        {{"frames", rep.activation_frames},
                         {"ego_only", massJson(rep.activation_mean_ego_only)},
                         {"cooperative", massJson(rep.activation_mean_cooperative)}}}};
  }
  return j;
}

}  // namespace evaluation
}  // namespace dh_vlm

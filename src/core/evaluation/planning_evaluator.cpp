// Open-loop planning evaluation (planning_evaluator.h).
#include "dh_vlm/evaluation/planning_evaluator.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <memory>
#include <sstream>

#include "dh_vlm/common/error.h"
#include "dh_vlm/training/scene_inputs.h"

namespace dh_vlm
{
namespace evaluation
{
namespace
{
using Clock = std::chrono::steady_clock;

double msSince(Clock::time_point t0)
{
  return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
}

std::vector<Eigen::Vector2d> waypointsOf(const model::PlannerOutput& plan)
{
  const torch::Tensor w = plan.waypoints.detach().to(torch::kFloat64).contiguous();  // [1, N, 2]
  const auto a = w.accessor<double, 3>();
  std::vector<Eigen::Vector2d> out;
  for (int64_t k = 0; k < w.size(1); ++k)
    out.emplace_back(a[0][k][0], a[0][k][1]);
  return out;
}

torch::Tensor probabilities(const torch::Tensor& logits)  // [1, cy, cx] -> [cy, cx]
{
  return torch::sigmoid(logits.detach().to(torch::kFloat32)).squeeze(0).contiguous();
}

void addMass(ActivationMass& sum, const ActivationMass& m)
{
  sum.cells += m.cells;
  sum.share += m.share;
  sum.mean_on += m.mean_on;
  sum.mean_off += m.mean_off;
}

ActivationMass meanMass(const ActivationMass& sum, std::size_t n)
{
  ActivationMass m = sum;
  if (n == 0)
    return ActivationMass();
  m.cells = sum.cells / n;
  m.share = sum.share / static_cast<double>(n);
  m.mean_on = sum.mean_on / static_cast<double>(n);
  m.mean_off = sum.mean_off / static_cast<double>(n);
  return m;
}
}  // namespace

const char* modeName(Mode mode)
{
  switch (mode)
  {
    case Mode::kCooperative:
      return "cooperative";
    case Mode::kEgoOnly:
      return "ego-only";
    case Mode::kInfraAdvice:
      return "infra-advice";
    case Mode::kConstantVelocity:
      return "constant-velocity";
  }
  return "?";
}

std::vector<Mode> parseModes(const std::string& text)
{
  bool seen[kNumModes] = {false, false, false, false};
  std::stringstream ss(text);
  std::string item;
  int count = 0;
  while (std::getline(ss, item, ','))
  {
    ++count;
    if (item == "all")
    {
      for (bool& s : seen)
        s = true;
      continue;
    }
    bool known = false;
    for (int m = 0; m < kNumModes; ++m)
    {
      if (item == modeName(static_cast<Mode>(m)))
      {
        if (seen[m])
          throw Error("", "evaluation mode", "'" + item + "' given twice in '" + text + "'");
        seen[m] = known = true;
      }
    }
    if (!known)
      throw Error("", "evaluation mode",
                  "unknown mode '" + item + "' (cooperative, ego-only, infra-advice, constant-velocity or all)");
  }
  if (count == 0)
    throw Error("", "evaluation mode", "no mode given");
  std::vector<Mode> out;
  for (int m = 0; m < kNumModes; ++m)
    if (seen[m])
      out.push_back(static_cast<Mode>(m));
  return out;
}

model::GuidanceEncoding parseEncodingFlag(const std::string& text)
{
  if (text == "f32")
    return model::GuidanceEncoding::Float32;
  if (text == "f16")
    return model::GuidanceEncoding::Float16;
  try
  {
    return model::parseEncoding(text);
  }
  catch (const Error&)
  {
    throw Error("", "guidance encoding", "unknown encoding '" + text + "' (f32, f16, int8; or float32, float16)");
  }
}

const char* guidanceUseName(GuidanceUse use)
{
  switch (use)
  {
    case GuidanceUse::kGuidance:
      return "guidance";
    case GuidanceUse::kNoSweep:
      return "no_sweep";
    case GuidanceUse::kSweepUnused:
      return "sweep_unused";
    case GuidanceUse::kTooOld:
      return "too_old";
  }
  return "?";
}

SequenceSchedule scheduleSequence(const std::vector<dataset::Sample>& samples, const dataset::SequenceInfo& sequence,
                                  int ratio, double max_guidance_age_s)
{
  if (ratio < 1)
    throw Error("", "ratio", "must be at least 1, got " + std::to_string(ratio));
  if (!std::isfinite(max_guidance_age_s) || max_guidance_age_s < 0.0)
    throw Error("", "max_guidance_age_s", "must be finite and >= 0");
  SequenceSchedule s;
  s.inputs = training::guidanceInputs(samples, ratio);
  for (std::size_t i = 0; i < samples.size(); ++i)
  {
    const dataset::GuidanceSlot slot = dataset::scheduledGuidance(samples[i], sequence, ratio);
    s.slots.push_back(slot);
    GuidanceUse use = GuidanceUse::kGuidance;
    if (slot.infrastructure_frame_index < 0)
      use = GuidanceUse::kNoSweep;
    else
    {
      const auto it = s.inputs.find(slot.infrastructure_frame_index);
      if (it == s.inputs.end() || it->second > i)
        use = GuidanceUse::kSweepUnused;
      else if (slot.age_s > max_guidance_age_s)
        use = GuidanceUse::kTooOld;
    }
    s.use.push_back(use);
  }
  return s;
}

std::vector<Eigen::Vector2d> retimeAdvice(const std::vector<Eigen::Vector2d>& advice, double dt,
                                          const Eigen::Isometry3d& source_to_world,
                                          const Eigen::Isometry3d& target_to_world, double shift_s, int steps,
                                          double step_s)
{
  if (advice.size() < 2)
    throw Error("", "advice", "needs at least 2 waypoints to re-time, got " + std::to_string(advice.size()));
  if (!(dt > 0.0) || !(step_s > 0.0))
    throw Error("", "dt", "must be positive");
  if (!(shift_s >= 0.0))
    throw Error("", "shift_s", "must be >= 0");
  // The trajectory with its start: point 0 is the source origin at t = 0, point i at i dt.
  std::vector<Eigen::Vector2d> pts;
  pts.emplace_back(0.0, 0.0);
  pts.insert(pts.end(), advice.begin(), advice.end());
  const double last_t = dt * static_cast<double>(pts.size() - 1);
  const Eigen::Isometry3d source_to_target = target_to_world.inverse() * source_to_world;
  std::vector<Eigen::Vector2d> out;
  for (int k = 0; k < steps; ++k)
  {
    const double t = shift_s + step_s * (k + 1);
    Eigen::Vector2d p;
    if (t >= last_t)
    {
      const Eigen::Vector2d v = (pts.back() - pts[pts.size() - 2]) / dt;
      p = pts.back() + v * (t - last_t);
    }
    else
    {
      const std::size_t i = static_cast<std::size_t>(std::floor(t / dt));
      const double f = t / dt - static_cast<double>(i);
      p = pts[i] + f * (pts[i + 1] - pts[i]);
    }
    const Eigen::Vector3d q = source_to_target * Eigen::Vector3d(p.x(), p.y(), 0.0);
    out.emplace_back(q.x(), q.y());
  }
  return out;
}

BandwidthSummary summarizeBandwidth(const std::vector<std::size_t>& message_bytes, std::size_t vehicle_frames,
                                    double vehicle_hz, int ratio)
{
  if (!(vehicle_hz > 0.0))
    throw Error("", "vehicle_hz", "must be positive");
  if (ratio < 1)
    throw Error("", "ratio", "must be at least 1");
  BandwidthSummary b;
  dataset::BandwidthMeter meter;
  for (std::size_t n : message_bytes)
  {
    meter.addMessage(n);
    b.bytes += n;
  }
  b.messages = message_bytes.size();
  b.vehicle_frames = vehicle_frames;
  b.seconds = static_cast<double>(vehicle_frames) / vehicle_hz;
  if (b.seconds > 0.0)
  {
    b.bytes_per_second = static_cast<double>(b.bytes) / b.seconds;
    b.bits_per_second = 8.0 * b.bytes_per_second;
  }
  b.mean_message_bytes = meter.meanBytes();
  b.nominal_bits_per_second =
      meter.messages() > 0 ? meter.bitsPerSecond(dataset::guidanceRate(vehicle_hz, ratio)) : 0.0;
  return b;
}

LatencyStats latencyStats(std::vector<double> ms)
{
  LatencyStats s;
  if (ms.empty())
    return s;
  std::sort(ms.begin(), ms.end());
  const std::size_t n = ms.size();
  s.count = n;
  s.median_ms = n % 2 == 1 ? ms[n / 2] : 0.5 * (ms[n / 2 - 1] + ms[n / 2]);
  const std::size_t rank = static_cast<std::size_t>(std::ceil(0.9 * static_cast<double>(n)));
  s.p90_ms = ms[std::max<std::size_t>(rank, 1) - 1];
  double sum = 0.0;
  for (double v : ms)
    sum += v;
  s.mean_ms = sum / static_cast<double>(n);
  return s;
}

dataset::BevGridConfig activationGrid(const model::ActivationConfig& config)
{
  dataset::BevGridConfig g;
  g.x_min = config.x_min_m;
  g.y_min = config.y_min_m;
  g.resolution = config.resolution_m;
  g.width = static_cast<int>(config.cellsX());
  g.height = static_cast<int>(config.cellsY());
  return g;
}

std::vector<dataset::GtAgent> roadsideOnlyAgents(const dataset::Sample& sample, const dataset::BevGridConfig& grid)
{
  std::vector<dataset::GtAgent> out;
  const double x_max = grid.x_min + grid.resolution * grid.width;
  const double y_max = grid.y_min + grid.resolution * grid.height;
  for (const auto& a : sample.agents)
  {
    const Eigen::Vector3d& c = a.box.center;
    if (a.seen_by == dataset::kSeenByInfrastructure && c.x() >= grid.x_min && c.x() < x_max && c.y() >= grid.y_min &&
        c.y() < y_max)
      out.push_back(a);
  }
  return out;
}

ActivationMass activationMass(const torch::Tensor& probabilities, const std::vector<dataset::GtAgent>& agents,
                              const dataset::BevGridConfig& grid)
{
  if (probabilities.dim() != 2 || probabilities.size(0) != grid.height || probabilities.size(1) != grid.width)
    throw Error("", "activation", "map shape differs from the grid");
  const dataset::BevGrid cells = dataset::rasterizeOccupancy(agents, grid);
  const torch::Tensor p = probabilities.to(torch::kFloat64).contiguous();
  const auto a = p.accessor<double, 2>();
  double on = 0.0, off = 0.0;
  std::size_t n_on = 0, n_off = 0;
  for (int iy = 0; iy < grid.height; ++iy)
    for (int ix = 0; ix < grid.width; ++ix)
    {
      if (cells.at(ix, iy))
      {
        on += a[iy][ix];
        ++n_on;
      }
      else
      {
        off += a[iy][ix];
        ++n_off;
      }
    }
  ActivationMass m;
  m.cells = n_on;
  m.share = on + off > 0.0 ? on / (on + off) : 0.0;
  m.mean_on = n_on > 0 ? on / static_cast<double>(n_on) : 0.0;
  m.mean_off = n_off > 0 ? off / static_cast<double>(n_off) : 0.0;
  return m;
}

// ---------------------------------------------------------------- PlanningEvaluator
struct PlanningEvaluator::SweepResult
{
  bool guidance = false;  // decoded and accepted
  torch::Tensor z;        // decoded z_inf [M, H]
  bool advice_ok = false;
  std::vector<Eigen::Vector2d> advice;
  double advice_dt = model::kAdviceDt;
};

PlanningEvaluator::PlanningEvaluator(EvaluatorOptions options, const model::InfraModel* infra,
                                     const model::EgoModel* ego)
    : options_(std::move(options)), infra_(infra), ego_(ego)
{
  if (options_.modes.empty())
    throw Error("", "evaluation mode", "no mode given");
  if (options_.ratio < 1)
    throw Error("", "ratio", "must be at least 1");
  if (!std::isfinite(options_.max_guidance_age_s) || options_.max_guidance_age_s < 0.0)
    throw Error("", "max_guidance_age_s", "must be finite and >= 0");
  for (Mode m : options_.modes)
  {
    if (want_[static_cast<int>(m)])
      throw Error("", "evaluation mode", std::string("'") + modeName(m) + "' given twice");
    want_[static_cast<int>(m)] = true;
    results_.emplace_back(m, options_.collision);
  }
  const bool need_ego = want_[static_cast<int>(Mode::kCooperative)] || want_[static_cast<int>(Mode::kEgoOnly)];
  const bool need_infra = want_[static_cast<int>(Mode::kCooperative)] || want_[static_cast<int>(Mode::kInfraAdvice)];
  if (need_ego && ego_ == nullptr)
    throw Error("", "ego model", "the chosen modes need an ego model");
  if (need_infra && infra_ == nullptr)
    throw Error("", "infrastructure model", "the chosen modes need an infrastructure model");
  if (need_ego && (ego_->config().planner.waypoints != dataset::kFutureSteps ||
                   std::abs(ego_->config().planner.step_s - dataset::kStepSeconds) > 1e-9))
    throw Error(ego_->config().name, "planner", "must plan 10 waypoints 0.5 s apart, as the labels are");
  if (want_[static_cast<int>(Mode::kCooperative)])
  {
    const model::GuidanceExpectation e = ego_->guidanceExpectation();
    const std::string fp = infra_->fingerprint();
    if (e.dim != infra_->config().llm.hidden_size || e.num_latents != infra_->config().hla.num_latents)
      throw Error(ego_->config().name, "guidance",
                  "the ego takes z_inf of " + std::to_string(e.num_latents) + " x " + std::to_string(e.dim) +
                      ", the infrastructure model '" + infra_->config().name + "' gives " +
                      std::to_string(infra_->config().hla.num_latents) + " x " +
                      std::to_string(infra_->config().llm.hidden_size));
    if (e.model_fingerprint != fp)
      throw Error(ego_->config().name, "guidance_fingerprint",
                  "the ego was trained with infrastructure model '" + e.model_fingerprint + "', not with '" +
                      infra_->config().name + "' (fingerprint '" + fp +
                      "'): every message would be refused; give the matching pair");
    const std::string k = "dh_vlm evaluate_planning guidance key";
    key_ = model::makeGuidanceKey(std::vector<uint8_t>(k.begin(), k.end()));
    verifier_ = std::make_unique<model::GuidanceVerifier>(key_, e);
  }
}

ModeResult* PlanningEvaluator::result(Mode mode)
{
  for (auto& r : results_)
    if (r.mode == mode)
      return &r;
  return nullptr;
}

void PlanningEvaluator::timed(const std::string& stage, double ms)
{
  latency_[stage].push_back(ms);
}

void PlanningEvaluator::addSequence(const std::vector<dataset::Sample>& samples, const dataset::SequenceInfo& sequence)
{
  torch::NoGradGuard no_grad;
  if (verifier_)
    verifier_->reset();  // each sequence's stamps start afresh
  for (const auto& s : samples)
  {
    if (s.sequence_id != sequence.sequence_id)
      throw Error(sequence.sequence_id, "sample " + s.vehicle_frame,
                  "belongs to sequence '" + s.sequence_id + "', not to this one");
  }
  const bool coop = want_[static_cast<int>(Mode::kCooperative)];
  const bool advice = want_[static_cast<int>(Mode::kInfraAdvice)];
  const bool ego_only = want_[static_cast<int>(Mode::kEgoOnly)];
  const SequenceSchedule schedule = scheduleSequence(samples, sequence, options_.ratio, options_.max_guidance_age_s);
  ++sequences_;
  samples_ += samples.size();

  const std::map<int, SweepResult> sweeps =
      coop || advice ? runInfrastructure(samples, sequence, schedule) : std::map<int, SweepResult>();

  // The vehicle side, sample by sample.
  std::unique_ptr<nn::RunState> ego_state;
  if (coop || ego_only)
    ego_state = std::make_unique<nn::RunState>(ego_->plan().newState());
  const dataset::BevGridConfig grid =
      ego_ != nullptr ? activationGrid(ego_->config().activation) : dataset::BevGridConfig();
  for (std::size_t i = 0; i < samples.size(); ++i)
  {
    const dataset::Sample& s = samples[i];
    const GuidanceUse use = schedule.use[i];
    const SweepResult* sr = nullptr;
    if (use == GuidanceUse::kGuidance && (coop || advice))
      sr = &sweeps.at(schedule.slots[i].infrastructure_frame_index);
    if (ModeResult* r = result(Mode::kConstantVelocity))
    {
      score(*r, s, constantVelocityPlan(s), false);
      ++r->frames;
    }
    if (coop || ego_only)
      planEgoModes(s, use, sr, *ego_state, grid);
    if (advice)
      planInfraAdvice(samples, i, schedule, sr);
  }
}

std::map<int, PlanningEvaluator::SweepResult> PlanningEvaluator::runInfrastructure(
    const std::vector<dataset::Sample>& samples, const dataset::SequenceInfo& sequence,
    const SequenceSchedule& schedule)
{
  std::map<int, SweepResult> sweeps;
  nn::RunState state = infra_->plan().newState();
  model::TemporalWindow window = infra_->newWindow();
  for (const auto& [j, feed] : schedule.inputs)
  {
    SweepResult& sr = sweeps[j];
    const dataset::Sample& src = samples[feed];
    const auto t0 = Clock::now();
    const model::InfraStep step = infra_->step(training::infraScene(src), j, state, window);
    timed("infra_step", msSince(t0));
    const double sweep_stamp = j < static_cast<int>(sequence.infrastructure_frames.size())
                                   ? sequence.infrastructure_frames[static_cast<std::size_t>(j)].stamp
                                   : src.infrastructure_stamp;
    if (want_[static_cast<int>(Mode::kCooperative)])
      sendGuidance(step.z_inf, sweep_stamp, sr);
    if (want_[static_cast<int>(Mode::kInfraAdvice)])
      generateAdvice(step, state, sequence.sequence_id + "/" + src.vehicle_frame, sr);
  }
  return sweeps;
}

void PlanningEvaluator::sendGuidance(const torch::Tensor& z_inf, double sweep_stamp, SweepResult& sr)
{
  model::GuidanceMeta meta;
  meta.stamp = model::GuidanceStamp::fromSec(std::max(0.0, sweep_stamp));
  meta.source_stamp = meta.stamp;
  meta.sequence = message_sequence_++;
  meta.model_fingerprint = infra_->fingerprint();
  meta.layer_indices = infra_->config().hla.layers;
  ++guidance_messages_;
  try
  {
    const model::LatentGuidance msg = model::encodeGuidance(z_inf, options_.encoding, meta, key_);
    guidance_bytes_.push_back(model::guidanceSerializedBytes(msg));
    const model::GuidanceDecodeResult got = verifier_->verify(msg);
    if (got.ok())
    {
      sr.guidance = true;
      sr.z = got.z;
    }
    else
      ++rejections_[model::rejectionName(got.rejection)];
  }
  catch (const Error&)
  {
    // The encoder refuses what it cannot carry (a value beyond float16's range, NaN): no message.
    ++rejections_["encoder_refused"];
  }
}

void PlanningEvaluator::generateAdvice(const model::InfraStep& step, nn::RunState& state, const std::string& where,
                                       SweepResult& sr)
{
  nn::GenerationOptions go;
  go.max_new_tokens = options_.advice_max_tokens;
  go.temperature = 0.0;
  const auto t0 = Clock::now();
  const model::InfraAdviceOutput out = infra_->advise(step, state, go);
  timed("infra_advice", msSince(t0));
  ++advice_generated_;
  advice_bytes_.push_back(out.text.size());
  if (out.parsed.ok)
  {
    sr.advice_ok = true;
    sr.advice = out.parsed.advice.waypoints;
    sr.advice_dt = out.parsed.advice.dt;
  }
  else
  {
    ++advice_failures_;
    if (advice_errors_.size() < 5)
      advice_errors_.push_back(where + ": " + out.parsed.error);
  }
}

void PlanningEvaluator::planEgoModes(const dataset::Sample& s, GuidanceUse use, const SweepResult* sr,
                                     nn::RunState& ego_state, const dataset::BevGridConfig& grid)
{
  auto t0 = Clock::now();
  const model::EgoPass1 p1 = ego_->pass1(training::egoScene(s), ego_state);
  const double pass1_ms = msSince(t0);
  timed("ego_pass1", pass1_ms);
  // The ego-only heads run at most once per sample, and only when a mode needs them.
  model::EgoOutput ego_out;
  bool have_ego_out = false;
  auto egoOnlyOutput = [&]() -> const model::EgoOutput&
  {
    if (!have_ego_out)
    {
      const auto t1 = Clock::now();
      ego_out = ego_->headsEgoOnly(p1);
      timed("ego_only_frame", pass1_ms + msSince(t1));
      have_ego_out = true;
    }
    return ego_out;
  };
  if (ModeResult* r = result(Mode::kEgoOnly))
  {
    score(*r, s, waypointsOf(egoOnlyOutput().plan), false);
    ++r->frames;
  }
  ModeResult* r = result(Mode::kCooperative);
  if (r == nullptr)
    return;
  ++r->frames;
  if (sr == nullptr || !sr->guidance)
  {
    score(*r, s, waypointsOf(egoOnlyOutput().plan), false);
    ++r->fallbacks[sr != nullptr ? "rejected" : guidanceUseName(use)];
    return;
  }
  const auto t1 = Clock::now();
  const model::IdleOutput refined = ego_->refine(p1, sr->z);
  const model::EgoOutput out = ego_->headsCooperative(p1, ego_->pass2(p1, refined.refined, ego_state));
  const double rest_ms = msSince(t1);
  timed("ego_refine_pass2_heads", rest_ms);
  timed("ego_cooperative_frame", pass1_ms + rest_ms);
  score(*r, s, waypointsOf(out.plan), true);
  ++r->guided_frames;
  if (options_.track_activation)
  {
    // Only frames with roadside-only agents in the grid pay for the ego-only heads here.
    const std::vector<dataset::GtAgent> hidden = roadsideOnlyAgents(s, grid);
    if (!hidden.empty())
      trackActivation(s, hidden, grid, egoOnlyOutput().activation, out.activation);
  }
}

void PlanningEvaluator::trackActivation(const dataset::Sample& s, const std::vector<dataset::GtAgent>& hidden,
                                        const dataset::BevGridConfig& grid, const torch::Tensor& ego_only,
                                        const torch::Tensor& cooperative)
{
  const torch::Tensor pe = probabilities(ego_only);
  const torch::Tensor pc = probabilities(cooperative);
  const ActivationMass me = activationMass(pe, hidden, grid);
  const ActivationMass mc = activationMass(pc, hidden, grid);
  addMass(activation_sum_ego_, me);
  addMass(activation_sum_coop_, mc);
  ++activation_frames_;
  if (!activation_.found || hidden.size() > activation_.roadside_only_agents)
  {
    activation_.found = true;
    activation_.sample = s;
    activation_.ego_only = pe;
    activation_.cooperative = pc;
    activation_.roadside_only_agents = hidden.size();
    activation_.mass_ego_only = me;
    activation_.mass_cooperative = mc;
  }
}

void PlanningEvaluator::planInfraAdvice(const std::vector<dataset::Sample>& samples, std::size_t i,
                                        const SequenceSchedule& schedule, const SweepResult* sr)
{
  ModeResult* r = result(Mode::kInfraAdvice);
  const dataset::Sample& s = samples[i];
  ++r->frames;
  if (sr != nullptr && sr->advice_ok)
  {
    const dataset::Sample& src = samples[schedule.inputs.at(schedule.slots[i].infrastructure_frame_index)];
    const double shift = std::max(0.0, s.vehicle_stamp - src.vehicle_stamp);
    score(*r, s, retimeAdvice(sr->advice, sr->advice_dt, src.vehicle_lidar_to_world, s.vehicle_lidar_to_world, shift),
          true);
    ++r->guided_frames;
  }
  else
  {
    score(*r, s, constantVelocityPlan(s), false);
    ++r->fallbacks[sr != nullptr ? "parse_failed" : guidanceUseName(schedule.use[i])];
  }
}

void PlanningEvaluator::score(ModeResult& r, const dataset::Sample& s, const std::vector<Eigen::Vector2d>& planned,
                              bool guided)
{
  const dataset::FrameScore f = r.metrics.score(s.future, s.future_agents, planned);
  r.metrics.add(s.scenario, f);
  if (!options_.keep_frames)
    return;
  FrameRecord rec;
  rec.sequence_id = s.sequence_id;
  rec.vehicle_frame = s.vehicle_frame;
  rec.family = s.scenario;
  rec.guided = guided;
  for (const auto& a : s.agents)
    rec.roadside_only += a.seen_by == dataset::kSeenByInfrastructure ? 1 : 0;
  rec.score = f;
  for (int p = 0; p < dataset::kNumProtocols; ++p)
  {
    for (int h = 0; h < dataset::kHorizons; ++h)
    {
      if (!f.collides(p, h))
        continue;
      const dataset::GtAgent& hit = s.future_agents[2 * h + 1].agents.at(f.plan_hit[p][h]);
      rec.hit_track[p] = hit.track_id;
      rec.hit_type[p] = hit.type;
      for (const auto& a : s.agents)
        if (a.track_id == hit.track_id)
        {
          rec.hit_seen_by[p] = a.seen_by;
          break;
        }
      break;
    }
  }
  r.frame_log.push_back(std::move(rec));
}

std::string frameLogCsv(const std::vector<ModeResult>& modes)
{
  std::ostringstream out;
  out << "mode,sequence,frame,family,guided,roadside_only";
  for (int h = 1; h <= dataset::kHorizons; ++h)
    out << ",l2_" << h << "s";
  for (int p = 0; p < dataset::kNumProtocols; ++p)
  {
    const std::string name = dataset::collisionProtocolName(static_cast<dataset::CollisionProtocol>(p));
    for (int h = 1; h <= dataset::kHorizons; ++h)
      out << "," << name << "_" << h << "s";
    out << "," << name << "_track," << name << "_class," << name << "_seen_by";
  }
  out << "\n";
  for (const ModeResult& r : modes)
  {
    for (const FrameRecord& rec : r.frame_log)
    {
      const dataset::FrameScore& f = rec.score;
      out << modeName(r.mode) << "," << rec.sequence_id << "," << rec.vehicle_frame << "," << rec.family << ","
          << (rec.guided ? 1 : 0) << "," << rec.roadside_only;
      for (int h = 0; h < dataset::kHorizons; ++h)
      {
        out << ",";
        if (f.counted[h])
          out << f.l2[h];
      }
      for (int p = 0; p < dataset::kNumProtocols; ++p)
      {
        for (int h = 0; h < dataset::kHorizons; ++h)
        {
          out << ",";
          if (!f.collision_counted[h])
            continue;
          if (f.plan_hit[p][h] < 0)
            out << "0";
          else
            out << (f.truth_collides[p][h] ? "x" : "1");
        }
        out << "," << rec.hit_track[p] << ","
            << (rec.hit_track[p].empty() ? "" : data::objectClassName(rec.hit_type[p])) << ","
            << static_cast<int>(rec.hit_seen_by[p]);
      }
      out << "\n";
    }
  }
  return out.str();
}

EvaluationReport PlanningEvaluator::report() const
{
  EvaluationReport rep;
  rep.modes = results_;
  rep.sequences = sequences_;
  rep.samples = samples_;
  for (auto& r : rep.modes)
  {
    if (r.mode == Mode::kCooperative)
      r.bandwidth = summarizeBandwidth(guidance_bytes_, r.frames, options_.vehicle_hz, options_.ratio);
    else if (r.mode == Mode::kInfraAdvice)
      r.bandwidth = summarizeBandwidth(advice_bytes_, r.frames, options_.vehicle_hz, options_.ratio);
    else
      r.bandwidth = summarizeBandwidth({}, r.frames, options_.vehicle_hz, options_.ratio);
  }
  rep.guidance_messages = guidance_messages_;
  rep.rejections = rejections_;
  rep.advice_generated = advice_generated_;
  rep.advice_parse_failures = advice_failures_;
  rep.advice_errors = advice_errors_;
  for (const auto& [stage, v] : latency_)
    rep.latency[stage] = latencyStats(v);
  rep.activation = activation_;
  rep.activation_frames = activation_frames_;
  rep.activation_mean_ego_only = meanMass(activation_sum_ego_, activation_frames_);
  rep.activation_mean_cooperative = meanMass(activation_sum_coop_, activation_frames_);
  return rep;
}

}  // namespace evaluation
}  // namespace dh_vlm

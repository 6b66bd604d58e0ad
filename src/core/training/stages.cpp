// The three training stages (stages.h).
#include "dh_vlm/training/stages.h"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <iostream>

#include <nlohmann/json.hpp>

#include "dh_vlm/common/error.h"
#include "dh_vlm/training/scene_inputs.h"

namespace dh_vlm
{
namespace training
{
namespace
{
constexpr double kEgoHalfWidth = 1.85 / 2.0;

std::vector<int64_t> toIds(const std::vector<int32_t>& v)
{
  return std::vector<int64_t>(v.begin(), v.end());
}

int32_t requireToken(const text::Tokenizer& tok, const std::string& s)
{
  const int32_t id = tok.tokenToId(s);
  if (id < 0)
    throw Error("", "tokenizer", "has no " + s + " token");
  return id;
}

// Validation items: n of them spread evenly over the set, not the first sequence only.
template <typename T>
std::vector<T> spreadItems(const std::vector<T>& all, int64_t n)
{
  std::vector<T> out;
  const size_t count = std::min<size_t>(all.size(), static_cast<size_t>(std::max<int64_t>(n, 0)));
  for (size_t i = 0; i < count; ++i)
    out.push_back(all[i * all.size() / count]);
  return out;
}

// Calls fn(chunk) on consecutive chunks of at most `batch` items (the validation batches).
template <typename T, typename Fn>
void forEachChunk(const std::vector<T>& items, int64_t batch, Fn fn)
{
  const size_t step = static_cast<size_t>(std::max<int64_t>(batch, 1));
  for (size_t b = 0; b < items.size(); b += step)
    fn(std::vector<T>(items.begin() + static_cast<long>(b),
                      items.begin() + static_cast<long>(std::min(items.size(), b + step))));
}

template <typename T>
std::vector<T> pick(const std::vector<T>& items, const std::vector<size_t>& idx)
{
  std::vector<T> out;
  for (size_t i : idx)
    out.push_back(items[i]);
  return out;
}

double meanL2(const torch::Tensor& planned, const PlanningTargets& t)
{
  const torch::Tensor d = (planned - t.xy).norm(2, -1) * t.valid;
  return (d.sum() / t.valid.sum().clamp_min(1.0)).item<double>();
}

// The L2 summed over the valid steps of the samples with roadside_on_path, and their count.
std::pair<double, double> onPathL2(const torch::Tensor& planned, const PlanningTargets& t)
{
  const torch::Tensor m = t.valid * t.roadside_on_path.unsqueeze(-1);  // [B, N]
  const torch::Tensor d = (planned - t.xy).norm(2, -1) * m;
  return {d.sum().item<double>(), m.sum().item<double>()};
}

struct PlanningLossParts
{
  torch::Tensor total;
  double waypoint = 0, collision = 0, activation = 0;
};

// sample_weight: [B] on the waypoint and collision terms, or undefined (all 1).
PlanningLossParts planningLoss(const torch::Tensor& waypoints, const torch::Tensor& activation,
                               const PlanningTargets& t, const StageConfig& c,
                               const torch::Tensor& sample_weight = torch::Tensor())
{
  PlanningLossParts p;
  const torch::Tensor wp = waypointLoss(waypoints, t, sample_weight);
  const torch::Tensor col =
      collisionLoss(waypoints, t, kEgoHalfWidth, c.collision_margin_m, c.collision_ego_length_m, sample_weight);
  const torch::Tensor act = activationLoss(activation, t, c.activation_pos_weight, c.activation_roadside_weight);
  p.total = c.waypoint_weight * wp + c.collision_weight * col + c.activation_weight * act;
  p.waypoint = wp.item<double>();
  p.collision = col.item<double>();
  p.activation = act.item<double>();
  return p;
}

std::vector<const dataset::Sample*> samplesOf(const SampleStore& store,
                                              const std::vector<std::pair<size_t, size_t>>& items)
{
  std::vector<const dataset::Sample*> out;
  for (const auto& i : items)
    out.push_back(&store.at(i));
  return out;
}

int64_t promptTokens(const std::vector<model::ScenePrompt>& prompts)
{
  int64_t n = 0;
  for (const auto& p : prompts)
    n += p.layout.length;
  return n;
}
}  // namespace

SampleStore loadSampleStore(const std::string& dir)
{
  dataset::SampleSet set(dir);
  SampleStore store;
  store.dir = dir;
  store.sequences = set.header().sequences;
  for (size_t s = 0; s < store.sequences.size(); ++s)
  {
    store.samples.push_back(set.readSequence(s));
    for (size_t i = 0; i < store.samples.back().size(); ++i)
      store.all.emplace_back(s, i);
  }
  if (store.all.empty())
    throw Error(dir, "dataset.json", "the sample set holds no samples");
  return store;
}

std::vector<QaItem> loadQa(const std::string& path, const SampleStore& store)
{
  std::ifstream in(path);
  if (!in)
    throw Error(path, "", "cannot open");
  std::map<std::string, size_t> seq;
  for (size_t s = 0; s < store.sequences.size(); ++s)
    seq[store.sequences[s].sequence_id] = s;
  std::vector<QaItem> out;
  std::string line;
  size_t line_no = 0;
  while (std::getline(in, line))
  {
    ++line_no;
    if (line.empty())
      continue;
    nlohmann::json j;
    try
    {
      j = nlohmann::json::parse(line);
    }
    catch (const std::exception& e)
    {
      throw Error(path, "line " + std::to_string(line_no), std::string("not valid JSON: ") + e.what());
    }
    QaItem q;
    try
    {
      const std::string sid = j.at("sequence_id").get<std::string>();
      const long index = j.at("sample_index").get<long>();
      auto it = seq.find(sid);
      if (it == seq.end())
        throw Error(path, "line " + std::to_string(line_no) + ": sequence_id",
                    "'" + sid + "' is not in the sample set " + store.dir);
      if (index < 0 || static_cast<size_t>(index) >= store.samples[it->second].size())
        throw Error(path, "line " + std::to_string(line_no) + ": sample_index",
                    std::to_string(index) + " is outside sequence " + sid);
      q.sequence = it->second;
      q.index = static_cast<size_t>(index);
      q.type = j.at("type").get<std::string>();
      q.question = j.at("question").get<std::string>();
      q.answer = j.at("answer").get<std::string>();
    }
    catch (const nlohmann::json::exception& e)
    {
      throw Error(path, "line " + std::to_string(line_no), std::string("bad record: ") + e.what());
    }
    if (store.samples[q.sequence][q.index].infrastructure_frame_index < 0)
      continue;
    out.push_back(std::move(q));
  }
  if (out.empty())
    throw Error(path, "", "no usable QA records (none refers to a sample with an infrastructure sweep)");
  return out;
}

QaTokens qaTokens(const text::Tokenizer& tokenizer, const QaItem& item, int64_t max_answer_tokens)
{
  QaTokens t;
  if (item.type != "recommendation")
    t.question = toIds(tokenizer.encode(item.question + "\n", false));
  t.answer = toIds(tokenizer.encode(item.answer, false));
  if (static_cast<int64_t>(t.answer.size()) > max_answer_tokens - 1)
    t.answer.resize(static_cast<size_t>(max_answer_tokens - 1));
  t.answer.push_back(requireToken(tokenizer, "<|im_end|>"));
  return t;
}

std::vector<NamedTensor> stageParameters(model::TrainingStage stage, model::InfraModel* infra, model::EgoModel* ego,
                                         bool train_planner)
{
  model::applyTrainingStage(stage, infra, ego);
  if (train_planner)
  {
    if (stage != model::TrainingStage::kLatent || !ego)
      throw Error("", "train_planner", "only for stage 3 with an ego model");
    ego->heads().setTrainable("planner\\..*", true);
  }
  std::vector<NamedTensor> out;
  auto add = [&](const std::string& prefix, const std::vector<std::pair<std::string, torch::Tensor>>& named)
  {
    for (const auto& kv : named)
      if (kv.second.requires_grad())
        out.push_back({prefix + kv.first, kv.second});
  };
  if (infra)
  {
    add("infra.backbone.", infra->weights().named(".*"));
    add("infra.heads.", infra->heads().named(".*"));
  }
  if (ego)
  {
    add("ego.backbone.", ego->weights().named(".*"));
    add("ego.heads.", ego->heads().named(".*"));
  }
  return out;
}

// ------------------------------------------------------------------------------ stage 1

namespace
{
struct LmBatchResult
{
  torch::Tensor loss;
  int64_t tokens = 0, answer_tokens = 0, correct = 0;
};

LmBatchResult lmStep(const model::InfraModel& infra, const SampleStore& store, const std::vector<QaItem>& items,
                     int64_t max_answer_tokens)
{
  std::vector<model::ScenePrompt> prompts;
  std::vector<std::vector<int64_t>> appended, answers;
  std::vector<int64_t> begin;
  LmBatchResult r;
  for (const auto& q : items)
  {
    prompts.push_back(infra.buildPrompt(infraScene(store.samples[q.sequence][q.index])));
    const QaTokens t = qaTokens(infra.tokenizer(), q, max_answer_tokens);
    std::vector<int64_t> seq = t.question;
    seq.insert(seq.end(), t.answer.begin(), t.answer.end());
    appended.push_back(seq);
    answers.push_back(t.answer);
    begin.push_back(prompts.back().layout.length + static_cast<int64_t>(t.question.size()));
    r.tokens += prompts.back().layout.length + static_cast<int64_t>(seq.size());
  }
  const nn::ForwardOutput f = infra.lmBatch(prompts, appended);
  r.loss = lmLoss(f.logits, begin, answers, &r.answer_tokens, &r.correct);
  return r;
}
}  // namespace

std::vector<size_t> qaPool(const std::vector<QaItem>& qa, const std::map<std::string, int64_t>& repeat)
{
  std::vector<size_t> pool;
  for (size_t i = 0; i < qa.size(); ++i)
  {
    const auto it = repeat.find(qa[i].type);
    pool.insert(pool.end(), static_cast<size_t>(it == repeat.end() ? 1 : it->second), i);
  }
  return pool;
}

void trainStage1(model::InfraModel& infra, Trainer& trainer, const StageInputs& in)
{
  if (!in.train || !in.qa || in.qa->empty())
    throw Error("", "stage 1", "needs a sample set and its QA set");
  const StageConfig& c = trainer.config();
  const std::vector<QaItem>& val_pool = in.val_qa && !in.val_qa->empty() ? *in.val_qa : *in.qa;
  const SampleStore& val_store = in.val_qa && !in.val_qa->empty() && in.val ? *in.val : *in.train;
  const std::vector<QaItem> val_items = spreadItems(val_pool, c.val_samples);
  auto validate = [&]()
  {
    torch::NoGradGuard ng;
    double loss_sum = 0;
    int64_t tokens = 0, correct = 0;
    forEachChunk(val_items, c.batch_size,
                 [&](const std::vector<QaItem>& chunk)
                 {
                   const LmBatchResult r = lmStep(infra, val_store, chunk, c.max_answer_tokens);
                   loss_sum += r.loss.item<double>() * static_cast<double>(r.answer_tokens);
                   tokens += r.answer_tokens;
                   correct += r.correct;
                 });
    trainer.logValidation({{"loss", loss_sum / std::max<int64_t>(tokens, 1)},
                           {"token_accuracy", static_cast<double>(correct) / std::max<int64_t>(tokens, 1)}});
  };
  const std::vector<size_t> pool = qaPool(*in.qa, c.qa_repeat);
  if (trainer.step() == 0)
    validate();
  while (!trainer.finished())
  {
    std::vector<QaItem> items;
    for (size_t k : trainer.batchIndices(trainer.step(), pool.size()))
      items.push_back((*in.qa)[pool[k]]);
    const LmBatchResult r = lmStep(infra, *in.train, items, c.max_answer_tokens);
    trainer.update(r.loss, {{"token_accuracy", static_cast<double>(r.correct) / std::max<int64_t>(r.answer_tokens, 1)}},
                   r.tokens);
    if (trainer.validationDue(pool.size()))
      validate();
  }
}

// ------------------------------------------------------------------------------ stage 2

void trainStage2(model::EgoModel& ego, Trainer& trainer, const StageInputs& in)
{
  if (!in.train)
    throw Error("", "stage 2", "needs a sample set");
  const StageConfig& c = trainer.config();
  const int64_t cy = ego.activation().config().cellsY(), cx = ego.activation().config().cellsX();
  const SampleStore& val_store = in.val ? *in.val : *in.train;
  const auto val_items = spreadItems(val_store.all, c.val_samples);
  auto forward = [&](const SampleStore& store, const std::vector<std::pair<size_t, size_t>>& items,
                     PlanningTargets* targets, int64_t* tokens)
  {
    std::vector<model::ScenePrompt> prompts;
    for (const auto& i : items)
      prompts.push_back(ego.buildPrompt(egoScene(store.at(i))));
    *targets = planningTargets(samplesOf(store, items), cy, cx);
    *tokens = promptTokens(prompts);
    return ego.trainForward(prompts);
  };
  auto validate = [&]()
  {
    torch::NoGradGuard ng;
    double loss = 0, l2 = 0;
    int64_t batches = 0;
    forEachChunk(val_items, c.batch_size,
                 [&](const std::vector<std::pair<size_t, size_t>>& chunk)
                 {
                   PlanningTargets t;
                   int64_t tok = 0;
                   const model::EgoTrainOutput o = forward(val_store, chunk, &t, &tok);
                   loss += planningLoss(o.ego_only.waypoints, o.activation_ego, t, c).total.item<double>();
                   l2 += meanL2(o.ego_only.waypoints, t);
                   ++batches;
                 });
    trainer.logValidation(
        {{"loss", loss / std::max<int64_t>(batches, 1)}, {"l2_m", l2 / std::max<int64_t>(batches, 1)}});
  };
  if (trainer.step() == 0)
    validate();
  while (!trainer.finished())
  {
    const auto items = pick(in.train->all, trainer.batchIndices(trainer.step(), in.train->all.size()));
    PlanningTargets t;
    int64_t tokens = 0;
    const model::EgoTrainOutput o = forward(*in.train, items, &t, &tokens);
    const PlanningLossParts p = planningLoss(o.ego_only.waypoints, o.activation_ego, t, c);
    trainer.update(p.total, {{"waypoint", p.waypoint}, {"collision", p.collision}, {"activation", p.activation}},
                   tokens);
    if (trainer.validationDue(in.train->all.size()))
      validate();
  }
}

// ------------------------------------------------------------------------------ stage 3

InfraTapCache::InfraTapCache(const model::InfraModel& infra, const SampleStore& store, int ratio)
{
  torch::NoGradGuard ng;
  const auto& layers = infra.config().hla.layers;
  for (size_t s = 0; s < store.samples.size(); ++s)
  {
    for (const auto& kv : guidanceInputs(store.samples[s], ratio))
    {
      const model::ScenePrompt prompt = infra.buildPrompt(infraScene(store.samples[s][kv.second]));
      const model::PromptBatch b = infra.batch({prompt});
      nn::ForwardOptions fo;
      fo.taps = layers;
      fo.logits = nn::LogitsMode::None;
      const nn::ForwardOutput f = infra.weights().forward(b.embeds, b.positions, b.valid, fo);
      std::vector<torch::Tensor> per_layer;
      for (int64_t l : layers)
        per_layer.push_back(f.taps.at(l)[0]);                          // [T, H]
      taps_[{s, kv.first}] = torch::stack(per_layer, 0).contiguous();  // [|S|, T, H]
    }
  }
}

const torch::Tensor* InfraTapCache::find(size_t sequence, int sweep) const
{
  auto it = taps_.find({sequence, sweep});
  return it == taps_.end() ? nullptr : &it->second;
}

size_t InfraTapCache::bytes() const
{
  size_t n = 0;
  for (const auto& kv : taps_)
    n += static_cast<size_t>(kv.second.numel()) * kv.second.element_size();
  return n;
}

namespace
{
// The window entries (sweep indices, oldest first) of a sample's scheduled guidance; empty
// when it has none within max_age_s.
std::vector<int> windowOf(const model::InfraModel& infra, const InfraTapCache& cache, const SampleStore& store,
                          const std::pair<size_t, size_t>& item, int ratio, double max_age_s)
{
  const dataset::Sample& s = store.at(item);
  const dataset::GuidanceSlot slot = dataset::scheduledGuidance(s, store.sequences[item.first], ratio);
  if (slot.infrastructure_frame_index < 0 || slot.age_s > max_age_s || slot.age_s < -1e-6 ||
      !cache.find(item.first, slot.infrastructure_frame_index))
    return {};
  const auto& tc = infra.temporal().config();
  std::vector<int> out;
  for (int j : dataset::guidanceWindow(slot, ratio, static_cast<int>(tc.window)))
    if (slot.infrastructure_frame_index - j <= tc.max_age && cache.find(item.first, j))
      out.push_back(j);
  std::reverse(out.begin(), out.end());
  return out;
}
}  // namespace

std::vector<std::pair<size_t, size_t>> cooperativeItems(const SampleStore& store, const InfraTapCache& cache, int ratio,
                                                        double max_age_s)
{
  // HLA/G are not needed to decide; windowOf only reads the temporal config, which a
  // cache-only check cannot know: the newest entry alone decides usability.
  std::vector<std::pair<size_t, size_t>> out;
  for (const auto& i : store.all)
  {
    const dataset::Sample& s = store.at(i);
    const dataset::GuidanceSlot slot = dataset::scheduledGuidance(s, store.sequences[i.first], ratio);
    if (slot.infrastructure_frame_index >= 0 && slot.age_s <= max_age_s && slot.age_s >= -1e-6 &&
        cache.find(i.first, slot.infrastructure_frame_index))
      out.push_back(i);
  }
  return out;
}

torch::Tensor guidanceLatents(const model::InfraModel& infra, const InfraTapCache& cache, const SampleStore& store,
                              const std::vector<std::pair<size_t, size_t>>& items, int ratio, double max_age_s,
                              std::vector<bool>* usable)
{
  const int64_t bsz = static_cast<int64_t>(items.size());
  const int64_t m = infra.config().hla.num_latents, h = infra.config().llm.hidden_size;
  std::vector<std::vector<int>> windows;
  std::vector<std::pair<size_t, int>> entries;  // unique (sequence, sweep)
  std::map<std::pair<size_t, int>, int64_t> entry_row;
  int64_t k_max = 1, t_max = 1;
  for (const auto& it : items)
  {
    windows.push_back(windowOf(infra, cache, store, it, ratio, max_age_s));
    k_max = std::max<int64_t>(k_max, static_cast<int64_t>(windows.back().size()));
    for (int j : windows.back())
      if (entry_row.emplace(std::make_pair(it.first, j), static_cast<int64_t>(entries.size())).second)
      {
        entries.emplace_back(it.first, j);
        t_max = std::max<int64_t>(t_max, cache.find(it.first, j)->size(1));
      }
  }
  if (usable)
  {
    usable->clear();
    for (const auto& w : windows)
      usable->push_back(!w.empty());
  }
  if (entries.empty())
    return torch::zeros({bsz, m, h});
  const int64_t e = static_cast<int64_t>(entries.size());
  const int64_t layers = static_cast<int64_t>(infra.config().hla.layers.size());
  torch::Tensor states = torch::zeros({e, layers, t_max, h});  // [E, |S|, T, H]
  torch::Tensor valid = torch::zeros({e, t_max}, torch::kBool);
  for (int64_t r = 0; r < e; ++r)
  {
    const torch::Tensor& taps =
        *cache.find(entries[static_cast<size_t>(r)].first, entries[static_cast<size_t>(r)].second);
    const int64_t t = taps.size(1);
    states[r].narrow(1, 0, t).copy_(taps);
    valid[r].narrow(0, 0, t).fill_(true);
  }
  const torch::Tensor z_tilde = infra.hla().forward(states, valid).z;  // [E, M, H]
  // Windows per sample, oldest first, ages in sweeps from the scheduled (newest) one.
  std::vector<torch::Tensor> rows;
  torch::Tensor ages = torch::zeros({bsz, k_max}, torch::kInt64);
  torch::Tensor wvalid = torch::zeros({bsz, k_max}, torch::kBool);
  const torch::Tensor pad = torch::zeros({m, h});
  for (int64_t b = 0; b < bsz; ++b)
  {
    const auto& w = windows[static_cast<size_t>(b)];
    std::vector<torch::Tensor> slots;
    for (int64_t k = 0; k < k_max; ++k)
    {
      if (k < static_cast<int64_t>(w.size()))
      {
        const int j = w[static_cast<size_t>(k)];
        slots.push_back(z_tilde[entry_row.at({items[static_cast<size_t>(b)].first, j})]);
        ages[b][k] = w.back() - j;
        wvalid[b][k] = true;
      }
      else
        slots.push_back(pad);
    }
    if (w.empty())
      wvalid[b][0] = true;  // a zero row keeps G defined; the caller drops it
    rows.push_back(torch::stack(slots, 0));
  }
  return infra.temporal().forward(torch::stack(rows, 0), ages, wvalid);  // [B, M, H]
}

void initPlanningQuery(model::EgoModel& ego)
{
  // The last token of every ego prompt is the newline after "<|im_start|>assistant".
  const model::ScenePrompt p = ego.buildPrompt(model::SceneInput{});
  const int64_t last = p.tail.back();
  torch::NoGradGuard ng;
  const torch::Tensor row = ego.weights().embed(torch::tensor({last}, torch::kInt64));  // [1, He]
  const_cast<torch::Tensor&>(ego.heads().at("plan_query.embedding")).copy_(row);
}

void trainStage3(model::InfraModel& infra, model::EgoModel& ego, Trainer& trainer, const StageInputs& in)
{
  if (!in.train)
    throw Error("", "stage 3", "needs a sample set");
  const StageConfig& c = trainer.config();
  const int64_t cy = ego.activation().config().cellsY(), cx = ego.activation().config().cellsX();
  std::cerr << "[stage 3] caching the frozen infrastructure's taps ...\n";
  const InfraTapCache cache(infra, *in.train, c.ratio);
  const auto items_all = cooperativeItems(*in.train, cache, c.ratio, c.max_guidance_age_s);
  std::cerr << "[stage 3] " << cache.size() << " scheduled sweeps cached (" << cache.bytes() / (1 << 20) << " MiB), "
            << items_all.size() << " of " << in.train->all.size() << " samples have fresh guidance\n";
  if (items_all.empty())
    throw Error(in.train->dir, "stage 3", "no sample has scheduled guidance within max_guidance_age_s");
  std::unique_ptr<InfraTapCache> val_cache_own;
  const SampleStore& val_store = in.val ? *in.val : *in.train;
  if (in.val)
    val_cache_own = std::make_unique<InfraTapCache>(infra, *in.val, c.ratio);
  const InfraTapCache& val_cache = in.val ? *val_cache_own : cache;
  const auto val_items =
      spreadItems(cooperativeItems(val_store, val_cache, c.ratio, c.max_guidance_age_s), c.val_samples);
  std::size_t on_path = 0;
  for (const auto& i : items_all)
    on_path += roadsideOnPath(in.train->at(i), c.relevance_radius_m) ? 1 : 0;
  std::cerr << "[stage 3] " << on_path << " of them have a roadside-only agent on the ego's road (within "
            << c.relevance_radius_m << " m)";
  if (c.relevance_weight > 0)
    std::cerr << ", weighted " << 1.0 + c.relevance_weight << " x";
  std::cerr << "\n";

  auto forward = [&](const SampleStore& store, const InfraTapCache& tc,
                     const std::vector<std::pair<size_t, size_t>>& items, PlanningTargets* targets, int64_t* tokens)
  {
    std::vector<model::ScenePrompt> prompts;
    for (const auto& i : items)
      prompts.push_back(ego.buildPrompt(egoScene(store.at(i))));
    *targets = planningTargets(samplesOf(store, items), cy, cx, c.relevance_radius_m);
    *tokens = 2 * promptTokens(prompts);
    const torch::Tensor z = guidanceLatents(infra, tc, store, items, c.ratio, c.max_guidance_age_s);
    return ego.trainForward(prompts, z);
  };
  auto validate = [&]()
  {
    if (val_items.empty())
      return;
    torch::NoGradGuard ng;
    double loss = 0, l2 = 0, l2_ego = 0, on_path = 0, on_path_ego = 0, on_path_steps = 0;
    int64_t batches = 0;
    forEachChunk(val_items, c.batch_size,
                 [&](const std::vector<std::pair<size_t, size_t>>& chunk)
                 {
                   PlanningTargets t;
                   int64_t tok = 0;
                   const model::EgoTrainOutput o = forward(val_store, val_cache, chunk, &t, &tok);
                   loss += planningLoss(o.cooperative.waypoints, o.activation_coop, t, c).total.item<double>() +
                           c.ego_only_weight *
                               planningLoss(o.ego_only.waypoints, o.activation_ego, t, c).total.item<double>();
                   l2 += meanL2(o.cooperative.waypoints, t);
                   l2_ego += meanL2(o.ego_only.waypoints, t);
                   const auto [sc, n] = onPathL2(o.cooperative.waypoints, t);
                   on_path += sc;
                   on_path_ego += onPathL2(o.ego_only.waypoints, t).first;
                   on_path_steps += n;
                   ++batches;
                 });
    const double n = static_cast<double>(std::max<int64_t>(batches, 1));
    const double m = std::max(on_path_steps, 1.0);
    // The on-path figures are over the samples where a roadside-only agent is on the ego's road
    // (roadsideOnPath at relevance_radius_m): what the guidance is for.
    trainer.logValidation({{"loss", loss / n},
                           {"l2_m", l2 / n},
                           {"l2_ego_only_m", l2_ego / n},
                           {"l2_on_path_m", on_path / m},
                           {"l2_ego_only_on_path_m", on_path_ego / m}});
  };
  if (trainer.step() == 0)
    validate();
  while (!trainer.finished())
  {
    const auto items = pick(items_all, trainer.batchIndices(trainer.step(), items_all.size()));
    PlanningTargets t;
    int64_t tokens = 0;
    const model::EgoTrainOutput o = forward(*in.train, cache, items, &t, &tokens);
    const torch::Tensor weight = c.relevance_weight > 0 ? relevanceWeights(t, c.relevance_weight) : torch::Tensor();
    const PlanningLossParts p = planningLoss(o.cooperative.waypoints, o.activation_coop, t, c, weight);
    torch::Tensor total = p.total;
    double ego_wp = 0.0;
    if (c.ego_only_weight > 0)
    {
      const PlanningLossParts e = planningLoss(o.ego_only.waypoints, o.activation_ego, t, c);
      total = total + c.ego_only_weight * e.total;
      ego_wp = e.waypoint;
    }
    trainer.update(total,
                   {{"waypoint", p.waypoint},
                    {"collision", p.collision},
                    {"activation", p.activation},
                    {"ego_only_waypoint", ego_wp}},
                   tokens);
    if (trainer.validationDue(items_all.size()))
      validate();
  }
}

}  // namespace training
}  // namespace dh_vlm

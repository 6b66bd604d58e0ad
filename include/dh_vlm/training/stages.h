// The three training stages of DH-VLM (paper §4.1) over sample sets (dataset/sample_io.h) and
// the QA set (dataset/qa.h), on the shared optimiser loop (trainer.h):
//   stage 1  infrastructure backbone + projectors, causal LM loss on the answer tokens of the
//            QA set, the question's scene (its sample's fused queries) as the prompt. The
//            question follows the prompt's assistant header as "<question>\n", the answer as
//            "<answer><|im_end|>"; the recommendation type (advice) has no question, since the
//            prompt's own tail asks for advice: exactly what InfraModel::advise continues.
//   stage 2  ego backbone + projectors + planner + activation head on the ego-only path:
//            waypoint L1 (validity-masked) + the collision-aware term + activation BCE.
//   stage 3  HLA + G + IDLE + the planning query, both backbones frozen: the cooperative path
//            on the guidance of the 5:1 schedule at its true age (dataset::scheduledGuidance,
//            guidanceWindow; scene_inputs.h guidanceInputs for the infrastructure prompt of
//            each scheduled sweep). The frozen infrastructure backbone's tapped states of every
//            scheduled sweep are computed once and cached (InfraTapCache); HLA and G run on
//            them each step. Only samples whose scheduled guidance exists and is no older than
//            max_guidance_age_s train here (the others plan ego-only, stage 2's path).
//            Optionally (StageConfig::train_planner, on in the tiny recipe) the planner head
//            is fine-tuned too, on the cooperative loss plus ego_only_weight times the
//            ego-only path's: with the paper's set alone the frozen planner, fitted to pass-1
//            states, kept the cooperative path 4 % behind ego-only in L2 on our test set.
//            Before training, the planning query starts as the embedding of the prompt's last
//            token (the newline of the assistant header), so that pass 2 starts near the
//            ego-only planning state the planner was trained on.
#pragma once

#include <cstddef>
#include <map>
#include <string>
#include <utility>
#include <vector>

#include "dh_vlm/dataset/sample_io.h"
#include "dh_vlm/model/model_folder.h"
#include "dh_vlm/training/losses.h"
#include "dh_vlm/training/trainer.h"

namespace dh_vlm
{
namespace training
{
// A sample set read into memory.
struct SampleStore
{
  std::string dir;
  std::vector<dataset::SequenceInfo> sequences;
  std::vector<std::vector<dataset::Sample>> samples;  // per sequence, vehicle-frame order
  std::vector<std::pair<size_t, size_t>> all;         // (sequence, index) of every sample
  const dataset::Sample& at(const std::pair<size_t, size_t>& i) const
  {
    return samples[i.first][i.second];
  }
};
SampleStore loadSampleStore(const std::string& dir);

struct QaItem
{
  size_t sequence = 0, index = 0;  // the sample in a SampleStore
  std::string type, question, answer;
};
// Reads make_qa's JSON lines, resolving each record's (sequence_id, sample_index) in `store`;
// records whose sample has no infrastructure sweep are left out (no infrastructure prompt).
// Errors name the file and line.
std::vector<QaItem> loadQa(const std::string& path, const SampleStore& store);
// Stage 1's epoch: QA indices, each repeated repeat[type] times (absent: once), in file order.
std::vector<size_t> qaPool(const std::vector<QaItem>& qa, const std::map<std::string, int64_t>& repeat);

struct QaTokens
{
  std::vector<int64_t> question, answer;  // answer ends with <|im_end|>
};
QaTokens qaTokens(const text::Tokenizer& tokenizer, const QaItem& item, int64_t max_answer_tokens);

// The stage's trainable tensors by name (after model::applyTrainingStage): "infra." / "ego."
// + "backbone." / "heads." + the tensor's own name.
// With train_planner (stage 3 only), the ego's planner.* joins the trainable set.
std::vector<NamedTensor> stageParameters(model::TrainingStage stage, model::InfraModel* infra, model::EgoModel* ego,
                                         bool train_planner = false);

// The frozen infrastructure's tapped states [|S|, T, H] of every scheduled sweep of a store.
class InfraTapCache
{
public:
  InfraTapCache(const model::InfraModel& infra, const SampleStore& store, int ratio);
  // (sequence, sweep index) -> taps; nullptr when the sweep produced no guidance input.
  const torch::Tensor* find(size_t sequence, int sweep) const;
  size_t size() const
  {
    return taps_.size();
  }
  size_t bytes() const;

private:
  std::map<std::pair<size_t, int>, torch::Tensor> taps_;
};

// z_inf [B, M, H] of samples through HLA + G on cached taps (differentiable in HLA and G);
// `usable[b]` false where a sample has no scheduled guidance within max_age_s (its row is
// then zeros).
torch::Tensor guidanceLatents(const model::InfraModel& infra, const InfraTapCache& cache, const SampleStore& store,
                              const std::vector<std::pair<size_t, size_t>>& items, int ratio, double max_age_s,
                              std::vector<bool>* usable = nullptr);
// The samples of a store that stage 3 trains on (scheduled guidance present and fresh).
std::vector<std::pair<size_t, size_t>> cooperativeItems(const SampleStore& store, const InfraTapCache& cache, int ratio,
                                                        double max_age_s);

struct StageInputs
{
  const SampleStore* train = nullptr;
  const SampleStore* val = nullptr;  // may be null: validation on the first training items
  const std::vector<QaItem>* qa = nullptr;
  const std::vector<QaItem>* val_qa = nullptr;
};

// Each runs the loop to trainer.config().steps (from trainer.step(), so after a resume) and
// validates when due. Validation metrics: stage 1 loss, token_accuracy; stage 2 loss, l2_m
// (mean waypoint error over valid steps); stage 3 loss, l2_m (cooperative), l2_ego_only_m.
void trainStage1(model::InfraModel& infra, Trainer& trainer, const StageInputs& in);
void trainStage2(model::EgoModel& ego, Trainer& trainer, const StageInputs& in);
void trainStage3(model::InfraModel& infra, model::EgoModel& ego, Trainer& trainer, const StageInputs& in);
// Stage 3's planning-query initialisation (see above); called once before the first step.
void initPlanningQuery(model::EgoModel& ego);

}  // namespace training
}  // namespace dh_vlm

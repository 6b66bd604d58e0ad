// Frame matching, average precision and the evaluator (detection_metrics.h).
#include "dh_vlm/perception/detection_metrics.h"

#include <algorithm>
#include <cmath>
#include <numeric>

namespace dh_vlm
{
namespace perception
{
namespace
{
double bevDistance(const data::Box3d& a, const data::Box3d& b)
{
  return std::hypot(a.center.x() - b.center.x(), a.center.y() - b.center.y());
}

double bevRange(const data::Box3d& b)
{
  return std::hypot(b.center.x(), b.center.y());
}

bool finiteBox(const EvalBox& b)
{
  return b.box.center.allFinite();
}

}  // namespace

FrameMatch matchFrame(const std::vector<EvalBox>& preds, const std::vector<EvalBox>& gts, double max_distance,
                      bool class_aware)
{
  FrameMatch m;
  m.pred_to_gt.assign(preds.size(), -1);
  m.gt_to_pred.assign(gts.size(), -1);
  std::vector<int> order(preds.size());
  std::iota(order.begin(), order.end(), 0);
  // NaN scores rank last so that they cannot break the strict weak ordering.
  auto key = [&](int i)
  { return std::isfinite(preds[i].score) ? preds[i].score : -std::numeric_limits<double>::max(); };
  std::stable_sort(order.begin(), order.end(), [&](int a, int b) { return key(a) > key(b); });
  for (const int i : order)
  {
    int best = -1;
    double best_d = max_distance;
    for (std::size_t j = 0; j < gts.size(); ++j)
    {
      if (m.gt_to_pred[j] >= 0 || (class_aware && gts[j].cls != preds[i].cls))
      {
        continue;
      }
      const double d = bevDistance(preds[i].box, gts[j].box);
      if (d <= best_d)
      {
        best_d = d;
        best = static_cast<int>(j);
      }
    }
    if (best >= 0)
    {
      m.pred_to_gt[i] = best;
      m.gt_to_pred[best] = i;
    }
  }
  return m;
}

double averagePrecision(std::vector<std::pair<double, bool>> ranked, int num_gt)
{
  if (num_gt <= 0 || ranked.empty())
  {
    return 0.0;
  }
  std::stable_sort(ranked.begin(), ranked.end(),
                   [](const std::pair<double, bool>& a, const std::pair<double, bool>& b)
                   { return a.first > b.first; });
  std::vector<double> precision(ranked.size()), recall(ranked.size());
  int tp = 0;
  for (std::size_t k = 0; k < ranked.size(); ++k)
  {
    tp += ranked[k].second;
    precision[k] = tp / static_cast<double>(k + 1);
    recall[k] = tp / static_cast<double>(num_gt);
  }
  // Monotone envelope from the right, then the area over each recall step.
  for (std::size_t k = ranked.size() - 1; k > 0; --k)
  {
    precision[k - 1] = std::max(precision[k - 1], precision[k]);
  }
  double ap = 0.0, prev_recall = 0.0;
  for (std::size_t k = 0; k < ranked.size(); ++k)
  {
    if (recall[k] > prev_recall)
    {
      ap += (recall[k] - prev_recall) * precision[k];
      prev_recall = recall[k];
    }
  }
  return ap;
}

DetectionEvaluator::DetectionEvaluator(const MatchConfig& config) : config_(config) {}

int DetectionEvaluator::bucketOf(data::ObjectClass cls) const
{
  return config_.class_aware ? static_cast<int>(cls) : static_cast<int>(data::ObjectClass::kUnknown);
}

void DetectionEvaluator::addFrame(const std::string& sequence, const std::vector<EvalBox>& preds_in,
                                  const std::vector<EvalBox>& gts_in)
{
  ++frames_;
  std::vector<EvalBox> preds, gts;
  for (const EvalBox& b : preds_in)
  {
    if (!finiteBox(b))
    {
      ++invalid_;
    }
    else if (bevRange(b.box) <= config_.max_range)
    {
      preds.push_back(b);
    }
  }
  for (const EvalBox& b : gts_in)
  {
    if (!finiteBox(b))
    {
      ++invalid_;
    }
    else if (bevRange(b.box) <= config_.max_range)
    {
      gts.push_back(b);
    }
  }
  const FrameMatch m = matchFrame(preds, gts, config_.max_distance, config_.class_aware);
  for (std::size_t i = 0; i < preds.size(); ++i)
  {
    buckets_[bucketOf(preds[i].cls)].ranked.emplace_back(preds[i].score, m.pred_to_gt[i] >= 0);
  }
  std::map<std::string, std::string>& last = last_match_[sequence];
  for (std::size_t j = 0; j < gts.size(); ++j)
  {
    const EvalBox& g = gts[j];
    ++buckets_[bucketOf(g.cls)].num_gt;
    subset_gt_ += g.in_subset;
    const int i = m.gt_to_pred[j];
    if (i < 0)
    {
      continue;
    }
    subset_tp_ += g.in_subset;
    const EvalBox& p = preds[i];
    if (g.has_velocity && p.has_velocity && g.velocity.allFinite() && p.velocity.allFinite())
    {
      velocity_error_sum_ += (p.velocity - g.velocity).norm();
      ++velocity_pairs_;
    }
    if (!g.track_id.empty() && !p.track_id.empty())
    {
      auto it = last.find(g.track_id);
      if (it != last.end() && it->second != p.track_id)
      {
        ++id_switches_;
      }
      last[g.track_id] = p.track_id;
    }
  }
}

ClassMetrics DetectionEvaluator::metrics(data::ObjectClass cls) const
{
  const Bucket& b = buckets_[bucketOf(cls)];
  ClassMetrics c;
  c.num_gt = b.num_gt;
  c.num_pred = static_cast<int>(b.ranked.size());
  for (const auto& r : b.ranked)
  {
    c.true_positives += r.second;
  }
  c.precision = c.num_pred > 0 ? c.true_positives / static_cast<double>(c.num_pred) : 0.0;
  c.recall = c.num_gt > 0 ? c.true_positives / static_cast<double>(c.num_gt) : 0.0;
  c.ap = averagePrecision(b.ranked, b.num_gt);
  return c;
}

ClassMetrics DetectionEvaluator::overall() const
{
  ClassMetrics all;
  double ap_sum = 0.0;
  int ap_classes = 0;
  for (int k = 0; k < kBuckets; ++k)
  {
    const ClassMetrics c = metrics(static_cast<data::ObjectClass>(k));
    if (!config_.class_aware && k != static_cast<int>(data::ObjectClass::kUnknown))
    {
      continue;
    }
    all.num_gt += c.num_gt;
    all.num_pred += c.num_pred;
    all.true_positives += c.true_positives;
    if (c.num_gt > 0)
    {
      ap_sum += c.ap;
      ++ap_classes;
    }
  }
  all.precision = all.num_pred > 0 ? all.true_positives / static_cast<double>(all.num_pred) : 0.0;
  all.recall = all.num_gt > 0 ? all.true_positives / static_cast<double>(all.num_gt) : 0.0;
  all.ap = ap_classes > 0 ? ap_sum / ap_classes : 0.0;
  return all;
}

std::vector<data::ObjectClass> DetectionEvaluator::classes() const
{
  std::vector<data::ObjectClass> out;
  for (int k = 0; k < kBuckets; ++k)
  {
    if (buckets_[k].num_gt > 0 || !buckets_[k].ranked.empty())
    {
      out.push_back(static_cast<data::ObjectClass>(k));
    }
  }
  return out;
}

double DetectionEvaluator::idSwitchesPer100Frames() const
{
  return frames_ > 0 ? 100.0 * id_switches_ / frames_ : 0.0;
}

double DetectionEvaluator::meanVelocityError() const
{
  return velocity_pairs_ > 0 ? velocity_error_sum_ / velocity_pairs_ : std::numeric_limits<double>::quiet_NaN();
}

double DetectionEvaluator::subsetRecall() const
{
  return subset_gt_ > 0 ? subset_tp_ / static_cast<double>(subset_gt_) : std::numeric_limits<double>::quiet_NaN();
}

}  // namespace perception
}  // namespace dh_vlm

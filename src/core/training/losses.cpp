// Stage losses and targets (losses.h).
#include "dh_vlm/training/losses.h"

#include <algorithm>
#include <cmath>

#include "dh_vlm/common/error.h"
#include "dh_vlm/dataset/planning_metrics.h"
#include <torch/nn/functional.h>

namespace dh_vlm
{
namespace training
{
torch::Tensor lmLoss(const torch::Tensor& logits, const std::vector<int64_t>& answer_begin,
                     const std::vector<std::vector<int64_t>>& answers, int64_t* tokens, int64_t* correct)
{
  const int64_t bsz = logits.size(0), t_len = logits.size(1), vocab = logits.size(2);
  if (static_cast<int64_t>(answers.size()) != bsz || static_cast<int64_t>(answer_begin.size()) != bsz)
    throw Error("", "lmLoss", "one answer and one answer start per batch row expected");
  // targets[b, p] = the token at p + 1 where that is an answer token, -100 elsewhere.
  std::vector<int64_t> targets(static_cast<size_t>(bsz * t_len), -100);
  int64_t n = 0;
  for (int64_t b = 0; b < bsz; ++b)
  {
    const auto& a = answers[static_cast<size_t>(b)];
    for (size_t i = 0; i < a.size(); ++i)
    {
      const int64_t pos = answer_begin[static_cast<size_t>(b)] + static_cast<int64_t>(i) - 1;
      if (pos < 0 || pos >= t_len)
        throw Error("", "lmLoss", "answer token outside the logits' positions");
      targets[static_cast<size_t>(b * t_len + pos)] = a[i];
      ++n;
    }
  }
  if (n == 0)
    throw Error("", "lmLoss", "no answer tokens in the batch");
  const torch::Tensor tgt = torch::tensor(targets, torch::kInt64);
  const torch::Tensor flat = logits.reshape({bsz * t_len, vocab}).to(torch::kFloat32);
  if (tokens)
    *tokens = n;
  if (correct)
  {
    torch::NoGradGuard ng;
    const torch::Tensor m = tgt.ne(-100);
    *correct = flat.argmax(1).eq(tgt).logical_and(m).sum().item<int64_t>();
  }
  return torch::nn::functional::cross_entropy(flat, tgt,
                                              torch::nn::functional::CrossEntropyFuncOptions().ignore_index(-100));
}

bool roadsideOnPath(const dataset::Sample& s, double radius_m)
{
  if (!(radius_m > 0.0))
    return false;
  const std::vector<Eigen::Vector2d> cv = dataset::constantVelocityPlan(s);
  for (const auto& a : s.agents)
  {
    if (a.seen_by != dataset::kSeenByInfrastructure)
      continue;
    for (size_t k = 0; k < s.future_agents.size(); ++k)
    {
      const dataset::FutureAgents& fa = s.future_agents[k];
      if (!fa.valid)
        continue;
      for (const auto& f : fa.agents)
      {
        if (f.track_id != a.track_id)
          continue;
        const double reach = radius_m + 0.5 * std::hypot(f.box.l, f.box.w);
        const Eigen::Vector2d c = f.box.center.head<2>();
        if ((c - cv[k]).norm() <= reach)
          return true;
        if (k < s.future.xy.size() && k < s.future.valid.size() && s.future.valid[k] &&
            (c - s.future.xy[k]).norm() <= reach)
          return true;
      }
    }
  }
  return false;
}

torch::Tensor relevanceWeights(const PlanningTargets& t, double weight)
{
  return 1.0 + weight * t.roadside_on_path;
}

PlanningTargets planningTargets(const std::vector<const dataset::Sample*>& samples, int64_t cells_y, int64_t cells_x,
                                double relevance_radius_m)
{
  const int64_t bsz = static_cast<int64_t>(samples.size());
  const int64_t n = dataset::kFutureSteps;
  size_t max_agents = 1;
  for (const auto* s : samples)
    for (const auto& f : s->future_agents)
      max_agents = std::max(max_agents, f.agents.size());
  const int64_t a = static_cast<int64_t>(max_agents);
  PlanningTargets t;
  t.xy = torch::zeros({bsz, n, 2});
  t.valid = torch::zeros({bsz, n});
  t.agent_boxes = torch::zeros({bsz, n, a, 5});
  t.agent_boxes.select(3, 2).fill_(1.0);  // padding: a 1 m box far away and masked out
  t.agent_boxes.select(3, 3).fill_(1.0);
  t.agent_boxes.select(3, 0).fill_(1e4);
  t.agent_mask = torch::zeros({bsz, n, a});
  t.occupancy = torch::zeros({bsz, cells_y, cells_x});
  t.roadside_only = torch::zeros({bsz, cells_y, cells_x});
  t.yaw = torch::zeros({bsz, n});
  t.roadside_on_path = torch::zeros({bsz});
  auto yaw = t.yaw.accessor<float, 2>();
  auto on_path = t.roadside_on_path.accessor<float, 1>();
  auto xy = t.xy.accessor<float, 3>();
  auto valid = t.valid.accessor<float, 2>();
  auto boxes = t.agent_boxes.accessor<float, 4>();
  auto mask = t.agent_mask.accessor<float, 3>();
  auto occ = t.occupancy.accessor<float, 3>();
  auto road = t.roadside_only.accessor<float, 3>();
  for (int64_t b = 0; b < bsz; ++b)
  {
    const dataset::Sample& s = *samples[static_cast<size_t>(b)];
    if (static_cast<int64_t>(s.future.xy.size()) != n || s.future.valid.size() != s.future.xy.size() ||
        s.future.yaw.size() != s.future.xy.size())
      throw Error(s.sequence_id, "sample " + s.vehicle_frame + ": future",
                  "expected 10 waypoints with their headings and mask");
    on_path[b] = roadsideOnPath(s, relevance_radius_m) ? 1.0f : 0.0f;
    for (int64_t k = 0; k < n; ++k)
    {
      yaw[b][k] = static_cast<float>(s.future.yaw[static_cast<size_t>(k)]);
      xy[b][k][0] = static_cast<float>(s.future.xy[static_cast<size_t>(k)].x());
      xy[b][k][1] = static_cast<float>(s.future.xy[static_cast<size_t>(k)].y());
      valid[b][k] = s.future.valid[static_cast<size_t>(k)] ? 1.0f : 0.0f;
      const auto& fa = s.future_agents[static_cast<size_t>(k)];
      if (!fa.valid)
        continue;
      for (size_t i = 0; i < fa.agents.size(); ++i)
      {
        const data::Box3d& box = fa.agents[i].box;
        boxes[b][k][static_cast<int64_t>(i)][0] = static_cast<float>(box.center.x());
        boxes[b][k][static_cast<int64_t>(i)][1] = static_cast<float>(box.center.y());
        boxes[b][k][static_cast<int64_t>(i)][2] = static_cast<float>(box.l);
        boxes[b][k][static_cast<int64_t>(i)][3] = static_cast<float>(box.w);
        boxes[b][k][static_cast<int64_t>(i)][4] = static_cast<float>(box.yaw);
        mask[b][k][static_cast<int64_t>(i)] = 1.0f;
      }
    }
    const dataset::BevGrid& g = s.occupancy;
    if (g.config.height != cells_y || g.config.width != cells_x)
      throw Error(s.sequence_id, "sample " + s.vehicle_frame + ": occupancy",
                  "grid is " + std::to_string(g.config.width) + " x " + std::to_string(g.config.height) +
                      " cells, the activation head has " + std::to_string(cells_x) + " x " + std::to_string(cells_y));
    std::vector<dataset::GtAgent> hidden;
    for (const auto& a : s.agents)
      if (a.seen_by == dataset::kSeenByInfrastructure)
        hidden.push_back(a);
    const dataset::BevGrid r = dataset::rasterizeOccupancy(hidden, g.config);
    for (int64_t y = 0; y < cells_y; ++y)
      for (int64_t x = 0; x < cells_x; ++x)
      {
        occ[b][y][x] = g.at(static_cast<int>(x), static_cast<int>(y)) ? 1.0f : 0.0f;
        road[b][y][x] = r.at(static_cast<int>(x), static_cast<int>(y)) ? 1.0f : 0.0f;
      }
  }
  return t;
}

torch::Tensor waypointLoss(const torch::Tensor& planned, const PlanningTargets& t, const torch::Tensor& sample_weight)
{
  torch::Tensor m = t.valid.unsqueeze(-1);  // [B, N, 1]
  if (sample_weight.defined())
    m = m * sample_weight.view({-1, 1, 1});
  const torch::Tensor err = (planned - t.xy).abs() * m;  // [B, N, 2]
  return err.sum() / (m.sum() * 2.0).clamp_min(1.0);
}

torch::Tensor boxSignedDistance(const torch::Tensor& p, const torch::Tensor& boxes)
{
  const torch::Tensor dx = p.select(-1, 0) - boxes.select(-1, 0);
  const torch::Tensor dy = p.select(-1, 1) - boxes.select(-1, 1);
  const torch::Tensor c = torch::cos(boxes.select(-1, 4)), s = torch::sin(boxes.select(-1, 4));
  // The point in the box's own axes (rotate by -yaw).
  const torch::Tensor lx = c * dx + s * dy;
  const torch::Tensor ly = -s * dx + c * dy;
  const torch::Tensor qx = lx.abs() - boxes.select(-1, 2) * 0.5;
  const torch::Tensor qy = ly.abs() - boxes.select(-1, 3) * 0.5;
  // Outside: the distance to the nearest edge point (the sqrt gets a floor so that its
  // gradient stays finite on the boundary); inside: minus the distance to the nearest edge.
  const torch::Tensor ox = qx.clamp_min(0.0), oy = qy.clamp_min(0.0);
  const torch::Tensor outside = torch::sqrt(ox * ox + oy * oy + 1e-12);
  const torch::Tensor inside = torch::maximum(qx, qy).clamp_max(0.0);
  return torch::where(torch::maximum(qx, qy) > 0, outside, inside);
}

torch::Tensor collisionLoss(const torch::Tensor& planned, const PlanningTargets& t, double ego_half_width,
                            double margin, double ego_length, const torch::Tensor& sample_weight)
{
  torch::Tensor step_w = t.valid;  // [B, N]
  if (sample_weight.defined())
    step_w = step_w * sample_weight.view({-1, 1});
  const torch::Tensor m = t.agent_mask * step_w.unsqueeze(-1);  // [B, N, A]
  torch::Tensor sdf;
  if (ego_length <= 2.0 * ego_half_width)
  {
    sdf = boxSignedDistance(planned.unsqueeze(2), t.agent_boxes);  // [B, N, A]
  }
  else
  {
    const int64_t discs = static_cast<int64_t>(std::ceil(ego_length / (2.0 * ego_half_width)));
    const double reach = 0.5 * ego_length - ego_half_width;                              // the end discs' offset
    const torch::Tensor offsets = torch::linspace(-reach, reach, discs);                 // [D]
    const torch::Tensor dir = torch::stack({torch::cos(t.yaw), torch::sin(t.yaw)}, -1);  // [B, N, 2]
    const torch::Tensor centres =
        planned.unsqueeze(2) + dir.unsqueeze(2) * offsets.view({1, 1, -1, 1});                    // [B, N, D, 2]
    const torch::Tensor d = boxSignedDistance(centres.unsqueeze(3), t.agent_boxes.unsqueeze(2));  // [B, N, D, A]
    sdf = std::get<0>(d.min(2));                                                                  // [B, N, A]
  }
  const torch::Tensor hinge = torch::relu(margin + ego_half_width - sdf) * m;
  return hinge.sum() / step_w.sum().clamp_min(1.0);
}

torch::Tensor activationLoss(const torch::Tensor& logits, const PlanningTargets& t, double pos_weight,
                             double roadside_weight)
{
  namespace F = torch::nn::functional;
  auto options = F::BinaryCrossEntropyWithLogitsFuncOptions().pos_weight(torch::tensor({pos_weight}));
  if (roadside_weight > 0.0)
    options = options.weight(1.0 + roadside_weight * t.roadside_only);
  return F::binary_cross_entropy_with_logits(logits, t.occupancy, options);
}

}  // namespace training
}  // namespace dh_vlm

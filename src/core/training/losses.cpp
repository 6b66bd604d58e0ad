// Stage losses and targets (losses.h).
#include "dh_vlm/training/losses.h"

#include <algorithm>

#include "dh_vlm/common/error.h"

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

PlanningTargets planningTargets(const std::vector<const dataset::Sample*>& samples, int64_t cells_y, int64_t cells_x)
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
  auto xy = t.xy.accessor<float, 3>();
  auto valid = t.valid.accessor<float, 2>();
  auto boxes = t.agent_boxes.accessor<float, 4>();
  auto mask = t.agent_mask.accessor<float, 3>();
  auto occ = t.occupancy.accessor<float, 3>();
  auto road = t.roadside_only.accessor<float, 3>();
  for (int64_t b = 0; b < bsz; ++b)
  {
    const dataset::Sample& s = *samples[static_cast<size_t>(b)];
    if (static_cast<int64_t>(s.future.xy.size()) != n || s.future.valid.size() != s.future.xy.size())
      throw Error(s.sequence_id, "sample " + s.vehicle_frame + ": future", "expected 10 waypoints with their mask");
    for (int64_t k = 0; k < n; ++k)
    {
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

torch::Tensor waypointLoss(const torch::Tensor& planned, const PlanningTargets& t)
{
  const torch::Tensor m = t.valid.unsqueeze(-1);         // [B, N, 1]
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
                            double margin)
{
  const torch::Tensor p = planned.unsqueeze(2);                   // [B, N, 1, 2]
  const torch::Tensor sdf = boxSignedDistance(p, t.agent_boxes);  // [B, N, A]
  const torch::Tensor m = t.agent_mask * t.valid.unsqueeze(-1);
  const torch::Tensor hinge = torch::relu(margin + ego_half_width - sdf) * m;
  return hinge.sum() / t.valid.sum().clamp_min(1.0);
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

// Losses of the three training stages and the target tensors they take from samples
// (dataset/sample.h). All differentiable in the predictions; targets carry no grad.
//
//   lmLoss         stage 1: causal LM cross-entropy on the answer tokens only
//   waypointLoss   stages 2, 3: masked L1 between planned and true waypoints (UniV2X's
//                  planning loss), mean over the valid (sample, step, axis) entries
//   collisionLoss  stages 2, 3: the collision-aware term: for each valid step, each
//                  ground-truth agent at that step, hinge on the signed distance from the
//                  planned waypoint to the agent's BEV box grown by the ego's half width and
//                  a margin: relu(margin + ego_half_width - sdf), mean over the batch's steps.
//                  With an ego length, the ego's body instead: discs of the half width spaced
//                  along the true heading over the length (a point ego misses the bonnet
//                  hitting what the waypoint stops short of), the deepest one's hinge
//   activationLoss stages 2, 3: BCE with logits against the BEV occupancy, occupied cells
//                  weighted by pos_weight (they are a few percent of the grid); optionally
//                  the cells of roadside-only agents weighted (1 + roadside_weight) on top,
//                  for stage 3, whose cooperative path exists to add exactly those
#pragma once

#include <cstdint>
#include <vector>

#include <torch/types.h>
#include <torch/utils.h>

#include "dh_vlm/dataset/sample.h"

namespace dh_vlm
{
namespace training
{
// logits [B, T, V] of prompt + answer (InfraModel::lmBatch); answer b's tokens start at
// position answer_begin[b] and are answers[b]. Each answer token t is predicted by the logits
// at t - 1. Returns the mean over answer tokens; *tokens (optional) gets their count and
// *correct (optional) how many the argmax predicts.
torch::Tensor lmLoss(const torch::Tensor& logits, const std::vector<int64_t>& answer_begin,
                     const std::vector<std::vector<int64_t>>& answers, int64_t* tokens = nullptr,
                     int64_t* correct = nullptr);

struct PlanningTargets
{
  torch::Tensor xy;     // [B, N, 2] true waypoints (m, vehicle_lidar)
  torch::Tensor valid;  // [B, N] float 0/1
  // Ground-truth agents at each future step, padded: boxes [B, N, A, 5] (x, y, l, w, yaw),
  // mask [B, N, A] float (0 where padding or the step's labels are invalid).
  torch::Tensor agent_boxes;
  torch::Tensor agent_mask;
  torch::Tensor occupancy;  // [B, Y, X] float 0/1 (row-major by y, as the activation head)
  // [B, Y, X] float 0/1: the cells of the agents only the roadside labelled (seen_by ==
  // kSeenByInfrastructure), rasterised as occupancy is.
  torch::Tensor roadside_only;
  torch::Tensor yaw;  // [B, N] true heading at each waypoint (rad, vehicle_lidar)
  // [B] float 0/1: roadsideOnPath(sample, relevance_radius_m) (all 0 for a radius of 0).
  torch::Tensor roadside_on_path;
};
// From samples; the occupancy grid must be cells_y x cells_x (error naming the sample
// otherwise).
PlanningTargets planningTargets(const std::vector<const dataset::Sample*>& samples, int64_t cells_y, int64_t cells_x,
                                double relevance_radius_m = 0.0);

// Whether the sample is one where the roadside's view can change the plan: an agent only the
// roadside labels now (seen_by == kSeenByInfrastructure) is, at a valid future step k, within
// radius_m (plus its half diagonal) of where the ego would be then if it kept its velocity
// (sample.ego.velocity (k + 1) 0.5 s), or of its true waypoint k. The true path alone almost
// never qualifies: the expert already avoids what it yields to (on the default test split no
// hidden agent comes within 3 m of it, while 10 % of the frames have one within 3 m of the
// constant-velocity path). False for radius_m <= 0.
bool roadsideOnPath(const dataset::Sample& sample, double radius_m);

// Per-sample weights [B] for the cooperative losses: 1 + weight on roadside_on_path samples.
torch::Tensor relevanceWeights(const PlanningTargets& t, double weight);

// sample_weight: [B] or undefined (all 1): a weighted mean over the valid entries.
torch::Tensor waypointLoss(const torch::Tensor& planned, const PlanningTargets& t,
                           const torch::Tensor& sample_weight = torch::Tensor());
// Signed distance of points p [..., 2] to boxes [..., 5] (x, y, l, w, yaw), broadcast:
// negative inside. Exact for rectangles (the reference the test checks by hand).
torch::Tensor boxSignedDistance(const torch::Tensor& p, const torch::Tensor& boxes);
// ego_length <= 2 ego_half_width: the point ego about the waypoint; longer: the body's discs
// (ceil(ego_length / (2 ego_half_width)) of them, centred on the waypoint, the end ones
// ego_length / 2 - ego_half_width ahead and behind along t.yaw). sample_weight as waypointLoss.
torch::Tensor collisionLoss(const torch::Tensor& planned, const PlanningTargets& t, double ego_half_width,
                            double margin, double ego_length = 0.0,
                            const torch::Tensor& sample_weight = torch::Tensor());
// roadside_weight 0 is the plain pos-weighted BCE; > 0 multiplies the per-cell loss by
// (1 + roadside_weight) on t.roadside_only cells.
torch::Tensor activationLoss(const torch::Tensor& logits, const PlanningTargets& t, double pos_weight,
                             double roadside_weight = 0.0);

}  // namespace training
}  // namespace dh_vlm

// Oriented box of one cluster by search-based rectangle fitting (Zhang et al., "Efficient
// L-Shape Fitting for Vehicle Detection Using Laser Scanners", closeness criterion), so that a
// car seen from one corner still gets its heading, and a size/shape rule that names its
// DAIR-V2X class with per-class probabilities and a score.
#pragma once

#include "dh_vlm/perception/detection.h"

#include <Eigen/Core>

#include <vector>

namespace dh_vlm
{
namespace perception
{
struct RectangleFitConfig
{
  // Coarse search step over [0, 90) deg, then a fine step around the best coarse angle (deg).
  // 2 and 0.25 (was 1 and 0.1): 61 angles instead of 111 for every cluster of a sweep, the
  // heading still within the tracker's smoothing of it.
  double coarse_step_deg = 2.0;
  double fine_step_deg = 0.25;
  // Closeness criterion: distances below this count as this (m), so that one point on an edge
  // cannot dominate.
  double min_edge_distance = 0.01;
  // The angle search scores at most this many points (an even stride through the cluster);
  // the box extents use all of them. 0: no limit.
  int max_search_points = 120;
};

// Box around the points: yaw in (-pi/2, pi/2] along the longer BEV side (l >= w), z from the
// points' extent, the bottom lowered to ground_z when that is finite and at most
// max_ground_gap below the lowest point (the ground filter removed the object's lowest
// centimetres). No finite point gives a zero box at the origin.
data::Box3d fitRectangle(const std::vector<Eigen::Vector3f>& points, double ground_z,
                         const RectangleFitConfig& config = RectangleFitConfig(), double max_ground_gap = 0.5);

struct ClassRuleConfig
{
  // Log-size tolerances (standard deviations of log l, log w, log h) when the box is smaller
  // than the class's mean (partial views make boxes small) and when it is larger.
  double sigma_smaller = 0.45;
  double sigma_larger = 0.18;
  double sigma_height = 0.15;
  // Taller than the class's mean: a box is rarely taller than its object (its top is seen, its
  // bottom goes to the ground), so this is tighter; it keeps tree trunks from passing for
  // pedestrians.
  double sigma_height_larger = 0.08;
  // A box narrower than this (m) shows one face only (a vehicle's side or end seen square
  // on): its width says nothing about the object's, and its length may be the object's
  // length or its width, whichever fits the class better.
  double single_face_width = 0.3;
  // Boxes whose best class is further than this (squared normalised distance) are no object.
  double max_distance = 25.0;
  // Points at which the score stops growing with the point count.
  int full_score_points = 30;
};

// Mean size (l, w, h in m) of a class (README, synthetic data sizes).
Eigen::Vector3d classMeanSize(data::ObjectClass cls);

// Fills cls, class_probs and score of `detection` from its box and num_points: a Gaussian in
// log size per class times a class prior, normalised over the classes. Returns false (class
// kUnknown, score 0) when no class is within max_distance or the box is not finite.
bool classifyBySize(Detection& detection, const ClassRuleConfig& config = ClassRuleConfig());

// Amodal completion of a vehicle box (Car, Van, Truck, Bus; others unchanged, returns false):
// the points show only the faces towards the sensor (at the sensor frame's origin), so a box
// shorter or narrower than the class's mean size grows to it away from the sensor, the seen
// faces staying where they are. A single face (w < single_face_width) that fits the class's
// width better than its length is the vehicle's end: the box turns by 90 deg first. The size
// never shrinks.
bool completeVehicleBox(Detection& detection, const ClassRuleConfig& config = ClassRuleConfig());

}  // namespace perception
}  // namespace dh_vlm

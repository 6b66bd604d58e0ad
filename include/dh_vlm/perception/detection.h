// One object detected in one LiDAR sweep (before tracking): oriented box, class with per-class
// probabilities, and the point statistics that the agent query feature carries.
#pragma once

#include "dh_vlm/data/types.h"

#include <array>

namespace dh_vlm
{
namespace perception
{
// The ten DAIR-V2X classes, in data::ObjectClass order (kCar .. kTrafficCone).
constexpr int kNumClasses = 10;

// Index of a class in class_probs; -1 for kUnknown.
int classIndex(data::ObjectClass cls);
// The class at an index (kUnknown outside 0..kNumClasses-1).
data::ObjectClass classAt(int index);

// Coarse groups used for association gates.
enum class ClassGroup
{
  kVehicle,       // Car, Van
  kLargeVehicle,  // Truck, Bus
  kPedestrian,    // Pedestrian
  kRider,         // Cyclist, Tricyclist, Motorcyclist, Barrowlist
  kStatic,        // Trafficcone
  kUnknown
};
ClassGroup classGroup(data::ObjectClass cls);

struct Detection
{
  // Box in the sensor frame; the bottom face lies on the estimated ground where it is known.
  data::Box3d box;
  data::ObjectClass cls = data::ObjectClass::kUnknown;
  // Confidence in [0, 1].
  double score = 0.0;
  // Probability per class (sums to 1 when the classifier ran, all zero otherwise).
  std::array<float, kNumClasses> class_probs{};
  // Points of the cluster (after the voxel grid).
  int num_points = 0;
  // Heights of the cluster's points above the box bottom (m): mean and standard deviation.
  double height_mean = 0.0;
  double height_std = 0.0;
};

}  // namespace perception
}  // namespace dh_vlm

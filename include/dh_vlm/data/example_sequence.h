// A small hand-built V2X-Seq-SPD example, written through SpdWriter: one four-way intersection
// map, a vehicle driving through it at 10 Hz (straight, then a gentle left turn), two labelled
// cars and a pedestrian, LiDAR clouds with points on box surfaces and a ground plane, an
// infrastructure LiDAR on a pole at the corner with timestamps ~30 ms after the vehicle's,
// cooperative pairs with a nonzero system_error_offset, and a split file. Deterministic.
#pragma once

#include "dh_vlm/data/spd_dataset.h"

#include <string>

namespace dh_vlm
{
namespace data
{
struct ExampleSpdOptions
{
  int frames = 40;           // vehicle frames (10 Hz), >= 1
  bool with_images = false;  // small 320x180 JPEGs with camera calibration
  unsigned seed = 7;         // point sampling
  // Offset written into every cooperative pair. Each infrastructure frame's virtuallidar_to_world
  // is written perturbed so that the SPD convention (offset added to the i2v translation)
  // recovers the true infrastructure -> vehicle transform.
  SystemErrorOffset system_error_offset{0.3, -0.2};
};

// Writes the example data set into dir (created). Returns the sequence id ("0000").
std::string writeExampleSpd(const std::string& dir, const ExampleSpdOptions& options = ExampleSpdOptions());
std::string writeExampleSpd(const std::string& dir, int frames);

// Location name of the example map (maps/{name}.json).
constexpr const char* kExampleMapLocation = "example_crossing";

}  // namespace data
}  // namespace dh_vlm

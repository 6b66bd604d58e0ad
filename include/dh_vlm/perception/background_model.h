// Static background of a fixed (roadside) LiDAR, learned online over its sweeps, as roadside
// pipelines do: a range image over azimuth x elevation in the sensor frame keeps, per cell, a
// few range modes, each with the fraction of sweeps in which the cell returned a point at
// (about) that range. A point is background when its cell (or a neighbour) holds a mode at the
// point's range that is occupied in at least `background_fraction` of the sweeps. Buildings,
// trees, poles, fences and kerb furniture are; moving road users are not.
//
// Learning rate. Every mode follows w <- w + a (h - w) once per sweep, h = 1 when the cell
// returned a point at the mode's range, 0 when it returned nothing there and nothing in front
// of it; a mode hidden behind a nearer return (a car in front of a wall) is left unchanged, so
// that occlusion does not erase the background. a = max(1 / n, learning_rate), n = sweeps seen:
// a plain running fraction over the first 1 / learning_rate sweeps, then exponential
// forgetting with a time constant of 1 / learning_rate sweeps (300 s at 10 Hz by default).
// Standing still. Once the rate is at its floor a, a new object's weight after t sweeps is
// 1 - (1 - a)^t: it reaches the default 0.6 after 0.92 / a sweeps (4.6 min at 10 Hz), so a car
// waiting at a red light stays foreground. While the model is young (a = 1 / n) an object is
// background once it has stood still in 60 % of the sweeps seen so far: a car parked, or
// waiting, since learning started is (test/core/perception_background_test.cpp measures it on
// the real roadside sweeps).
//
// The model is saved to one file per intersection, with what it was built for (intersection,
// LiDAR id, sensor pose); loading refuses another intersection or a moved sensor.
#pragma once

#include "dh_vlm/data/types.h"

#include <Eigen/Geometry>

#include <cstdint>
#include <string>
#include <vector>

namespace dh_vlm
{
namespace perception
{
// The layout of the range image; fixed once a model exists (saved with it).
struct BackgroundGrid
{
  // Cell size (deg); 0.4 deg is 0.35 m at 50 m. The DAIR-V2X roadside LiDAR does not return
  // on the same angles every sweep: in 0.2 deg cells the occupancy of a wall splits over
  // neighbouring cells (about half of the facade points stayed below the fraction), 0.4 deg
  // cells hold it (measured on the development subset, see perception_background_test).
  double azimuth_resolution_deg = 0.4;
  double elevation_resolution_deg = 0.4;
  // Elevation rows cover [min, max) (deg, from the sensor's x-y plane); points outside are
  // never background and never learned.
  double elevation_min_deg = -60.0;
  double elevation_max_deg = 60.0;
  // Range limits (m): nearer or farther points are never background and never learned.
  double min_range = 1.0;
  double max_range = 250.0;
  // Range modes per cell: an edge cell sees a pole and the wall behind it, a cell of road at a
  // grazing angle spans metres of range; spare modes keep passing traffic from evicting a mode
  // that is still being learned. 6: of the road and kerb points 3 modes kept 75 %, 6 85 %.
  int modes_per_cell = 6;
};

struct BackgroundModelConfig
{
  BackgroundGrid grid;
  // A range matches a mode within max(range_tolerance, range_tolerance_per_metre * range) (m).
  double range_tolerance = 0.3;
  double range_tolerance_per_metre = 0.01;
  // A point is background when a matching mode is occupied in at least this fraction of the
  // sweeps (the mode weight).
  double background_fraction = 0.6;
  // Before the model has seen this many sweeps nothing is background (a fraction of few sweeps
  // says little).
  int min_sweeps = 10;
  // The point's cell and the cells within this many rows / columns are looked up: the detector
  // asks about voxel centroids, not the LiDAR's own returns.
  int neighbour_cells = 1;
  // Floor of the per-sweep rate a (see the header comment); 1 / 3000: 300 s at 10 Hz.
  double learning_rate = 1.0 / 3000.0;
};

// What a model was built for, saved with it.
struct BackgroundIdentity
{
  // DAIR-V2X intersection_loc ("yizhuang08").
  std::string intersection;
  // The LiDAR's id where known ("" otherwise).
  std::string lidar_id;
  // Sensor (virtual LiDAR) -> world.
  Eigen::Isometry3d sensor_to_world = Eigen::Isometry3d::Identity();
};

// What a loader expects of a file.
struct BackgroundExpectation
{
  // "" accepts any.
  std::string intersection;
  // "" accepts any (and a file without an id).
  std::string lidar_id;
  // Checked against the file's sensor_to_world when set.
  bool check_pose = false;
  Eigen::Isometry3d sensor_to_world = Eigen::Isometry3d::Identity();
  // Largest translation (m) and rotation angle (deg) between the two poses. 1 m: the DAIR-V2X-C
  // cooperative calibration offset moves virtuallidar_to_world by up to ~0.9 m without the
  // sensor moving; a re-mounted or another LiDAR is further off.
  double translation_tolerance = 1.0;
  double rotation_tolerance_deg = 1.0;
};

// Translation (m) and rotation angle (deg) between two poses.
struct PoseDifference
{
  double translation = 0.0;
  double rotation_deg = 0.0;
};
PoseDifference poseDifference(const Eigen::Isometry3d& a, const Eigen::Isometry3d& b);

// Checks a model's identity against an expectation; throws dh_vlm::Error(file, field, ...)
// naming the field that differs ("intersection", "lidar_id", "sensor_to_world").
void checkBackgroundIdentity(const BackgroundIdentity& identity, const BackgroundExpectation& expect,
                             const std::string& file);

// Per-call counts of filter() / update().
struct BackgroundStats
{
  int input_points = 0;
  int background_points = 0;
  // update(): modes created in this sweep.
  int new_modes = 0;
};

class BackgroundModel
{
public:
  // Throws dh_vlm::Error naming the field of a config it cannot use (resolutions <= 0, empty
  // elevation or range interval, modes_per_cell outside 1..8, a fraction outside (0, 1], ...).
  explicit BackgroundModel(const BackgroundModelConfig& config = BackgroundModelConfig(),
                           const BackgroundIdentity& identity = BackgroundIdentity());

  // Learns one sweep (sensor frame). Non-finite points are ignored.
  void update(const data::PointCloud& cloud);
  void update(const std::vector<Eigen::Vector3f>& points);

  // True when p (sensor frame) lies on the learned background; false for non-finite points,
  // points outside the grid and while fewer than min_sweeps sweeps were learned.
  bool isBackground(const Eigen::Vector3f& p) const;

  // The foreground points (intensity and per-point time kept alongside).
  data::PointCloud filter(const data::PointCloud& cloud, BackgroundStats* stats = nullptr) const;

  // Saves to / loads from one file (format in background_model.cpp). load() throws
  // dh_vlm::Error naming the file and field: not a background file, another version, a
  // truncated or malformed file, or an identity that the expectation refuses.
  void save(const std::string& path) const;
  static BackgroundModel load(const std::string& path, const BackgroundExpectation& expect = BackgroundExpectation());

  // Sweeps learned so far.
  std::int64_t sweeps() const
  {
    return sweeps_;
  }
  const BackgroundModelConfig& config() const
  {
    return config_;
  }
  const BackgroundIdentity& identity() const
  {
    return identity_;
  }
  void setIdentity(const BackgroundIdentity& identity)
  {
    identity_ = identity;
  }
  // The thresholds and the rate may change on a loaded model (the grid may not): throws
  // dh_vlm::Error when config.grid differs from this model's grid or a value is unusable.
  void setConfig(const BackgroundModelConfig& config);
  // Modes with a weight > 0.
  std::size_t activeModes() const;
  // Modes at or above background_fraction.
  std::size_t backgroundModes() const;
  // Weight and range of a cell's modes (tests and diagnostics); cell = row * columns + column.
  int rows() const
  {
    return rows_;
  }
  int columns() const
  {
    return cols_;
  }
  // Cell of a point, -1 outside the grid.
  int cellOf(const Eigen::Vector3f& p, float* range = nullptr) const;
  float modeWeight(int cell, int mode) const
  {
    return cells_[static_cast<std::size_t>(cell) * modes_ + mode].weight;
  }
  float modeRange(int cell, int mode) const
  {
    return cells_[static_cast<std::size_t>(cell) * modes_ + mode].range;
  }

private:
  float tolerance(float range) const;
  bool matchesBackground(int cell, float range) const;
  void cacheConfig();

  BackgroundModelConfig config_;
  BackgroundIdentity identity_;
  int rows_ = 0;
  int cols_ = 0;
  int modes_ = 0;
  std::int64_t sweeps_ = 0;
  // config_ in the hot loops' terms (single precision, reciprocals).
  float inv_azimuth_res_ = 0.0f;
  float inv_elevation_res_ = 0.0f;
  float elevation_min_ = 0.0f;
  float tolerance_ = 0.0f;
  float tolerance_per_metre_ = 0.0f;
  float fraction_ = 0.0f;
  struct Mode
  {
    float range = 0.0f;
    float weight = 0.0f;  // 0: empty slot
  };
  // Scratch of update() per cell: the nearest return of this sweep, the nearest that matched
  // no mode, and a bit per mode that was hit.
  struct Scratch
  {
    float nearest;
    float unmatched;
    std::uint8_t hits;
  };
  // Per cell x mode, a cell's modes side by side (one cache line for 6 modes): the update and
  // the lookup touch one or a few cells per point.
  std::vector<Mode> cells_;
  std::vector<Scratch> scratch_;
  // Cells that returned a point in this sweep.
  std::vector<int> touched_;
  // Cells holding at least one mode (kept sorted on demand).
  std::vector<std::uint8_t> has_modes_;
  std::vector<int> active_cells_;
};

}  // namespace perception
}  // namespace dh_vlm

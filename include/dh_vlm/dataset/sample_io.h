// The on-disk format of a sample set (sample.h), version 1. A folder:
//
//   DIR/dataset.json          header (JSON, below)
//   DIR/samples/SEQ.bin       the samples of sequence SEQ, in vehicle-frame order
//   DIR/maps/LOCATION.json    the HD maps the samples refer to (data::writeHdMap layout)
//
// dataset.json: {"format": "dh_vlm_samples", "version": 1, "source_root", "split" (train, val,
// test or all), "queries" (labels or perception), "future": {"steps": 10, "step_s": 0.5},
// "occupancy": {"x_min", "y_min", "resolution", "width", "height"} (m, cells),
// "feature_dims": {"agent": 32, "lane": 32, "fused_agent": 68}, "sequences": [{"sequence_id",
// "location", "scenario", "control", "lanes", "file", "num_samples", "infrastructure_frames":
// [["000000", 1.6e9], ...] (frame id, stamp s)}], "num_samples"}.
//
// SEQ.bin: little-endian. Magic "DHVLMSMP", u32 version (1), u32 sample count, then per sample a
// u32 byte length and the record, whose fields follow the order of struct Sample:
//   str = u32 length + bytes; f32 / f64 IEEE; i32; u8; iso = 16 f64 (4x4 column-major)
//   strings sequence_id, location, scenario, vehicle_frame, infrastructure_frame,
//   pair_infrastructure_frame; i32 vehicle_frame_index, infrastructure_frame_index; f64
//   vehicle_stamp, infrastructure_stamp; iso vehicle_lidar_to_world, infrastructure_to_vehicle;
//   side vehicle, side infrastructure (side = f64 stamp, u32 n agents + agents, u32 n lanes +
//   lanes); fused = f64 frame_stamp, f64 time, u32 n + agents, u32 n + lanes;
//   ego = f64 speed, acceleration, yaw_rate, vx, vy;
//   future = u32 n, n x (f64 x, f64 y, f64 yaw, u8 valid), u8 command;
//   u32 n + current agents; 10 x (u8 valid, u32 n + agents);
//   occupancy = i32 width, i32 height, f64 x_min, y_min, resolution, bit-packed cells
//   (ceil(w*h/8) bytes, cell i in bit i % 8 of byte i / 8).
//   agent query = i32 track_id, u8 source, str category, f32 score, 3 f64 centre, f32 length,
//   width, height, yaw, 3 f64 velocity, u32 n + n f32 feature;
//   lane query = str lane_id, lane_type, turn_direction, u8 is_intersection,
//   has_traffic_control, u32 n + n x 3 f64 centreline, f64 length, distance, u32 n + n f32 feature;
//   gt agent = str track_id, u8 class (data::ObjectClass order), 7 f64 box (x, y, z, l, w, h,
//   yaw), 2 f64 velocity, u8 seen_by.
// A reader refuses another magic or version, a record whose length disagrees with its fields,
// a truncated file or a count above the bytes present, naming the file and the sample index.
#pragma once

#include "dh_vlm/dataset/sample.h"

#include <cstdint>
#include <fstream>
#include <string>
#include <vector>

namespace dh_vlm
{
namespace dataset
{
constexpr int kSampleFormatVersion = 1;

struct DatasetHeader
{
  std::string source_root;
  std::string split = "all";
  std::string queries = "labels";
  BevGridConfig occupancy;
  std::vector<SequenceInfo> sequences;
  std::size_t num_samples = 0;
};

// Serialises one sample (the record layout above, without the length prefix), and back.
std::vector<std::uint8_t> encodeSample(const Sample& sample);
// file and index name the record in errors.
Sample decodeSample(const std::vector<std::uint8_t>& bytes, const std::string& file, std::size_t index);

// Writes a sample set folder sequence by sequence.
class SampleWriter
{
public:
  // Creates DIR, DIR/samples and DIR/maps.
  SampleWriter(const std::string& dir, const DatasetHeader& header);
  ~SampleWriter();

  // Starts SEQ.bin (the previous sequence's file is closed).
  void beginSequence(const SequenceInfo& info);
  void add(const Sample& sample);
  void writeMap(const data::HdMap& map);
  // Closes the last file and writes dataset.json (sequences with their sample counts).
  void finish();

  const DatasetHeader& header() const
  {
    return header_;
  }

private:
  void closeSequence();

  std::string dir_;
  DatasetHeader header_;
  std::ofstream out_;
  std::string file_;
  std::uint32_t count_ = 0;
  bool open_ = false;
  bool finished_ = false;
};

// Reads a sample set folder.
class SampleSet
{
public:
  // Reads DIR/dataset.json (the samples are read on demand).
  explicit SampleSet(const std::string& dir);

  const DatasetHeader& header() const
  {
    return header_;
  }
  const std::string& dir() const
  {
    return dir_;
  }
  // All samples of one sequence (by position in header().sequences), in vehicle-frame order.
  std::vector<Sample> readSequence(std::size_t sequence_index) const;
  // DIR/maps/LOCATION.json; throws dh_vlm::Error naming the file when it is absent.
  data::HdMap loadMap(const std::string& location) const;

private:
  std::string dir_;
  DatasetHeader header_;
};

}  // namespace dataset
}  // namespace dh_vlm

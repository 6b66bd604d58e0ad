// Entry points of the data-reader fuzz targets (fuzz/data_*_fuzz.cpp), shared with the
// regression gtest test/core/data_fuzz_regressions_test.cpp so that the two cannot drift. Each
// writes the input where the reader expects a file, runs the reader and checks the result's
// invariants; a refused input throws (dh_vlm::Error or std::exception).
#pragma once

#include "dh_vlm/common/error.h"
#include "dh_vlm/data/calib.h"
#include "dh_vlm/data/dair_v2x_c.h"
#include "dh_vlm/data/hd_map.h"
#include "dh_vlm/data/labels.h"
#include "dh_vlm/data/pcd_io.h"
#include "dh_vlm/data/spd_dataset.h"

#include "fuzz_scratch.h"

#include <pcl/console/print.h>

#include <cstdint>
#include <exception>
#include <functional>
#include <string>
#include <vector>

namespace dh_vlm_fuzz
{
// PCD file (any encoding) through readPcd.
inline void fuzzPcd(const uint8_t* data, std::size_t size)
{
  // PCL prints every header complaint to stderr, which would slow the fuzzer down tenfold.
  static const bool quiet = []
  {
    pcl::console::setVerbosityLevel(pcl::console::L_ALWAYS);
    return true;
  }();
  (void)quiet;
  const std::string path = scratch().write("cloud.pcd", data, size);
  const dh_vlm::data::PointCloud cloud = dh_vlm::data::readPcd(path);
  require(cloud.intensity.size() == cloud.points.size(), "pcd: one intensity per point");
  require(cloud.timestamp.empty() || cloud.timestamp.size() == cloud.points.size(), "pcd: one timestamp per point");
  // A cloud cannot hold more points than the file has bytes (every encoding needs >= 1 per point).
  require(cloud.points.size() <= size, "pcd: more points than bytes");
}

// Runs every reader on the same input; throws the first error when all of them refuse it.
inline void anyOf(const std::vector<std::function<void()>>& readers)
{
  std::exception_ptr first;
  for (const auto& read : readers)
  {
    try
    {
      read();
      return;
    }
    catch (const std::exception&)
    {
      if (!first)
        first = std::current_exception();
    }
  }
  std::rethrow_exception(first);
}

// A calibration file: rigid transform (plain and nested under "transform", with the optional
// relative_error) or camera intrinsics.
inline void fuzzCalib(const uint8_t* data, std::size_t size)
{
  const std::string path = scratch().write("calib.json", data, size);
  anyOf({[&] { dh_vlm::data::readTransformCalib(path, false); }, [&] { dh_vlm::data::readTransformCalib(path, true); },
         [&] { dh_vlm::data::readCameraIntrinsic(path); }});
}

// A label list (camera, LiDAR, cooperative or world labels: one reader for all of them).
inline void fuzzLabels(const uint8_t* data, std::size_t size)
{
  const std::string path = scratch().write("label.json", data, size);
  const std::vector<dh_vlm::data::Label> labels = dh_vlm::data::readLabels(path);
  for (const auto& l : labels)
    require(l.world_8_points.empty() || l.world_8_points.size() == 8, "labels: 0 or 8 world points");
}

inline void fuzzHdMap(const uint8_t* data, std::size_t size)
{
  const std::string path = scratch().write("maps/loc.json", data, size);
  const dh_vlm::data::HdMap map = dh_vlm::data::readHdMap(path);
  for (const auto& lane : map.lanes)
    require(!lane.centerline.empty() || !lane.left_boundary.empty() || !lane.right_boundary.empty(),
            "hd map: lane without geometry");
}

// Splits the input at NUL bytes (which JSON text cannot hold) into up to `parts` files.
inline std::vector<std::string> splitAtNul(const uint8_t* data, std::size_t size, std::size_t parts)
{
  std::vector<std::string> out(1);
  for (std::size_t i = 0; i < size; ++i)
  {
    if (data[i] == 0 && out.size() < parts)
      out.emplace_back();
    else
      out.back().push_back(static_cast<char>(data[i]));
  }
  return out;
}

// Files that data_info records may point at: the seeds (fuzz/seeds/data_spd_info) name "p" as
// every path and frames 000000..000009, so that records pass the existence checks and the
// reader gets as far as building sequences.
inline const std::string& spdRoot()
{
  static const std::string root = []
  {
    const Scratch& s = scratch();
    s.write("spd/vehicle-side/p", "");
    s.write("spd/infrastructure-side/p", "");
    for (int k = 0; k < 10; ++k)
      s.write("spd/cooperative/label/00000" + std::to_string(k) + ".json", "[]");
    return s.path("spd");
  }();
  return root;
}

// V2X-Seq-SPD: the input is vehicle-side, infrastructure-side and cooperative data_info.json
// and the split file, separated by NUL bytes ("[]" for an absent data_info part, no split file
// when that part is absent). Frames whose files are missing are skipped (skip_missing).
inline void fuzzSpdInfo(const uint8_t* data, std::size_t size)
{
  const std::string& root = spdRoot();
  const std::vector<std::string> parts = splitAtNul(data, size, 4);
  const char* files[] = {"spd/vehicle-side/data_info.json", "spd/infrastructure-side/data_info.json",
                         "spd/cooperative/data_info.json"};
  for (std::size_t i = 0; i < 3; ++i)
    scratch().write(files[i], i < parts.size() ? parts[i] : std::string("[]"));
  if (parts.size() > 3)
    scratch().write("spd/cooperative-split-data-spd.json", parts[3]);
  else
    scratch().remove("spd/cooperative-split-data-spd.json");

  dh_vlm::data::DatasetOptions options;
  options.skip_missing = true;
  const dh_vlm::data::SpdDataset ds(root, options);
  for (const std::string& id : ds.sequenceIds())
  {
    const dh_vlm::data::SpdSequence& s = ds.sequence(id);
    for (std::size_t v : s.vehicle_frames)
      require(v < ds.vehicleFrames().size(), "spd: vehicle frame index");
    for (std::size_t k : s.infrastructure_frames)
      require(k < ds.infrastructureFrames().size(), "spd: infrastructure frame index");
    for (std::size_t c : s.cooperative_pairs)
      require(c < ds.cooperativePairs().size(), "spd: pair index");
  }
  for (const auto& pair : ds.cooperativePairs())
    require(ds.pairOfVehicleFrame(pair.vehicle_frame) == &pair, "spd: pair lookup");
  ds.loadSplit();
}

// Files that DAIR-V2X-C records may point at: the seeds name "p.pcd" for both clouds (so the
// frame ids are "p") and "l.json" for the label.
inline const std::string& dairRoot()
{
  static const std::string root = []
  {
    const Scratch& s = scratch();
    for (const char* f : {"dair/p.pcd", "dair/l.json", "dair/vehicle-side/calib/lidar_to_novatel/p.json",
                          "dair/vehicle-side/calib/novatel_to_world/p.json",
                          "dair/infrastructure-side/calib/virtuallidar_to_world/p.json"})
      s.write(f, "");
    return s.path("dair");
  }();
  return root;
}

// DAIR-V2X-C: the input is cooperative/data_info.json.
inline void fuzzDairV2xCInfo(const uint8_t* data, std::size_t size)
{
  const std::string& root = dairRoot();
  scratch().write("dair/cooperative/data_info.json", data, size);
  dh_vlm::data::DatasetOptions options;
  options.skip_missing = true;
  const dh_vlm::data::DairV2xCDataset ds(root, options);
  require(ds.frames().size() + ds.skipped().count() <= size, "dair-v2x-c: more records than bytes");
}

}  // namespace dh_vlm_fuzz

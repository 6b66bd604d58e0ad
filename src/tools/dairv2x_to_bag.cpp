// dairv2x_to_bag: converts V2X-Seq-SPD sequences or a DAIR-V2X-C root into rosbags (point
// clouds, optional images, tf tree, ground-truth boxes, ego future path, driving command, the
// SPD sequence's HD map).
// The conversion itself lives in dh_vlm_ros (dh_vlm/ros/dairv2x_bag.h); this file is the
// command line, the progress bar and the closing summary.
#include "cli.h"
#include "dh_vlm/common/error.h"
#include "dh_vlm/ros/dairv2x_bag.h"

#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <optional>
#include <string>
#include <vector>

namespace
{
using dh_vlm::Error;
using dh_vlm::rosglue::BagSummary;

struct Arguments
{
  std::string root;
  std::string format;
  std::vector<std::string> sequences;
  bool all = false;
  std::string out;
  bool images = false;
  bool skip_missing = false;
};

// Returns the exit code when main should stop (after --help or a bad command line).
std::optional<int> parseArguments(int argc, char** argv, Arguments& args)
{
  CLI::App app{
      "Converts V2X-Seq-SPD sequences or a DAIR-V2X-C root into rosbags (point clouds, optional "
      "images, tf tree, ground-truth boxes, ego future path, driving command).",
      "dairv2x_to_bag"};
  dh_vlm::tools::configureApp(app);
  app.add_option("--root", args.root,
                 "data set root (V2X-Seq-SPD: vehicle-side/, infrastructure-side/, cooperative/; "
                 "DAIR-V2X-C: the cooperative-vehicle-infrastructure folder)")
      ->required()
      ->check(CLI::ExistingDirectory);
  app.add_option("--format", args.format, "spd (V2X-Seq-SPD) or dair-v2x-c")
      ->required()
      ->check(CLI::IsMember({"spd", "dair-v2x-c"}));
  // One ID per --sequence, as before CLI11: a second word is an error, not a second ID.
  CLI::Option* sequence =
      app.add_option("--sequence", args.sequences,
                     "SPD sequence / DAIR-V2X-C record (batch_id) to convert (repeatable)")
          ->allow_extra_args(false);
  app.add_flag("--all", args.all, "every sequence (SPD) / every record (DAIR-V2X-C)")->excludes(sequence);
  app.add_option("--out", args.out,
                 "output bag; with several sequences / records a directory receiving ID.bag / batch_ID.bag each")
      ->required();
  app.add_flag("--images", args.images, "also write the camera images");
  app.add_flag("--skip-missing", args.skip_missing,
               "leave out (and count) frames whose files are missing or unreadable");
  return dh_vlm::tools::parseCommandLine(app, argc, argv);
}

// A one-line progress bar on stderr, redrawn in place on a terminal and printed every 10% when
// stderr is a file.
class ProgressBar
{
public:
  explicit ProgressBar(std::string label) : label_(std::move(label)), tty_(isatty(STDERR_FILENO) != 0)
  {
    start_ = std::chrono::steady_clock::now();
  }

  void update(std::size_t done, std::size_t total)
  {
    const int percent = total == 0 ? 100 : static_cast<int>(100 * done / total);
    if (!tty_ && percent / 10 == last_decile_ && done != total)
    {
      return;
    }
    last_decile_ = percent / 10;
    const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
    constexpr int kWidth = 30;
    const int filled = percent * kWidth / 100;
    std::fprintf(stderr, "%s%s [%s%s] %3d%% %zu/%zu frames %.1f frames/s%s", tty_ ? "\r" : "", label_.c_str(),
                 std::string(filled, '#').c_str(), std::string(kWidth - filled, '.').c_str(), percent, done, total,
                 elapsed > 0 ? done / elapsed : 0.0, tty_ ? "" : "\n");
    if (tty_ && done == total)
    {
      std::fputc('\n', stderr);
    }
    std::fflush(stderr);
  }

private:
  std::string label_;
  bool tty_;
  int last_decile_ = -1;
  std::chrono::steady_clock::time_point start_;
};

std::string humanBytes(std::uint64_t bytes)
{
  char text[32];
  if (bytes >= (1ull << 30))
  {
    std::snprintf(text, sizeof(text), "%.2f GiB", bytes / double(1ull << 30));
  }
  else if (bytes >= (1ull << 20))
  {
    std::snprintf(text, sizeof(text), "%.2f MiB", bytes / double(1ull << 20));
  }
  else if (bytes >= 1024)
  {
    std::snprintf(text, sizeof(text), "%.1f KiB", bytes / 1024.0);
  }
  else
  {
    std::snprintf(text, sizeof(text), "%llu B", static_cast<unsigned long long>(bytes));
  }
  return text;
}

void printSummary(const BagSummary& s)
{
  std::printf("bag %s%s%s\n", s.bag_path.c_str(),
              s.sequence_id.empty() ? "" : (" (sequence / record " + s.sequence_id + ")").c_str(),
              s.intersection.empty() ? "" : (" at " + s.intersection).c_str());
  std::printf("  frames: %zu vehicle, %zu infrastructure, %zu cooperative; %zu skipped\n", s.vehicle_frames,
              s.infrastructure_frames, s.cooperative_frames, s.skipped_frames);
  std::printf("  labels: %zu vehicle frames with cooperative labels, %zu with the vehicle's own; "
              "%zu roadside frames with their own\n",
              s.cooperative_label_frames, s.vehicle_label_frames, s.infrastructure_label_frames);
  if (s.frames_without_pose > 0)
  {
    std::printf("  %zu vehicle frames without a pose: no tf, ego future or command for them\n", s.frames_without_pose);
  }
  std::printf("  duration: %.3f s (%.6f .. %.6f)\n", s.durationSeconds(), s.start.toSec(), s.end.toSec());
  if (!s.map_location.empty())
  {
    std::printf("  map: %s (latched /map, /map/markers)\n", s.map_location.c_str());
  }
  std::printf("  %-36s %10s %12s\n", "topic", "messages", "bytes");
  std::uint64_t total = 0;
  for (const auto& [topic, stats] : s.topics)
  {
    std::printf("  %-36s %10zu %12s\n", topic.c_str(), stats.messages, humanBytes(stats.bytes).c_str());
    total += stats.bytes;
  }
  std::printf("  messages %s, file %s\n", humanBytes(total).c_str(), humanBytes(s.file_bytes).c_str());
  for (const std::string& r : s.skip_reasons)
  {
    std::printf("  skipped %s\n", r.c_str());
  }
  for (const std::string& w : s.warnings)
  {
    std::printf("  warning: %s\n", w.c_str());
  }
}

int run(const Arguments& args)
{
  const auto format = dh_vlm::rosglue::parseDatasetFormat(args.format);
  dh_vlm::data::DatasetOptions dataset_options;
  dataset_options.skip_missing = args.skip_missing;
  dh_vlm::rosglue::BagWriterOptions options;
  options.images = args.images;
  options.skip_missing = args.skip_missing;

  const auto wall_start = std::chrono::steady_clock::now();
  std::vector<BagSummary> summaries;
  std::size_t dataset_skipped = 0;
  std::vector<std::string> dataset_reasons;
  if (format == dh_vlm::rosglue::DatasetFormat::kSpd)
  {
    if (!args.all && args.sequences.empty())
    {
      throw Error("", "--sequence", "give --sequence ID (repeatable) or --all");
    }
    const dh_vlm::data::SpdDataset dataset(args.root, dataset_options);
    dataset_skipped = dataset.skipped().count();
    dataset_reasons = dataset.skipped().reasons;
    const std::vector<std::string> ids = args.all ? dataset.sequenceIds() : args.sequences;
    if (ids.empty())
    {
      throw Error(args.root, "vehicle-side/data_info.json", "no sequence in the data set");
    }
    const bool one_file = ids.size() == 1;
    const std::filesystem::path out(args.out);
    if (!one_file && out.extension() == ".bag")
    {
      throw Error("", "--out",
                  "names one bag file, but " + std::to_string(ids.size()) +
                      " sequences are converted: give a directory (one ID.bag per sequence)");
    }
    for (const std::string& id : ids)
    {
      const std::string path = one_file && out.extension() == ".bag" ? out.string() : (out / (id + ".bag")).string();
      ProgressBar bar("sequence " + id);
      options.progress = [&bar](std::size_t done, std::size_t total) { bar.update(done, total); };
      summaries.push_back(dh_vlm::rosglue::writeSpdSequenceBag(dataset, id, path, options));
    }
  }
  else
  {
    // DAIR-V2X-C records (batches) play the part of SPD sequences: --sequence names a batch_id.
    if (!args.all && args.sequences.empty())
    {
      throw Error("", "--sequence", "give --sequence BATCH_ID (a DAIR-V2X-C record, repeatable) or --all");
    }
    const dh_vlm::data::DairV2xCDataset dataset(args.root, dataset_options);
    dataset_skipped = dataset.skipped().count();
    dataset_reasons = dataset.skipped().reasons;
    if (!dataset.hasSideFrames())
    {
      throw Error(args.root, "vehicle-side/data_info.json, infrastructure-side/data_info.json",
                  "not found: needed for every frame's time and pose");
    }
    std::vector<std::string> ids = args.sequences;
    if (args.all)
    {
      for (const dh_vlm::data::DairV2xCRecord& r : dataset.records())
      {
        ids.push_back(r.batch_id);
      }
    }
    const std::filesystem::path out(args.out);
    const bool one_file = ids.size() == 1 && out.extension() == ".bag";
    if (ids.size() > 1 && out.extension() == ".bag")
    {
      throw Error("", "--out",
                  "names one bag file, but " + std::to_string(ids.size()) +
                      " records are converted: give a directory (one BATCH_ID.bag per record)");
    }
    for (const std::string& id : ids)
    {
      const std::string name = id.empty() ? "dair_v2x_c" : "batch_" + id;
      const std::string path = one_file ? out.string() : (out / (name + ".bag")).string();
      ProgressBar bar("record " + name);
      options.progress = [&bar](std::size_t done, std::size_t total) { bar.update(done, total); };
      summaries.push_back(dh_vlm::rosglue::writeDairV2xCRecordBag(dataset, id, path, options));
    }
  }
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - wall_start).count();

  std::size_t frames = 0;
  for (const BagSummary& s : summaries)
  {
    printSummary(s);
    frames += s.vehicle_frames + s.infrastructure_frames;
  }
  if (dataset_skipped > 0)
  {
    std::printf("skipped while reading the data set: %zu frames\n", dataset_skipped);
    for (const std::string& r : dataset_reasons)
    {
      std::printf("  %s\n", r.c_str());
    }
  }
  std::printf("converted %zu bag(s), %zu frames in %.2f s (%.0f frames/min)\n", summaries.size(), frames, wall,
              wall > 0 ? 60.0 * frames / wall : 0.0);
  return 0;
}

}  // namespace

int main(int argc, char** argv)
{
  Arguments args;
  if (const auto exit_code = parseArguments(argc, argv, args))
  {
    return *exit_code;
  }
  try
  {
    return run(args);
  }
  catch (const dh_vlm::Error& e)
  {
    // Data set errors and the flag combinations the parser cannot check (--sequence with
    // DAIR-V2X-C, a .bag --out for several sequences) keep the exit status they always had.
    std::fprintf(stderr, "dairv2x_to_bag: error: %s\n", e.what());
    return 2;
  }
  catch (const std::exception& e)
  {
    std::fprintf(stderr, "dairv2x_to_bag: error: %s\n", e.what());
    return 1;
  }
}

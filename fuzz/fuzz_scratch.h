// Scratch files for the fuzz entry points (fuzz/*_fuzz_entries.h): the readers take paths, so
// each input is written to a file in a per-process folder first. Shared by the libFuzzer
// targets and the regression gtests (test/core/*_fuzz_regressions_test.cpp).
#pragma once

#include <unistd.h>

#include <algorithm>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <string>
#include <vector>

namespace dh_vlm_fuzz
{
// Folder removed when the process exits normally (a crash leaves it for inspection).
class Scratch
{
public:
  Scratch() : root_(std::filesystem::temp_directory_path() / ("dh_vlm_fuzz_" + std::to_string(::getpid())))
  {
    std::filesystem::remove_all(root_);
    std::filesystem::create_directories(root_);
  }
  ~Scratch()
  {
    std::error_code ec;
    std::filesystem::remove_all(root_, ec);
  }
  std::string path(const std::string& relative) const
  {
    return (root_ / relative).string();
  }
  // Writes the bytes to root/relative (parents created) and returns the full path.
  std::string write(const std::string& relative, const uint8_t* data, std::size_t size) const
  {
    const std::filesystem::path p = root_ / relative;
    std::filesystem::create_directories(p.parent_path());
    std::ofstream out(p, std::ios::binary | std::ios::trunc);
    out.write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
    return p.string();
  }
  std::string write(const std::string& relative, const std::string& text) const
  {
    return write(relative, reinterpret_cast<const uint8_t*>(text.data()), text.size());
  }
  void remove(const std::string& relative) const
  {
    std::error_code ec;
    std::filesystem::remove(root_ / relative, ec);
  }

private:
  std::filesystem::path root_;
};

inline const Scratch& scratch()
{
  static const Scratch s;
  return s;
}

// A broken invariant of a reader's result (not a refused input): abort, so that libFuzzer
// reports the input as a crash and the regression gtest dies instead of passing.
inline void require(bool ok, const char* what)
{
  if (!ok)
  {
    std::fprintf(stderr, "dh_vlm fuzz invariant broken: %s\n", what);
    std::abort();
  }
}

// Inputs kept from earlier findings: test/data/fuzz_regressions/TARGET/FILE for every TARGET that
// starts with prefix (e.g. "data_"), files sorted by name.
inline std::map<std::string, std::vector<std::string>> regressionInputs(const std::string& folder,
                                                                        const std::string& prefix)
{
  std::map<std::string, std::vector<std::string>> out;
  std::error_code ec;
  for (const auto& target : std::filesystem::directory_iterator(folder, ec))
  {
    const std::string name = target.path().filename().string();
    if (!target.is_directory() || name.rfind(prefix, 0) != 0)
      continue;
    std::vector<std::string>& files = out[name];
    for (const auto& f : std::filesystem::directory_iterator(target.path()))
      if (f.is_regular_file())
        files.push_back(f.path().string());
    std::sort(files.begin(), files.end());
  }
  return out;
}

}  // namespace dh_vlm_fuzz

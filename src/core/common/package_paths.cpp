// Package file lookup (package_paths.h).
#include "dh_vlm/common/package_paths.h"

#include <dlfcn.h>

#include <cstdlib>
#include <filesystem>
#include <vector>

#include "dh_vlm/common/error.h"

namespace dh_vlm
{
namespace fs = std::filesystem;

std::string findPackagePath(const std::string& relative, const std::string& env_var)
{
  std::vector<fs::path> candidates;
  const fs::path rel(relative);
  if (const char* env = env_var.empty() ? nullptr : std::getenv(env_var.c_str()))
  {
    // The variable names the folder of the first component: DH_VLM_MODELS_DIR=/x finds
    // "models/ego-tiny" as /x/ego-tiny.
    fs::path rest;
    for (auto it = std::next(rel.begin()); it != rel.end(); ++it)
      rest /= *it;
    candidates.push_back(fs::path(env) / rest);
  }
  if (const char* root = std::getenv("DH_VLM_PACKAGE_DIR"))
    candidates.push_back(fs::path(root) / rel);
  std::error_code ec;
  // Folders above this library (a nodelet runs inside /usr/lib/nodelet/nodelet, so the
  // executable alone says nothing about where the package is), then above the executable.
  std::vector<fs::path> starts;
  Dl_info info;
  if (dladdr(reinterpret_cast<void*>(&findPackagePath), &info) != 0 && info.dli_fname != nullptr)
    starts.push_back(fs::absolute(fs::path(info.dli_fname), ec));
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  if (!ec)
    starts.push_back(exe);
  for (const fs::path& start : starts)
  {
    for (fs::path p = start.parent_path(); !p.empty() && p != p.root_path(); p = p.parent_path())
    {
      candidates.push_back(p / rel);
      candidates.push_back(p / "share" / "dh_vlm" / rel);
    }
  }
  for (const auto& c : candidates)
  {
    if (fs::exists(c, ec))
      return c.string();
  }
  throw Error("", relative,
              "not found in $" + env_var +
                  " nor in a folder above the dh_vlm libraries or the executable (or its share/dh_vlm)");
}

std::string findModelConfig(const std::string& name, const std::string& flag)
{
  std::error_code ec;
  if (fs::is_regular_file(name, ec))
    return name;
  if (const char* env = std::getenv("DH_VLM_CONFIG_DIR"))
  {
    const fs::path p = fs::path(env) / name;
    if (fs::exists(p, ec))
      return p.string();
  }
  try
  {
    return findPackagePath("config/models/" + name, "");
  }
  catch (const Error&)
  {
    throw Error("", flag, "no config/models/" + name + " found (set DH_VLM_CONFIG_DIR)");
  }
}

}  // namespace dh_vlm

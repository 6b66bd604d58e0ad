// Package file lookup: the override variable first, then the folders above the library.
#include <gtest/gtest.h>

#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>

#include "dh_vlm/common/error.h"
#include "dh_vlm/common/package_paths.h"

namespace dh_vlm
{
namespace
{
namespace fs = std::filesystem;

TEST(PackagePaths, FindsTheSourceTreesFilesAboveTheLibrary)
{
  // The build folder lies below the source checkout, so config/ is found from the library's
  // own location (as a nodelet loaded into nodelet's executable must).
  const std::string got = findPackagePath("config/models/dhvlm-ego-tiny.yaml", "");
  EXPECT_TRUE(fs::exists(got)) << got;
  EXPECT_EQ(fs::path(got).filename(), "dhvlm-ego-tiny.yaml");
}

TEST(PackagePaths, VariableStandsInForTheFirstComponentAndComesFirst)
{
  const fs::path dir = fs::temp_directory_path() / ("dh_vlm_paths_" + std::to_string(::getpid()));
  fs::create_directories(dir / "ego-tiny");
  setenv("DH_VLM_TEST_MODELS", dir.c_str(), 1);
  EXPECT_EQ(fs::path(findPackagePath("models/ego-tiny", "DH_VLM_TEST_MODELS")), dir / "ego-tiny");
  try
  {
    findPackagePath("models/no-such-model", "DH_VLM_TEST_MODELS");
    FAIL();
  }
  catch (const Error& e)
  {
    EXPECT_NE(std::string(e.what()).find("models/no-such-model"), std::string::npos) << e.what();
  }
  unsetenv("DH_VLM_TEST_MODELS");
  fs::remove_all(dir);
}

}  // namespace
}  // namespace dh_vlm

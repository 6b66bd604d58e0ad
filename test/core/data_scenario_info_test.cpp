// scenario-info.json: round trip, absence, and the errors of a malformed file.
#include "dh_vlm/common/error.h"
#include "dh_vlm/data/scenario_info.h"

#include <gtest/gtest.h>

#include <unistd.h>
#include <filesystem>
#include <fstream>

namespace dh_vlm
{
namespace data
{
namespace
{
class ScenarioInfoTest : public ::testing::Test
{
protected:
  void SetUp() override
  {
    dir_ = (std::filesystem::temp_directory_path() / ("dh_vlm_scen_" + std::to_string(::getpid()))).string();
    std::filesystem::create_directories(dir_);
  }
  void TearDown() override
  {
    std::filesystem::remove_all(dir_);
  }
  void write(const std::string& text)
  {
    std::ofstream(dir_ + "/" + kScenarioInfoFileName) << text;
  }
  std::string error()
  {
    try
    {
      readScenarioInfo(dir_);
    }
    catch (const Error& e)
    {
      return e.field();
    }
    return "(accepted)";
  }
  std::string dir_;
};

TEST_F(ScenarioInfoTest, RoundTripAndAbsence)
{
  EXPECT_FALSE(readScenarioInfo(dir_).has_value());
  ScenarioInfo info;
  info["0000"] = {"occluded_pedestrian", "signal", 2};
  info["0003"] = {"dense", "all_way_stop", 3};
  writeScenarioInfo(dir_, info);
  const auto back = readScenarioInfo(dir_);
  ASSERT_TRUE(back);
  ASSERT_EQ(back->size(), 2u);
  EXPECT_EQ(back->at("0003").scenario, "dense");
  EXPECT_EQ(back->at("0003").control, "all_way_stop");
  EXPECT_EQ(back->at("0003").lanes, 3);
  EXPECT_EQ(back->at("0000").control, "signal");
}

TEST_F(ScenarioInfoTest, MalformedFilesNameTheField)
{
  write("{\"format\": \"other\", \"version\": 1, \"sequences\": {}}");
  EXPECT_EQ(error(), "format");
  write("{\"format\": \"dh_vlm_scenario_info\", \"version\": 7, \"sequences\": {}}");
  EXPECT_EQ(error(), "version");
  write("{\"format\": \"dh_vlm_scenario_info\", \"version\": 1, \"sequences\": []}");
  EXPECT_EQ(error(), "sequences");
  write("{\"format\": \"dh_vlm_scenario_info\", \"version\": 1, \"sequences\": {\"0001\": {\"control\": \"yield\"}}}");
  EXPECT_EQ(error(), "sequences.0001.control");
  write("{\"format\": \"dh_vlm_scenario_info\", \"version\": 1, \"sequences\": {\"0001\": {\"lanes\": \"x\"}}}");
  EXPECT_EQ(error(), "sequences.0001.lanes");
  write("{not json");
  EXPECT_EQ(error(), "");
}

}  // namespace
}  // namespace data
}  // namespace dh_vlm

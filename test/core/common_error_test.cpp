// The error type names file and field in its message.
#include <gtest/gtest.h>

#include "dh_vlm/common/error.h"

TEST(Error, NamesFileAndField)
{
  const dh_vlm::Error e("calib/lidar_to_novatel/000001.json", "transform.rotation", "expected 3x3, got 2x3");
  EXPECT_STREQ(e.what(), "calib/lidar_to_novatel/000001.json: transform.rotation: expected 3x3, got 2x3");
  EXPECT_EQ(e.file(), "calib/lidar_to_novatel/000001.json");
  EXPECT_EQ(e.field(), "transform.rotation");
  EXPECT_STREQ(dh_vlm::Error("", "x", "bad").what(), "x: bad");
}

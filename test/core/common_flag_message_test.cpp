// The tools' flagMessage (src/tools/cli.h): a core error about a field the tool gave from a
// flag reads with the flag in the field's place, the file and the message kept; other errors
// (another field, no field, not a dh_vlm::Error) read as they are.
#include <gtest/gtest.h>

#include <stdexcept>

#include "../../src/tools/cli.h"

namespace dh_vlm
{
namespace tools
{
namespace
{
const FlagOfField kFlags = {{"evaluation mode", "--mode"}, {"output folder", "--out"}};

TEST(FlagMessage, NamesTheFlagInPlaceOfTheField)
{
  EXPECT_EQ(flagMessage(Error("", "evaluation mode", "unknown mode 'x'"), kFlags), "--mode: unknown mode 'x'");
  EXPECT_EQ(flagMessage(Error("/d", "output folder", "cannot write"), kFlags), "/d: --out: cannot write");
}

TEST(FlagMessage, LeavesOtherErrorsAsTheyAre)
{
  EXPECT_EQ(flagMessage(Error("/f.json", "split", "bad"), kFlags), "/f.json: split: bad");
  EXPECT_EQ(flagMessage(Error("/f.json", "", "cannot read"), kFlags), "/f.json: cannot read");
  EXPECT_EQ(flagMessage(Error("plain message"), kFlags), "plain message");
  EXPECT_EQ(flagMessage(std::runtime_error("evaluation mode: x"), kFlags), "evaluation mode: x");
}

}  // namespace
}  // namespace tools
}  // namespace dh_vlm

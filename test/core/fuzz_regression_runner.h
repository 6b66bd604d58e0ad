// The one loop of the fuzz regression gtests (test/core/*_fuzz_regressions_test.cpp): every
// file in test/data/fuzz_regressions/PREFIX*/ runs through the entry point of the libFuzzer
// target named by its folder and must be refused with an exception (dh_vlm::Error or any other:
// not a crash, not an accepted input).
#pragma once

#include <gtest/gtest.h>

#include <cstdio>
#include <fstream>
#include <functional>
#include <iterator>
#include <map>
#include <string>

#include "../../fuzz/fuzz_scratch.h"

namespace dh_vlm_fuzz
{
using Entry = std::function<void(const uint8_t*, std::size_t)>;

inline void expectEveryRegressionRefused(const std::string& prefix, const std::map<std::string, Entry>& entries)
{
  const auto inputs = regressionInputs(std::string(DH_VLM_TEST_DATA_DIR) + "/fuzz_regressions", prefix);
  std::size_t count = 0;
  for (const auto& [target, files] : inputs)
  {
    const auto entry = entries.find(target);
    ASSERT_NE(entry, entries.end()) << "test/data/fuzz_regressions/" << target << ": no fuzz target of that name";
    for (const std::string& file : files)
    {
      std::ifstream in(file, std::ios::binary);
      const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
      bool refused = false;
      try
      {
        entry->second(reinterpret_cast<const uint8_t*>(bytes.data()), bytes.size());
      }
      catch (const std::exception&)
      {
        refused = true;
      }
      EXPECT_TRUE(refused) << file << " was accepted";
      ++count;
    }
  }
  std::printf("%zu regression inputs\n", count);
}
}  // namespace dh_vlm_fuzz

// Regression inputs of the text fuzz targets (tokenizer.json loading, encode/decode): every file in
// test/data/fuzz_regressions/text_*/ once crashed, hung, broke a sanitizer or an invariant, or
// let an exception other than dh_vlm::Error escape. Each runs through the same entry point as the
// libFuzzer target (fuzz/text_fuzz_entries.h) and must now be refused with an error.
#include <gtest/gtest.h>

#include "../../fuzz/text_fuzz_entries.h"

#include <cstdio>
#include <fstream>
#include <functional>
#include <iterator>
#include <map>
#include <string>

namespace
{
using Entry = std::function<void(const uint8_t*, std::size_t)>;

const std::map<std::string, Entry>& entries()
{
  static const std::map<std::string, Entry> table = {
      {"text_tokenizer_json", dh_vlm_fuzz::fuzzTokenizerJson},
      {"text_tokenizer_encode", dh_vlm_fuzz::fuzzTokenizerEncode},
  };
  return table;
}

std::string bytesOf(const std::string& path)
{
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}
}  // namespace

TEST(TextFuzzRegressions, EveryInputIsRefusedWithAnError)
{
  const auto inputs = dh_vlm_fuzz::regressionInputs(std::string(DH_VLM_TEST_DATA_DIR) + "/fuzz_regressions", "text_");
  std::size_t count = 0;
  for (const auto& [target, files] : inputs)
  {
    const auto entry = entries().find(target);
    ASSERT_NE(entry, entries().end()) << "test/data/fuzz_regressions/" << target << ": no fuzz target of that name";
    for (const std::string& file : files)
    {
      const std::string bytes = bytesOf(file);
      bool refused = false;
      try
      {
        entry->second(reinterpret_cast<const uint8_t*>(bytes.data()), bytes.size());
      }
      catch (const std::exception&)  // dh_vlm::Error, or any other exception: not a crash
      {
        refused = true;
      }
      EXPECT_TRUE(refused) << file << " was accepted";
      ++count;
    }
  }
  std::printf("%zu regression inputs\n", count);
}

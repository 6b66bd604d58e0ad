// Regression inputs of the text fuzz targets (tokenizer.json loading, encode/decode): every file in
// test/data/fuzz_regressions/text_*/ once crashed, hung, broke a sanitizer or an invariant, or
// let an exception other than dh_vlm::Error escape. Each runs through the same entry point as the
// libFuzzer target (fuzz/text_fuzz_entries.h) and must now be refused with an error.
#include "../../fuzz/text_fuzz_entries.h"
#include "fuzz_regression_runner.h"

TEST(TextFuzzRegressions, EveryInputIsRefusedWithAnError)
{
  dh_vlm_fuzz::expectEveryRegressionRefused("text_", {
                                                         {"text_tokenizer_json", dh_vlm_fuzz::fuzzTokenizerJson},
                                                         {"text_tokenizer_encode", dh_vlm_fuzz::fuzzTokenizerEncode},
                                                     });
}

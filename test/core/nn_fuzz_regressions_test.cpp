// Regression inputs of the nn fuzz targets (safetensors header and data offsets): every file in
// test/data/fuzz_regressions/nn_*/ once crashed, hung, broke a sanitizer or an invariant, or
// let an exception other than dh_vlm::Error escape. Each runs through the same entry point as the
// libFuzzer target (fuzz/nn_fuzz_entries.h) and must now be refused with an error.
#include "../../fuzz/nn_fuzz_entries.h"
#include "fuzz_regression_runner.h"

TEST(NnFuzzRegressions, EveryInputIsRefusedWithAnError)
{
  dh_vlm_fuzz::expectEveryRegressionRefused("nn_", {
                                                       {"nn_safetensors", dh_vlm_fuzz::fuzzSafetensorsHeader},
                                                   });
}

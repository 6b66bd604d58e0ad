// Regression inputs of the data fuzz targets (PCD, calibration, labels, HD maps, SPD and DAIR-V2X-C data_info): every
// file in test/data/fuzz_regressions/data_*/ once crashed, hung, broke a sanitizer or an invariant, or let an exception
// other than dh_vlm::Error escape. Each runs through the same entry point as the libFuzzer target
// (fuzz/data_fuzz_entries.h) and must now be refused with an error.
#include "../../fuzz/data_fuzz_entries.h"
#include "fuzz_regression_runner.h"

TEST(DataFuzzRegressions, EveryInputIsRefusedWithAnError)
{
  dh_vlm_fuzz::expectEveryRegressionRefused("data_", {
                                                         {"data_pcd", dh_vlm_fuzz::fuzzPcd},
                                                         {"data_calib", dh_vlm_fuzz::fuzzCalib},
                                                         {"data_labels", dh_vlm_fuzz::fuzzLabels},
                                                         {"data_hd_map", dh_vlm_fuzz::fuzzHdMap},
                                                         {"data_spd_info", dh_vlm_fuzz::fuzzSpdInfo},
                                                         {"data_dair_v2x_c_info", dh_vlm_fuzz::fuzzDairV2xCInfo},
                                                     });
}

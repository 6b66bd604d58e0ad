// libFuzzer target: calibration files (transforms, nested transforms, camera intrinsics). The entry point lives in
// fuzz/data_fuzz_entries.h, shared with test/core/data_fuzz_regressions_test.cpp.
#include "data_fuzz_entries.h"
#include "fuzz_target.h"

DH_VLM_FUZZ_TARGET(dh_vlm_fuzz::fuzzCalib)

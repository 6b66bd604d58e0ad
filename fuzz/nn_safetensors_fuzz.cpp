// libFuzzer target: safetensors header and data offsets. The entry point lives in
// fuzz/nn_fuzz_entries.h, shared with test/core/nn_fuzz_regressions_test.cpp.
#include "fuzz_target.h"
#include "nn_fuzz_entries.h"

DH_VLM_FUZZ_TARGET(dh_vlm_fuzz::fuzzSafetensorsHeader)

// libFuzzer target: tokenizer.json loading. The entry point lives in
// fuzz/text_fuzz_entries.h, shared with test/core/text_fuzz_regressions_test.cpp.
#include "fuzz_target.h"
#include "text_fuzz_entries.h"

DH_VLM_FUZZ_TARGET(dh_vlm_fuzz::fuzzTokenizerJson)

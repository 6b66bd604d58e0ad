// The libFuzzer glue of every target: runs one entry point (fuzz/*_fuzz_entries.h) on the input.
// A dh_vlm::Error is the expected way to refuse an input; any other exception escaping a reader
// means a case it does not turn into an error naming file and field, so it is reported as a
// finding (abort) unless DH_VLM_FUZZ_ANY_EXCEPTION=1 is set. DH_VLM_FUZZ_VERBOSE=1 prints every
// refusal (to see why a seed is refused: build-fuzz/TARGET_fuzz FILE...).
#pragma once

#include "dh_vlm/common/error.h"

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <typeinfo>

namespace dh_vlm_fuzz
{
template <typename Entry>
int runTarget(const Entry& entry, const uint8_t* data, std::size_t size)
{
  static const bool any_exception = std::getenv("DH_VLM_FUZZ_ANY_EXCEPTION") != nullptr;
  static const bool verbose = std::getenv("DH_VLM_FUZZ_VERBOSE") != nullptr;
  try
  {
    entry(data, size);
    if (verbose)
      std::fprintf(stderr, "dh_vlm fuzz: accepted\n");
  }
  catch (const dh_vlm::Error& e)
  {
    if (verbose)
      std::fprintf(stderr, "dh_vlm fuzz: refused: %s\n", e.what());
  }
  catch (const std::exception& e)
  {
    std::fprintf(stderr, "dh_vlm fuzz: %s escaped as %s, not dh_vlm::Error\n", e.what(), typeid(e).name());
    if (!any_exception)
      std::abort();
  }
  return 0;
}
}  // namespace dh_vlm_fuzz

#define DH_VLM_FUZZ_TARGET(entry)                                              \
  extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, std::size_t size) \
  {                                                                            \
    return dh_vlm_fuzz::runTarget(entry, data, size);                          \
  }

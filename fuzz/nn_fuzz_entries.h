// Entry point of the safetensors fuzz target (fuzz/nn_safetensors_fuzz.cpp), shared with the
// regression gtest test/core/nn_fuzz_regressions_test.cpp so that the two cannot drift. It
// parses the header only (safetensors_header.h: no torch), as SafetensorsFile does after mapping.
#pragma once

#include "dh_vlm/common/error.h"
#include "dh_vlm/nn/safetensors_header.h"

#include "fuzz_scratch.h"

#include <cstdint>
#include <cstring>
#include <string>
#include <vector>

namespace dh_vlm_fuzz
{
inline void fuzzSafetensorsHeader(const uint8_t* data, std::size_t size)
{
  const dh_vlm::nn::SafetensorsHeader h = dh_vlm::nn::parseSafetensorsHeader(data, size, "fuzz.safetensors");
  require(h.data_offset >= 8 && h.data_offset <= size, "safetensors: data block outside the file");
  for (const auto& [name, e] : h.entries)
  {
    require(e.begin >= h.data_offset && e.begin <= e.end && e.end <= size, "safetensors: byte range outside the file");
    // What a tensor built from the entry would read: shape x element size, computed without
    // wrapping, must be exactly the byte range.
    unsigned __int128 bytes = e.dtype == "F32" ? 4 : 2;
    for (int64_t d : e.shape)
    {
      require(d >= 0, "safetensors: negative dimension accepted");
      bytes *= static_cast<uint64_t>(d);
      if (bytes > size)
        bytes = static_cast<unsigned __int128>(size) + 1;  // saturate: larger than the file either way
    }
    require(bytes == e.end - e.begin, "safetensors: shape does not match the byte range");
    // Touch the range (ASan checks it lies inside the input buffer).
    std::vector<uint8_t> copy(static_cast<std::size_t>(e.end - e.begin));
    if (!copy.empty())
      std::memcpy(copy.data(), data + e.begin, copy.size());
  }
}

}  // namespace dh_vlm_fuzz

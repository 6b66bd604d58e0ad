// Parsing of a safetensors file's header (the 8-byte length, the JSON table of dtype, shape and
// byte range per tensor, and __metadata__) without torch types, so that it can be checked on
// its own: the libFuzzer target fuzz/nn_safetensors_fuzz.cpp runs it in a sanitizer build that
// does not link libtorch. SafetensorsFile (safetensors.h) maps the file and calls it.
#pragma once

#include <cstddef>
#include <cstdint>
#include <map>
#include <string>
#include <vector>

namespace dh_vlm
{
namespace nn
{
struct SafetensorsEntry
{
  std::string dtype;  // "F32", "F16" or "BF16"
  std::vector<int64_t> shape;
  uint64_t begin = 0;  // byte range inside the data block
  uint64_t end = 0;
};

struct SafetensorsHeader
{
  std::map<std::string, SafetensorsEntry> entries;  // begin/end relative to the file's start
  std::map<std::string, std::string> metadata;
  uint64_t data_offset = 0;  // 8 + header length
};

// Bytes per element of a dtype the reader supports; throws Error(file, tensor) for any other.
std::size_t safetensorsElementSize(const std::string& dtype, const std::string& file, const std::string& tensor);

// Parses and validates the header of the size bytes of a whole file (path names it in errors).
// Every entry's byte range lies inside the file and matches its shape and dtype exactly (shape
// products that overflow 64 bits are refused), so that tensors built from it never read past the
// mapping. Throws dh_vlm::Error(path, field, ...) on any problem.
SafetensorsHeader parseSafetensorsHeader(const uint8_t* bytes, std::size_t size, const std::string& path);

}  // namespace nn
}  // namespace dh_vlm

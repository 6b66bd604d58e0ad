// safetensors header parsing without torch (see safetensors_header.h).
#include "dh_vlm/nn/safetensors_header.h"

#include <nlohmann/json.hpp>

#include <cstdint>

#include "dh_vlm/common/error.h"

namespace dh_vlm
{
namespace nn
{
std::size_t safetensorsElementSize(const std::string& dtype, const std::string& file, const std::string& tensor)
{
  if (dtype == "F32")
    return 4;
  if (dtype == "F16" || dtype == "BF16")
    return 2;
  throw Error(file, tensor, "unsupported dtype " + dtype + " (F32, F16 and BF16 are read)");
}

namespace
{
// nlohmann's get<int64_t>/get<uint64_t> cast floats and out-of-range integers unchecked (a
// float cast is undefined behaviour there), so every number is checked before it is converted.
std::vector<int64_t> shapeOf(const nlohmann::json& j, const std::string& path, const std::string& name)
{
  if (!j.is_array())
    throw Error(path, name + ".shape", "expected a list of dimensions");
  std::vector<int64_t> out;
  for (const auto& d : j)
  {
    if (!d.is_number_integer() || (d.is_number_unsigned() && d.get<uint64_t>() > INT64_MAX))
      throw Error(path, name + ".shape", "expected non-negative integer dimensions, got " + j.dump());
    if (d.get<int64_t>() < 0)
      throw Error(path, name + ".shape", "negative dimension");
    out.push_back(d.get<int64_t>());
  }
  return out;
}

uint64_t offsetOf(const nlohmann::json& j, const std::string& path, const std::string& name)
{
  if (!j.is_number_integer() || (!j.is_number_unsigned() && j.get<int64_t>() < 0))
    throw Error(path, name + ".data_offsets", "expected non-negative integers, got " + j.dump());
  return j.get<uint64_t>();
}
}  // namespace

SafetensorsHeader parseSafetensorsHeader(const uint8_t* bytes, std::size_t size, const std::string& path)
{
  if (size < 8)
    throw Error(path, "header", "file shorter than the 8-byte header length");
  uint64_t header_len = 0;
  for (int i = 7; i >= 0; --i)
    header_len = (header_len << 8) | bytes[i];
  if (header_len > size - 8)
    throw Error(path, "header",
                "header length " + std::to_string(header_len) + " exceeds the file size " + std::to_string(size));
  nlohmann::json header;
  try
  {
    header = nlohmann::json::parse(bytes + 8, bytes + 8 + header_len);
  }
  catch (const nlohmann::json::exception& e)
  {
    throw Error(path, "header", std::string("not valid JSON: ") + e.what());
  }
  if (!header.is_object())
    throw Error(path, "header", "not a JSON object");
  SafetensorsHeader out;
  out.data_offset = 8 + header_len;
  const uint64_t data_size = size - 8 - header_len;
  for (auto it = header.begin(); it != header.end(); ++it)
  {
    if (it.key() == "__metadata__")
    {
      if (!it->is_object())
        throw Error(path, "__metadata__", "expected an object of strings");
      for (auto m = it->begin(); m != it->end(); ++m)
        if (m->is_string())
          out.metadata[m.key()] = m->get<std::string>();
      continue;
    }
    if (!it->is_object())
      throw Error(path, it.key(), "malformed entry: expected an object");
    const auto field = [&](const char* key) -> const nlohmann::json&
    {
      const auto f = it->find(key);
      if (f == it->end())
        throw Error(path, it.key() + "." + key, "missing");
      return *f;
    };
    SafetensorsEntry e;
    const nlohmann::json& dtype = field("dtype");
    if (!dtype.is_string())
      throw Error(path, it.key() + ".dtype", "expected a string");
    e.dtype = dtype.get<std::string>();
    e.shape = shapeOf(field("shape"), path, it.key());
    const nlohmann::json& off = field("data_offsets");
    if (!off.is_array() || off.size() != 2)
      throw Error(path, it.key(), "data_offsets must have two entries");
    e.begin = offsetOf(off[0], path, it.key());
    e.end = offsetOf(off[1], path, it.key());
    const uint64_t element = safetensorsElementSize(e.dtype, path, it.key());
    // A product that wraps around could match a short byte range while the shape claims far
    // more data than the file holds, so overflow is refused rather than wrapped.
    uint64_t bytes_needed = element;
    for (int64_t d : e.shape)
    {
      const auto ud = static_cast<uint64_t>(d);
      if (ud != 0 && bytes_needed > UINT64_MAX / ud)
        throw Error(path, it.key() + ".shape", "element count overflows 64 bits");
      bytes_needed *= ud;
    }
    if (e.end < e.begin || e.end > data_size)
      throw Error(path, it.key(), "data_offsets out of the data block");
    if (e.end - e.begin != bytes_needed)
      throw Error(path, it.key(),
                  "byte range " + std::to_string(e.end - e.begin) + " does not match shape and dtype (" +
                      std::to_string(bytes_needed) + " bytes)");
    e.begin += out.data_offset;
    e.end += out.data_offset;
    out.entries[it.key()] = e;
  }
  return out;
}

}  // namespace nn
}  // namespace dh_vlm

// Reader (mmap) and writer of the safetensors format: an 8-byte little-endian header length,
// a JSON header naming each tensor's dtype, shape and byte range, then the raw data. Folders
// may be sharded through model.safetensors.index.json, as Hugging Face writes them.
#pragma once

#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include <torch/types.h>
#include <torch/utils.h>

#include "dh_vlm/nn/safetensors_header.h"

namespace dh_vlm
{
namespace nn
{
// One memory-mapped .safetensors file. Tensors returned by tensor() alias the mapping
// (copy-on-write, so writing to them never touches the file) and keep it alive.
class SafetensorsFile
{
public:
  explicit SafetensorsFile(const std::string& path);
  const std::string& path() const
  {
    return path_;
  }
  const std::map<std::string, SafetensorsEntry>& entries() const
  {
    return entries_;
  }
  const std::map<std::string, std::string>& metadata() const
  {
    return metadata_;
  }
  torch::Tensor tensor(const std::string& name) const;

private:
  struct Mapping;
  std::string path_;
  std::shared_ptr<Mapping> mapping_;
  std::map<std::string, SafetensorsEntry> entries_;
  std::map<std::string, std::string> metadata_;
};

// Lazily opened set of tensors: one file, or a folder with model.safetensors or a sharded
// model.safetensors.index.json. file(name) says which file holds a tensor (for messages).
class SafetensorsReader
{
public:
  explicit SafetensorsReader(const std::string& path);
  std::vector<std::string> names() const;
  bool contains(const std::string& name) const;
  const SafetensorsEntry& entry(const std::string& name) const;
  const std::string& file(const std::string& name) const;
  torch::Tensor tensor(const std::string& name) const;

private:
  std::vector<std::shared_ptr<SafetensorsFile>> files_;
  std::map<std::string, size_t> where_;
};

// Writes tensors (F32, F16 or BF16; made contiguous) to one file.
void saveSafetensors(const std::string& path, const std::map<std::string, torch::Tensor>& tensors,
                     const std::map<std::string, std::string>& metadata = {});
// Writes a folder of shards model-0000i-of-0000n.safetensors of at most max_shard_bytes each
// (a tensor larger than that gets its own shard) plus model.safetensors.index.json; with one
// shard only, writes model.safetensors and no index.
void saveSafetensorsFolder(const std::string& folder, const std::map<std::string, torch::Tensor>& tensors,
                           uint64_t max_shard_bytes);

torch::ScalarType safetensorsDtype(const std::string& dtype, const std::string& file, const std::string& tensor);
std::string safetensorsDtypeName(torch::ScalarType type);

}  // namespace nn
}  // namespace dh_vlm

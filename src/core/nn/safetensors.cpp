// safetensors reading (mmap) and writing, single files and sharded folders.
#include "dh_vlm/nn/safetensors.h"

#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cstring>
#include <filesystem>
#include <fstream>

#include <nlohmann/json.hpp>

#include "dh_vlm/common/error.h"

namespace dh_vlm
{
namespace nn
{
namespace fs = std::filesystem;

struct SafetensorsFile::Mapping
{
  void* data = nullptr;
  size_t size = 0;
  ~Mapping()
  {
    if (data != nullptr && data != MAP_FAILED)
      munmap(data, size);
  }
};

torch::ScalarType safetensorsDtype(const std::string& dtype, const std::string& file, const std::string& tensor)
{
  if (dtype == "F32")
    return torch::kFloat32;
  if (dtype == "F16")
    return torch::kFloat16;
  if (dtype == "BF16")
    return torch::kBFloat16;
  throw Error(file, tensor, "unsupported dtype " + dtype + " (F32, F16 and BF16 are read)");
}

std::string safetensorsDtypeName(torch::ScalarType type)
{
  switch (type)
  {
    case torch::kFloat32:
      return "F32";
    case torch::kFloat16:
      return "F16";
    case torch::kBFloat16:
      return "BF16";
    default:
      throw Error("", "", std::string("safetensors: unsupported tensor type ") + c10::toString(type));
  }
}

namespace
{
size_t elementSize(const std::string& dtype)
{
  return safetensorsElementSize(dtype, "", "");
}
}  // namespace

SafetensorsFile::SafetensorsFile(const std::string& path) : path_(path), mapping_(std::make_shared<Mapping>())
{
  const int fd = ::open(path.c_str(), O_RDONLY);
  if (fd < 0)
    throw Error(path, "", std::string("cannot open: ") + std::strerror(errno));
  struct stat st;
  if (fstat(fd, &st) != 0)
  {
    ::close(fd);
    throw Error(path, "", "cannot stat");
  }
  const size_t size = static_cast<size_t>(st.st_size);
  if (size < 8)
  {
    ::close(fd);
    throw Error(path, "header", "file shorter than the 8-byte header length");
  }
  // MAP_PRIVATE + PROT_WRITE: tensors aliasing the file may be written (copy-on-write).
  mapping_->data = mmap(nullptr, size, PROT_READ | PROT_WRITE, MAP_PRIVATE, fd, 0);
  ::close(fd);
  if (mapping_->data == MAP_FAILED)
    throw Error(path, "", "mmap failed");
  mapping_->size = size;
  // The header parser checks every byte range against the mapping's size (safetensors_header.h).
  SafetensorsHeader header = parseSafetensorsHeader(static_cast<const uint8_t*>(mapping_->data), size, path);
  entries_ = std::move(header.entries);
  metadata_ = std::move(header.metadata);
}

torch::Tensor SafetensorsFile::tensor(const std::string& name) const
{
  auto it = entries_.find(name);
  if (it == entries_.end())
    throw Error(path_, name, "no such tensor");
  const SafetensorsEntry& e = it->second;
  auto keep = mapping_;
  auto* ptr = static_cast<uint8_t*>(mapping_->data) + e.begin;
  const auto type = safetensorsDtype(e.dtype, path_, name);
  // Data offsets need not be aligned to the element size; copy when they are not.
  if (reinterpret_cast<uintptr_t>(ptr) % elementSize(e.dtype) != 0)
  {
    auto out = torch::empty(e.shape, torch::TensorOptions().dtype(type));
    std::memcpy(out.data_ptr(), ptr, e.end - e.begin);
    return out;
  }
  return torch::from_blob(
      ptr, e.shape, [keep](void*) {}, torch::TensorOptions().dtype(type));
}

SafetensorsReader::SafetensorsReader(const std::string& path)
{
  std::vector<std::string> files;
  if (fs::is_directory(path))
  {
    const fs::path index = fs::path(path) / "model.safetensors.index.json";
    const fs::path single = fs::path(path) / "model.safetensors";
    if (fs::exists(index))
    {
      std::ifstream in(index);
      nlohmann::json j;
      try
      {
        in >> j;
      }
      catch (const nlohmann::json::exception& e)
      {
        throw Error(index.string(), "", std::string("not valid JSON: ") + e.what());
      }
      if (!j.contains("weight_map") || !j["weight_map"].is_object())
        throw Error(index.string(), "weight_map", "missing");
      std::map<std::string, size_t> file_ids;
      std::map<std::string, std::string> declared;
      for (auto it = j["weight_map"].begin(); it != j["weight_map"].end(); ++it)
      {
        if (!it->is_string())
          throw Error(index.string(), "weight_map." + it.key(), "expected a shard file name");
        const std::string f = it->get<std::string>();
        if (!file_ids.count(f))
        {
          file_ids[f] = files.size();
          files.push_back((fs::path(path) / f).string());
        }
        declared[it.key()] = f;
      }
      for (const auto& f : files)
        files_.push_back(std::make_shared<SafetensorsFile>(f));
      for (const auto& [name, f] : declared)
      {
        const size_t id = file_ids[f];
        if (!files_[id]->entries().count(name))
          throw Error(index.string(), name, "index names shard " + f + ", which lacks the tensor");
      }
    }
    else if (fs::exists(single))
    {
      files_.push_back(std::make_shared<SafetensorsFile>(single.string()));
    }
    else
    {
      throw Error(path, "", "holds neither model.safetensors nor model.safetensors.index.json");
    }
  }
  else
  {
    files_.push_back(std::make_shared<SafetensorsFile>(path));
  }
  for (size_t i = 0; i < files_.size(); ++i)
    for (const auto& kv : files_[i]->entries())
    {
      if (where_.count(kv.first))
        throw Error(files_[i]->path(), kv.first, "tensor also stored in " + files_[where_[kv.first]]->path());
      where_[kv.first] = i;
    }
}

std::vector<std::string> SafetensorsReader::names() const
{
  std::vector<std::string> out;
  for (const auto& kv : where_)
    out.push_back(kv.first);
  return out;
}

bool SafetensorsReader::contains(const std::string& name) const
{
  return where_.count(name) != 0;
}

const SafetensorsEntry& SafetensorsReader::entry(const std::string& name) const
{
  auto it = where_.find(name);
  if (it == where_.end())
    throw Error(files_.front()->path(), name, "no such tensor");
  return files_[it->second]->entries().at(name);
}

const std::string& SafetensorsReader::file(const std::string& name) const
{
  auto it = where_.find(name);
  if (it == where_.end())
    return files_.front()->path();
  return files_[it->second]->path();
}

torch::Tensor SafetensorsReader::tensor(const std::string& name) const
{
  auto it = where_.find(name);
  if (it == where_.end())
    throw Error(files_.front()->path(), name, "no such tensor");
  return files_[it->second]->tensor(name);
}

void saveSafetensors(const std::string& path, const std::map<std::string, torch::Tensor>& tensors,
                     const std::map<std::string, std::string>& metadata)
{
  nlohmann::json header = nlohmann::json::object();
  if (!metadata.empty())
    header["__metadata__"] = metadata;
  std::vector<torch::Tensor> data;
  uint64_t offset = 0;
  for (const auto& [name, t] : tensors)
  {
    torch::Tensor c = t.detach().to(torch::kCPU).contiguous();
    if (c.is_mkldnn())
      c = c.to_dense();
    const std::string dtype = safetensorsDtypeName(c.scalar_type());
    const uint64_t bytes = static_cast<uint64_t>(c.numel()) * c.element_size();
    header[name] = {{"dtype", dtype}, {"shape", c.sizes().vec()}, {"data_offsets", {offset, offset + bytes}}};
    offset += bytes;
    data.push_back(c);
  }
  std::string h = header.dump();
  // Pad the header so that the data block starts 8-byte aligned (as the reference writer does).
  while ((h.size() + 8) % 8 != 0)
    h.push_back(' ');
  std::ofstream out(path, std::ios::binary);
  if (!out)
    throw Error(path, "", "cannot write");
  uint8_t len[8];
  uint64_t n = h.size();
  for (int i = 0; i < 8; ++i)
    len[i] = static_cast<uint8_t>((n >> (8 * i)) & 0xff);
  out.write(reinterpret_cast<const char*>(len), 8);
  out.write(h.data(), static_cast<std::streamsize>(h.size()));
  for (const auto& c : data)
    out.write(static_cast<const char*>(c.data_ptr()), static_cast<std::streamsize>(c.numel() * c.element_size()));
  if (!out)
    throw Error(path, "", "write failed");
}

void saveSafetensorsFolder(const std::string& folder, const std::map<std::string, torch::Tensor>& tensors,
                           uint64_t max_shard_bytes)
{
  fs::create_directories(folder);
  std::vector<std::map<std::string, torch::Tensor>> shards(1);
  uint64_t current = 0;
  for (const auto& [name, t] : tensors)
  {
    const uint64_t bytes = static_cast<uint64_t>(t.numel()) * t.element_size();
    if (current > 0 && current + bytes > max_shard_bytes)
    {
      shards.emplace_back();
      current = 0;
    }
    shards.back()[name] = t;
    current += bytes;
  }
  if (shards.size() == 1)
  {
    saveSafetensors((fs::path(folder) / "model.safetensors").string(), shards[0], {{"format", "pt"}});
    return;
  }
  nlohmann::json index;
  uint64_t total = 0;
  char buf[64];
  for (size_t i = 0; i < shards.size(); ++i)
  {
    std::snprintf(buf, sizeof(buf), "model-%05zu-of-%05zu.safetensors", i + 1, shards.size());
    saveSafetensors((fs::path(folder) / buf).string(), shards[i], {{"format", "pt"}});
    for (const auto& [name, t] : shards[i])
    {
      index["weight_map"][name] = buf;
      total += static_cast<uint64_t>(t.numel()) * t.element_size();
    }
  }
  index["metadata"]["total_size"] = total;
  const std::string ipath = (fs::path(folder) / "model.safetensors.index.json").string();
  std::ofstream out(ipath);
  if (!out)
    throw Error(ipath, "", "cannot write");
  out << index.dump(2) << "\n";
}

}  // namespace nn
}  // namespace dh_vlm

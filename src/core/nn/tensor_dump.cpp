// Raw float32 dumps with a JSON index, shared by llm_forward and the tests.
#include "dh_vlm/nn/tensor_dump.h"

#include <filesystem>
#include <fstream>

#include <nlohmann/json.hpp>

#include "dh_vlm/common/error.h"

namespace dh_vlm
{
namespace nn
{
namespace fs = std::filesystem;

void writeTensorDump(const std::string& folder, const std::vector<int64_t>& tokens,
                     const std::map<std::string, torch::Tensor>& tensors)
{
  fs::create_directories(folder);
  nlohmann::json index;
  index["tokens"] = tokens;
  index["tensors"] = nlohmann::json::object();
  for (const auto& [name, t] : tensors)
  {
    const torch::Tensor c = t.detach().to(torch::kFloat32).contiguous();
    const int64_t cols = c.dim() > 0 ? c.size(-1) : 1;
    const int64_t rows = cols > 0 ? c.numel() / cols : 0;
    const std::string path = (fs::path(folder) / (name + ".f32")).string();
    std::ofstream out(path, std::ios::binary);
    // x86 and ARM Linux are little-endian, so float bytes are written as they are.
    out.write(static_cast<const char*>(c.data_ptr()), static_cast<std::streamsize>(c.numel() * sizeof(float)));
    if (!out)
      throw Error(path, "", "write failed");
    index["tensors"][name] = {rows, cols};
  }
  const std::string ipath = (fs::path(folder) / "index.json").string();
  std::ofstream out(ipath);
  if (!out)
    throw Error(ipath, "", "cannot write");
  out << index.dump() << "\n";
}

torch::Tensor readTensorDump(const std::string& folder, const std::string& name)
{
  const std::string ipath = (fs::path(folder) / "index.json").string();
  std::ifstream in(ipath);
  if (!in)
    throw Error(ipath, "", "cannot open");
  nlohmann::json index;
  try
  {
    in >> index;
  }
  catch (const nlohmann::json::exception& e)
  {
    throw Error(ipath, "", std::string("not valid JSON: ") + e.what());
  }
  if (!index.contains("tensors") || !index["tensors"].contains(name))
    throw Error(ipath, "tensors." + name, "missing");
  const auto shape = index["tensors"][name].get<std::vector<int64_t>>();
  if (shape.size() != 2)
    throw Error(ipath, "tensors." + name, "shape must be [rows, cols]");
  const std::string path = (fs::path(folder) / (name + ".f32")).string();
  std::ifstream data(path, std::ios::binary);
  if (!data)
    throw Error(path, "", "cannot open");
  torch::Tensor t = torch::empty({shape[0], shape[1]}, torch::kFloat32);
  const auto bytes = static_cast<std::streamsize>(t.numel() * sizeof(float));
  data.read(static_cast<char*>(t.data_ptr()), bytes);
  if (data.gcount() != bytes)
    throw Error(path, "", "holds fewer than the " + std::to_string(bytes) + " bytes its index declares");
  return t;
}

std::map<std::string, torch::Tensor> forwardForDump(const Qwen2Plan& model, const std::vector<int64_t>& tokens,
                                                    const std::vector<int64_t>& layers)
{
  torch::NoGradGuard no_grad;
  ForwardOptions fo;
  fo.taps = layers;
  fo.logits = LogitsMode::All;
  const ForwardOutput out = model.forward({Segment::fromTokens(tokens)}, fo);
  std::map<std::string, torch::Tensor> dump;
  dump["logits"] = out.logits[0];
  dump["result_norm"] = out.hidden[0];
  for (const auto& [layer, t] : out.taps)
    dump["l_out_" + std::to_string(layer)] = t[0];
  return dump;
}

}  // namespace nn
}  // namespace dh_vlm

// Registry of the head weights: declaration, seeded initialisation, safetensors round trip.
#include "dh_vlm/model/head_weights.h"

#include <regex>
#include <sstream>

#include "dh_vlm/common/error.h"
#include "dh_vlm/nn/safetensors.h"

namespace dh_vlm
{
namespace model
{
namespace
{
std::string shapeText(const std::vector<int64_t>& shape)
{
  std::ostringstream s;
  s << "[";
  for (size_t i = 0; i < shape.size(); ++i)
    s << (i ? ", " : "") << shape[i];
  s << "]";
  return s.str();
}

// FNV-1a of the name: a stable per-tensor seed, so that tensors of one shape declared side by
// side (IDLE's q, k, v, o) do not start equal.
uint64_t nameSeed(const std::string& name)
{
  uint64_t h = 1469598103934665603ull;
  for (unsigned char c : name)
    h = (h ^ c) * 1099511628211ull;
  return h;
}

void fill(torch::Tensor& t, const HeadWeightSpec& spec, at::Generator& gen)
{
  switch (spec.init)
  {
    case HeadInit::Zeros:
      t.zero_();
      break;
    case HeadInit::Ones:
      t.fill_(1.0);
      break;
    case HeadInit::Normal:
      t.normal_(0.0, spec.std, gen);
      break;
  }
}
}  // namespace

std::string shapeOf(const torch::Tensor& t)
{
  return t.defined() ? shapeText(t.sizes().vec()) : std::string("undefined");
}

torch::Tensor HeadWeights::declare(const std::string& name, std::vector<int64_t> shape, HeadInit init, double std)
{
  if (tensors_.count(name))
    throw Error("", name, "head weight declared twice");
  for (int64_t d : shape)
    if (d <= 0)
      throw Error("", name, "head weight shape " + shapeText(shape) + " has a non-positive size");
  HeadWeightSpec spec{name, shape, init, std};
  torch::Tensor t = torch::empty(shape, torch::kFloat32);
  {
    torch::NoGradGuard no_grad;
    auto gen = at::make_generator<at::CPUGeneratorImpl>(nameSeed(name));
    fill(t, spec, gen);
  }
  specs_.push_back(spec);
  tensors_.emplace(name, t);
  return t;
}

bool HeadWeights::contains(const std::string& name) const
{
  return tensors_.count(name) > 0;
}

const torch::Tensor& HeadWeights::at(const std::string& name) const
{
  auto it = tensors_.find(name);
  if (it == tensors_.end())
    throw Error("", name, "no such head weight");
  return it->second;
}

void HeadWeights::initRandom(uint64_t seed)
{
  torch::NoGradGuard no_grad;
  auto gen = at::make_generator<at::CPUGeneratorImpl>(seed);
  for (const HeadWeightSpec& spec : specs_)
  {
    torch::Tensor t = tensors_.at(spec.name);
    fill(t, spec, gen);
  }
}

void HeadWeights::save(const std::string& path, const std::map<std::string, std::string>& metadata) const
{
  std::map<std::string, torch::Tensor> detached;
  for (const auto& [name, t] : tensors_)
    detached.emplace(name, t.detach());
  nn::saveSafetensors(path, detached, metadata);
}

std::map<std::string, std::string> HeadWeights::load(const std::string& path)
{
  nn::SafetensorsFile file(path);  // errors name the file
  const auto& entries = file.entries();
  for (const HeadWeightSpec& spec : specs_)
  {
    auto it = entries.find(spec.name);
    if (it == entries.end())
      throw Error(path, spec.name, "missing head weight (expected shape " + shapeText(spec.shape) + ")");
    if (it->second.shape != spec.shape)
      throw Error(path, spec.name,
                  "shape " + shapeText(it->second.shape) + " in the file, expected " + shapeText(spec.shape));
  }
  for (const auto& [name, entry] : entries)
    if (!tensors_.count(name))
      throw Error(path, name, "unexpected tensor (not a declared head weight)");
  torch::NoGradGuard no_grad;
  for (const HeadWeightSpec& spec : specs_)
    tensors_.at(spec.name).copy_(file.tensor(spec.name).to(torch::kFloat32));
  return file.metadata();
}

std::vector<std::pair<std::string, torch::Tensor>> HeadWeights::named(const std::string& regex) const
{
  std::regex re;
  try
  {
    re = std::regex(regex);
  }
  catch (const std::regex_error& e)
  {
    throw Error("", "parameter group", "invalid regular expression '" + regex + "': " + e.what());
  }
  std::vector<std::pair<std::string, torch::Tensor>> out;
  for (const HeadWeightSpec& spec : specs_)
    if (std::regex_match(spec.name, re))
      out.emplace_back(spec.name, tensors_.at(spec.name));
  return out;
}

int64_t HeadWeights::setTrainable(const std::string& regex, bool trainable)
{
  auto group = named(regex);
  for (auto& [name, t] : group)
    t.set_requires_grad(trainable);
  return static_cast<int64_t>(group.size());
}

std::vector<torch::Tensor> HeadWeights::trainableParameters() const
{
  std::vector<torch::Tensor> out;
  for (const HeadWeightSpec& spec : specs_)
  {
    const torch::Tensor& t = tensors_.at(spec.name);
    if (t.requires_grad())
      out.push_back(t);
  }
  return out;
}

int64_t HeadWeights::parameterCount(const std::string& regex) const
{
  int64_t n = 0;
  for (const auto& [name, t] : named(regex))
    n += t.numel();
  return n;
}

torch::Tensor checkShape(const torch::Tensor& t, const std::string& head, const std::string& arg,
                         const std::vector<int64_t>& expected)
{
  const std::string field = head + ": " + arg;
  if (!t.defined())
    throw Error("", field, "tensor is undefined");
  const auto type = t.scalar_type();
  if (type != torch::kFloat32 && type != torch::kBFloat16 && type != torch::kHalf)
    throw Error("", field, std::string("expected a float32, bfloat16 or float16 tensor, got ") + c10::toString(type));
  bool ok = t.dim() == static_cast<int64_t>(expected.size());
  for (size_t i = 0; ok && i < expected.size(); ++i)
    ok = expected[i] < 0 || t.size(static_cast<int64_t>(i)) == expected[i];
  if (!ok)
  {
    std::ostringstream s;
    s << "shape " << shapeOf(t) << ", expected [";
    for (size_t i = 0; i < expected.size(); ++i)
      s << (i ? ", " : "") << (expected[i] < 0 ? std::string("*") : std::to_string(expected[i]));
    s << "]";
    throw Error("", field, s.str());
  }
  return t.to(torch::kFloat32);
}

void checkMask(const torch::Tensor& mask, const std::string& head, const std::string& arg, int64_t batch, int64_t n)
{
  if (!mask.defined())
    return;
  const std::string field = head + ": " + arg;
  if (mask.scalar_type() != torch::kBool)
    throw Error("", field, std::string("expected a bool mask, got ") + c10::toString(mask.scalar_type()));
  if (mask.dim() != 2 || mask.size(0) != batch || mask.size(1) != n)
    throw Error(
        "", field,
        "mask shape " + shapeOf(mask) + ", expected [" + std::to_string(batch) + ", " + std::to_string(n) + "]");
}

}  // namespace model
}  // namespace dh_vlm

// Registry of the DH-VLM head weights (projectors, HLA, temporal aggregator G, IDLE, planner,
// activation head): every tensor declared once by name with its expected shape and its
// initialisation, all of them saved to and loaded from one safetensors file. Heads keep
// handles to the registry's tensors; loading copies into them in place, so the handles (and
// their requires_grad flags) stay valid.
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <utility>
#include <vector>

#include <torch/types.h>
#include <torch/utils.h>

namespace dh_vlm
{
namespace model
{
enum class HeadInit
{
  Zeros,
  Ones,
  Normal,  // N(0, std)
};

struct HeadWeightSpec
{
  std::string name;  // e.g. "hla.queries"
  std::vector<int64_t> shape;
  HeadInit init = HeadInit::Normal;
  double std = 0.02;  // for HeadInit::Normal
};

// All head tensors are float32 (they are small next to the backbone, and train in fp32).
class HeadWeights
{
public:
  // Declares a tensor (filled by its init, seeded by a hash of its name, requires_grad off); a second
  // declaration of the same name is an error naming it.
  torch::Tensor declare(const std::string& name, std::vector<int64_t> shape, HeadInit init = HeadInit::Normal,
                        double std = 0.02);

  const std::vector<HeadWeightSpec>& specs() const
  {
    return specs_;
  }
  bool contains(const std::string& name) const;
  // The tensor of a declared name; an undeclared name is an error naming it.
  const torch::Tensor& at(const std::string& name) const;
  // name -> tensor (the registry's own tensors, not copies).
  const std::map<std::string, torch::Tensor>& tensors() const
  {
    return tensors_;
  }

  // Every weight re-drawn from its init with this seed (tensor by tensor in declaration order,
  // so a given declaration sequence and seed always give the same weights).
  void initRandom(uint64_t seed);

  // Writes one .safetensors file holding every declared tensor (F32), plus metadata.
  void save(const std::string& path, const std::map<std::string, std::string>& metadata = {}) const;
  // Loads a file written by save: every declared name must be present with its declared shape,
  // and no other tensor may be there; violations are dh_vlm::Error(path, tensor, ...) naming
  // both shapes, and nothing is changed unless the whole file is valid. Values are copied
  // (converted to float32) into the existing tensors. Returns the file's metadata.
  std::map<std::string, std::string> load(const std::string& path);

  // Weights whose names match the regular expression (whole-name match, e.g. "hla\\..*").
  std::vector<std::pair<std::string, torch::Tensor>> named(const std::string& regex) const;
  // Sets requires_grad on the matching weights; returns how many matched.
  int64_t setTrainable(const std::string& regex, bool trainable);
  std::vector<torch::Tensor> trainableParameters() const;
  // Number of scalar weights whose names match (all by default).
  int64_t parameterCount(const std::string& regex = ".*") const;

private:
  std::vector<HeadWeightSpec> specs_;
  std::map<std::string, torch::Tensor> tensors_;
};

// Shapes of a tensor and a spec as "[a, b]" (for messages).
std::string shapeOf(const torch::Tensor& t);

// Checks a tensor argument: defined, floating (float32, bfloat16 or float16: the engine's
// states in any compute dtype), `expected.size()` dimensions, and each size equal to the
// expected one where that is >= 0; returns it as float32 (the same tensor when it is).
// Errors are dh_vlm::Error("", "<head>: <arg>", ...).
torch::Tensor checkShape(const torch::Tensor& t, const std::string& head, const std::string& arg,
                         const std::vector<int64_t>& expected);
// Checks an optional bool mask against [B, N] (undefined is accepted: all valid).
void checkMask(const torch::Tensor& mask, const std::string& head, const std::string& arg, int64_t batch, int64_t n);

}  // namespace model
}  // namespace dh_vlm

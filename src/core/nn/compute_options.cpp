// Dtype names of the compute options (see compute_options.h).
#include "dh_vlm/nn/compute_options.h"

#include "dh_vlm/common/error.h"

namespace dh_vlm
{
namespace nn
{
torch::ScalarType parseDtype(const std::string& name, const std::string& field)
{
  if (name == "f32" || name == "float32" || name == "F32")
    return torch::kFloat32;
  if (name == "f16" || name == "float16" || name == "F16")
    return torch::kFloat16;
  if (name == "bf16" || name == "bfloat16" || name == "BF16")
    return torch::kBFloat16;
  if (name == "int8" || name == "i8" || name == "INT8" || name == "I8")
    return torch::kInt8;
  throw Error("", field, "unknown dtype '" + name + "' (f32, f16, bf16 or int8)");
}

std::string dtypeName(torch::ScalarType t)
{
  switch (t)
  {
    case torch::kFloat32:
      return "f32";
    case torch::kFloat16:
      return "f16";
    case torch::kBFloat16:
      return "bf16";
    case torch::kInt8:
      return "int8";
    default:
      return c10::toString(t);
  }
}
}  // namespace nn
}  // namespace dh_vlm

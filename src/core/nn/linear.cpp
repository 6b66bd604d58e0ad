// Dispatch of one linear map to its chosen kernel (see linear.h).
#include "dh_vlm/nn/linear.h"

#include "dh_vlm/common/error.h"
#include "dh_vlm/nn/few_row_kernels.h"

namespace dh_vlm
{
namespace nn
{
const char* kernelName(Kernel k)
{
  switch (k)
  {
    case Kernel::Linear:
      return "linear";
    case Kernel::Mv:
      return "mv";
    case Kernel::Onednn:
      return "onednn";
    case Kernel::FewRowF32:
      return "few_row_f32";
    case Kernel::FewRowBf16:
      return "few_row_bf16";
    case Kernel::FewRowAvx2:
      return "few_row_f32_avx2";
    case Kernel::Int8WidenAvx2:
      return "int8_widen_avx2";
    case Kernel::Int8DotAvx2:
      return "int8_dot_avx2";
    case Kernel::Int8Panel:
      return "int8_panel";
  }
  return "?";
}

namespace
{
torch::Tensor runKernel(Kernel kernel, const torch::Tensor& x2, const torch::Tensor& w, const torch::Tensor& b)
{
  switch (kernel)
  {
    case Kernel::Mv:
    {
      torch::Tensor y = torch::mv(w, x2.select(0, 0));
      if (b.defined())
        y = y + b;
      return y.unsqueeze(0);
    }
    case Kernel::Onednn:
    {
      const c10::optional<torch::Tensor> bias = b.defined() ? c10::optional<torch::Tensor>(b) : c10::nullopt;
      return torch::mkldnn_linear(x2.contiguous().to_mkldnn(), w, bias).to_dense();
    }
    case Kernel::FewRowBf16:
      return fewRowGemmBf16(x2, w, b);
    case Kernel::FewRowF32:
      return fewRowGemmF32(x2, w, b);
    case Kernel::FewRowAvx2:
      return fewRowGemmF32Avx2(x2, w, b);
    case Kernel::Int8WidenAvx2:
    case Kernel::Int8DotAvx2:
    case Kernel::Int8Panel:
      throw c10::Error({__func__, __FILE__, __LINE__}, "int8 kernels need the row scales: call int8Linear");
    case Kernel::Linear:
    default:
      return torch::linear(x2, w, b);
  }
}
}  // namespace

torch::Tensor applyLinear(const torch::Tensor& x, const torch::Tensor& weight, const torch::Tensor& bias,
                          const KernelChoice& choice, const PackedMatrix* packed)
{
  if (packed != nullptr && packed->defined())
  {
    if (torch::GradMode::is_enabled())
      throw Error("", "applyLinear", "packed weights are for inference (no autograd through panels)");
    const auto lead = x.sizes().slice(0, x.dim() - 1).vec();
    torch::Tensor y = packedLinear(x.reshape({-1, packed->k}), *packed, bias);
    auto shape = lead;
    shape.push_back(packed->n);
    return y.view(shape);
  }
  if (torch::GradMode::is_enabled())
  {
    const torch::Tensor w = weight.scalar_type() == torch::kFloat32 ? weight : weight.to(torch::kFloat32);
    return torch::linear(x, w, bias);
  }
  const int64_t in = weight.size(1), out = weight.size(0);
  const auto lead = x.sizes().slice(0, x.dim() - 1).vec();
  torch::Tensor x2 = x.reshape({-1, in});
  const int64_t rows = x2.size(0);
  Kernel k = rows == 1 ? choice.one_row : rows <= kFewRows ? choice.few_rows : choice.many_rows;
  const bool avx2_weight = weight.scalar_type() == torch::kFloat32 || weight.scalar_type() == torch::kBFloat16;
  // Past its rows the AVX2 kernel hands over to the matrix's many-row kernel (oneDNN for a
  // layer matrix; torch::linear for the vocabulary head, which oneDNN would reorder per call).
  if (k == Kernel::FewRowAvx2 && (rows > kAvx2FewRows || !avx2_weight || choice.compute != torch::kFloat32))
    k = choice.many_rows == Kernel::FewRowAvx2 ? Kernel::Onednn : choice.many_rows;
  if (k == Kernel::Mv && rows != 1)
    k = Kernel::Linear;
  const bool few_row = k == Kernel::FewRowBf16 || k == Kernel::FewRowF32;
  if (few_row && rows > kFewRows)
    k = Kernel::Linear;
  // 16-bit storage is converted to the compute dtype per call (one matrix at a time), except
  // where the fp32 few-row kernels widen bf16 weights themselves.
  const bool widened = (k == Kernel::FewRowF32 || k == Kernel::FewRowAvx2) && weight.scalar_type() == torch::kBFloat16;
  torch::Tensor w = weight.scalar_type() == choice.compute || widened ? weight : weight.to(choice.compute);
  torch::Tensor b = bias.defined() && bias.scalar_type() != choice.compute ? bias.to(choice.compute) : bias;
  if (x2.scalar_type() != choice.compute)
    x2 = x2.to(choice.compute);
  // The few-row kernels add the fp32 bias themselves (no rounding of the bias to bf16).
  torch::Tensor y = runKernel(k, x2, w, few_row ? bias : b);
  if (y.scalar_type() != torch::kFloat32)
    y = y.to(torch::kFloat32);
  auto shape = lead;
  shape.push_back(out);
  return y.view(shape);
}

}  // namespace nn
}  // namespace dh_vlm

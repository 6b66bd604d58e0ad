// Kernel candidates and their load-time timing.
#include "dh_vlm/nn/compute_path.h"

#include <chrono>
#include <fstream>
#include <sstream>

#include "dh_vlm/common/error.h"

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
  }
  return "?";
}

torch::ScalarType parseDtype(const std::string& name, const std::string& field)
{
  if (name == "f32" || name == "float32" || name == "F32")
    return torch::kFloat32;
  if (name == "f16" || name == "float16" || name == "F16")
    return torch::kFloat16;
  if (name == "bf16" || name == "bfloat16" || name == "BF16")
    return torch::kBFloat16;
  throw Error("", field, "unknown dtype '" + name + "' (f32, f16 or bf16)");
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
    default:
      return c10::toString(t);
  }
}

bool cpuHasBf16()
{
  std::ifstream in("/proc/cpuinfo");
  std::string line;
  while (std::getline(in, line))
  {
    if (line.rfind("flags", 0) != 0)
      continue;
    std::istringstream words(line);
    std::string w;
    while (words >> w)
      if (w == "avx512_bf16" || w == "amx_bf16")
        return true;
    return false;
  }
  return false;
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
    case Kernel::Linear:
    default:
      return torch::linear(x2, w, b);
  }
}
}  // namespace

torch::Tensor applyLinear(const torch::Tensor& x, const torch::Tensor& weight, const torch::Tensor& bias,
                          const KernelChoice& choice)
{
  if (torch::GradMode::is_enabled())
  {
    const torch::Tensor w = weight.scalar_type() == torch::kFloat32 ? weight : weight.to(torch::kFloat32);
    return torch::linear(x, w, bias);
  }
  const int64_t in = weight.size(1), out = weight.size(0);
  const auto lead = x.sizes().slice(0, x.dim() - 1).vec();
  torch::Tensor x2 = x.reshape({-1, in});
  const int64_t rows = x2.size(0);
  // Per-call conversion of 16-bit storage to the compute type (one layer at a time, so only
  // one layer's fp32 copy exists at once).
  torch::Tensor w = weight.scalar_type() == choice.compute ? weight : weight.to(choice.compute);
  torch::Tensor b = bias.defined() && bias.scalar_type() != choice.compute ? bias.to(choice.compute) : bias;
  if (x2.scalar_type() != choice.compute)
    x2 = x2.to(choice.compute);
  Kernel k = rows == 1 ? choice.decode : choice.prefill;
  if (k == Kernel::Mv && rows != 1)
    k = Kernel::Linear;
  torch::Tensor y = runKernel(k, x2, w, b);
  if (y.scalar_type() != torch::kFloat32)
    y = y.to(torch::kFloat32);
  auto shape = lead;
  shape.push_back(out);
  return y.view(shape);
}

KernelSelector::KernelSelector(const ComputeOptions& options) : options_(options), compute_(options.compute)
{
  if (compute_ != torch::kFloat32 && compute_ != torch::kBFloat16)
    throw Error("", "compute", "compute dtype must be f32 or bf16, got " + dtypeName(compute_));
  if (compute_ == torch::kBFloat16 && !cpuHasBf16())
    compute_ = torch::kFloat32;  // no BF16 instructions: bf16 GEMM would be emulated and slow
}

KernelChoice KernelSelector::choose(const torch::Tensor& weight, const torch::Tensor& bias)
{
  KernelChoice choice;
  choice.compute = compute_;
  if (!options_.measure)
    return choice;
  const int64_t out = weight.size(0), in = weight.size(1);
  const auto key = std::make_tuple(out, in);
  auto it = cache_.find(key);
  if (it != cache_.end())
    return it->second;
  torch::NoGradGuard no_grad;
  using Clock = std::chrono::steady_clock;
  // Large heads (the vocabulary projection) are timed on fewer rows: at 128 rows they would
  // cost seconds at load time, and prompts request logits for a few rows only.
  const bool huge = out * in > 32 * 1000 * 1000;
  const int64_t many = huge ? 8 : 128;
  auto time_kernel = [&](Kernel k, int64_t rows) {
    const torch::Tensor x = torch::randn({rows, in});
    KernelChoice c = choice;
    c.decode = c.prefill = k;
    applyLinear(x, weight, bias, c);  // warm-up (first oneDNN call creates its primitive)
    const double flop = 2.0 * static_cast<double>(rows * in * out);
    // Enough repetitions for ~20 ms of work, at least 2.
    int reps = std::max(2, static_cast<int>(std::min(50.0, 2e-2 / (flop / 50e9))));
    const auto t0 = Clock::now();
    for (int r = 0; r < reps; ++r)
      applyLinear(x, weight, bias, c);
    const double s = std::chrono::duration<double>(Clock::now() - t0).count() / reps;
    return flop / s / 1e9;
  };
  auto best = [&](std::initializer_list<Kernel> ks, int64_t rows, double* gflops) {
    Kernel b = *ks.begin();
    double g = -1.0;
    for (Kernel k : ks)
    {
      double v = -1.0;
      try
      {
        v = time_kernel(k, rows);
      }
      catch (const c10::Error&)
      {
        continue;  // kernel unavailable for this dtype/shape in this libtorch build
      }
      if (v > g)
      {
        g = v;
        b = k;
      }
    }
    *gflops = g;
    return b;
  };
  choice.decode = best({Kernel::Mv, Kernel::Linear, Kernel::Onednn}, 1, &choice.decode_gflops);
  choice.prefill = best({Kernel::Linear, Kernel::Onednn}, many, &choice.prefill_gflops);
  cache_[key] = choice;
  return choice;
}

std::string KernelSelector::report() const
{
  std::ostringstream os;
  for (const auto& [key, c] : cache_)
    os << std::get<0>(key) << "x" << std::get<1>(key) << " " << dtypeName(c.compute) << ": decode "
       << kernelName(c.decode) << " (" << static_cast<int>(c.decode_gflops) << " GFLOPS), prefill "
       << kernelName(c.prefill) << " (" << static_cast<int>(c.prefill_gflops) << " GFLOPS)\n";
  return os.str();
}

}  // namespace nn
}  // namespace dh_vlm

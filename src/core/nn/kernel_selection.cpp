// The kernel rule and the load-time tuner (see kernel_selection.h).
#include "dh_vlm/nn/kernel_selection.h"

#include <chrono>
#include <cmath>
#include <sstream>

#include "dh_vlm/common/error.h"
#include "dh_vlm/nn/cpu_features.h"
#include "dh_vlm/nn/few_row_kernels.h"

namespace dh_vlm
{
namespace nn
{
namespace
{
// Rows the tuner times a matrix on: one decoded token, a second pass, a prefill; the
// vocabulary head's "many" is 8 (at 128 rows it would cost seconds at load time, and prompts
// ask for the logits of a few rows).
constexpr int64_t kTuneFewRows = 16;
constexpr int64_t kTuneManyRows = 128;
constexpr int64_t kTuneHeadRows = 8;
// Row-major matrices with at least this many weights run oneDNN for one row too (the 0.5B MLP
// matrices, 4.4M and 8.7M weights; not its 0.8M-1M attention matrices).
constexpr int64_t kOnednnOneRowMinWeights = int64_t{4} << 20;
// Weights fewRowGemmF32Avx2 reads.
bool avx2FewRowWeight(const torch::Tensor& w)
{
  return w.scalar_type() == torch::kFloat32 || w.scalar_type() == torch::kBFloat16;
}
}  // namespace

KernelSelector::KernelSelector(const ComputeOptions& options) : options_(options), compute_(options.compute)
{
  if (compute_ != torch::kFloat32 && compute_ != torch::kBFloat16)
    throw Error("", "compute", "compute dtype must be f32 or bf16, got " + dtypeName(compute_));
  if (options.storage == torch::kInt8 && compute_ != torch::kFloat32)
    throw Error("", "compute", "int8 weights compute in f32, got " + dtypeName(compute_));
  if (compute_ == torch::kBFloat16 && !(cpuHasBf16() && options.allow_bf16))
    compute_ = torch::kFloat32;  // no BF16 instructions: bf16 GEMMs would be emulated and slow
}

bool KernelSelector::canPack(const torch::Tensor& weight, bool vocabulary_head) const
{
  // bf16 weights with fp32 compute pack too (widened in registers); f16 ones do not.
  return options_.packing != Packing::Never && !vocabulary_head &&
         (weight.scalar_type() == compute_ || weight.scalar_type() == torch::kBFloat16) &&
         packedAvailable(weight.scalar_type(), compute_);
}

KernelChoice KernelSelector::choose(const torch::Tensor& weight, const torch::Tensor& bias, bool vocabulary_head)
{
  const auto key = std::make_tuple(weight.size(0), weight.size(1), vocabulary_head);
  auto it = cache_.find(key);
  if (it != cache_.end())
    return it->second;
  // int8 matrices follow the rule under tune too (their kernels need the row scales).
  const KernelChoice c = options_.tune && weight.scalar_type() != torch::kInt8 ? tuned(weight, bias, vocabulary_head)
                                                                               : rule(weight, vocabulary_head);
  cache_[key] = c;
  return c;
}

KernelChoice KernelSelector::rule(const torch::Tensor& weight, bool vocabulary_head) const
{
  KernelChoice c;
  if (weight.scalar_type() == torch::kInt8)
  {
    // int8 weights (int8_kernels.h), vocabulary head included: fp32 activations, the widening
    // AVX2 kernel up to kInt8FewRows rows, the dequantized-panel GEMM past that and without
    // AVX2 (docs/benchmarks.md).
    c.compute = torch::kFloat32;
    c.one_row = c.few_rows = cpuHasAvx2Fma() ? Kernel::Int8WidenAvx2 : Kernel::Int8Panel;
    c.many_rows = Kernel::Int8Panel;
    return c;
  }
  c.compute = compute_;
  c.packed = canPack(weight, vocabulary_head);
  // Row-major layer matrices run oneDNN, which splits its GEMMs over the OpenMP threads
  // (OpenBLAS is kept single-threaded, runtime.h), except one row of a small matrix, where
  // OpenBLAS's GEMV is faster; the vocabulary head never runs oneDNN (it would reorder the
  // whole matrix on every call). Measurements: docs/benchmarks.md.
  if (!vocabulary_head)
  {
    c.few_rows = c.many_rows = Kernel::Onednn;
    c.one_row = weight.numel() >= kOnednnOneRowMinWeights ? Kernel::Onednn : Kernel::Mv;
  }
  else
  {
    c.one_row = Kernel::Mv;
  }
  // Without AVX-512, one row and a few rows of an unpacked fp32 or bf16 matrix (the
  // vocabulary head; layer matrices under Packing::Never) stream the weights with the AVX2
  // kernel, bf16 widened in registers: oneDNN reorders per call, OpenBLAS's GEMV runs on one
  // thread, and both would need an fp32 copy of bf16 weights per call (docs/benchmarks.md).
  if (!cpuHasAvx512() && cpuHasAvx2Fma() && compute_ == torch::kFloat32 && avx2FewRowWeight(weight) && !c.packed)
    c.one_row = c.few_rows = Kernel::FewRowAvx2;
  if (vocabulary_head)
  {
    const torch::ScalarType w = weight.scalar_type();
    if (compute_ == torch::kFloat32 && cpuHasAvx512() && (w == torch::kFloat32 || w == torch::kBFloat16))
      c.one_row = c.few_rows = Kernel::FewRowF32;
    else if (compute_ == torch::kBFloat16 && w == torch::kBFloat16)  // compute_ bf16 implies the CPU has it
      c.one_row = c.few_rows = Kernel::FewRowBf16;
  }
  return c;
}

KernelChoice KernelSelector::tuned(const torch::Tensor& weight, const torch::Tensor& bias, bool vocabulary_head) const
{
  KernelChoice choice;
  choice.compute = compute_;
  const int64_t out = weight.size(0), in = weight.size(1);
  torch::NoGradGuard no_grad;
  using Clock = std::chrono::steady_clock;
  const int64_t many = vocabulary_head ? kTuneHeadRows : kTuneManyRows;
  // GFLOPS of call() on `rows` rows: best of 3 batches of repetitions, so that a burst of
  // load from other processes does not decide the choice.
  auto time_call = [&](const auto& call, int64_t rows)
  {
    call();  // warm-up (the first oneDNN call creates its primitive)
    const double flop = 2.0 * static_cast<double>(rows * in * out);
    const int reps = std::max(2, static_cast<int>(std::min(30.0, 1e-2 / (flop / 50e9))));  // ~10 ms of work
    double best_s = 1e30;
    for (int trial = 0; trial < 3; ++trial)
    {
      const auto t0 = Clock::now();
      for (int r = 0; r < reps; ++r)
        call();
      best_s = std::min(best_s, std::chrono::duration<double>(Clock::now() - t0).count() / reps);
    }
    return flop / best_s / 1e9;
  };
  auto best = [&](std::initializer_list<Kernel> ks, int64_t rows, double* gflops)
  {
    const torch::Tensor x = torch::randn({rows, in});
    Kernel b = *ks.begin();
    double g = -1.0;
    for (Kernel k : ks)
    {
      // oneDNN reorders a dense weight into its blocked layout on every call: for the
      // vocabulary projection a transient copy of hundreds of MB, and it never won there.
      if (vocabulary_head && k == Kernel::Onednn)
        continue;
      KernelChoice c = choice;
      c.one_row = c.few_rows = c.many_rows = k;
      double v = -1.0;
      try
      {
        v = time_call([&] { applyLinear(x, weight, bias, c); }, rows);
      }
      catch (const c10::Error&)
      {
        continue;  // kernel unavailable for this dtype, shape or CPU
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
  // The few-row kernels are candidates for the vocabulary head only: for layer matrices the
  // packed GEMM took their place (docs/benchmarks.md).
  // Without AVX-512 the AVX2 kernel takes the few-row kernels' place.
  const bool avx2 = !cpuHasAvx512() && cpuHasAvx2Fma();
  const Kernel few = compute_ == torch::kBFloat16 ? Kernel::FewRowBf16 : avx2 ? Kernel::FewRowAvx2 : Kernel::FewRowF32;
  if (vocabulary_head && compute_ == torch::kFloat32 && weight.scalar_type() == torch::kBFloat16 &&
      (cpuHasAvx512() || avx2))
  {
    // Every other kernel converts a bf16 head to an fp32 copy per call (545 MB for the 0.5B
    // shape), at load time and in every decode step: only the widening kernel is timed.
    choice.one_row = best({few}, 1, &choice.gflops[0]);
    choice.few_rows = best({few}, kTuneFewRows, &choice.gflops[1]);
    return choice;
  }
  if (vocabulary_head)
  {
    choice.one_row = best({few, Kernel::Mv, Kernel::Linear}, 1, &choice.gflops[0]);
    choice.few_rows = best({few, Kernel::Linear}, kTuneFewRows, &choice.gflops[1]);
  }
  else
  {
    choice.one_row = best({Kernel::Mv, Kernel::Linear, Kernel::Onednn}, 1, &choice.gflops[0]);
    choice.few_rows = best({Kernel::Linear, Kernel::Onednn}, kTuneFewRows, &choice.gflops[1]);
  }
  choice.many_rows = best({Kernel::Linear, Kernel::Onednn}, many, &choice.gflops[2]);
  if (canPack(weight, vocabulary_head))
  {
    // Timed on a packed copy; the plan packs the real weight if it wins. Packed replaces the
    // row-major form, so it is all or nothing for a matrix: geometric mean over row counts.
    const PackedMatrix packed = packWeight(weight, compute_);
    const int64_t rows[3] = {1, kTuneFewRows, many};
    double log_speedup = 0.0;
    for (int i = 0; i < 3; ++i)
    {
      const torch::Tensor x = torch::randn({rows[i], in});
      choice.packed_gflops[i] = time_call([&] { packedLinear(x, packed, bias); }, rows[i]);
      log_speedup += std::log(choice.packed_gflops[i] / std::max(choice.gflops[i], 1e-9));
    }
    choice.packed = log_speedup > 0.0;
  }
  return choice;
}

std::string KernelSelector::report() const
{
  std::ostringstream os;
  for (const auto& [key, c] : cache_)
  {
    os << std::get<0>(key) << "x" << std::get<1>(key) << (std::get<2>(key) ? " vocabulary head " : " ")
       << dtypeName(c.compute) << ": ";
    if (c.packed)
      os << "packed";
    else
      os << "1 row " << kernelName(c.one_row) << ", " << kFewRows << " rows " << kernelName(c.few_rows) << ", more "
         << kernelName(c.many_rows);
    if (options_.tune)
    {
      os << " (tuned: row-major " << static_cast<int>(c.gflops[0]) << " / " << static_cast<int>(c.gflops[1]) << " / "
         << static_cast<int>(c.gflops[2]) << " GFLOPS";
      if (c.packed_gflops[0] > 0.0)
        os << ", packed " << static_cast<int>(c.packed_gflops[0]) << " / " << static_cast<int>(c.packed_gflops[1])
           << " / " << static_cast<int>(c.packed_gflops[2]) << " GFLOPS";
      os << ")";
    }
    os << "\n";
  }
  return os.str();
}

}  // namespace nn
}  // namespace dh_vlm

// Few-row forward of the Qwen2 decoder in one thread team. In the decode step and IDLE's
// second pass (1 + 10 tokens) the work per op is tens of microseconds, so opening one OpenMP
// region per op (about 12 per layer) and running the small ops between the GEMMs on one
// thread left the weight stream idle. Here all threads enter one region per forward and meet
// at a barrier only where a step needs another thread's results (5 per layer); the small
// inputs each GEMM needs whole (a normed row block) are computed by every thread for itself
// instead of once and shared. Profiles and timings: docs/benchmarks.md.
#include <omp.h>

#include <cstdint>
#include <cstring>
#include <memory>

#include "dh_vlm/common/error.h"
#include "dh_vlm/nn/fused_ops.h"
#include "dh_vlm/nn/packed_gemm.h"
#include "dh_vlm/nn/panel_schedule.h"
#include "dh_vlm/nn/qwen2_plan.h"

namespace dh_vlm
{
namespace nn
{
namespace
{
// A row block in the input dtype of a packed matrix inside a scratch vector: rows of
// `stride` values. Columns past the input width (bf16 with odd k reads one) are zeroed here,
// since the vector is reused from pass to pass.
struct InputBlock
{
  char* base = nullptr;
  int64_t stride = 0;
  int64_t element = 4;
  InputBlock(std::vector<float>& storage, int64_t rows, const PackedMatrix& w)
      : stride(packedInputStride(w)), element(w.inputType() == torch::kBFloat16 ? 2 : 4)
  {
    const size_t floats = static_cast<size_t>(rows * stride);
    if (storage.size() < floats)
      storage.resize(floats, 0.0f);
    base = reinterpret_cast<char*>(storage.data());
    for (int64_t r = 0; r < rows; ++r)
      for (int64_t c = w.k; c < stride; ++c)
        std::memset(row(r, c), 0, static_cast<size_t>(element));
  }
  void* row(int64_t r, int64_t column = 0) const
  {
    return base + (r * stride + column) * element;
  }
  const void* data() const
  {
    return base;
  }
};

template <typename T>
T* grown(std::vector<T>& v, size_t n)
{
  if (v.size() < n)
    v.resize(n);
  return v.data();
}
}  // namespace

void Qwen2Plan::layersInTeam(torch::Tensor& x_t, const torch::Tensor& allowed_t, const torch::Tensor& cos_t,
                             const torch::Tensor& sin_t, RunState& state, const std::vector<int64_t>& taps,
                             std::map<int64_t, torch::Tensor>& tap_out) const
{
  KvCache& cache = state.cache;
  TeamScratch& sc = state.team;
  const int64_t t = x_t.size(1), hid = config_.hidden_size;
  const int64_t nh = config_.num_attention_heads, nkv = config_.num_key_value_heads, d = config_.headDim();
  const int64_t nl = config_.num_hidden_layers, inter = config_.intermediate_size;
  const int64_t group = nh / nkv, qkv_n = (nh + 2 * nkv) * d;
  const int64_t past = cache.length(), s = past + t;
  if (!x_t.is_contiguous() || x_t.scalar_type() != torch::kFloat32 || allowed_t.size(2) != s)
    throw Error("", "layersInTeam", "x must be contiguous fp32 [1, T, hidden] and the mask [1, T, past + T]");
  const int threads = std::min(PanelSchedule::kMaxThreads, std::max(1, at::get_num_threads()));
  const float eps = static_cast<float>(config_.rms_norm_eps);
  const float scale = 1.0f / std::sqrt(static_cast<float>(d));

  // Everything the team touches, resolved before it starts (no libtorch inside the region).
  const torch::Tensor allowed = allowed_t.to(torch::kBool).contiguous();
  const torch::Tensor cos = cos_t.to(torch::kFloat32).contiguous(), sin = sin_t.to(torch::kFloat32).contiguous();
  float** kp = grown(sc.k, static_cast<size_t>(nl));
  float** vp = grown(sc.v, static_cast<size_t>(nl));
  int64_t* strides = grown(sc.kv_strides, static_cast<size_t>(4 * nl));
  for (int64_t li = 0; li < nl; ++li)
  {
    const torch::Tensor k = cache.keys(li, t), v = cache.values(li, t);
    if (k.scalar_type() != torch::kFloat32 || k.stride(3) != 1 || v.stride(3) != 1)
      throw Error("", "kv_cache", "K/V storage must be fp32 with contiguous head vectors");
    kp[li] = k.data_ptr<float>();
    vp[li] = v.data_ptr<float>();
    strides[4 * li] = k.stride(1);
    strides[4 * li + 1] = k.stride(2);
    strides[4 * li + 2] = v.stride(1);
    strides[4 * li + 3] = v.stride(2);
  }
  float** tap_ptr = grown(sc.tap, static_cast<size_t>(nl));
  std::fill(tap_ptr, tap_ptr + nl, nullptr);
  for (int64_t tap : taps)
  {
    tap_out[tap] = torch::empty({1, t, hid}, torch::kFloat32);
    tap_ptr[tap] = tap_out[tap].data_ptr<float>();
  }

  const Layer& first = layers_[0];
  const int64_t normed_stride = packedInputStride(first.qkv_p);
  std::vector<InputBlock> normed;  // per thread: the normed rows every GEMM thread needs whole
  grown(sc.normed, static_cast<size_t>(threads * t * normed_stride));
  normed.reserve(static_cast<size_t>(threads));
  for (int i = 0; i < threads; ++i)
  {
    // Each thread's block is a slice of the shared vector (rows t, so thread i starts at row i t).
    InputBlock b(sc.normed, threads * t, first.qkv_p);
    b.base += static_cast<int64_t>(i) * t * b.stride * b.element;
    normed.push_back(b);
  }
  const InputBlock attn_in(sc.attn_in, t, first.o_p), act_in(sc.act_in, t, first.down_p);
  float* qkv = grown(sc.qkv, static_cast<size_t>(t * qkv_n));
  float* act = grown(sc.act, static_cast<size_t>(t * inter));
  float* rows = grown(sc.row, static_cast<size_t>(threads * hid));
  float* att_out = grown(sc.att_out, static_cast<size_t>(threads * group * t * d));
  const float** q_rows = grown(sc.q_rows, static_cast<size_t>(threads * group * t));
  const bool** visible = grown(sc.visible, static_cast<size_t>(threads * group * t));
  float** out_rows = grown(sc.out_rows, static_cast<size_t>(threads * group * t));
  // One schedule per GEMM of the pass, set before the team starts (no reset races).
  if (sc.schedule_count < 4 * nl)
  {
    sc.schedules.reset(new PanelSchedule[static_cast<size_t>(4 * nl)]);
    sc.schedule_count = 4 * nl;
  }
  PanelSchedule* sched = sc.schedules.get();
  for (int64_t li = 0; li < nl; ++li)
  {
    const Layer& l = layers_[li];
    sched[4 * li].reset(packedPanelCount(l.qkv_p), threads);
    sched[4 * li + 1].reset(packedPanelCount(l.o_p), threads);
    sched[4 * li + 2].reset(packedPanelCount(l.gate_up_p), threads);
    sched[4 * li + 3].reset(packedPanelCount(l.down_p), threads);
  }
  float* x = x_t.data_ptr<float>();
  const bool* mask = allowed.data_ptr<bool>();
  const float* cp = cos.data_ptr<float>();
  const float* sp = sin.data_ptr<float>();

#pragma omp parallel num_threads(threads)
  {
    const int id = omp_get_thread_num(), team = omp_get_num_threads();
    const InputBlock& own = normed[id];
    float* row = rows + id * hid;  // one normed row
    // This thread's attention rows of one K/V group: query, mask and output pointers.
    const float** my_q = q_rows + id * group * t;
    const bool** my_visible = visible + id * group * t;
    float** my_out = out_rows + id * group * t;
    for (int64_t gr = 0; gr < group * t; ++gr)
      my_out[gr] = att_out + (id * group * t + gr) * d;
    // Norm of every row of x into this thread's input block (fp32 rows converted).
    auto normRows = [&](const torch::Tensor& w, const PackedMatrix& m)
    {
      for (int64_t i = 0; i < t; ++i)
      {
        rmsNormRow(x + i * hid, w.data_ptr<float>(), hid, eps, row);
        toPanelInput(row, hid, m, own.row(i));
      }
    };
    for (int64_t li = 0; li < nl; ++li)
    {
      const Layer& l = layers_[li];
      // q/k/v projection (+ bias).
      normRows(l.in_norm, l.qkv_p);
      sched[4 * li].run(
          id, [&](int64_t p0, int64_t p1)
          { packedPanels(own.data(), t, own.stride, l.qkv_p, l.qkv_b.data_ptr<float>(), false, qkv, qkv_n, p0, p1); });
#pragma omp barrier
      // Per K/V head (its owner thread): RoPE on k, K/V into the cache, then RoPE on the
      // group's queries and their attention rows, so no barrier separates the cache write
      // from the attention that reads it.
      const int64_t k_head = strides[4 * li], k_row = strides[4 * li + 1];
      const int64_t v_head = strides[4 * li + 2], v_row = strides[4 * li + 3];
      for (int64_t g = id; g < nkv; g += team)
      {
        float* kg = kp[li] + g * k_head;
        float* vg = vp[li] + g * v_head;
        for (int64_t i = 0; i < t; ++i)
        {
          float* kr = qkv + i * qkv_n + (nh + g) * d;
          ropeRow(kr, cp + i * d, sp + i * d, d);
          std::copy(kr, kr + d, kg + (past + i) * k_row);
          const float* vr = qkv + i * qkv_n + (nh + nkv + g) * d;
          std::copy(vr, vr + d, vg + (past + i) * v_row);
        }
        // The group's query rows (head-major), one attendGroup over them, then each output
        // row into the o projection's input.
        for (int64_t hq = g * group; hq < (g + 1) * group; ++hq)
          for (int64_t i = 0; i < t; ++i)
          {
            float* q = qkv + i * qkv_n + hq * d;
            ropeRow(q, cp + i * d, sp + i * d, d);
            const int64_t gr = (hq - g * group) * t + i;
            my_q[gr] = q;
            my_visible[gr] = mask + i * s;
          }
        attendGroup(my_q, group * t, kg, k_row, vg, v_row, my_visible, s, d, scale, my_out);
        for (int64_t hq = g * group; hq < (g + 1) * group; ++hq)
          for (int64_t i = 0; i < t; ++i)
            toPanelInput(my_out[(hq - g * group) * t + i], d, l.o_p, attn_in.row(i, hq * d));
      }
#pragma omp barrier
      // Output projection added onto the residual stream.
      sched[4 * li + 1].run(id, [&](int64_t p0, int64_t p1)
                            { packedPanels(attn_in.data(), t, attn_in.stride, l.o_p, nullptr, true, x, hid, p0, p1); });
#pragma omp barrier
      // Gate/up projection with SwiGLU in its epilogue; each thread converts the columns it
      // produced into the down projection's input.
      normRows(l.post_norm, l.gate_up_p);
      sched[4 * li + 2].run(id,
                            [&](int64_t p0, int64_t p1)
                            {
                              packedGatedPanels(own.data(), t, own.stride, l.gate_up_p, act, inter, p0, p1);
                              const int64_t c0 = p0 * kPanelWidth, c1 = std::min(inter, p1 * kPanelWidth);
                              for (int64_t i = 0; i < t; ++i)
                                toPanelInput(act + i * inter + c0, c1 - c0, l.down_p, act_in.row(i, c0));
                            });
#pragma omp barrier
      sched[4 * li + 3].run(
          id, [&](int64_t p0, int64_t p1)
          { packedPanels(act_in.data(), t, act_in.stride, l.down_p, nullptr, true, x, hid, p0, p1); });
#pragma omp barrier
      // x is next written by the following layer's output projection, two barriers on.
      if (id == 0 && tap_ptr[li] != nullptr)
        std::copy(x, x + t * hid, tap_ptr[li]);
    }
  }
}

}  // namespace nn
}  // namespace dh_vlm

// Few-row forward of the Qwen2 decoder in one thread team. In the decode step and IDLE's
// second pass (1 + 10 tokens) the work per op is tens of microseconds, so opening one
// OpenMP region per op (about 12 per layer) and running the small ops between the GEMMs on
// one thread left the weight stream idle: a profile of the bf16 second pass had the worker
// thread waiting 20 % of the time, and streaming the same 96 weight matrices with a region
// per matrix reached 46-49 GB/s against 58-63 GB/s inside one region. Here both threads
// enter one region per forward and meet at a barrier only where a step needs another
// thread's results (5 per layer); the small inputs each GEMM needs whole (a normed row
// block) are computed by every thread for itself instead of once and shared.
#include <omp.h>

#include <atomic>
#include <cstdint>
#include <memory>

#include "dh_vlm/common/error.h"
#include "dh_vlm/nn/fused_ops.h"
#include "dh_vlm/nn/packed_gemm.h"
#include "dh_vlm/nn/qwen2_model.h"

namespace dh_vlm
{
namespace nn
{
namespace
{
// A row block in the input dtype of a packed matrix: rows of `stride` values, the columns
// past the input width left zero (bf16 with odd k reads one of them).
struct InputBlock
{
  std::vector<float> storage;  // fp32 words; bf16 uses the first half of them
  int64_t stride = 0;
  int64_t element = 4;
  InputBlock(int64_t rows, const PackedMatrix& w)
      : storage(static_cast<size_t>(rows * packedInputStride(w)), 0.0f),
        stride(packedInputStride(w)),
        element(w.inputType() == torch::kBFloat16 ? 2 : 4)
  {
  }
  void* row(int64_t r, int64_t column = 0)
  {
    return reinterpret_cast<char*>(storage.data()) + (r * stride + column) * element;
  }
  const void* data() const
  {
    return storage.data();
  }
};

// Panels of one GEMM split into one contiguous range per thread. Each thread works through
// its own range from the front, a few panels per claim, so that its weight reads stay one
// linear stream for the hardware prefetcher (in alternating runs of the 96 matrices of the
// 0.5B shape, 11 rows, bf16, in one region: a shared counter handing out eighths of a
// thread's share took 16.0 ms median, quarters 15.1, halves 14.5); a thread that finishes
// early takes single panels from the back of the others' ranges, so that a core slowed by
// another tenant of a shared host does not hold the rest at the barrier.
class PanelRanges
{
public:
  void reset(int64_t panels, int threads)
  {
    for (int i = 0; i < threads; ++i)
      range_[i].store(pack(panels * i / threads, panels * (i + 1) / threads));
  }
  template <typename F>
  void run(int id, int threads, const F& body)
  {
    for (;;)  // own range, from the front
    {
      uint64_t cur = range_[id].load();
      const int64_t lo = front(cur), hi = back(cur);
      if (lo >= hi)
        break;
      const int64_t take = std::min<int64_t>(kClaim, hi - lo);
      if (range_[id].compare_exchange_weak(cur, pack(lo + take, hi)))
        body(lo, lo + take);
    }
    for (int step = 1; step < threads; ++step)  // the others' ranges, from the back
    {
      std::atomic<uint64_t>& other = range_[(id + step) % threads];
      for (;;)
      {
        uint64_t cur = other.load();
        const int64_t lo = front(cur), hi = back(cur);
        if (lo >= hi)
          break;
        if (other.compare_exchange_weak(cur, pack(lo, hi - 1)))
          body(hi - 1, hi);
      }
    }
  }

  static constexpr int kMaxThreads = 64;

private:
  static constexpr int64_t kClaim = 2;
  static uint64_t pack(int64_t lo, int64_t hi)
  {
    return static_cast<uint64_t>(lo) << 32 | static_cast<uint64_t>(hi);
  }
  static int64_t front(uint64_t v)
  {
    return static_cast<int64_t>(v >> 32);
  }
  static int64_t back(uint64_t v)
  {
    return static_cast<int64_t>(v & 0xFFFFFFFFu);
  }
  std::atomic<uint64_t> range_[kMaxThreads];
};
}  // namespace

bool Qwen2Model::runsInTeam(int64_t batch, int64_t tokens) const
{
  if (!team_forward_ || !packed_ || batch != 1 || tokens < 1 || tokens > kTeamRows)
    return false;
  for (const Layer& l : layers_)
    if (!l.qkv_p.defined() || !l.o_p.defined() || !l.gate_up_p.defined() || !l.down_p.defined())
      return false;
  return true;
}

void Qwen2Model::layersInTeam(torch::Tensor& x_t, const torch::Tensor& allowed_t, const torch::Tensor& cos_t,
                              const torch::Tensor& sin_t, KvCache* cache, const std::vector<int64_t>& taps,
                              std::map<int64_t, torch::Tensor>& tap_out) const
{
  const int64_t t = x_t.size(1), hid = config_.hidden_size;
  const int64_t nh = config_.num_attention_heads, nkv = config_.num_key_value_heads, d = config_.headDim();
  const int64_t nl = config_.num_hidden_layers, inter = config_.intermediate_size;
  const int64_t group = nh / nkv, qkv_n = (nh + 2 * nkv) * d;
  const int64_t past = cache != nullptr ? cache->length() : 0, s = past + t;
  if (!x_t.is_contiguous() || x_t.scalar_type() != torch::kFloat32 || allowed_t.size(2) != s)
    throw Error("", "layersInTeam", "x must be contiguous fp32 [1, T, hidden] and the mask [1, T, past + T]");
  const int threads = std::min(PanelRanges::kMaxThreads, std::max(1, at::get_num_threads()));
  const float eps = static_cast<float>(config_.rms_norm_eps);
  const float scale = 1.0f / std::sqrt(static_cast<float>(d));

  // Everything the team touches, resolved before it starts (no libtorch inside the region).
  const torch::Tensor allowed = allowed_t.to(torch::kBool).contiguous();
  const torch::Tensor cos = cos_t.to(torch::kFloat32).contiguous(), sin = sin_t.to(torch::kFloat32).contiguous();
  struct LayerRefs
  {
    torch::Tensor in_norm, post_norm, qkv_b;
    float* k = nullptr;
    float* v = nullptr;
    int64_t k_head = 0, k_row = 0, v_head = 0, v_row = 0;  // strides in floats
  };
  std::vector<LayerRefs> refs(static_cast<size_t>(nl));
  torch::Tensor kv_scratch;  // [2, nkv, T, d] without a cache
  if (cache == nullptr)
    kv_scratch = torch::empty({2, nkv, t, d}, torch::kFloat32);
  for (int64_t li = 0; li < nl; ++li)
  {
    const Layer& l = layers_[li];
    LayerRefs& r = refs[li];
    r.in_norm = l.in_norm.to(torch::kFloat32).contiguous();
    r.post_norm = l.post_norm.to(torch::kFloat32).contiguous();
    r.qkv_b = l.qkv_b.defined() ? l.qkv_b.to(torch::kFloat32).contiguous() : torch::Tensor();
    const torch::Tensor k = cache != nullptr ? cache->keys(li, t) : kv_scratch[0].unsqueeze(0);
    const torch::Tensor v = cache != nullptr ? cache->values(li, t) : kv_scratch[1].unsqueeze(0);
    if (k.scalar_type() != torch::kFloat32 || k.stride(3) != 1 || v.stride(3) != 1)
      throw Error("", "kv_cache", "K/V storage must be fp32 with contiguous head vectors");
    r.k = k.data_ptr<float>();
    r.v = v.data_ptr<float>();
    r.k_head = k.stride(1);
    r.k_row = k.stride(2);
    r.v_head = v.stride(1);
    r.v_row = v.stride(2);
  }
  std::vector<char> is_tap(static_cast<size_t>(nl), 0);
  for (int64_t tap : taps)
  {
    is_tap[tap] = 1;
    tap_out[tap] = torch::empty({1, t, hid}, torch::kFloat32);
  }
  std::vector<float*> tap_ptr(static_cast<size_t>(nl), nullptr);
  for (auto& [li, tensor] : tap_out)
    tap_ptr[li] = tensor.data_ptr<float>();

  const Layer& first = layers_[0];
  std::vector<InputBlock> normed;  // per thread: the normed rows every GEMM thread needs whole
  for (int i = 0; i < threads; ++i)
    normed.emplace_back(t, first.qkv_p);
  InputBlock attn_in(t, first.o_p), act_in(t, first.down_p);
  std::vector<float> qkv(static_cast<size_t>(t * qkv_n)), act(static_cast<size_t>(t * inter));
  // One set of ranges per GEMM of the pass, set before the team starts (no reset races).
  std::vector<PanelRanges> ranges(static_cast<size_t>(4 * nl));
  for (int64_t li = 0; li < nl; ++li)
  {
    const Layer& l = layers_[li];
    ranges[4 * li].reset(packedPanelCount(l.qkv_p), threads);
    ranges[4 * li + 1].reset(packedPanelCount(l.o_p), threads);
    ranges[4 * li + 2].reset(packedPanelCount(l.gate_up_p), threads);
    ranges[4 * li + 3].reset(packedPanelCount(l.down_p), threads);
  }
  float* x = x_t.data_ptr<float>();
  const bool* mask = allowed.data_ptr<bool>();
  const float* cp = cos.data_ptr<float>();
  const float* sp = sin.data_ptr<float>();

#pragma omp parallel num_threads(threads)
  {
    const int id = omp_get_thread_num(), team = omp_get_num_threads();
    InputBlock& own = normed[id];
    std::vector<float> row(static_cast<size_t>(hid));  // one normed row
    // This thread's attention rows of one K/V group: query, mask and output pointers.
    std::vector<float> att_out(static_cast<size_t>(group * t * d));
    std::vector<const float*> q_rows(static_cast<size_t>(group * t));
    std::vector<const bool*> visible(static_cast<size_t>(group * t));
    std::vector<float*> out_rows(static_cast<size_t>(group * t));
    for (int64_t gr = 0; gr < group * t; ++gr)
      out_rows[gr] = att_out.data() + gr * d;
    // Norm of every row of x into this thread's input block (fp32 rows converted).
    auto normRows = [&](const torch::Tensor& w, const PackedMatrix& m)
    {
      for (int64_t i = 0; i < t; ++i)
      {
        rmsNormRow(x + i * hid, w.data_ptr<float>(), hid, eps, row.data());
        toPanelInput(row.data(), hid, m, own.row(i));
      }
    };
    for (int64_t li = 0; li < nl; ++li)
    {
      const Layer& l = layers_[li];
      const LayerRefs& r = refs[li];
      // q/k/v projection (+ bias).
      normRows(r.in_norm, l.qkv_p);
      ranges[4 * li].run(id, team,
                         [&](int64_t p0, int64_t p1)
                         {
                           packedPanels(own.data(), t, own.stride, l.qkv_p,
                                        r.qkv_b.defined() ? r.qkv_b.data_ptr<float>() : nullptr, false, qkv.data(),
                                        qkv_n, p0, p1);
                         });
#pragma omp barrier
      // Per K/V head (its owner thread): RoPE on k, K/V into the cache, then RoPE on the
      // group's queries and their attention rows, so no barrier separates the cache write
      // from the attention that reads it.
      for (int64_t g = id; g < nkv; g += team)
      {
        float* kg = r.k + g * r.k_head;
        float* vg = r.v + g * r.v_head;
        for (int64_t i = 0; i < t; ++i)
        {
          float* kr = qkv.data() + i * qkv_n + (nh + g) * d;
          ropeRow(kr, cp + i * d, sp + i * d, d);
          std::copy(kr, kr + d, kg + (past + i) * r.k_row);
          const float* vr = qkv.data() + i * qkv_n + (nh + nkv + g) * d;
          std::copy(vr, vr + d, vg + (past + i) * r.v_row);
        }
        // The group's query rows (head-major), one attendGroup over them, then each output
        // row into the o projection's input.
        for (int64_t hq = g * group; hq < (g + 1) * group; ++hq)
          for (int64_t i = 0; i < t; ++i)
          {
            float* q = qkv.data() + i * qkv_n + hq * d;
            ropeRow(q, cp + i * d, sp + i * d, d);
            const int64_t gr = (hq - g * group) * t + i;
            q_rows[gr] = q;
            visible[gr] = mask + i * s;
          }
        attendGroup(q_rows.data(), group * t, kg, r.k_row, vg, r.v_row, visible.data(), s, d, scale, out_rows.data());
        for (int64_t hq = g * group; hq < (g + 1) * group; ++hq)
          for (int64_t i = 0; i < t; ++i)
            toPanelInput(out_rows[(hq - g * group) * t + i], d, l.o_p, attn_in.row(i, hq * d));
      }
#pragma omp barrier
      // Output projection added onto the residual stream.
      ranges[4 * li + 1].run(id, team,
                             [&](int64_t p0, int64_t p1) {
                               packedPanels(attn_in.data(), t, attn_in.stride, l.o_p, nullptr, true, x, hid, p0, p1);
                             });
#pragma omp barrier
      // Gate/up projection with SwiGLU in its epilogue; each thread converts the columns it
      // produced into the down projection's input.
      normRows(r.post_norm, l.gate_up_p);
      ranges[4 * li + 2].run(id, team,
                             [&](int64_t p0, int64_t p1)
                             {
                               packedGatedPanels(own.data(), t, own.stride, l.gate_up_p, act.data(), inter, p0, p1);
                               const int64_t c0 = p0 * kPanelWidth, c1 = std::min(inter, p1 * kPanelWidth);
                               for (int64_t i = 0; i < t; ++i)
                                 toPanelInput(act.data() + i * inter + c0, c1 - c0, l.down_p, act_in.row(i, c0));
                             });
#pragma omp barrier
      ranges[4 * li + 3].run(id, team,
                             [&](int64_t p0, int64_t p1) {
                               packedPanels(act_in.data(), t, act_in.stride, l.down_p, nullptr, true, x, hid, p0, p1);
                             });
#pragma omp barrier
      // x is next written by the following layer's output projection, two barriers on.
      if (id == 0 && is_tap[li])
        std::copy(x, x + t * hid, tap_ptr[li]);
    }
  }
}

}  // namespace nn
}  // namespace dh_vlm

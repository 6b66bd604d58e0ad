// Key/value cache of a decoder: per layer K and V [B, Hkv, S, D] (fp32), with the position
// and validity of every cached entry, so that a later pass attends to an earlier prefix
// without recomputing it (the ego's second pass reuses the first pass this way).
#pragma once

#include <vector>

#include <torch/types.h>
#include <torch/utils.h>

namespace dh_vlm
{
namespace nn
{
class KvCache
{
public:
  KvCache() = default;
  KvCache(int64_t layers, int64_t batch, int64_t kv_heads, int64_t head_dim);

  int64_t length() const
  {
    return length_;
  }
  int64_t layers() const
  {
    return static_cast<int64_t>(keys_.size());
  }
  int64_t batch() const
  {
    return positions_.defined() ? positions_.size(0) : 0;
  }
  bool empty() const
  {
    return length_ == 0;
  }
  // Position that follows the last cached entry of batch row 0 (0 when empty).
  int64_t nextPosition() const;

  // Reserves room for new_tokens more entries (storage grows geometrically).
  void reserve(int64_t new_tokens);
  // Stores layer `layer`'s new k, v [B, Hkv, T, D] at [length, length + T). The length
  // advances by commit(T) once every layer has been written.
  void write(int64_t layer, const torch::Tensor& k, const torch::Tensor& v);
  void writePositions(const torch::Tensor& positions, const torch::Tensor& valid);
  void commit(int64_t new_tokens);
  // Views of the first length()+pending entries.
  torch::Tensor keys(int64_t layer, int64_t pending) const;
  torch::Tensor values(int64_t layer, int64_t pending) const;
  torch::Tensor positions(int64_t pending) const;  // [B, S] int64
  torch::Tensor valid(int64_t pending) const;      // [B, S] bool

  // Keeps the first n entries (n <= length()).
  void truncate(int64_t n);
  // Deep copy (the original stays usable: e.g. several second passes from one prefix).
  KvCache copy() const;

private:
  int64_t length_ = 0;
  int64_t capacity_ = 0;
  std::vector<torch::Tensor> keys_, values_;
  torch::Tensor positions_, valid_;
};

}  // namespace nn
}  // namespace dh_vlm

// KV cache storage with amortised growth.
#include "dh_vlm/nn/kv_cache.h"

#include "dh_vlm/common/error.h"

namespace dh_vlm
{
namespace nn
{
KvCache::KvCache(int64_t layers, int64_t batch, int64_t kv_heads, int64_t head_dim)
{
  for (int64_t l = 0; l < layers; ++l)
  {
    keys_.push_back(torch::zeros({batch, kv_heads, 0, head_dim}));
    values_.push_back(torch::zeros({batch, kv_heads, 0, head_dim}));
  }
  positions_ = torch::zeros({batch, 0}, torch::kInt64);
  valid_ = torch::zeros({batch, 0}, torch::kBool);
}

int64_t KvCache::nextPosition() const
{
  if (length_ == 0)
    return 0;
  return positions_.select(0, 0).narrow(0, 0, length_).max().item<int64_t>() + 1;
}

void KvCache::reserve(int64_t new_tokens)
{
  if (keys_.empty())
    throw Error("", "kv_cache", "cache has no layers (default-constructed)");
  const int64_t need = length_ + new_tokens;
  if (need <= capacity_)
    return;
  const int64_t cap = std::max<int64_t>(need, std::max<int64_t>(64, capacity_ * 2));
  auto grow = [&](torch::Tensor& t, int64_t dim)
  {
    auto sizes = t.sizes().vec();
    sizes[dim] = cap;
    torch::Tensor n = torch::zeros(sizes, t.options());
    if (length_ > 0)
      n.narrow(dim, 0, length_).copy_(t.narrow(dim, 0, length_));
    t = n;
  };
  for (auto& k : keys_)
    grow(k, 2);
  for (auto& v : values_)
    grow(v, 2);
  grow(positions_, 1);
  grow(valid_, 1);
  capacity_ = cap;
}

void KvCache::write(int64_t layer, const torch::Tensor& k, const torch::Tensor& v)
{
  const int64_t t = k.size(2);
  keys_.at(layer).narrow(2, length_, t).copy_(k);
  values_.at(layer).narrow(2, length_, t).copy_(v);
}

void KvCache::writePositions(const torch::Tensor& positions, const torch::Tensor& valid)
{
  const int64_t t = positions.size(1);
  positions_.narrow(1, length_, t).copy_(positions);
  valid_.narrow(1, length_, t).copy_(valid);
}

void KvCache::commit(int64_t new_tokens)
{
  length_ += new_tokens;
}

torch::Tensor KvCache::keys(int64_t layer, int64_t pending) const
{
  return keys_.at(layer).narrow(2, 0, length_ + pending);
}

torch::Tensor KvCache::values(int64_t layer, int64_t pending) const
{
  return values_.at(layer).narrow(2, 0, length_ + pending);
}

torch::Tensor KvCache::positions(int64_t pending) const
{
  return positions_.narrow(1, 0, length_ + pending);
}

torch::Tensor KvCache::valid(int64_t pending) const
{
  return valid_.narrow(1, 0, length_ + pending);
}

void KvCache::truncate(int64_t n)
{
  if (n < 0 || n > length_)
    throw Error("", "kv_cache",
                "cannot truncate a cache of " + std::to_string(length_) + " entries to " + std::to_string(n));
  length_ = n;
}

KvCache KvCache::copy() const
{
  KvCache c;
  c.length_ = length_;
  c.capacity_ = capacity_;
  for (const auto& k : keys_)
    c.keys_.push_back(k.clone());
  for (const auto& v : values_)
    c.values_.push_back(v.clone());
  c.positions_ = positions_.clone();
  c.valid_ = valid_.clone();
  return c;
}

}  // namespace nn
}  // namespace dh_vlm

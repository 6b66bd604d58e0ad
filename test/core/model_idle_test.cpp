// IDLE (eq. 6-8) against a hand-written loop: vehicle MLP, adapter, multi-head cross-attention
// and residual; rows without guidance; gradients.
#include <gtest/gtest.h>

#include <cmath>

#include "dh_vlm/model/idle.h"
#include "model_test_util.h"

using namespace dh_vlm::model;
using model_test::errorOf;

namespace
{
using Vec = std::vector<double>;

double gelu(double x)
{
  return 0.5 * x * (1.0 + std::erf(x / std::sqrt(2.0)));
}

Vec linear(const torch::Tensor& w, const torch::Tensor& b, const Vec& x)
{
  Vec y(static_cast<size_t>(w.size(0)));
  for (int64_t o = 0; o < w.size(0); ++o)
  {
    double s = b[o].item<double>();
    for (int64_t i = 0; i < w.size(1); ++i)
      s += w[o][i].item<double>() * x[i];
    y[o] = s;
  }
  return y;
}

Vec row(const torch::Tensor& t)
{
  Vec v(static_cast<size_t>(t.numel()));
  for (int64_t i = 0; i < t.numel(); ++i)
    v[i] = t[i].item<double>();
  return v;
}

struct Fixture
{
  HeadWeights w;
  Idle idle;
  explicit Fixture(IdleConfig c) : idle(c, w)
  {
    uint64_t seed = 100;
    for (const auto& spec : w.specs())  // biases and norms too, so that every term is exercised
      model_test::fillNormal(w.at(spec.name), seed++, 0.4);
  }
  const torch::Tensor& at(const std::string& n) const
  {
    return w.at("idle." + n);
  }
};

// The whole of IDLE for one sample, by hand. valid: which guidance vectors count.
std::vector<Vec> reference(const Fixture& f, const torch::Tensor& states, const torch::Tensor& z_inf,
                           const std::vector<bool>& valid, int64_t heads)
{
  const int64_t P = states.size(0), M = z_inf.size(0), He = states.size(1), hd = He / heads;
  std::vector<Vec> zveh, k, v, q;
  for (int64_t p = 0; p < P; ++p)
  {
    Vec h = linear(f.at("veh_mlp.fc1.weight"), f.at("veh_mlp.fc1.bias"), row(states[p]));
    for (auto& x : h)
      x = gelu(x);
    zveh.push_back(linear(f.at("veh_mlp.fc2.weight"), f.at("veh_mlp.fc2.bias"), h));
    q.push_back(linear(f.at("attn.q.weight"), f.at("attn.q.bias"), zveh.back()));
  }
  for (int64_t m = 0; m < M; ++m)
  {
    Vec x = row(z_inf[m]);
    double ms = 0;
    for (double e : x)
      ms += e * e;
    const double inv = 1.0 / std::sqrt(ms / double(x.size()) + 1e-6);
    for (size_t i = 0; i < x.size(); ++i)
      x[i] *= inv * f.at("adapter.norm.weight")[int64_t(i)].item<double>();
    Vec h = linear(f.at("adapter.fc1.weight"), f.at("adapter.fc1.bias"), x);
    for (auto& e : h)
      e = gelu(e);
    const Vec zbar = linear(f.at("adapter.fc2.weight"), f.at("adapter.fc2.bias"), h);
    k.push_back(linear(f.at("attn.k.weight"), f.at("attn.k.bias"), zbar));
    v.push_back(linear(f.at("attn.v.weight"), f.at("attn.v.bias"), zbar));
  }
  bool any = false;
  for (bool b : valid)
    any = any || b;
  std::vector<Vec> out;
  for (int64_t p = 0; p < P; ++p)
  {
    if (!any)
    {
      out.push_back(zveh[p]);
      continue;
    }
    Vec ctx(static_cast<size_t>(He), 0.0);
    for (int64_t hh = 0; hh < heads; ++hh)
    {
      std::vector<double> a(static_cast<size_t>(M), 0.0);
      double denom = 0;
      for (int64_t m = 0; m < M; ++m)
      {
        if (!valid[m])
          continue;
        double s = 0;
        for (int64_t d = 0; d < hd; ++d)
          s += q[p][hh * hd + d] * k[m][hh * hd + d];
        a[m] = std::exp(s / std::sqrt(double(hd)));
        denom += a[m];
      }
      for (int64_t m = 0; m < M; ++m)
        for (int64_t d = 0; d < hd; ++d)
          ctx[hh * hd + d] += a[m] / denom * v[m][hh * hd + d];
    }
    Vec o = linear(f.at("attn.o.weight"), f.at("attn.o.bias"), ctx);
    for (int64_t i = 0; i < He; ++i)
      o[i] += zveh[p][i];
    out.push_back(o);
  }
  return out;
}
}  // namespace

TEST(ModelIdle, MatchesHandWrittenAttention)
{
  Fixture f(IdleConfig{IntegrationKind::kIdle, 8, 6, 2, 5});
  const torch::Tensor states = model_test::randn({2, 3, 8}, 1);
  const torch::Tensor z_inf = model_test::randn({2, 4, 6}, 2, 3.0);
  torch::Tensor valid = torch::ones({2, 4}, torch::kBool);
  valid[1][0] = false;
  valid[1][2] = false;
  const IdleOutput out = f.idle.forward(states, z_inf, valid);
  ASSERT_EQ(out.refined.sizes(), (std::vector<int64_t>{2, 3, 8}));
  ASSERT_EQ(out.attention.sizes(), (std::vector<int64_t>{2, 2, 3, 4}));
  for (int64_t b = 0; b < 2; ++b)
  {
    std::vector<bool> vb;
    for (int64_t m = 0; m < 4; ++m)
      vb.push_back(valid[b][m].item<bool>());
    const auto ref = reference(f, states[b], z_inf[b], vb, 2);
    for (int64_t p = 0; p < 3; ++p)
      for (int64_t i = 0; i < 8; ++i)
        EXPECT_NEAR(out.refined[b][p][i].item<float>(), ref[p][i], 2e-5) << b << " " << p << " " << i;
  }
  EXPECT_EQ(out.attention[1].select(-1, 0).abs().sum().item<float>(), 0.0f);
  EXPECT_TRUE(torch::allclose(out.attention.sum(-1), torch::ones({2, 2, 3})));
}

TEST(ModelIdle, SingleGuidanceVectorAndNoGuidance)
{
  Fixture f(IdleConfig{IntegrationKind::kIdle, 8, 4, 4, 0});
  const torch::Tensor states = model_test::randn({2, 2, 8}, 3);
  const torch::Tensor z_inf = model_test::randn({2, 1, 4}, 4);
  // Row 1 has no guidance: its refined latent is z_veh exactly.
  const torch::Tensor valid = torch::tensor({1, 0}).to(torch::kBool).view({2, 1});
  const IdleOutput out = f.idle.forward(states, z_inf, valid);
  EXPECT_TRUE(torch::equal(out.refined[1], out.z_veh[1]));
  EXPECT_EQ(out.attention[1].abs().sum().item<float>(), 0.0f);
  const auto ref = reference(f, states[0], z_inf[0], {true}, 4);
  for (int64_t p = 0; p < 2; ++p)
    for (int64_t i = 0; i < 8; ++i)
      EXPECT_NEAR(out.refined[0][p][i].item<float>(), ref[p][i], 2e-5);
}

TEST(ModelIdle, GradientsReachEveryWeightAndTheGuidance)
{
  IdleConfig c{IntegrationKind::kIdle, 8, 6, 2, 0};
  HeadWeights w;
  Idle idle(c, w);
  w.initRandom(5);  // the default init: nothing starts at an exact zero that blocks gradients
  w.setTrainable(".*", true);
  torch::Tensor z_inf = model_test::randn({1, 3, 6}, 6).requires_grad_(true);
  const IdleOutput out = idle.forward(model_test::randn({1, 2, 8}, 7), z_inf);
  (out.refined * model_test::randn({1, 2, 8}, 8)).sum().backward();
  for (const auto& spec : w.specs())
  {
    ASSERT_TRUE(w.at(spec.name).grad().defined()) << spec.name;
    EXPECT_GT(w.at(spec.name).grad().abs().sum().item<float>(), 0.0f) << spec.name;
  }
  EXPECT_GT(z_inf.grad().abs().sum().item<float>(), 0.0f);
}

TEST(ModelIdle, RejectsBadShapes)
{
  HeadWeights w;
  EXPECT_NE(errorOf(
                [&] {
                  Idle(IdleConfig{IntegrationKind::kIdle, 10, 4, 4, 0}, w);
                })
                .find("idle.num_heads"),
            std::string::npos);
  Fixture f(IdleConfig{IntegrationKind::kIdle, 8, 6, 2, 0});
  EXPECT_NE(errorOf(
                [&] {
                  f.idle.forward(model_test::randn({1, 2, 7}, 1), model_test::randn({1, 1, 6}, 1));
                })
                .find("idle: states"),
            std::string::npos);
  EXPECT_NE(errorOf(
                [&] {
                  f.idle.forward(model_test::randn({1, 2, 8}, 1), model_test::randn({1, 1, 5}, 1));
                })
                .find("idle: z_inf"),
            std::string::npos);
  EXPECT_NE(errorOf(
                [&] {
                  f.idle.forward(model_test::randn({1, 2, 8}, 1), model_test::randn({2, 1, 6}, 1));
                })
                .find("batch"),
            std::string::npos);
  EXPECT_NE(errorOf(
                [&]
                {
                  f.idle.forward(model_test::randn({1, 2, 8}, 1), model_test::randn({1, 2, 6}, 1),
                                 torch::ones({1, 3}, torch::kBool));
                })
                .find("guidance_valid"),
            std::string::npos);
}

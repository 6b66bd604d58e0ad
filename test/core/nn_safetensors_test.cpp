// safetensors: a hand-built file, round trips per dtype and sharded, and every error path.
#include <gtest/gtest.h>

#include <cstring>
#include <filesystem>
#include <fstream>

#include "dh_vlm/common/error.h"
#include "dh_vlm/nn/safetensors.h"

using namespace dh_vlm::nn;
namespace fs = std::filesystem;

namespace
{
fs::path tempDir(const std::string& name)
{
  const fs::path p = fs::temp_directory_path() / ("dh_vlm_nn_st_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(p);
  fs::create_directories(p);
  return p;
}

void writeRaw(const fs::path& path, const std::string& header, const std::vector<uint8_t>& data)
{
  std::ofstream out(path, std::ios::binary);
  uint64_t n = header.size();
  for (int i = 0; i < 8; ++i)
    out.put(static_cast<char>((n >> (8 * i)) & 0xff));
  out << header;
  out.write(reinterpret_cast<const char*>(data.data()), static_cast<std::streamsize>(data.size()));
}

std::string errorOf(const std::function<void()>& f)
{
  try
  {
    f();
  }
  catch (const dh_vlm::Error& e)
  {
    return e.what();
  }
  return "";
}
}  // namespace

TEST(NnSafetensors, ReadsHandBuiltFile)
{
  const fs::path dir = tempDir("hand");
  // Two F32 values 1.5, -2 then one BF16 value 1.0 (0x3f80), one F16 value 2.0 (0x4000).
  std::vector<uint8_t> data(12);
  const float f[2] = {1.5f, -2.0f};
  std::memcpy(data.data(), f, 8);
  data[8] = 0x80;
  data[9] = 0x3f;
  data[10] = 0x00;
  data[11] = 0x40;
  writeRaw(
      dir / "a.safetensors",
      R"({"a":{"dtype":"F32","shape":[2,1],"data_offsets":[0,8]},"b":{"dtype":"BF16","shape":[1],"data_offsets":[8,10]},)"
      R"("c":{"dtype":"F16","shape":[],"data_offsets":[10,12]},"__metadata__":{"format":"pt"}})",
      data);
  SafetensorsFile file((dir / "a.safetensors").string());
  EXPECT_EQ(file.entries().size(), 3u);
  EXPECT_EQ(file.metadata().at("format"), "pt");
  const torch::Tensor a = file.tensor("a");
  EXPECT_EQ(a.sizes().vec(), (std::vector<int64_t>{2, 1}));
  EXPECT_FLOAT_EQ(a[0][0].item<float>(), 1.5f);
  EXPECT_FLOAT_EQ(a[1][0].item<float>(), -2.0f);
  EXPECT_EQ(file.tensor("b").scalar_type(), torch::kBFloat16);
  EXPECT_FLOAT_EQ(file.tensor("b")[0].item<float>(), 1.0f);
  EXPECT_FLOAT_EQ(file.tensor("c").item<float>(), 2.0f);
  fs::remove_all(dir);
}

TEST(NnSafetensors, RoundTripEachDtype)
{
  const fs::path dir = tempDir("dtypes");
  torch::manual_seed(4);
  std::map<std::string, torch::Tensor> t;
  t["x.f32"] = torch::randn({3, 5});
  t["x.f16"] = torch::randn({7}).to(torch::kFloat16);
  t["x.bf16"] = torch::randn({2, 2, 3}).to(torch::kBFloat16);
  t["x.strided"] = torch::randn({4, 6}).t();  // written contiguous
  saveSafetensors((dir / "m.safetensors").string(), t, {{"note", "round trip"}});
  SafetensorsFile file((dir / "m.safetensors").string());
  EXPECT_EQ(file.metadata().at("note"), "round trip");
  for (const auto& [name, v] : t)
  {
    const torch::Tensor r = file.tensor(name);
    EXPECT_EQ(r.scalar_type(), v.scalar_type()) << name;
    EXPECT_EQ(r.sizes(), v.sizes()) << name;
    EXPECT_TRUE(torch::equal(r, v)) << name;
  }
  // Tensors alias a private mapping: writing to one leaves the file as it was.
  file.tensor("x.f32").fill_(0.0);
  SafetensorsFile again((dir / "m.safetensors").string());
  EXPECT_TRUE(torch::equal(again.tensor("x.f32"), t["x.f32"]));
  fs::remove_all(dir);
}

TEST(NnSafetensors, ShardedFolderRoundTrip)
{
  const fs::path dir = tempDir("sharded");
  std::map<std::string, torch::Tensor> t;
  for (int i = 0; i < 5; ++i)
    t["w" + std::to_string(i)] = torch::full({100}, static_cast<float>(i));  // 400 bytes each
  saveSafetensorsFolder(dir.string(), t, 900);                               // 2 per shard -> 3 shards
  EXPECT_TRUE(fs::exists(dir / "model.safetensors.index.json"));
  EXPECT_TRUE(fs::exists(dir / "model-00003-of-00003.safetensors"));
  EXPECT_FALSE(fs::exists(dir / "model.safetensors"));
  SafetensorsReader reader(dir.string());
  EXPECT_EQ(reader.names().size(), 5u);
  for (const auto& [name, v] : t)
    EXPECT_TRUE(torch::equal(reader.tensor(name), v)) << name;
  EXPECT_NE(reader.file("w0"), reader.file("w4"));
  // One shard only: a plain model.safetensors, no index.
  const fs::path single = tempDir("single");
  saveSafetensorsFolder(single.string(), t, 1 << 20);
  EXPECT_TRUE(fs::exists(single / "model.safetensors"));
  EXPECT_FALSE(fs::exists(single / "model.safetensors.index.json"));
  EXPECT_TRUE(torch::equal(SafetensorsReader(single.string()).tensor("w3"), t["w3"]));
  fs::remove_all(dir);
  fs::remove_all(single);
}

TEST(NnSafetensors, ErrorsNameFileAndTensor)
{
  const fs::path dir = tempDir("errors");
  const std::vector<uint8_t> eight(8, 0);
  auto open = [](const fs::path& p) { return errorOf([&] { SafetensorsFile f(p.string()); }); };

  EXPECT_NE(open(dir / "absent.safetensors").find("cannot open"), std::string::npos);

  {
    std::ofstream(dir / "short.safetensors") << "abc";
  }
  EXPECT_NE(open(dir / "short.safetensors").find("shorter than"), std::string::npos);

  writeRaw(dir / "json.safetensors", "{not json", eight);
  EXPECT_NE(open(dir / "json.safetensors").find("not valid JSON"), std::string::npos);

  {
    std::ofstream out(dir / "len.safetensors", std::ios::binary);
    const uint8_t len[8] = {0xff, 0xff, 0, 0, 0, 0, 0, 0};
    out.write(reinterpret_cast<const char*>(len), 8);
    out << "{}";
  }
  EXPECT_NE(open(dir / "len.safetensors").find("exceeds the file size"), std::string::npos);

  writeRaw(dir / "dtype.safetensors", R"({"q":{"dtype":"I8","shape":[8],"data_offsets":[0,8]}})", eight);
  const std::string e_dtype = open(dir / "dtype.safetensors");
  EXPECT_NE(e_dtype.find("q: unsupported dtype I8"), std::string::npos) << e_dtype;
  EXPECT_NE(e_dtype.find("dtype.safetensors"), std::string::npos) << e_dtype;

  writeRaw(dir / "size.safetensors", R"({"s":{"dtype":"F32","shape":[3],"data_offsets":[0,8]}})", eight);
  EXPECT_NE(open(dir / "size.safetensors").find("s: byte range 8 does not match"), std::string::npos);

  writeRaw(dir / "range.safetensors", R"({"r":{"dtype":"F32","shape":[4],"data_offsets":[0,16]}})", eight);
  EXPECT_NE(open(dir / "range.safetensors").find("r: data_offsets out of the data block"), std::string::npos);

  writeRaw(dir / "ok.safetensors", R"({"a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]}})", eight);
  EXPECT_NE(
      errorOf([&] { SafetensorsFile((dir / "ok.safetensors").string()).tensor("zz"); }).find("zz: no such tensor"),
      std::string::npos);

  const fs::path empty = dir / "empty_folder";
  fs::create_directories(empty);
  EXPECT_NE(errorOf([&] { SafetensorsReader r(empty.string()); }).find("holds neither"), std::string::npos);

  // An index naming a shard that lacks the tensor.
  const fs::path bad_index = dir / "bad_index";
  fs::create_directories(bad_index);
  fs::copy_file(dir / "ok.safetensors", bad_index / "s1.safetensors");
  {
    std::ofstream(bad_index / "model.safetensors.index.json")
        << R"({"weight_map":{"a":"s1.safetensors","b":"s1.safetensors"}})";
  }
  EXPECT_NE(errorOf([&] { SafetensorsReader r(bad_index.string()); }).find("b: index names shard s1.safetensors"),
            std::string::npos);
  fs::remove_all(dir);
}

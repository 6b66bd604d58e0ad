// The tokenizer against Hugging Face tokenizers' own output (test/data/tokenizer/golden.json,
// made by the Rust library on the same tokenizer.json), and the trainer's reproducibility.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include <fstream>
#include <sstream>

#include "dh_vlm/text/bpe_trainer.h"
#include "dh_vlm/text/tokenizer.h"
#include "dh_vlm/text/tokenizer_text.h"

namespace
{
const std::string kDir = std::string(DH_VLM_TEST_DATA_DIR) + "/tokenizer";

std::string readFile(const std::string& path)
{
  std::ifstream in(path, std::ios::binary);
  EXPECT_TRUE(in.good()) << path;
  std::ostringstream text;
  text << in.rdbuf();
  return text.str();
}

TEST(TokenizerGolden, SameIdsAsHuggingFace)
{
  const dh_vlm::text::Tokenizer tok = dh_vlm::text::Tokenizer::fromFile(kDir + "/tokenizer.json");
  const nlohmann::json golden = nlohmann::json::parse(readFile(kDir + "/golden.json"));
  ASSERT_GT(golden["cases"].size(), 100u);
  std::size_t tokens = 0;
  for (const auto& c : golden["cases"])
  {
    const std::string text = c["text"].get<std::string>();
    const std::vector<int32_t> expected = c["ids"].get<std::vector<int32_t>>();
    const std::vector<int32_t> ids = tok.encode(text);
    EXPECT_EQ(ids, expected) << text;
    EXPECT_EQ(tok.decode(ids), dh_vlm::text::nfcNormalize(text));
    tokens += expected.size();
  }
  EXPECT_GT(tokens, 5000u);
}

TEST(TokenizerGolden, RetrainingReproducesTheFile)
{
  dh_vlm::text::BpeTrainerOptions options;
  options.vocab_size = 512;
  options.special_tokens.push_back("<|vision_pad|>");
  dh_vlm::text::BpeTrainer trainer(options);
  trainer.addFile(kDir + "/corpus.txt");
  EXPECT_EQ(dh_vlm::text::bpeModelToTokenizerJson(trainer.train()), readFile(kDir + "/tokenizer.json"));
}

}  // namespace

// Entry points of the tokenizer fuzz targets (fuzz/text_*_fuzz.cpp), shared with the regression
// gtest test/core/text_fuzz_regressions_test.cpp so that the two cannot drift.
#pragma once

#include "dh_vlm/common/error.h"
#include "dh_vlm/text/tokenizer.h"
#include "dh_vlm/text/tokenizer_text.h"

#include "fuzz_scratch.h"

#include <cstdint>
#include <cstring>
#include <string>
#include <vector>

#ifndef DH_VLM_TEST_DATA_DIR
#error "DH_VLM_TEST_DATA_DIR must name test/data (the fixed tokenizer of fuzzTokenizerEncode)"
#endif

namespace dh_vlm_fuzz
{
// Encodes and decodes text, checking the round trip the tokenizer promises (tokenizer.h):
// decode(encode(x)) == x whenever the normalizer leaves x unchanged.
inline void checkRoundTrip(const dh_vlm::text::Tokenizer& tok, const std::string& text, bool parse_special)
{
  const std::vector<int32_t> ids = tok.encode(text, parse_special);
  for (int32_t id : ids)
    require(id >= 0 && id < tok.vocabSize(), "tokenizer: encode gave an id outside the vocabulary");
  const std::string back = tok.decode(ids);
  if (!tok.normalizesNfc() || dh_vlm::text::nfcNormalize(text) == text)
    require(back == text, "tokenizer: decode(encode(x)) != x");
  std::string pieces;
  for (int32_t id : ids)
    pieces += tok.decodeToken(id);
  require(pieces == back, "tokenizer: decodeToken pieces differ from decode");
}

// tokenizer.json text: load (validation throws dh_vlm::Error), then a round trip of a fixed
// sample through whatever vocabulary, merges, regex and added tokens the file declares.
inline void fuzzTokenizerJson(const uint8_t* data, std::size_t size)
{
  const std::string text(reinterpret_cast<const char*>(data), size);
  const dh_vlm::text::Tokenizer tok = dh_vlm::text::Tokenizer::fromJsonText(text, "fuzz/tokenizer.json");
  for (const auto& added : tok.addedTokens())
    require(tok.tokenToId(added.content) == added.id, "tokenizer: added token lookup");
  checkRoundTrip(tok, "Hello, world! 12345 \xe4\xbd\xa0\xe5\xa5\xbd <|im_start|>user\n\xff\xfe", true);
  checkRoundTrip(tok, "  tabs\t\tand\r\nnewlines  ", false);
}

inline const dh_vlm::text::Tokenizer& testTokenizer()
{
  static const dh_vlm::text::Tokenizer tok =
      dh_vlm::text::Tokenizer::fromFile(std::string(DH_VLM_TEST_DATA_DIR) + "/tokenizer/tokenizer.json");
  return tok;
}

// Arbitrary bytes through the test tokenizer (test/data/tokenizer): the first byte picks
// parse_special (bit 0) and whether the rest is also decoded as little-endian int32 ids (bit 1,
// where unknown ids must be refused with dh_vlm::Error); the rest is the text.
inline void fuzzTokenizerEncode(const uint8_t* data, std::size_t size)
{
  if (size == 0)
    return;
  const dh_vlm::text::Tokenizer& tok = testTokenizer();
  const std::string text(reinterpret_cast<const char*>(data + 1), size - 1);
  checkRoundTrip(tok, text, (data[0] & 1) != 0);
  if ((data[0] & 2) != 0)
  {
    std::vector<int32_t> ids((size - 1) / 4);
    if (!ids.empty())
      std::memcpy(ids.data(), data + 1, ids.size() * 4);
    bool known = true;
    for (int32_t id : ids)
      known = known && id >= 0 && id < tok.vocabSize();
    try
    {
      tok.decode(ids, (data[0] & 4) != 0);
    }
    catch (const dh_vlm::Error&)
    {
      require(!known, "tokenizer: decode refused ids inside the vocabulary");
    }
  }
  tok.preTokenize(text, (data[0] & 1) != 0);
}

}  // namespace dh_vlm_fuzz

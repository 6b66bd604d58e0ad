// Byte-level BPE tokenizer loaded from a Hugging Face tokenizer.json (the Qwen2 / GPT-2 kind):
// added tokens are split out first, the rest is NFC-normalized (when the file asks for it),
// pre-tokenized with the file's split regex, mapped to the GPT-2 byte alphabet and merged by
// rank. Also the Qwen chat template. Any byte string encodes, and decode(encode(x)) == x for
// every x that the normalizer leaves unchanged (all x without normalizer; NFC text with NFC).
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

namespace dh_vlm
{
namespace text
{
struct AddedToken
{
  int32_t id = -1;
  std::string content;
  bool special = false;
};

class Tokenizer
{
public:
  // Reads and validates a tokenizer.json. Throws dh_vlm::Error naming the file and the field
  // (e.g. "model.merges[12]") on any problem: missing file, malformed JSON, unsupported
  // normalizer/pre-tokenizer/decoder, merges referring to unknown tokens, clashing ids, ...
  static Tokenizer fromFile(const std::string& path);
  // Same from the JSON text; source names it in errors.
  static Tokenizer fromJsonText(const std::string& json_text, const std::string& source);

  // Text (any bytes) -> token ids. Non-special added tokens are always matched; special ones
  // only when parse_special is true (otherwise their text is tokenized like any other text).
  std::vector<int32_t> encode(const std::string& text, bool parse_special = true) const;
  // Ids -> raw bytes (not replaced by U+FFFD where they are not valid UTF-8, so that invalid
  // input round trips). Added tokens come out verbatim; with skip_special, special ones are
  // left out. Throws dh_vlm::Error for ids that name no token.
  std::string decode(const std::vector<int32_t>& ids, bool skip_special = false) const;
  // Bytes of one token (for streaming output); a token may hold part of a UTF-8 character.
  std::string decodeToken(int32_t id) const;

  // The pieces that BPE runs on, as raw bytes: added tokens split out, normalized and split by
  // the pre-tokenizer regex (added tokens appear as their content).
  std::vector<std::string> preTokenize(const std::string& text, bool parse_special = true) const;

  // Id of a token given in its vocabulary spelling (byte-level string, or added token content);
  // -1 when there is none.
  int32_t tokenToId(const std::string& token) const;
  // Vocabulary spelling of an id; throws dh_vlm::Error when no token has it.
  const std::string& idToToken(int32_t id) const;
  bool isSpecial(int32_t id) const;
  // One more than the largest id (model.vocab and added_tokens together).
  int32_t vocabSize() const;
  const std::vector<AddedToken>& addedTokens() const;
  bool normalizesNfc() const;
  std::size_t mergeCount() const;

  struct Impl;

private:
  explicit Tokenizer(std::shared_ptr<Impl> impl);
  std::shared_ptr<Impl> impl_;  // immutable after loading except a thread-safe word cache
};

struct ChatMessage
{
  std::string role;  // "system", "user", "assistant", ...
  std::string content;
};

// System prompt that Qwen2-Instruct's chat template inserts when the first message is not a
// system message.
extern const char* const kQwen2DefaultSystemPrompt;
// The one Qwen2.5-Instruct's template inserts instead (pass it as default_system for those models).
extern const char* const kQwen25DefaultSystemPrompt;

// Qwen (ChatML) chat template: "<|im_start|>ROLE\nCONTENT<|im_end|>\n" per message, a
// "<|im_start|>system\nDEFAULT<|im_end|>\n" first when the first message is not a system one
// and default_system is not empty, and "<|im_start|>assistant\n" at the end when
// add_generation_prompt is true.
std::string applyChatTemplate(const std::vector<ChatMessage>& messages, bool add_generation_prompt,
                              const std::string& default_system = kQwen2DefaultSystemPrompt);

}  // namespace text
}  // namespace dh_vlm

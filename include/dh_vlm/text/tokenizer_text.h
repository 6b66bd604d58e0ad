// Text-level building blocks of the byte-level BPE tokenizer: the GPT-2 byte <-> unicode
// mapping, strict UTF-8 validation (so that invalid bytes can be split out instead of
// failing), NFC normalization (ICU) and the pre-tokenizer regex split (PCRE2 with Unicode
// properties). Shared by the tokenizer and the BPE trainer so that both split text the same way.
#pragma once

#include <array>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

namespace dh_vlm
{
namespace text
{
// Qwen2's pre-tokenizer split regex (tokenizer.json: pre_tokenizer.pretokenizers[0].pattern.Regex).
extern const char* const kQwen2SplitPattern;
// GPT-2's regex, used by a plain ByteLevel pre-tokenizer with use_regex = true.
extern const char* const kGpt2SplitPattern;

// GPT-2 byte-level alphabet: byte b -> code point. Printable Latin-1 bytes ('!'..'~',
// U+00A1..U+00AC, U+00AE..U+00FF) map to themselves; the other 68 bytes map in increasing
// order to U+0100, U+0101, ... (so 0x00 -> U+0100, 0x20 -> U+0120 'Ġ', 0x0A -> U+010A 'Ċ').
const std::array<uint32_t, 256>& byteToCodepoint();
// Same mapping, each entry already encoded as UTF-8.
const std::array<std::string, 256>& byteToUnicode();

// Bytes -> byte-level string (each byte becomes the UTF-8 encoding of its mapped code point).
std::string bytesToByteLevel(const std::string& bytes);
// Byte-level string -> bytes. Returns false (and leaves *bytes unspecified) when the input is
// not valid UTF-8 or holds a code point outside the byte-level alphabet.
bool byteLevelToBytes(const std::string& byte_level, std::string* bytes);

// Appends the UTF-8 encoding of a code point (<= U+10FFFF, no surrogates) to *out.
void appendUtf8(uint32_t codepoint, std::string* out);

// Length of the well-formed UTF-8 sequence at text[pos] (1..4), or 0 when the bytes there are
// not a well-formed sequence (stray continuation byte, overlong form, surrogate, > U+10FFFF,
// truncated sequence). Same rules as Unicode's "well-formed UTF-8" table.
std::size_t utf8SequenceLength(const std::string& text, std::size_t pos);

// A piece of a byte string: either a maximal run of well-formed UTF-8, or one byte that is not
// part of any well-formed sequence.
struct Utf8Piece
{
  std::string text;
  bool valid;
};
// Splits bytes into maximal valid runs and single invalid bytes; concatenating the pieces
// gives back the input.
std::vector<Utf8Piece> splitValidUtf8(const std::string& bytes);

// NFC normalization (ICU). Invalid bytes are kept as they are and act as boundaries: only the
// valid runs between them are normalized.
std::string nfcNormalize(const std::string& bytes);

// Splits text with a regex in Hugging Face's "Isolated" manner: each match is one piece and
// so is each non-empty stretch between matches. Invalid UTF-8 bytes are split out first, each
// as its own piece, and the regex runs on the valid runs between them, so any byte string
// splits and the pieces concatenate back to the input.
class RegexSplitter
{
public:
  // Compiles with PCRE2_UTF | PCRE2_UCP (Unicode \p{L}, \p{N}, \s). Throws dh_vlm::Error naming
  // file and field when the pattern does not compile.
  RegexSplitter(const std::string& pattern, const std::string& file, const std::string& field);

  std::vector<std::string> split(const std::string& text) const;
  const std::string& pattern() const
  {
    return pattern_;
  }

private:
  void splitValid(const std::string& text, std::vector<std::string>* pieces) const;

  std::string pattern_;
  std::shared_ptr<void> code_;  // pcre2_code_8, freed with pcre2_code_free
};

// Leftmost-longest search of literal strings (added tokens) in text.
class LiteralMatcher
{
public:
  LiteralMatcher() = default;
  // Literals must be non-empty; index i in matches refers to literals[i].
  explicit LiteralMatcher(const std::vector<std::string>& literals);

  struct Match
  {
    std::size_t begin;
    std::size_t length;
    std::size_t literal;
  };
  // Non-overlapping matches, scanning left to right and taking the longest literal that starts
  // at the leftmost position.
  std::vector<Match> findAll(const std::string& text) const;
  bool empty() const
  {
    return literals_.empty();
  }

private:
  std::vector<std::string> literals_;
  std::array<std::vector<std::size_t>, 256> by_first_byte_;  // literal indices, longest first
};

}  // namespace text
}  // namespace dh_vlm

// Byte-level alphabet, UTF-8 validation, NFC (ICU) and regex pre-tokenization (PCRE2) for the
// byte-level BPE tokenizer and trainer.
#include "dh_vlm/text/tokenizer_text.h"

#define PCRE2_CODE_UNIT_WIDTH 8
#include <pcre2.h>
#include <unicode/bytestream.h>
#include <unicode/normalizer2.h>
#include <unicode/stringpiece.h>

#include <algorithm>

#include "dh_vlm/common/error.h"

namespace dh_vlm
{
namespace text
{
const char* const kQwen2SplitPattern =
    R"((?i:'s|'t|'re|'ve|'m|'ll|'d)|[^\r\n\p{L}\p{N}]?\p{L}+|\p{N}| ?[^\s\p{L}\p{N}]+[\r\n]*|\s*[\r\n]+|\s+(?!\S)|\s+)";
const char* const kGpt2SplitPattern = R"('s|'t|'re|'ve|'m|'ll|'d| ?\p{L}+| ?\p{N}+| ?[^\s\p{L}\p{N}]+|\s+(?!\S)|\s+)";

namespace
{
std::array<uint32_t, 256> makeByteToCodepoint()
{
  std::array<uint32_t, 256> table{};
  uint32_t next = 256;
  for (uint32_t b = 0; b < 256; ++b)
  {
    const bool printable = (b >= '!' && b <= '~') || (b >= 0xA1 && b <= 0xAC) || (b >= 0xAE && b <= 0xFF);
    table[b] = printable ? b : next++;
  }
  return table;
}

std::string pcre2Message(int code)
{
  PCRE2_UCHAR buffer[256];
  if (pcre2_get_error_message(code, buffer, sizeof(buffer)) < 0)
    return "PCRE2 error " + std::to_string(code);
  return std::string(reinterpret_cast<const char*>(buffer));
}
}  // namespace

const std::array<uint32_t, 256>& byteToCodepoint()
{
  static const std::array<uint32_t, 256> table = makeByteToCodepoint();
  return table;
}

const std::array<std::string, 256>& byteToUnicode()
{
  static const std::array<std::string, 256> table = []
  {
    std::array<std::string, 256> t;
    for (int b = 0; b < 256; ++b)
      appendUtf8(byteToCodepoint()[b], &t[b]);
    return t;
  }();
  return table;
}

void appendUtf8(uint32_t cp, std::string* out)
{
  if (cp < 0x80)
  {
    out->push_back(static_cast<char>(cp));
  }
  else if (cp < 0x800)
  {
    out->push_back(static_cast<char>(0xC0 | (cp >> 6)));
    out->push_back(static_cast<char>(0x80 | (cp & 0x3F)));
  }
  else if (cp < 0x10000)
  {
    out->push_back(static_cast<char>(0xE0 | (cp >> 12)));
    out->push_back(static_cast<char>(0x80 | ((cp >> 6) & 0x3F)));
    out->push_back(static_cast<char>(0x80 | (cp & 0x3F)));
  }
  else
  {
    out->push_back(static_cast<char>(0xF0 | (cp >> 18)));
    out->push_back(static_cast<char>(0x80 | ((cp >> 12) & 0x3F)));
    out->push_back(static_cast<char>(0x80 | ((cp >> 6) & 0x3F)));
    out->push_back(static_cast<char>(0x80 | (cp & 0x3F)));
  }
}

std::string bytesToByteLevel(const std::string& bytes)
{
  const auto& table = byteToUnicode();
  std::string out;
  out.reserve(bytes.size() * 2);
  for (unsigned char c : bytes)
    out += table[c];
  return out;
}

bool byteLevelToBytes(const std::string& byte_level, std::string* bytes)
{
  // Inverse table over the 324 code points U+0000..U+0143 that the alphabet uses.
  static const std::array<int, 0x144> inverse = []
  {
    std::array<int, 0x144> inv;
    inv.fill(-1);
    for (int b = 0; b < 256; ++b)
      inv[byteToCodepoint()[b]] = b;
    return inv;
  }();
  bytes->clear();
  std::size_t pos = 0;
  while (pos < byte_level.size())
  {
    const std::size_t len = utf8SequenceLength(byte_level, pos);
    if (len == 0 || len > 2)
      return false;
    uint32_t cp = static_cast<unsigned char>(byte_level[pos]);
    if (len == 2)
      cp = ((cp & 0x1F) << 6) | (static_cast<unsigned char>(byte_level[pos + 1]) & 0x3F);
    if (cp >= inverse.size() || inverse[cp] < 0)
      return false;
    bytes->push_back(static_cast<char>(inverse[cp]));
    pos += len;
  }
  return true;
}

std::size_t utf8SequenceLength(const std::string& text, std::size_t pos)
{
  const std::size_t n = text.size();
  auto at = [&](std::size_t i) { return static_cast<unsigned char>(text[i]); };
  auto cont = [&](std::size_t i, unsigned char lo = 0x80, unsigned char hi = 0xBF)
  { return i < n && at(i) >= lo && at(i) <= hi; };
  const unsigned char c = at(pos);
  if (c < 0x80)
    return 1;
  if (c >= 0xC2 && c <= 0xDF)
    return cont(pos + 1) ? 2 : 0;
  if (c >= 0xE0 && c <= 0xEF)
  {
    // E0: no overlong forms; ED: no surrogates.
    const unsigned char lo = c == 0xE0 ? 0xA0 : 0x80;
    const unsigned char hi = c == 0xED ? 0x9F : 0xBF;
    return cont(pos + 1, lo, hi) && cont(pos + 2) ? 3 : 0;
  }
  if (c >= 0xF0 && c <= 0xF4)
  {
    // F0: no overlong forms; F4: nothing above U+10FFFF.
    const unsigned char lo = c == 0xF0 ? 0x90 : 0x80;
    const unsigned char hi = c == 0xF4 ? 0x8F : 0xBF;
    return cont(pos + 1, lo, hi) && cont(pos + 2) && cont(pos + 3) ? 4 : 0;
  }
  return 0;
}

std::vector<Utf8Piece> splitValidUtf8(const std::string& bytes)
{
  std::vector<Utf8Piece> pieces;
  std::size_t run_begin = 0;
  std::size_t pos = 0;
  while (pos < bytes.size())
  {
    const std::size_t len = utf8SequenceLength(bytes, pos);
    if (len > 0)
    {
      pos += len;
      continue;
    }
    if (pos > run_begin)
      pieces.push_back({bytes.substr(run_begin, pos - run_begin), true});
    pieces.push_back({bytes.substr(pos, 1), false});
    run_begin = ++pos;
  }
  if (pos > run_begin)
    pieces.push_back({bytes.substr(run_begin, pos - run_begin), true});
  return pieces;
}

std::string nfcNormalize(const std::string& bytes)
{
  UErrorCode status = U_ZERO_ERROR;
  const icu::Normalizer2* nfc = icu::Normalizer2::getNFCInstance(status);
  if (U_FAILURE(status))
    throw Error("", "normalizer", std::string("ICU NFC normalizer unavailable: ") + u_errorName(status));
  std::string out;
  out.reserve(bytes.size());
  for (const Utf8Piece& piece : splitValidUtf8(bytes))
  {
    if (!piece.valid)
    {
      out += piece.text;
      continue;
    }
    const icu::StringPiece src(piece.text.data(), static_cast<int32_t>(piece.text.size()));
    if (nfc->isNormalizedUTF8(src, status) && U_SUCCESS(status))
    {
      out += piece.text;
      continue;
    }
    status = U_ZERO_ERROR;
    icu::StringByteSink<std::string> sink(&out);
    nfc->normalizeUTF8(0, src, sink, nullptr, status);
    if (U_FAILURE(status))
      throw Error("", "normalizer", std::string("ICU NFC normalization failed: ") + u_errorName(status));
  }
  return out;
}

RegexSplitter::RegexSplitter(const std::string& pattern, const std::string& file, const std::string& field)
    : pattern_(pattern)
{
  int error_code = 0;
  PCRE2_SIZE error_offset = 0;
  pcre2_code* code = pcre2_compile(reinterpret_cast<PCRE2_SPTR>(pattern.data()), pattern.size(), PCRE2_UTF | PCRE2_UCP,
                                   &error_code, &error_offset, nullptr);
  if (code == nullptr)
    throw Error(file, field,
                "regex does not compile at offset " + std::to_string(error_offset) + ": " + pcre2Message(error_code));
  // JIT is only a speed-up; the interpreter is used where it is unavailable.
  pcre2_jit_compile(code, PCRE2_JIT_COMPLETE);
  code_ = std::shared_ptr<void>(code, [](void* p) { pcre2_code_free(static_cast<pcre2_code*>(p)); });
}

std::vector<std::string> RegexSplitter::split(const std::string& text) const
{
  std::vector<std::string> pieces;
  for (const Utf8Piece& piece : splitValidUtf8(text))
  {
    if (piece.valid)
      splitValid(piece.text, &pieces);
    else
      pieces.push_back(piece.text);
  }
  return pieces;
}

void RegexSplitter::splitValid(const std::string& text, std::vector<std::string>* pieces) const
{
  auto* code = static_cast<pcre2_code*>(code_.get());
  std::unique_ptr<pcre2_match_data, void (*)(pcre2_match_data*)> match(
      pcre2_match_data_create_from_pattern(code, nullptr), pcre2_match_data_free);
  const auto* subject = reinterpret_cast<PCRE2_SPTR>(text.data());
  const std::size_t n = text.size();
  std::size_t offset = 0;
  std::size_t last = 0;  // end of the last emitted piece
  while (offset < n)
  {
    // The text was validated by splitValidUtf8, so PCRE2 need not check it again on every call.
    int rc = pcre2_match(code, subject, n, offset, PCRE2_NO_UTF_CHECK, match.get(), nullptr);
    if (rc == PCRE2_ERROR_JIT_STACKLIMIT)
      rc = pcre2_match(code, subject, n, offset, PCRE2_NO_UTF_CHECK | PCRE2_NO_JIT, match.get(), nullptr);
    if (rc == PCRE2_ERROR_NOMATCH)
      break;
    if (rc < 0)
      throw Error("", "pre_tokenizer", "regex match failed: " + pcre2Message(rc));
    const PCRE2_SIZE* ovector = pcre2_get_ovector_pointer(match.get());
    const std::size_t begin = ovector[0];
    const std::size_t end = ovector[1];
    if (end == begin)
    {
      // An empty match yields no piece; step over one character so the scan moves on.
      offset = begin + std::max<std::size_t>(1, utf8SequenceLength(text, begin));
      continue;
    }
    if (begin > last)
      pieces->push_back(text.substr(last, begin - last));
    pieces->push_back(text.substr(begin, end - begin));
    last = offset = end;
  }
  if (last < n)
    pieces->push_back(text.substr(last));
}

LiteralMatcher::LiteralMatcher(const std::vector<std::string>& literals) : literals_(literals)
{
  for (std::size_t i = 0; i < literals_.size(); ++i)
  {
    if (literals_[i].empty())
      throw Error("", "literal", "empty literal");
    by_first_byte_[static_cast<unsigned char>(literals_[i][0])].push_back(i);
  }
  for (auto& list : by_first_byte_)
    std::stable_sort(list.begin(), list.end(),
                     [this](std::size_t a, std::size_t b) { return literals_[a].size() > literals_[b].size(); });
}

std::vector<LiteralMatcher::Match> LiteralMatcher::findAll(const std::string& text) const
{
  std::vector<Match> matches;
  if (literals_.empty())
    return matches;
  std::size_t pos = 0;
  while (pos < text.size())
  {
    bool found = false;
    for (std::size_t index : by_first_byte_[static_cast<unsigned char>(text[pos])])
    {
      const std::string& lit = literals_[index];
      if (text.compare(pos, lit.size(), lit) == 0)
      {
        matches.push_back({pos, lit.size(), index});
        pos += lit.size();
        found = true;
        break;
      }
    }
    if (!found)
      ++pos;
  }
  return matches;
}

}  // namespace text
}  // namespace dh_vlm

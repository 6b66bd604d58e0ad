// tokenize: encodes text with a tokenizer.json and prints the ids, or decodes ids.
//
//   tokenize --tokenizer tokenizer.json --text "Hello world"       # ids on one line
//   tokenize --tokenizer tokenizer.json --file input.txt [--lines] # --lines: one line of ids per input line
//   tokenize --tokenizer tokenizer.json --decode 9707 1879          # text
//   [--no-special]: special-token text is tokenized as ordinary text; [--pieces]: print tokens too
#include <fstream>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

#include "dh_vlm/common/error.h"
#include "dh_vlm/text/tokenizer.h"

namespace
{
void usage(std::ostream& out)
{
  out << "usage: tokenize --tokenizer tokenizer.json (--text TEXT | --file FILE [--lines] | --decode ID...)\n"
         "                [--no-special] [--pieces]\n";
}

void printIds(const dh_vlm::text::Tokenizer& tok, const std::vector<int32_t>& ids, bool pieces)
{
  for (std::size_t i = 0; i < ids.size(); ++i)
    std::cout << (i ? " " : "") << ids[i];
  std::cout << "\n";
  if (pieces)
  {
    for (std::size_t i = 0; i < ids.size(); ++i)
      std::cout << (i ? " " : "") << tok.idToToken(ids[i]);
    std::cout << "\n";
  }
}
}  // namespace

int main(int argc, char** argv)
{
  std::string tokenizer_path, text, file;
  bool have_text = false, lines = false, parse_special = true, pieces = false, decode = false;
  std::vector<int32_t> ids;
  try
  {
    for (int i = 1; i < argc; ++i)
    {
      const std::string arg = argv[i];
      auto value = [&]() -> std::string
      {
        if (i + 1 >= argc)
          throw dh_vlm::Error("", arg, "missing value");
        return argv[++i];
      };
      if (arg == "--tokenizer")
        tokenizer_path = value();
      else if (arg == "--text")
      {
        text = value();
        have_text = true;
      }
      else if (arg == "--file")
        file = value();
      else if (arg == "--lines")
        lines = true;
      else if (arg == "--no-special")
        parse_special = false;
      else if (arg == "--pieces")
        pieces = true;
      else if (arg == "--decode")
      {
        decode = true;
        while (i + 1 < argc && std::string(argv[i + 1]).rfind("--", 0) != 0)
        {
          const std::string v = argv[++i];
          std::size_t used = 0;
          long id = -1;
          try
          {
            id = std::stol(v, &used);
          }
          catch (const std::exception&)
          {
            used = 0;
          }
          if (used != v.size())
            throw dh_vlm::Error("", "--decode", "not an integer id: '" + v + "'");
          ids.push_back(static_cast<int32_t>(id));
        }
      }
      else if (arg == "--help" || arg == "-h")
      {
        usage(std::cout);
        return 0;
      }
      else
        throw dh_vlm::Error("", arg, "unknown option");
    }
    if (tokenizer_path.empty() ||
        (static_cast<int>(have_text) + static_cast<int>(!file.empty()) + static_cast<int>(decode)) != 1)
    {
      usage(std::cerr);
      return 2;
    }
    const dh_vlm::text::Tokenizer tok = dh_vlm::text::Tokenizer::fromFile(tokenizer_path);
    if (decode)
    {
      std::cout << tok.decode(ids) << "\n";
      return 0;
    }
    if (!file.empty())
    {
      std::ifstream in(file, std::ios::binary);
      if (!in)
        throw dh_vlm::Error(file, "", "cannot open input file");
      if (lines)
      {
        std::string line;
        while (std::getline(in, line))
          printIds(tok, tok.encode(line, parse_special), pieces);
        return 0;
      }
      std::ostringstream all;
      all << in.rdbuf();
      text = all.str();
    }
    printIds(tok, tok.encode(text, parse_special), pieces);
  }
  catch (const std::exception& e)
  {
    std::cerr << "tokenize: " << e.what() << "\n";
    return 1;
  }
  return 0;
}

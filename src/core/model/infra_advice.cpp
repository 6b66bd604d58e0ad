// Text form of the infrastructure advice: writer and strict parser (contract in the header).
#include "dh_vlm/model/infra_advice.h"

#include <cctype>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <sstream>

#include "dh_vlm/common/error.h"

namespace dh_vlm
{
namespace model
{
namespace
{
const char kAdvicePrefix[] = "advice: ";
const char kWaypointsPrefix[] = "waypoints: ";

bool startsWith(const std::string& s, const std::string& prefix)
{
  return s.compare(0, prefix.size(), prefix) == 0;
}

std::string oneDecimal(double v)
{
  char buf[64];
  std::snprintf(buf, sizeof(buf), "%.1f", v);
  std::string s(buf);
  return s == "-0.0" ? "0.0" : s;
}

// Reads a decimal number at s[i] (C locale, strtod syntax without hex or inf/nan words);
// advances i. False when none is there.
bool readNumber(const std::string& s, size_t& i, double& value, std::string& text)
{
  size_t j = i;
  if (j < s.size() && (s[j] == '-' || s[j] == '+'))
    ++j;
  const size_t digits_begin = j;
  while (j < s.size() && (std::isdigit(static_cast<unsigned char>(s[j])) || s[j] == '.'))
    ++j;
  if (j < s.size() && (s[j] == 'e' || s[j] == 'E'))
  {
    size_t k = j + 1;
    if (k < s.size() && (s[k] == '-' || s[k] == '+'))
      ++k;
    if (k < s.size() && std::isdigit(static_cast<unsigned char>(s[k])))
    {
      j = k;
      while (j < s.size() && std::isdigit(static_cast<unsigned char>(s[j])))
        ++j;
    }
  }
  // Take the run up to the next delimiter so that "nan", "1.2.3" or "4x" are reported whole.
  size_t end = j;
  while (end < s.size() && s[end] != ',' && s[end] != ')' && s[end] != ' ')
    ++end;
  text = s.substr(i, end - i);
  if (end != j || j == digits_begin)
    return false;
  char* parse_end = nullptr;
  value = std::strtod(text.c_str(), &parse_end);
  if (parse_end != text.c_str() + text.size())
    return false;
  i = end;
  return true;
}

AdviceParseResult fail(const std::string& why)
{
  AdviceParseResult r;
  r.error = why;
  return r;
}

}  // namespace

std::string formatAdvice(const InfraAdvice& advice)
{
  if (advice.text.empty())
    throw Error("", "advice.text", "empty");
  if (advice.text.find('\n') != std::string::npos || advice.text.find('\r') != std::string::npos)
    throw Error("", "advice.text", "holds a line break");
  if (advice.waypoints.size() != static_cast<size_t>(kAdviceWaypoints))
    throw Error("", "advice.waypoints",
                std::to_string(advice.waypoints.size()) + " points, expected " + std::to_string(kAdviceWaypoints));
  std::string out = kAdvicePrefix + advice.text + "\n" + kWaypointsPrefix;
  for (size_t i = 0; i < advice.waypoints.size(); ++i)
  {
    const Eigen::Vector2d& p = advice.waypoints[i];
    for (int c = 0; c < 2; ++c)
    {
      // Rounded as printed, so that a written value near the limit never parses as out of range.
      const double printed = std::strtod(oneDecimal(p[c]).c_str(), nullptr);
      if (!std::isfinite(p[c]) || std::abs(printed) > kAdviceMaxCoordinate)
        throw Error("", "advice.waypoints[" + std::to_string(i) + "]",
                    "coordinate not finite or beyond " + oneDecimal(kAdviceMaxCoordinate) + " m");
    }
    out += (i ? " (" : "(") + oneDecimal(p.x()) + ", " + oneDecimal(p.y()) + ")";
  }
  return out;
}

AdviceParseResult parseAdvice(const std::string& text)
{
  std::vector<std::string> lines;
  {
    std::string line;
    std::istringstream in(text);
    while (std::getline(in, line))
    {
      if (!line.empty() && line.back() == '\r')
        line.pop_back();
      lines.push_back(line);
    }
  }
  while (!lines.empty() && lines.back().find_first_not_of(" \t") == std::string::npos)
    lines.pop_back();
  if (lines.empty())
    return fail("line 1: missing (empty text)");
  if (!startsWith(lines[0], kAdvicePrefix))
    return fail("line 1: does not start with \"advice: \"");
  AdviceParseResult r;
  r.advice.text = lines[0].substr(sizeof(kAdvicePrefix) - 1);
  if (r.advice.text.find_first_not_of(" \t") == std::string::npos)
    return fail("line 1: empty advice sentence");
  if (lines.size() < 2)
    return fail("line 2: missing (no waypoints line)");
  if (lines.size() > 2)
    return fail("line 3: unexpected text after the waypoints line");
  const std::string& w = lines[1];
  if (!startsWith(w, kWaypointsPrefix))
    return fail("line 2: does not start with \"waypoints: \"");
  size_t i = sizeof(kWaypointsPrefix) - 1;
  int pair = 0;
  while (true)
  {
    while (i < w.size() && w[i] == ' ')
      ++i;
    if (i >= w.size())
      break;
    ++pair;
    const std::string where = "line 2: pair " + std::to_string(pair) + ": ";
    if (w[i] != '(')
      return fail(where + "expected '(' at column " + std::to_string(i + 1));
    ++i;
    double xy[2];
    for (int c = 0; c < 2; ++c)
    {
      while (i < w.size() && w[i] == ' ')
        ++i;
      std::string num;
      if (!readNumber(w, i, xy[c], num))
        return fail(where + (c ? "y" : "x") + " is not a number: \"" + num + "\"");
      if (!std::isfinite(xy[c]))
        return fail(where + (c ? "y" : "x") + " is not finite");
      if (std::abs(xy[c]) > kAdviceMaxCoordinate)
        return fail(where + (c ? "y" : "x") + " = " + num + " m is beyond " + oneDecimal(kAdviceMaxCoordinate) + " m");
      while (i < w.size() && w[i] == ' ')
        ++i;
      const char expected = c ? ')' : ',';
      if (i >= w.size() || w[i] != expected)
        return fail(where + "expected '" + std::string(1, expected) + "' at column " + std::to_string(i + 1));
      ++i;
    }
    r.advice.waypoints.emplace_back(xy[0], xy[1]);
  }
  if (pair != kAdviceWaypoints)
    return fail("line 2: " + std::to_string(pair) + " waypoint pairs, expected " + std::to_string(kAdviceWaypoints));
  r.advice.dt = kAdviceDt;
  r.ok = true;
  return r;
}

}  // namespace model
}  // namespace dh_vlm

// Error type of the core library: every failure on bad input names the file and the
// field (or tensor, or parameter) it concerns, so that users can fix their data.
#pragma once

#include <stdexcept>
#include <string>

namespace dh_vlm
{
class Error : public std::runtime_error
{
public:
  // what() reads "<file>: <field>: <message>", leaving out empty parts.
  Error(const std::string& file, const std::string& field, const std::string& message);
  explicit Error(const std::string& message);

  const std::string& file() const
  {
    return file_;
  }
  const std::string& field() const
  {
    return field_;
  }

private:
  std::string file_;
  std::string field_;
};

}  // namespace dh_vlm

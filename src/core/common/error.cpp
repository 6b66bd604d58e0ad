// Error formatting shared by all core modules.
#include "dh_vlm/common/error.h"

namespace dh_vlm
{
namespace
{
std::string compose(const std::string& file, const std::string& field, const std::string& message)
{
  std::string out;
  if (!file.empty())
    out += file + ": ";
  if (!field.empty())
    out += field + ": ";
  return out + message;
}
}  // namespace

Error::Error(const std::string& file, const std::string& field, const std::string& message)
  : std::runtime_error(compose(file, field, message)), file_(file), field_(field)
{
}

Error::Error(const std::string& message) : std::runtime_error(message)
{
}

}  // namespace dh_vlm

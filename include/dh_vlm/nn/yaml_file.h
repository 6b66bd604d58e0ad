// Reading one YAML configuration file as a mapping, with the errors every config loader of
// the engine and the model reports the same way (file named, reason given).
#pragma once

#include <string>

#include <yaml-cpp/yaml.h>

#include "dh_vlm/common/error.h"

namespace dh_vlm
{
namespace nn
{
// The top-level mapping of `path`; throws Error for a missing file, invalid YAML or a
// top level that is not a mapping.
inline YAML::Node loadYamlMapping(const std::string& path)
{
  YAML::Node n;
  try
  {
    n = YAML::LoadFile(path);
  }
  catch (const YAML::BadFile&)
  {
    throw Error(path, "", "cannot open");
  }
  catch (const YAML::Exception& e)
  {
    throw Error(path, "", std::string("not valid YAML: ") + e.what());
  }
  if (!n.IsMap())
    throw Error(path, "", "top level is not a mapping");
  return n;
}
}  // namespace nn
}  // namespace dh_vlm

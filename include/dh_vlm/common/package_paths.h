// Locating the package's own files (config/, models/) from a tool or a nodelet: the shipped
// defaults must be found in a source checkout (devel or build folders below it) and in an
// install space (share/dh_vlm/...), without ROS and without the caller knowing which.
#pragma once

#include <string>

namespace dh_vlm
{
// `relative` (e.g. "models/ego-tiny") under, in this order: $env_var (a folder standing in for
// the relative path's first component, e.g. DH_VLM_MODELS_DIR for "models/..."), then
// $DH_VLM_PACKAGE_DIR (a package root, e.g. a source checkout, for tools run from elsewhere), then every
// folder above this library (libdh_vlm_common.so: nodelets run in nodelet's own executable) and
// above the running executable, as P/relative and P/share/dh_vlm/relative. Throws
// dh_vlm::Error naming `relative` and the variable when none exists.
std::string findPackagePath(const std::string& relative, const std::string& env_var);

// A model config the tools name by file (e.g. "dhvlm-ego-tiny.yaml", "tiny.yaml"): `name` itself
// when it is a file, else $DH_VLM_CONFIG_DIR/name (that variable names the config/models folder),
// else config/models/name by findPackagePath. Errors name `flag` (the tool's option).
std::string findModelConfig(const std::string& name, const std::string& flag);

}  // namespace dh_vlm

// Reading the parameters of the ROS wrappers: once, at start-up, from the private node handle.
// A required parameter that is missing or of the wrong type is a start-up error (dh_vlm::Error
// naming the fully resolved parameter), so that a launch file that forgot it fails loudly.
#pragma once

#include "dh_vlm/common/error.h"

#include <ros/node_handle.h>

#include <string>

namespace dh_vlm
{
namespace rosglue
{
// The value of a required private parameter.
template <class T>
T requireParam(const ros::NodeHandle& pnh, const std::string& name)
{
  T value{};
  if (!pnh.hasParam(name))
  {
    throw Error("", pnh.resolveName(name), "required parameter is not set (see the nodelet's config/*.yaml)");
  }
  if (!pnh.getParam(name, value))
  {
    throw Error("", pnh.resolveName(name), "parameter has the wrong type");
  }
  return value;
}

// Overwrites `value` when the parameter is set; a set parameter of the wrong type is an error.
template <class T>
void optionalParam(const ros::NodeHandle& pnh, const std::string& name, T& value)
{
  if (!pnh.hasParam(name))
  {
    return;
  }
  if (!pnh.getParam(name, value))
  {
    throw Error("", pnh.resolveName(name), "parameter has the wrong type");
  }
}

// The same for a core config field of another type than XmlRpc holds (float, long, ...).
template <class Stored, class T>
void optionalParamAs(const ros::NodeHandle& pnh, const std::string& name, T& value)
{
  Stored stored = static_cast<Stored>(value);
  optionalParam(pnh, name, stored);
  value = static_cast<T>(stored);
}

}  // namespace rosglue
}  // namespace dh_vlm

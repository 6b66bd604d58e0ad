// dh_vlm/InfraVlm: the nodelet shell over rosglue::InfraVlmRos (the infrastructure model).
#include "dh_vlm/ros/infra_vlm_ros.h"
#include "model_nodelet.h"

#include <pluginlib/class_list_macros.hpp>

namespace dh_vlm
{
using InfraVlmNodelet = ModelNodelet<rosglue::InfraVlmRos>;
}  // namespace dh_vlm

PLUGINLIB_EXPORT_CLASS(dh_vlm::InfraVlmNodelet, nodelet::Nodelet)

// dh_vlm/EgoVlm: the nodelet shell over rosglue::EgoVlmRos (the ego model).
#include "dh_vlm/ros/ego_vlm_ros.h"
#include "model_nodelet.h"

#include <pluginlib/class_list_macros.hpp>

namespace dh_vlm
{
using EgoVlmNodelet = ModelNodelet<rosglue::EgoVlmRos>;
}  // namespace dh_vlm

PLUGINLIB_EXPORT_CLASS(dh_vlm::EgoVlmNodelet, nodelet::Nodelet)

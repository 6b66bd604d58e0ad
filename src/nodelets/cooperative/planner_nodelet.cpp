// dh_vlm/Planner: the nodelet shell over rosglue::PlannerRos (the planner head and safety check).
#include "dh_vlm/ros/planner_ros.h"
#include "model_nodelet.h"

#include <pluginlib/class_list_macros.hpp>

namespace dh_vlm
{
using PlannerNodelet = ModelNodelet<rosglue::PlannerRos>;
}  // namespace dh_vlm

PLUGINLIB_EXPORT_CLASS(dh_vlm::PlannerNodelet, nodelet::Nodelet)

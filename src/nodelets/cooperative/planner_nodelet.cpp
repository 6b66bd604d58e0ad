// dh_vlm/Planner: the nodelet shell over rosglue::PlannerRos (the planner head and safety check).
#include "dh_vlm/ros/planner_ros.h"

#include <nodelet/nodelet.h>
#include <pluginlib/class_list_macros.hpp>

#include <memory>

namespace dh_vlm
{
class PlannerNodelet : public nodelet::Nodelet
{
private:
  void onInit() override
  {
    try
    {
      impl_ = std::make_unique<rosglue::PlannerRos>(getNodeHandle(), getPrivateNodeHandle());
    }
    catch (const std::exception& e)
    {
      // A throw from onInit makes the manager refuse the load (and `nodelet load` exit).
      NODELET_FATAL("%s", e.what());
      throw;
    }
  }

  std::unique_ptr<rosglue::PlannerRos> impl_;
};

}  // namespace dh_vlm

PLUGINLIB_EXPORT_CLASS(dh_vlm::PlannerNodelet, nodelet::Nodelet)

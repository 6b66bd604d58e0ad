// dh_vlm/Perception: the nodelet shell over rosglue::PerceptionRos (one side's perception).
#include "dh_vlm/ros/perception_ros.h"

#include <nodelet/nodelet.h>
#include <pluginlib/class_list_macros.hpp>

#include <memory>

namespace dh_vlm
{
class PerceptionNodelet : public nodelet::Nodelet
{
private:
  void onInit() override
  {
    try
    {
      impl_ = std::make_unique<rosglue::PerceptionRos>(getNodeHandle(), getPrivateNodeHandle());
    }
    catch (const std::exception& e)
    {
      // A throw from onInit makes the manager refuse the load (and `nodelet load` exit).
      NODELET_FATAL("%s", e.what());
      throw;
    }
  }

  std::unique_ptr<rosglue::PerceptionRos> impl_;
};

}  // namespace dh_vlm

PLUGINLIB_EXPORT_CLASS(dh_vlm::PerceptionNodelet, nodelet::Nodelet)

// dh_vlm/EgoVlm: the nodelet shell over rosglue::EgoVlmRos (the ego model).
#include "dh_vlm/ros/ego_vlm_ros.h"

#include <nodelet/nodelet.h>
#include <pluginlib/class_list_macros.hpp>

#include <memory>

namespace dh_vlm
{
class EgoVlmNodelet : public nodelet::Nodelet
{
private:
  void onInit() override
  {
    try
    {
      impl_ = std::make_unique<rosglue::EgoVlmRos>(getNodeHandle(), getPrivateNodeHandle());
    }
    catch (const std::exception& e)
    {
      // A throw from onInit makes the manager refuse the load (and `nodelet load` exit).
      NODELET_FATAL("%s", e.what());
      throw;
    }
  }

  std::unique_ptr<rosglue::EgoVlmRos> impl_;
};

}  // namespace dh_vlm

PLUGINLIB_EXPORT_CLASS(dh_vlm::EgoVlmNodelet, nodelet::Nodelet)

// dh_vlm/InfraVlm: the nodelet shell over rosglue::InfraVlmRos (the infrastructure model).
#include "dh_vlm/ros/infra_vlm_ros.h"

#include <nodelet/nodelet.h>
#include <pluginlib/class_list_macros.hpp>

#include <memory>

namespace dh_vlm
{
class InfraVlmNodelet : public nodelet::Nodelet
{
private:
  void onInit() override
  {
    try
    {
      impl_ = std::make_unique<rosglue::InfraVlmRos>(getNodeHandle(), getPrivateNodeHandle());
    }
    catch (const std::exception& e)
    {
      // A throw from onInit makes the manager refuse the load (and `nodelet load` exit).
      NODELET_FATAL("%s", e.what());
      throw;
    }
  }

  std::unique_ptr<rosglue::InfraVlmRos> impl_;
};

}  // namespace dh_vlm

PLUGINLIB_EXPORT_CLASS(dh_vlm::InfraVlmNodelet, nodelet::Nodelet)

// dh_vlm/QueryFusion: the nodelet shell over rosglue::QueryFusionRos (V2X query fusion).
#include "dh_vlm/ros/query_fusion_ros.h"

#include <nodelet/nodelet.h>
#include <pluginlib/class_list_macros.hpp>

#include <memory>

namespace dh_vlm
{
class QueryFusionNodelet : public nodelet::Nodelet
{
private:
  void onInit() override
  {
    try
    {
      impl_ = std::make_unique<rosglue::QueryFusionRos>(getNodeHandle(), getPrivateNodeHandle());
    }
    catch (const std::exception& e)
    {
      // A throw from onInit makes the manager refuse the load (and `nodelet load` exit).
      NODELET_FATAL("%s", e.what());
      throw;
    }
  }

  std::unique_ptr<rosglue::QueryFusionRos> impl_;
};

}  // namespace dh_vlm

PLUGINLIB_EXPORT_CLASS(dh_vlm::QueryFusionNodelet, nodelet::Nodelet)

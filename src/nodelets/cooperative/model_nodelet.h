// The nodelet shell of a cooperative model wrapper (rosglue::InfraVlmRos, EgoVlmRos, PlannerRos):
// onInit builds the wrapper from the node handles; a throw refuses the load.
#pragma once

#include <nodelet/nodelet.h>

#include <memory>

namespace dh_vlm
{
template <class Wrapper>
class ModelNodelet : public nodelet::Nodelet
{
private:
  void onInit() override
  {
    try
    {
      impl_ = std::make_unique<Wrapper>(getNodeHandle(), getPrivateNodeHandle());
    }
    catch (const std::exception& e)
    {
      // A throw from onInit makes the manager refuse the load (and `nodelet load` exit).
      NODELET_FATAL("%s", e.what());
      throw;
    }
  }

  std::unique_ptr<Wrapper> impl_;
};

}  // namespace dh_vlm

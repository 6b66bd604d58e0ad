// Anchor of the ROS glue library: the package version, so that dh_vlm_ros always has a
// translation unit even before a nodelet is added, and tools can print what they run.
namespace dh_vlm
{
const char* packageVersion()
{
  return "0.1.0";
}
}  // namespace dh_vlm

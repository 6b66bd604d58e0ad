// The guidance-security parameters of a nodelet that signs or verifies dh_vlm/LatentGuidance
// (the infrastructure and ego VLMs), read once at start-up from its private handle, so that
// every such nodelet names them alike:
//   guidance_key_file (string, required): the shared key (hex text, model/guidance_codec.h
//     loadGuidanceKey); a relative path is taken relative to the dh_vlm package folder, so
//     "config/v2x_demo.key" names the shipped demo key (public, NOT a secret);
//   replay_window (int, default 32), replay_source_horizon (s, default 1.0),
//   accept_producer_restart (bool, default true): model::ReplayWindowConfig.
// Header-only because it uses the model library (libtorch) that dh_vlm_ros does not link:
// include it from code that links dh_vlm_model.
#pragma once

#include "dh_vlm/common/error.h"
#include "dh_vlm/model/guidance_codec.h"
#include "dh_vlm/ros/params.h"

#include <ros/node_handle.h>
#include <ros/package.h>

#include <string>

namespace dh_vlm
{
namespace rosglue
{
// The key named by ~guidance_key_file. Errors (dh_vlm::Error) name the parameter and, for the
// file's own problems, the file. A world-readable key file is accepted with a warning.
inline model::GuidanceKey loadGuidanceKeyParam(const ros::NodeHandle& pnh)
{
  std::string path = requireParam<std::string>(pnh, "guidance_key_file");
  if (path.empty())
  {
    throw Error("", pnh.resolveName("guidance_key_file"), "empty path");
  }
  if (path.front() != '/')
  {
    path = ros::package::getPath("dh_vlm") + "/" + path;
  }
  bool world_readable = false;
  model::GuidanceKey key;
  try
  {
    key = model::loadGuidanceKey(path, &world_readable);
  }
  catch (const Error& e)
  {
    throw Error(e.file(), pnh.resolveName("guidance_key_file"), e.what());
  }
  if (world_readable)
  {
    ROS_WARN_STREAM(pnh.getNamespace() << ": guidance key " << path << " (" << key.id
                                       << ") is readable by everyone: fine for the demo key, not for a real one");
  }
  return key;
}

inline model::ReplayWindowConfig readReplayWindowParams(const ros::NodeHandle& pnh)
{
  model::ReplayWindowConfig cfg;
  int window = static_cast<int>(cfg.window);
  optionalParam(pnh, "replay_window", window);
  if (window < 1 || window > 64)
  {
    throw Error("", pnh.resolveName("replay_window"), std::to_string(window) + " is outside 1..64");
  }
  cfg.window = static_cast<uint32_t>(window);
  optionalParam(pnh, "replay_source_horizon", cfg.source_horizon_s);
  if (!(cfg.source_horizon_s >= 0))
  {
    throw Error("", pnh.resolveName("replay_source_horizon"), "must be >= 0 s");
  }
  optionalParam(pnh, "accept_producer_restart", cfg.accept_producer_restart);
  return cfg;
}

}  // namespace rosglue
}  // namespace dh_vlm
